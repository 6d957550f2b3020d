"""Sliding Door Open: slide a door panel sideways along its track by the grip on its top."""

from __future__ import annotations

import mujoco
import numpy as np

from tacbench.tasks._door import (
    DARK_WOOD,
    GLASS,
    HANDLE,
    WOOD,
    DoorTask,
    add_box,
    add_capsule,
    add_grasp_site,
)
from tacbench.tasks.registry import register_task


@register_task
class SlidingDoorOpen(DoorTask):
    """Slide the door panel sideways along its track until it is at least half open.

    **Task**: a low cabinet (220 mm wide, 195 mm deep, 100 mm tall) stands on the table with its
    front towards the robot; in front of it a track (45 x 420 x 12 mm) carries a sliding door
    panel (200 mm wide, 120 mm tall, 16 mm thick, 1.0 kg, top edge 132 mm above the table) on a
    slide joint along the track, 0-170 mm to the robot's left of the cabinet (door frame +y).
    The panel is glass (friction 0.15), the handle a round grip bar (a capsule, 22 mm diameter,
    80 mm long) lying along the panel's top edge; the fingers close across it (through the
    panel's thickness), so sliding the panel along the bar relies on friction alone, and fingers
    that slid off the bar cannot drag the slippery panel.

    **Randomizations** (episode seed): the frame origin (the track's back edge, in front of the
    cabinet) at x in [0.52, 0.60] m, the closed panel's centre at y in [-0.14, 0.00] m, yaw in
    [-0.35, 0.35] rad; grip bar shifted
    along the panel by [-40, 40] mm; slide friction (``frictionloss``) in [3, 8] N and damping
    in [450, 600] N s/m. A pull at the hand's full speed asks more than the grip's friction
    holds, so the bar slides out of the grasp and the panel stops 37-54 mm open (10 seeds);
    the expert's 0.03 m/s asks 17-26 N.

    **Success**: panel slid open at least 100 mm (half its width), held for 0.5 s (the friction
    keeps it there).

    **Dense reward** (per control step, 0 to 5, 6 on success; see
    :class:`~tacbench.tasks._door.DoorTask`): reaching 1 - tanh(10 d) for the TCP-to-grasp-point
    distance d [m], +1 while both pads touch the grip bar, + 3 x opening / 100 mm (capped at 3).

    **Expert** (phases reach, descend, grasp, pull, release, retreat): over the bar with the
    fingers across it, down, close, then slide along the track at 1.5 mm per step, aiming 10 mm
    ahead of the current opening so that the force stays bounded; to 120 mm, let go, lift. Each
    step aims at the bar's current grasp point, and a hand pushed off the track (e.g. by
    executed action noise) is brought back at the full step limits without slowing the slide.
    On a lost grasp (the pads off the bar for more than 3 steps: it slipped out) it opens, goes
    back over the bar where the panel now is, grasps again and slides on from that opening.

    **Touch phase**: grasp and slide. The hand hides the bar between the pads from the workspace
    camera, and whether the bar is held or creeping along the pads under the track's friction
    and damping shows only as shear on the pads.

    **State** (``obs_state``): as :class:`~tacbench.tasks._door.DoorTask`: the frame's pose,
    the grip bar's grasp point and the panel's opening [m]. Excluded: the slide's friction and
    damping (felt, not seen).
    """

    name = "sliding_door_open"
    max_episode_steps = 170
    FRAME_Y = (-0.14, 0.00)
    HANDLE_OFFSET = (-0.04, 0.04)

    PANEL_WIDTH, PANEL_HEIGHT, PANEL_T = 0.20, 0.12, 0.016
    TRACK_TOP = 0.012
    PANEL_X = -0.022  # panel mid-plane, door frame x [m]
    BAR_LENGTH, BAR_RADIUS = 0.08, 0.011
    CABINET_HEIGHT = 0.10

    def build_door(self, spec: mujoco.MjSpec, frame: mujoco.MjsBody) -> mujoco.MjsBody:
        top = self.TRACK_TOP + self.PANEL_HEIGHT
        add_box(frame, [-0.045, -0.12, 0], [0.0, 0.30, self.TRACK_TOP], DARK_WOOD)
        add_box(frame, [-0.045, 0.29, self.TRACK_TOP], [0.0, 0.30, 0.07], DARK_WOOD)  # end stop
        # The cabinet behind the door: a shell (back, top, bottom, sides) with an open front.
        h, t = self.CABINET_HEIGHT, 0.012
        add_box(frame, [0.005, -0.11, 0], [0.2, 0.11, t], WOOD)
        add_box(frame, [0.005, -0.11, h - t], [0.2, 0.11, h], WOOD)
        add_box(frame, [0.005, -0.11, t], [0.2, -0.11 + t, h - t], WOOD)
        add_box(frame, [0.005, 0.11 - t, t], [0.2, 0.11, h - t], WOOD)
        add_box(frame, [0.2 - t, -0.11 + t, t], [0.2, 0.11 - t, h - t], DARK_WOOD)

        door = frame.add_body(name="door")
        door.add_joint(name="door_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], range=[0.0, 0.17],
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=500.0, frictionloss=5.0)
        px, pt, w = self.PANEL_X, self.PANEL_T / 2, self.PANEL_WIDTH / 2
        # A glass panel: slippery (friction 0.15, and it sets the friction of its contacts), so
        # the door moves by its grip bar, not by fingers clamping the panel's edge.
        glass = add_box(door, [px - pt, -w, self.TRACK_TOP], [px + pt, w, top], GLASS, name="door_panel", mass=1.0)
        glass.friction = [0.15, 0.005, 0.0001]
        glass.priority = 2
        # A round bar lying on the panel's top edge: a line contact along each pad.
        r, half = self.BAR_RADIUS, self.BAR_LENGTH / 2 - self.BAR_RADIUS
        bar = add_capsule(door, [px, -half, top + r], [px, half, top + r], r, HANDLE, name="door_handle", mass=0.05)
        bar.condim = 4
        add_grasp_site(door, [px, 0.0, top + r], hand_yaw=np.pi / 2)
        return door
