"""Blind Insertion: find a hidden socket by touch and insert the held peg, in the dark."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.sim.transforms import yaw_quat
from tacbench.tasks.base import pose_action
from tacbench.tasks.peg_insertion import PegInsertion
from tacbench.tasks.registry import register_task


@register_task
class BlindInsertion(PegInsertion):
    """Locate the socket by contact and insert the peg, with no informative camera image.

    **Task**: the peg of :class:`~tacbench.tasks.peg_insertion.PegInsertion` (diameter 12.0 mm)
    must go into a hole (16-sided, inscribed diameter 12.8 mm, 20 mm deep) flush with a large
    plate whose surface is 30 mm above the table. The mouth has a 45-degree, 3 mm chamfer
    (outer diameter 18.8 mm). The scene lights are off (ambient light only, about 3 %), so the
    workspace camera sees an almost black image and the flush hole cannot be seen.

    **Randomizations** (episode seed): hole x in [0.48, 0.58] m, y in [-0.10, 0.10] m (no yaw);
    in-hand pose, start (+-20 mm beside and 40-70 mm above the true hole's mouth) and hand yaw
    (+-0.3 rad) as in peg insertion; the expert's prior on the hole position is off by a
    uniformly random offset in a disc of radius 8 mm (larger than the 3.4 mm capture range of
    the chamfer, so most episodes need a search).

    **Success**: peg tip at least 10 mm inside the hole, within 3 mm of its axis, for 0.5 s.

    **Dense reward** (per step -0.5 to 4, 5 on success): as peg insertion
    (:class:`~tacbench.tasks._insertion.InsertionTask`), measured from the true hole, which
    the reward thus reveals. The plate, flush with the mouth, keeps a peg off the table near
    the hole (the audit's ``beside`` probe, the peg held 45 mm off the axis, earns about 0.55 per
    step on the plate: seeds 0-2, sensor none); the depth term counts only in the hole, so a
    dropped peg earns no depth reward (before that gate it earned about 1.4 per step on the
    plate, 1.5 on the table).

    **Expert** (phases align, approach, search, insert, hold): it knows the in-hand pose (to
    hold the peg upright) and only the noisy prior on the hole position. It lowers the peg until
    it touches the plate, then traces an Archimedean spiral (2 mm pitch, 1.5 mm per step) around the prior while
    pressing lightly; when the tip drops into the chamfer (depth > 1 mm) it stops resisting
    laterally (its target follows the tip), so the chamfer centres the peg, and pushes it in.

    **Touch phase**: the whole search: the hole is found only by the contact drop and the shear
    of the peg against the chamfer.

    **State** (``obs_state``): ``hole_prior`` (3), the prior on the hole position the expert
    starts from (the noisy estimate, or the centre of the reset range with
    ``prior_from_range``). Excluded: the true hole position and the plate (centred on the hole,
    so its pose would give the hole away), both unseen in the dark; the peg's pose (it would
    reveal the in-hand offset and tilt).
    """

    name = "blind_insertion"
    EXPERT_PHASES = ("align", "approach", "search", "insert", "hold")
    max_episode_steps = 250
    CHAMFER = 0.003
    SOCKET_YAW = (0.0, 0.0)
    PRIOR_RADIUS = 0.008
    SPIRAL_PITCH = 0.002
    SPIRAL_SPEED = 0.0015  # arc length per control step [m]
    # True: the expert's prior is the centre of the socket's reset range instead of the noisy
    # privileged estimate (what a policy that cannot see the hole could assume).
    prior_from_range: bool = False
    STATE_FIELDS = (("hole_prior", 3),)

    def visible_state(self, world: World) -> np.ndarray:
        return np.asarray(self._prior, dtype=np.float32).copy()

    def build(self, spec: mujoco.MjSpec) -> None:
        super().build(spec)
        for light in spec.lights:
            light.active = False
        spec.visual.headlight.ambient = [0.03, 0.03, 0.03]
        spec.visual.headlight.diffuse = [0.0, 0.0, 0.0]
        spec.visual.headlight.specular = [0.0, 0.0, 0.0]

    def build_socket(self, spec: mujoco.MjSpec, body: mujoco.MjsBody) -> None:
        grey = [0.45, 0.45, 0.47, 1]
        sides, outer, depth, ch = 16, 0.022, self.SOCKET_DEPTH, self.CHAMFER
        r_in, r_mid = self.HOLE_RADIUS, self.HOLE_RADIUS + ch
        fric = [0.3, 0.005, 0.0001]
        box = mujoco.mjtGeom.mjGEOM_BOX
        for k in range(sides):
            a = 2 * np.pi * k / sides
            rot = yaw_quat(a)
            c, s = np.cos(a), np.sin(a)
            # Lower walls (below the chamfer) and upper walls (outside it).
            for r0, z0, z1 in ((r_in, -depth, -ch), (r_mid, -ch, 0.0)):
                half_t = np.tan(np.pi / sides) * outer
                r = (r0 + outer) / 2
                body.add_geom(type=box, size=[(outer - r0) / 2, half_t, (z1 - z0) / 2],
                              pos=[r * c, r * s, (z0 + z1) / 2], quat=rot.tolist(), rgba=grey, friction=fric)
            # Chamfer facet: a box whose top face runs from (r_in, -ch) up to (r_mid, 0).
            t = 0.003
            centre_r = (r_in + r_mid) / 2 + t / 2 / np.sqrt(2)
            centre_z = -ch / 2 - t / 2 / np.sqrt(2)
            tilt = np.array([np.cos(-np.pi / 8), 0.0, np.sin(-np.pi / 8), 0.0])  # -45 deg about y
            quat = np.zeros(4)
            mujoco.mju_mulQuat(quat, rot, tilt)
            body.add_geom(type=box, size=[ch * np.sqrt(2) / 2, np.tan(np.pi / sides) * r_mid + 0.0003, t / 2],
                          pos=[centre_r * c, centre_r * s, centre_z], quat=quat.tolist(), rgba=grey, friction=fric)
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[outer, (self.SOCKET_TOP - depth) / 2, 0],
                      pos=[0, 0, -depth - (self.SOCKET_TOP - depth) / 2], rgba=grey)
        # The plate around it, flush with the mouth, down to the table.
        half, hole = 0.2, 0.014
        h = self.SOCKET_TOP / 2
        for px, py, sx, sy in (((half + hole) / 2, 0, (half - hole) / 2, half),
                               (-(half + hole) / 2, 0, (half - hole) / 2, half),
                               (0, (half + hole) / 2, hole, (half - hole) / 2),
                               (0, -(half + hole) / 2, hole, (half - hole) / 2)):
            body.add_geom(type=box, size=[sx, sy, h], pos=[px, py, -h], rgba=grey, friction=[0.3, 0.005, 0.0001])

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        super().initialize_episode(world, rng)
        r = self.PRIOR_RADIUS * np.sqrt(rng.uniform())
        a = rng.uniform(-np.pi, np.pi)
        self._prior = self._socket_pose(world)[0] + np.array([r * np.cos(a), r * np.sin(a), 0.0])
        if self.prior_from_range:
            self._prior[:2] = [np.mean(self.SOCKET_X), np.mean(self.SOCKET_Y)]

    # --- expert -----------------------------------------------------------------------------
    def expert_action(self, world: World) -> np.ndarray:
        spos, _ = self._socket_pose(world)
        tip_w, _ = self._expert_plug_pose(world)
        depth = spos[2] - tip_w[2]  # below the plate surface; the plate is flat, so this is known
        phase = self.expert_phase
        tcp_pos, _ = world.ee_pose()

        def goal_action(tip_goal, speed=1.0, max_down=None):
            pos, quat = self._hand_goal(world, tip_goal)
            if max_down is not None:
                pos = pos.copy()
                pos[2] = max(pos[2], tcp_pos[2] - max_down)
            return pose_action(world, pos, quat, close=True, speed=speed)

        if phase == "align":
            act = goal_action(self._prior + [0.0, 0.0, self.ALIGN_HEIGHT])
            aligned = np.linalg.norm(tip_w - (self._prior + [0.0, 0.0, self.ALIGN_HEIGHT])) < self.ALIGN_TOL
            if aligned and self._axis_error(world, True) < self.AXIS_TOL:
                self._advance()
        elif phase == "approach":
            act = goal_action(self._prior - [0.0, 0.0, 0.01], speed=0.4, max_down=self.PRESS_LEAD)
            self._counter += 1
            if depth > -0.0005 or self._counter > 40:
                self._advance()
        elif phase == "search":
            self._search_t += 1.0
            # Spiral r = pitch * theta / (2 pi), advancing SPIRAL_SPEED (1.5 mm) of arc per step.
            theta = np.sqrt(2 * 2 * np.pi * self.SPIRAL_SPEED * self._search_t / self.SPIRAL_PITCH)
            r = self.SPIRAL_PITCH * theta / (2 * np.pi)
            goal = self._prior + np.array([r * np.cos(theta), r * np.sin(theta), -0.01])
            act = goal_action(goal, speed=0.5, max_down=0.002)  # about 10 N: little drag
            if depth > 0.001:
                self._advance()
            elif r > self.PRIOR_RADIUS + 0.004:  # missed it: start again at the prior
                self._search_t = 0.0
        elif phase == "insert":
            # Admittance: move the target laterally along the contact force, which the
            # impedance controller shows as the hand lagging its target (the chamfer pushes the
            # peg towards the axis); press down.
            # Past the chamfer the walls guide the peg: stop following (it would oscillate).
            lag = (tcp_pos - world.data.mocap_pos[world.mocap_id])[:2]
            xy = tip_w[:2] + (3.0 * lag if depth < self.CHAMFER else 0.0)
            act = goal_action(np.array([xy[0], xy[1], spos[2] - 0.016]), speed=0.4, max_down=self.PRESS_LEAD)
            self._counter = self._counter + 1 if depth < 0.0005 else 0
            if depth >= self.SUCCESS_DEPTH + 0.002:
                self._advance()
            elif self._counter > 5:  # slipped out of the chamfer: search again from here
                self._goto("search")
        else:
            act = pose_action(world, world.data.mocap_pos[world.mocap_id].copy(),
                              world.data.mocap_quat[world.mocap_id].copy(), close=True)
        return act

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "prior": self._prior.copy()}

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._prior = np.array(state["prior"], dtype=float)

