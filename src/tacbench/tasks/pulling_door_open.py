"""Pulling Door Open: pull a drawer out of its cabinet by its knob."""

from __future__ import annotations

import mujoco

from tacbench.tasks._door import (
    DARK_WOOD,
    HANDLE,
    PANEL,
    WOOD,
    DoorTask,
    add_box,
    add_capsule,
    add_grasp_site,
)
from tacbench.tasks.registry import register_task


@register_task
class PullingDoorOpen(DoorTask):
    """Pull the drawer out of the cabinet by its knob, at least 100 mm.

    **Task**: a cabinet (260 mm wide, 220 mm deep, 130 mm tall, 12 mm walls) stands on the table
    with its open front towards the robot. Its drawer (a 256 x 125 x 18 mm front, 1.0 kg, the
    drawer box behind it drawn only) runs on a slide joint straight out towards the robot,
    0-170 mm. The handle is a round knob (a capsule, 18 mm diameter) sticking 50 mm out of the
    front, its axis 12 mm below the front's top edge (116 mm above the table), 50 g. The fingers
    close across the knob (along the drawer front), so pulling along its axis relies on friction
    alone.

    **Randomizations** (episode seed): cabinet front at x in [0.52, 0.60] m, y in
    [-0.10, 0.10] m, yaw in [-0.35, 0.35] rad; knob shifted along the front by
    [-60, 60] mm; slide friction (``frictionloss``) in [3, 8] N (``FRICTIONLOSS``) and damping in
    [450, 600] N s/m. Pulling at the hand's full speed (0.2 m/s) asks far more than the grip's
    friction holds (about 48 N), so a fast pull slides off the knob with the drawer 24-34 mm
    out (10 seeds); the expert's 0.03 m/s asks 17-26 N.

    **Success**: drawer out at least 100 mm, held for 0.5 s (the friction keeps it there).

    **Dense reward** (per control step, 0 to 5, 6 on success; see
    :class:`~tacbench.tasks._door.DoorTask`): reaching 1 - tanh(10 d) for the TCP-to-grasp-point
    distance d [m], +1 while both pads touch the knob, + 3 x opening / 100 mm (capped at 3).

    **Expert** (phases reach, descend, grasp, pull, release, retreat): over the knob with the
    fingers across it, down, close, then pull along the slide at 1.5 mm per step, aiming
    10 mm ahead of the current opening so that the pull force stays bounded; to 120 mm, let go,
    lift. Each step aims at the knob's current grasp point, and a hand pushed off the slide's
    line (e.g. by executed action noise) is brought back at the full step limits without
    slowing the pull. On a lost grasp (the pads off the knob for more than 3 steps: it slipped
    out) it opens, goes back over the knob where the drawer now is, grasps again and pulls on
    from that opening.

    **Touch phase**: grasp and pull. The fingers hide the knob from the workspace camera, and
    whether the knob is held or creeping out of the grasp under the drawer's friction and
    damping shows only as shear on the pads.

    **State** (``obs_state``): as :class:`~tacbench.tasks._door.DoorTask`: the cabinet's
    pose, the knob's grasp point and the drawer's opening [m]. Excluded: the slide's friction
    and damping (felt, not seen).
    """

    name = "pulling_door_open"
    max_episode_steps = 180
    HANDLE_OFFSET = (-0.06, 0.06)

    WIDTH, DEPTH, HEIGHT, WALL = 0.26, 0.22, 0.13, 0.012
    FRONT_T, FRONT_TOP = 0.018, 0.128
    KNOB_LENGTH, KNOB_R = 0.050, 0.009
    KNOB_Z = FRONT_TOP - 0.012
    GRASP_OUT = 0.029  # grasp point: this far out from the drawer front [m]

    def build_door(self, spec: mujoco.MjSpec, frame: mujoco.MjsBody) -> mujoco.MjsBody:
        w, dp, h, t = self.WIDTH / 2, self.DEPTH, self.HEIGHT, self.WALL
        add_box(frame, [0, -w, 0], [dp, w, t], WOOD)
        add_box(frame, [0, -w, h - t], [dp, w, h], WOOD)
        add_box(frame, [0, -w, t], [dp, -w + t, h - t], WOOD)
        add_box(frame, [0, w - t, t], [dp, w, h - t], WOOD)
        add_box(frame, [dp - t, -w + t, t], [dp, w - t, h - t], DARK_WOOD)

        door = frame.add_body(name="door")
        door.add_joint(name="door_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[-1, 0, 0], range=[0.0, 0.17],
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=250.0, frictionloss=6.0)
        ft = self.FRONT_T
        add_box(door, [-ft, -w + 0.002, 0.003], [0, w - 0.002, self.FRONT_TOP], PANEL, name="door_front", mass=1.0)
        # The drawer box behind the front: drawn, not simulated (the slide joint carries it).
        iw = w - t - 0.004
        add_box(door, [0, -iw, t + 0.002], [dp - 0.03, iw, t + 0.008], DARK_WOOD, collide=False)
        add_box(door, [0, -iw, t + 0.008], [dp - 0.03, -iw + 0.008, h - t - 0.02], DARK_WOOD, collide=False)
        add_box(door, [0, iw - 0.008, t + 0.008], [dp - 0.03, iw, h - t - 0.02], DARK_WOOD, collide=False)
        add_box(door, [dp - 0.038, -iw, t + 0.008], [dp - 0.03, iw, h - t - 0.02], DARK_WOOD, collide=False)
        k = self.KNOB_R
        # A round knob (its inner end cap buried in the door): a line contact across each pad.
        knob = add_capsule(door, [-ft, 0.0, self.KNOB_Z], [-ft - self.KNOB_LENGTH + k, 0.0, self.KNOB_Z], k,
                           HANDLE, name="door_handle", mass=0.05)
        knob.condim = 4
        add_grasp_site(door, [-ft - self.GRASP_OUT, 0.0, self.KNOB_Z], hand_yaw=0.0)
        return door
