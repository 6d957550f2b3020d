"""Bimanual Handover (ALOHA): pick up a bar with the left arm and hand it to the right arm."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from tacbench.sim import AlohaWorld
from tacbench.sim.transforms import quat_mul, quat_to_mat, quat_yaw, wrap_angle, yaw_quat
from tacbench.tasks.base import Task, geoms_touching, set_free_body
from tacbench.tasks.registry import register_task

LEFT, RIGHT = 0, 1


@register_task
class BimanualHandover(Task):
    """The left arm picks the bar up from the table and hands it to the right arm, whose grasp
    must be confirmed (both of its pads on the bar, the grip settled) before the left lets go,
    and carries it to its side.

    **Platform**: ALOHA (``platform = "aloha"``, :mod:`tacbench.sim.aloha`): a (14,) joint-space
    action, four tactile pads. Not one of the paper's 14 tasks; it proves the platform.

    **Task**: a bar (30 x 160 x 30 mm, 80 g, its long axis across the table between the arms)
    lies on the table in front of the left arm.

    **Randomizations** (episode seed): bar centre x in [0.41, 0.49] m, y in [0.06, 0.10] m, yaw
    in [-0.3, 0.3] rad about its nominal direction (along world y).

    **Success**: the right gripper holds the bar (both right pads touch it), no left pad touches
    it, the bar's centre is at least 100 mm above the table and on the right arm's side
    (y < -0.03 m); held for 0.5 s.

    **Dense reward** (per control step; ``REWARD_RANGE`` (0, 5)): 5 while the success predicate
    holds at that instant; otherwise the sum of, in (0, 3.5):

    * left reach 0.5 (1 - tanh(10 d_L)), d_L [m] from the left TCP to the left grasp point on
      the bar (0.5 once the right hand holds the bar and the left has let go);
    * lift h = clip(dz / 0.15 m, 0, 1), dz the bar's rise above its resting height, paid while
      a hand holds it (both pads of one gripper on it);
    * right reach 0.5 (1 - tanh(10 d_R)), d_R [m] from the right TCP to the right grasp point,
      paid once the bar is 50 mm up (h >= 1/3) or the right hand alone holds it;
    * right grasp 0.5 while both right pads touch the bar, and release 0.5 while in addition no
      left pad does;
    * carry 0.5 (1 - tanh(10 d_G)) while the right hand alone holds it, d_G [m] from the bar's
      centre to the goal 60 mm on the right arm's side of the handover point.

    Audit (``benchmarks/reward_audit.py``, 3 episodes): the expert earns 614, the zero action 5,
    the best farming attempt 459 (none out-earns the expert), no fall between phases:
    ``rl_tuned``.

    **Expert** (phases reach, descend, grasp, lift, receive, squeeze, release, carry): reads the
    bar's true pose; the left hand (yaw matched to the bar) grasps the bar 45 mm from its centre
    on its own side and lifts it to the handover point (0.45, 0, 0.18) m, turned to lie along
    world y; the right hand comes down on the bar 45 mm on the other side and closes; the left
    opens only after three control steps (not necessarily consecutive; once settled the grip
    stays so) at which both right pads touch the bar and the right grip has settled, then goes
    back up, and the right carries the bar to its side. Being privileged, the expert reads
    that confirmation from MuJoCo's contacts of the pads; they are what the receiving pads'
    sensors register (``tests/tasks/test_bimanual_handover.py`` checks both pads read force
    before the release), and a learned policy has to read it from touch. Both arms move
    by damped-least-squares steps through their joints
    (:meth:`~tacbench.sim.aloha.AlohaWorld.joint_step_towards`).

    **Touch phase**: the squeeze before the release: the receiving pads' contact says the bar
    is held (the camera sees both hands on it either way).

    **State** (``obs_state``): ``bar_pos`` (3), the bar's centre, and ``bar_yaw`` (2), (cos, sin)
    of twice its yaw (the bar looks the same after a half turn).
    """

    name = "bimanual_handover"
    platform = "aloha"
    max_episode_steps = 220
    REWARD_RANGE = (0.0, 5.0)
    rl_tuned = True
    EXPERT_PHASES = ("reach", "descend", "grasp", "lift", "receive", "squeeze", "release", "carry")

    HALF = (0.015, 0.08, 0.015)  # bar half sizes [m] (x, y, z in the bar frame)
    MASS = 0.08
    X_RANGE, Y_RANGE, YAW_RANGE = (0.41, 0.49), (0.06, 0.10), (-0.3, 0.3)
    GRIP_OFFSET = 0.045  # grasp points along the bar from its centre [m]
    HANDOVER = np.array([0.45, 0.0, 0.18])  # the bar centre's handover point [m]
    GOAL = np.array([0.45, -0.06, 0.18])  # where the right hand carries it
    LIFT_FULL = 0.15
    SUCCESS_HEIGHT, SUCCESS_Y = 0.10, -0.03
    ABOVE = 0.06  # approach height over a grasp point [m]
    REACH_TOL = 0.006
    GRASP_STEPS, SQUEEZE_STEPS, RELEASE_STEPS = 3, 3, 4

    # --- scene ------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        body = spec.worldbody.add_body(name="bar", pos=[0.45, 0.08, self.HALF[2]])
        body.add_freejoint(name="bar_joint")
        g = body.add_geom(name="bar_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(self.HALF),
                          rgba=[0.2, 0.45, 0.85, 1], friction=[1.0, 0.01, 0.0001], condim=4)
        g.mass = self.MASS

    def bind(self, world: AlohaWorld) -> None:
        m = world.model
        self._joint = m.joint("bar_joint").id
        self._body = m.body("bar").id
        self._geom = m.geom("bar_geom").id
        self._pads = [tuple(m.geom(g).id for g in world.names.arm_pad_geoms(k)) for k in (LEFT, RIGHT)]
        self._home_pos = [pos for pos, _ in world.home_tcp]
        self._home_quat = [quat for _, quat in world.home_tcp]
        self.reset_expert()

    def initialize_episode(self, world: AlohaWorld, rng: np.random.Generator) -> None:
        x, y = rng.uniform(*self.X_RANGE), rng.uniform(*self.Y_RANGE)
        yaw = rng.uniform(*self.YAW_RANGE)
        set_free_body(world, self._joint, [x, y, self.HALF[2]], yaw_quat(yaw))
        world.forward()
        self.reset_expert()

    def privileged_state(self, world: AlohaWorld) -> dict[str, Any]:
        """``bar_pos`` (3), ``bar_quat`` (4): the bar's pose (centre)."""
        d = world.data
        return {"bar_pos": d.xpos[self._body].copy(), "bar_quat": d.xquat[self._body].copy()}

    STATE_FIELDS = (("bar_pos", 3), ("bar_yaw", 2))

    def visible_state(self, world: AlohaWorld) -> np.ndarray:
        d = world.data
        yaw = 2.0 * quat_yaw(d.xquat[self._body])
        return np.concatenate([d.xpos[self._body], [np.cos(yaw), np.sin(yaw)]]).astype(np.float32)

    # --- evaluation -------------------------------------------------------------------------
    def _grip_point(self, world: AlohaWorld, arm: int) -> np.ndarray:
        """The arm's grasp point on the bar [m]: GRIP_OFFSET along the bar towards the arm."""
        d = world.data
        axis = quat_to_mat(d.xquat[self._body])[:, 1]
        return d.xpos[self._body] + (1.0 if arm == LEFT else -1.0) * self.GRIP_OFFSET * axis

    def _holds(self, world: AlohaWorld, arm: int) -> tuple[bool, bool]:
        """(both pads of the arm touch the bar, any pad of it does)."""
        touch = [geoms_touching(world, p, self._geom) for p in self._pads[arm]]
        return all(touch), any(touch)

    def evaluate(self, world: AlohaWorld) -> dict[str, Any]:
        d = world.data
        bar = d.xpos[self._body]
        left_holds, left_touches = self._holds(world, LEFT)
        right_holds, _ = self._holds(world, RIGHT)
        success = right_holds and not left_touches and bar[2] >= self.SUCCESS_HEIGHT and bar[1] < self.SUCCESS_Y
        return {
            "success": bool(success),
            "left_holds": bool(left_holds),
            "left_touches": bool(left_touches),
            "right_holds": bool(right_holds),
            "bar_height": float(bar[2]),
            "bar_y": float(bar[1]),
        }

    def dense_reward(self, world: AlohaWorld, metrics: dict[str, Any]) -> float:
        if metrics["success"]:
            return 5.0
        d = world.data
        bar = d.xpos[self._body]
        right_alone = metrics["right_holds"] and not metrics["left_touches"]
        if right_alone:
            reach_l = 0.5
        else:
            d_l = np.linalg.norm(world.ee_pose(LEFT)[0] - self._grip_point(world, LEFT))
            reach_l = 0.5 * (1.0 - np.tanh(10.0 * d_l))
        held = metrics["left_holds"] or metrics["right_holds"]
        h = float(np.clip((bar[2] - self.HALF[2]) / self.LIFT_FULL, 0.0, 1.0)) if held else 0.0
        r = reach_l + h
        if h >= 1.0 / 3.0 or right_alone:
            d_r = np.linalg.norm(world.ee_pose(RIGHT)[0] - self._grip_point(world, RIGHT))
            r += 0.5 * (1.0 - np.tanh(10.0 * d_r))
        if metrics["right_holds"]:
            r += 0.5
            if right_alone:
                r += 0.5 + 0.5 * (1.0 - np.tanh(10.0 * np.linalg.norm(bar - self.GOAL)))
        return float(r)

    # --- expert -----------------------------------------------------------------------------
    def _bar_yaw(self, world: AlohaWorld) -> float:
        """The bar's yaw about its nominal direction, folded into [-pi/2, pi/2)."""
        return wrap_angle(2.0 * quat_yaw(world.data.xquat[self._body])) / 2.0

    def _hand_quat(self, arm: int, yaw: float) -> np.ndarray:
        return quat_mul(yaw_quat(yaw), self._home_quat[arm])

    def _near(self, world: AlohaWorld, arm: int, pos) -> bool:
        return bool(np.linalg.norm(world.ee_pose(arm)[0] - pos) < self.REACH_TOL)

    def expert_action(self, world: AlohaWorld) -> np.ndarray:
        phase = self.expert_phase
        yaw = self._bar_yaw(world)
        grip_l, grip_r = self._grip_point(world, LEFT), self._grip_point(world, RIGHT)
        z_grasp = max(grip_l[2], world.fingertip_offset + 0.004)  # the fingertips clear the table
        left = (self._home_pos[LEFT], self._home_quat[LEFT], False)
        right = (self._home_pos[RIGHT] + np.array([0.0, -0.05, 0.05]), self._home_quat[RIGHT], False)
        above_l = np.array([grip_l[0], grip_l[1], z_grasp + self.ABOVE])
        at_l = np.array([grip_l[0], grip_l[1], z_grasp])
        hand_over = self.HANDOVER + np.array([0.0, self.GRIP_OFFSET, 0.0])

        if phase == "reach":
            left = (above_l, self._hand_quat(LEFT, yaw), False)
            if self._near(world, LEFT, above_l):
                self._advance()
        elif phase == "descend":
            left = (at_l, self._hand_quat(LEFT, yaw), False)
            if self._near(world, LEFT, at_l):
                self._advance()
        elif phase == "grasp":
            left = (at_l, self._hand_quat(LEFT, yaw), True)
            if world.gripper_settled(LEFT):
                self._counter += 1
            if self._counter >= self.GRASP_STEPS:
                self._advance()
        elif phase == "lift":
            left = (hand_over, self._home_quat[LEFT], True)
            if self._near(world, LEFT, hand_over) and abs(yaw) < 0.03:
                self._advance()
        elif phase == "receive":  # the right hand over its grasp point, then down to it
            left = (hand_over, self._home_quat[LEFT], True)
            above_r = grip_r + np.array([0.0, 0.0, self.ABOVE])
            self._receive_down = self._receive_down or self._near(world, RIGHT, above_r)
            target = grip_r if self._receive_down else above_r
            right = (target, self._hand_quat(RIGHT, yaw), False)
            if self._receive_down and self._near(world, RIGHT, grip_r):
                self._advance()
        elif phase == "squeeze":
            left = (hand_over, self._home_quat[LEFT], True)
            right = (grip_r, self._hand_quat(RIGHT, yaw), True)
            # The touch confirmation: both receiving pads on the bar and the grip settled.
            if self._holds(world, RIGHT)[0] and world.gripper_settled(RIGHT):
                self._counter += 1
            if self._counter >= self.SQUEEZE_STEPS:
                self._advance()
        elif phase == "release":
            left = (hand_over, self._home_quat[LEFT], False)
            right = (grip_r, self._hand_quat(RIGHT, yaw), True)
            _, left_touches = self._holds(world, LEFT)
            if world.gripper_settled(LEFT) and not left_touches:
                self._counter += 1
            if self._counter >= self.RELEASE_STEPS:
                self._advance()
        else:  # carry
            left = (hand_over + np.array([0.0, 0.04, 0.08]), self._home_quat[LEFT], False)
            goal_r = self.GOAL + (grip_r - world.data.xpos[self._body])
            right = (goal_r, self._hand_quat(RIGHT, 0.0), True)

        a = np.zeros(14)
        for k, (pos, quat, close) in ((LEFT, left), (RIGHT, right)):
            a[7 * k: 7 * k + 6] = world.joint_step_towards(k, pos, quat)
            a[7 * k + 6] = 1.0 if close else -1.0
        return a

    def reset_expert(self) -> None:
        super().reset_expert()
        self._receive_down = False  # the right hand has reached its approach point

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "receive_down": self._receive_down}

    def set_state(self, world: AlohaWorld, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._receive_down = bool(state["receive_down"])
