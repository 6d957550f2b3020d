"""Stack Cube: pick up a cube and stack it on a second cube."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.sim.transforms import quat_yaw, wrap_angle, yaw_quat
from tacbench.tasks.base import Task, geoms_touching, gripper_down_quat, is_grasped, pose_action, set_free_body
from tacbench.tasks.registry import register_task


@register_task
class StackCube(Task):
    """Lift the red cube and stack it on the green cube.

    **Task**: two 40 mm cubes (red: 60 g, to be picked; green: 150 g, the base) lie on the table.

    **Randomizations** (all from the episode seed): each cube's centre x in [0.42, 0.58] m and
    y in [-0.15, 0.15] m (robot base frame = world), yaw in [-pi/4, pi/4) rad; the cubes'
    centres are at least 90 mm apart.

    **Success**: the red cube rests on the green one — red centre 40 mm (+-5 mm) above the green
    centre, horizontal offset below 10 mm, red speed below 5 cm/s — with the gripper open
    (neither pad touching the red cube); held for 0.5 s.

    **Dense reward** (per control step, staged, the first stage that applies; ``REWARD_RANGE``
    (0, 6)): 6 while the success predicate holds at that instant; else 4 + w / 80 mm, in [4, 5],
    while the red cube sits on the green one (within the height and offset tolerances, any
    speed, grasped or not), w the gripper opening [m] (not capped, but the finger joints' limits
    hold it to 80 mm: 1e-10 m over at most, measured); else, while grasped (both pads on the red
    cube), 2 + (1 - tanh(5 d_goal)), in (2, 3], d_goal [m] from the red centre to its goal 40 mm
    above the green centre; else reaching 1 - tanh(5 d), in (0, 1], d [m] the TCP-to-red-centre
    distance (0.5 at 110 mm). Audit: monotone along the expert's phases, no farming (the cube
    held on the green one earns 4.5), the zero action earns about 1 % of the largest return:
    ``rl_tuned``.

    **Expert** (named phases): reach above red, descend, grasp, lift, transport above green,
    lower, release, retreat. It aligns its yaw with each cube modulo a quarter turn.

    **Touch phase**: grasp and lift — grip force must be reached before lifting and the gripper
    partially occludes the red cube from the workspace camera during transport and release.

    **State** (``obs_state``): ``pick_pos`` (3) and ``pick_yaw`` (2) of the red cube,
    ``base_pos`` (3) and ``base_yaw`` (2) of the green one; each yaw as (cos, sin) of four times
    the cube's yaw (a cube looks the same every quarter turn). Nothing is hidden from the camera
    here: the grip force and the cubes' masses, which only touch tells, are not state.
    """

    name = "stack_cube"
    max_episode_steps = 200
    REWARD_RANGE = (0.0, 6.0)
    rl_tuned = True
    success_hold_s = 0.5
    EXPERT_PHASES = ("reach", "descend", "grasp", "lift", "transport", "lower", "release", "retreat")

    HALF = 0.02  # cube half-size [m]
    MASS_PICK, MASS_BASE = 0.06, 0.15
    X_RANGE, Y_RANGE = (0.42, 0.58), (-0.15, 0.15)
    MIN_SEPARATION = 0.09
    YAW_RANGE = (-np.pi / 4, np.pi / 4)
    HEIGHT_TOL, XY_TOL, SPEED_TOL = 0.005, 0.010, 0.05
    LIFT_CLEARANCE = 0.05  # red bottom above green top while transporting [m]
    # Expert: the hand at a waypoint, at the grasp (and the red cube over the green one), at the
    # place pose [m].
    REACH_TOL, ALIGN_TOL, PLACE_TOL = 0.01, 0.004, 0.003

    def build(self, spec: mujoco.MjSpec) -> None:
        for name, rgba, mass, x in (
            ("cube_pick", [0.85, 0.15, 0.12, 1], self.MASS_PICK, 0.5),
            ("cube_base", [0.15, 0.65, 0.25, 1], self.MASS_BASE, 0.6),
        ):
            body = spec.worldbody.add_body(name=name, pos=[x, 0, self.HALF])
            body.add_freejoint(name=f"{name}_joint")
            g = body.add_geom(
                name=f"{name}_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[self.HALF] * 3, rgba=rgba,
                friction=[1.0, 0.01, 0.0001], condim=4,
            )
            g.mass = mass

    def bind(self, world: World) -> None:
        m = world.model
        self._pick_joint = m.joint("cube_pick_joint").id
        self._base_joint = m.joint("cube_base_joint").id
        self._pick_body = m.body("cube_pick").id
        self._base_body = m.body("cube_base").id
        self._pick_geom = m.geom("cube_pick_geom").id
        self._base_geom = m.geom("cube_base_geom").id
        self._pads = tuple(m.geom(g).id for g in world.names.pad_geoms)
        self.reset_expert()

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        while True:
            xy = rng.uniform([self.X_RANGE[0], self.Y_RANGE[0]], [self.X_RANGE[1], self.Y_RANGE[1]], size=(2, 2))
            if np.linalg.norm(xy[0] - xy[1]) >= self.MIN_SEPARATION:
                break
        yaws = rng.uniform(*self.YAW_RANGE, size=2)
        for joint, p, yaw in ((self._pick_joint, xy[0], yaws[0]), (self._base_joint, xy[1], yaws[1])):
            set_free_body(world, joint, [p[0], p[1], self.HALF], yaw_quat(yaw))
        world.forward()
        self.reset_expert()

    def privileged_state(self, world: World) -> dict[str, Any]:
        """``pick_pos`` (3), ``pick_quat`` (4): the red cube's pose; ``base_pos`` (3),
        ``base_quat`` (4): the green cube's (centres). Their masses are in the model."""
        d = world.data
        return {"pick_pos": d.xpos[self._pick_body].copy(), "pick_quat": d.xquat[self._pick_body].copy(),
                "base_pos": d.xpos[self._base_body].copy(), "base_quat": d.xquat[self._base_body].copy()}

    # --- visible state ----------------------------------------------------------------------
    STATE_FIELDS = (("pick_pos", 3), ("pick_yaw", 2), ("base_pos", 3), ("base_yaw", 2))

    def visible_state(self, world: World) -> np.ndarray:
        d, parts = world.data, []
        for body in (self._pick_body, self._base_body):
            yaw = 4.0 * quat_yaw(d.xquat[body])
            parts += [d.xpos[body], [np.cos(yaw), np.sin(yaw)]]
        return np.concatenate(parts).astype(np.float32)

    # --- evaluation -------------------------------------------------------------------------
    def _poses(self, world: World):
        d = world.data
        return d.xpos[self._pick_body].copy(), d.xpos[self._base_body].copy()

    def evaluate(self, world: World) -> dict[str, Any]:
        pick, base = self._poses(world)
        offset = pick - base
        touching = any(geoms_touching(world, p, self._pick_geom) for p in self._pads)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(world.model, world.data, mujoco.mjtObj.mjOBJ_BODY, self._pick_body, vel, 0)
        on_base = (
            abs(offset[2] - 2 * self.HALF) < self.HEIGHT_TOL
            and np.linalg.norm(offset[:2]) < self.XY_TOL
        )
        return {
            "success": bool(on_base and not touching and np.linalg.norm(vel[3:]) < self.SPEED_TOL),
            "on_base": bool(on_base),
            "grasped": is_grasped(world, self._pick_geom),
            "xy_offset": float(np.linalg.norm(offset[:2])),
            "lift_height": float(pick[2] - self.HALF),
        }

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        if metrics["success"]:
            return 6.0
        tcp, _ = world.ee_pose()
        pick, base = self._poses(world)
        if metrics["on_base"]:
            return 4.0 + world.gripper_width() / 0.08
        reach = 1.0 - np.tanh(5.0 * np.linalg.norm(tcp - pick))
        if not metrics["grasped"]:
            return float(reach)
        goal = base + np.array([0.0, 0.0, 2 * self.HALF])
        return float(2.0 + 1.0 - np.tanh(5.0 * np.linalg.norm(pick - goal)))

    # --- expert -----------------------------------------------------------------------------
    def expert_action(self, world: World) -> np.ndarray:
        pick, base = self._poses(world)
        d = world.data
        target = d.mocap_pos[world.mocap_id]
        pick_yaw = quat_yaw(d.xquat[self._pick_body])
        base_yaw = quat_yaw(d.xquat[self._base_body])
        grasp_yaw = wrap_angle(pick_yaw, np.pi / 2)  # a cube looks the same every quarter turn
        phase = self.expert_phase
        carry_z = base[2] + self.HALF + self.LIFT_CLEARANCE + self.HALF
        place_yaw = grasp_yaw + wrap_angle(base_yaw - pick_yaw, np.pi / 2)

        if phase == "reach":
            goal = np.array([pick[0], pick[1], pick[2] + 0.08])
            act = pose_action(world, goal, gripper_down_quat(grasp_yaw), close=False)
            if self._reached(world, goal, self.REACH_TOL):
                self._advance()
        elif phase == "descend":
            goal = np.array([pick[0], pick[1], pick[2] + 0.003])
            act = pose_action(world, goal, gripper_down_quat(grasp_yaw), close=False, speed=0.7)
            if self._reached(world, goal, self.ALIGN_TOL):
                self._advance()
        elif phase == "grasp":
            act = pose_action(world, target.copy(), d.mocap_quat[world.mocap_id].copy(), close=True)
            self._count_grip(world)
            if self._counter >= 6:
                self._advance()
        elif phase == "lift":
            goal = np.array([target[0], target[1], carry_z])
            act = pose_action(world, goal, d.mocap_quat[world.mocap_id].copy(), close=True)
            if self._reached(world, goal, self.REACH_TOL):
                self._advance()
        elif phase == "transport":
            in_hand = world.ee_pose()[0] - pick
            goal = np.array([base[0] + in_hand[0], base[1] + in_hand[1], carry_z])
            act = pose_action(world, goal, gripper_down_quat(place_yaw), close=True)
            if self._reached(world, goal, self.ALIGN_TOL) and np.linalg.norm((pick - base)[:2]) < self.ALIGN_TOL:
                self._advance()
        elif phase == "lower":
            # The TCP is at the cube centre height, so aim the cube centre 2 mm above resting.
            in_hand = world.ee_pose()[0] - pick
            goal = base + in_hand + np.array([0.0, 0.0, 2 * self.HALF + 0.002])
            act = pose_action(world, goal, gripper_down_quat(place_yaw), close=True, speed=0.5)
            if self._reached(world, goal, self.PLACE_TOL):
                self._advance()
        elif phase == "release":
            act = pose_action(world, target.copy(), d.mocap_quat[world.mocap_id].copy(), close=False)
            self._counter += 1
            if self._counter >= 6:
                self._advance()
        else:  # retreat, then hold
            goal = np.array([pick[0], pick[1], base[2] + 0.15])
            act = pose_action(world, goal, d.mocap_quat[world.mocap_id].copy(), close=False, speed=0.6)
        return act
