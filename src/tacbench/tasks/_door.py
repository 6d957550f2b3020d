"""Shared machinery of the door family: a frame fixed on the table (a mocap body placed at
reset), a door body on one joint (slide or hinge) whose Coulomb friction (``frictionloss``)
and viscous damping are drawn per episode, a handle the gripper squeezes, and a phased expert
that pulls the handle along the door's own path.

Frames: the door frame's origin lies on the table at the middle of the door opening's front
edge; its x axis points away from the robot (into the cabinet), z up. The robot faces the
doors from -x. The grasp site ``door_grasp`` sits on the door body at the point between the
pads when the handle is grasped, oriented as the hand should be (gripper pointing down, the
fingers closing along the site's y axis), so it moves (and, on a hinge, turns) with the door.

Why a careless pull slips: every handle is held by friction only in the direction the door
moves (the pads squeeze faces parallel to the motion). The grip holds at most about
2 x 1.2 x 20 N = 48 N (two pads, friction coefficient 1.2, 20 N per finger), while the door
resists with its friction plus damping times speed; the damping is large enough that pulling at
the controller's full speed (0.2 m/s at the handle) needs more than the grip can hold, and an
open gripper does not touch the handle at all.

Model parameters drawn per episode (friction, damping, the handle's place on the door) are
written into ``world.model`` and kept in the task state, so ``set_state`` restores them.
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.sim.transforms import (
    axis_angle_quat,
    mat_to_quat,
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_yaw,
    wrap_angle,
    yaw_quat,
)
from tacbench.tasks.base import Task, geoms_touching, gripper_down_quat, is_grasped, pose_action

BOX = mujoco.mjtGeom.mjGEOM_BOX
WOOD = (0.72, 0.55, 0.38, 1.0)
DARK_WOOD = (0.5, 0.36, 0.24, 1.0)
PANEL = (0.82, 0.84, 0.88, 1.0)
HANDLE = (0.2, 0.25, 0.6, 1.0)
GLASS = (0.7, 0.85, 0.95, 0.35)


def add_box(body: mujoco.MjsBody, lo, hi, rgba, name: str | None = None, collide: bool = True,
            mass: float | None = None) -> mujoco.MjsGeom:
    """An axis-aligned box spanning the corners ``lo`` .. ``hi`` [m] in the body frame."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    g = body.add_geom(type=BOX, size=((hi - lo) / 2).tolist(), pos=((hi + lo) / 2).tolist(), rgba=list(rgba))
    if name:
        g.name = name
    if not collide:
        g.contype = 0
        g.conaffinity = 0
        g.mass = 0.0
    elif mass is not None:
        g.mass = mass
    return g


def add_capsule(body: mujoco.MjsBody, a, b, radius: float, rgba, name: str | None = None,
                mass: float | None = None) -> mujoco.MjsGeom:
    """A capsule of ``radius`` [m] whose axis runs from ``a`` to ``b`` (body frame)."""
    g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[radius, 0, 0], rgba=list(rgba))
    g.fromto = [*a, *b]
    if name:
        g.name = name
    if mass is not None:
        g.mass = mass
    return g


class DoorTask(Task):
    """Base class of the doors; subclasses build the geometry (see their docstrings).

    Subclass attributes (metres, radians, N, N s/m or the hinge's N m, N m s/rad):
        JOINT_TYPE: ``"slide"`` or ``"hinge"``.
        SUCCESS_OPENING: opening (joint position) that counts as open.
        EXPERT_TARGET: opening the expert pulls to before it lets go.
        FRAME_X, FRAME_Y, FRAME_YAW: ranges of the door frame's pose on the table.
        HANDLE_OFFSET: range of the handle's shift along the door body's y axis.
        FRICTIONLOSS, DAMPING: ranges of the joint's Coulomb friction and viscous damping.
        PULL_SPEED: expert pull speed along the door's path as a fraction of the per-step limits
            (1 cm, 0.05 rad); errors off the path are corrected at the full limits.
        PULL_LEAD: how far [joint units] ahead of the current opening the expert aims.

    **Dense reward** (per control step, from the true state; ``REWARD_RANGE`` (0, 6)): 6 while
    the door is open at least ``SUCCESS_OPENING`` (at that instant); otherwise ``r + g + 3 f``,
    in [0, 5), with reaching r = 1 - tanh(10 d) in (0, 1], d [m] the TCP's distance to the
    grasp site (0.5 at 55 mm); grasp g = 1 while both pads touch the handle, else 0; and
    opening f = clip(q / SUCCESS_OPENING, 0, 1) in [0, 1), q the door joint's position. The
    opening counts however the door moved (pushed or pulled), and after success the expert lets
    go and lifts away while the friction keeps the door open (6 per step to the end). Audit:
    monotone along the expert's phases, no farming (holding the handle still earns at most
    about 2 + 3 f per step), the zero action earns about 0, so the doors are ``rl_tuned``.

    **State** (``obs_state``): ``frame_pos`` (3) and ``frame_yaw`` (2, cos and sin) of the door
    frame, ``handle_pos`` (3), the handle's grasp point (site ``door_grasp``, which follows the
    handle's drawn place on the door and the door's motion), and ``opening`` (1), the door
    joint's position [m or rad]. Excluded: the joint's friction and damping, felt only as the
    resistance to the pull.
    """

    EXPERT_PHASES = ("reach", "descend", "grasp", "pull", "release", "retreat")
    REWARD_RANGE = (0.0, 6.0)
    rl_tuned = True
    JOINT_TYPE: ClassVar[str] = "slide"
    SUCCESS_OPENING: ClassVar[float] = 0.10
    EXPERT_TARGET: ClassVar[float] = 0.12
    FRAME_X: ClassVar[tuple[float, float]] = (0.52, 0.60)
    FRAME_Y: ClassVar[tuple[float, float]] = (-0.10, 0.10)
    FRAME_YAW: ClassVar[tuple[float, float]] = (-0.35, 0.35)
    HANDLE_OFFSET: ClassVar[tuple[float, float]] = (-0.05, 0.05)
    # The defaults are the slide doors' (drawer, sliding panel); the hinge door sets its own.
    FRICTIONLOSS: ClassVar[tuple[float, float]] = (3.0, 8.0)
    DAMPING: ClassVar[tuple[float, float]] = (450.0, 600.0)
    PULL_SPEED: ClassVar[float] = 0.15
    PULL_LEAD: ClassVar[float] = 0.01
    PREGRASP_HEIGHT: ClassVar[float] = 0.06
    PREFERRED_YAW: ClassVar[float] = np.pi / 4  # hand yaw [rad] with the last wrist joint mid-range
    GRASP_STEPS: ClassVar[int] = 6
    RELEASE_STEPS: ClassVar[int] = 6
    LOST_STEPS: ClassVar[int] = 3  # steps without a two-pad grasp during the pull before re-grasping
    # Expert tolerances: of the controller target to a goal [m] (executed noise keeps the
    # target off the goal by about 2 mm), of the hand to the pre-grasp point and to the grasp
    # site [m], and of the hand's orientation before descending [rad].
    TARGET_TOL = 3e-3
    PREGRASP_TOL: ClassVar[float] = 0.01
    GRASP_TOL: ClassVar[float] = 0.004
    ORIENT_TOL: ClassVar[float] = 0.02
    # The expert turns its hand with the grasp site (a hinge door turns the handle). False keeps
    # the yaw it grasped with: what a hand that does not follow the arc does.
    follow_yaw: bool = True

    # --- to be provided by subclasses -------------------------------------------------------
    def build_door(self, spec: mujoco.MjSpec, frame: mujoco.MjsBody) -> mujoco.MjsBody:
        """Add the frame's geoms to ``frame`` and a child body named ``door`` carrying the joint
        ``door_joint``, the handle geom ``door_handle`` and the site ``door_grasp``; return it."""
        raise NotImplementedError

    # --- scene ------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        frame = spec.worldbody.add_body(name="door_frame", mocap=True, pos=[np.mean(self.FRAME_X), 0.0, 0.0])
        self.build_door(spec, frame)
        # The door moves inside its frame on its joint; the two never collide (the joint's range
        # stands for the rails' end stops).
        spec.add_exclude(bodyname1="door_frame", bodyname2="door")

    def bind(self, world: World) -> None:
        m = world.model
        self._frame_mocap = m.body("door_frame").mocapid[0]
        self._door_body = m.body("door").id
        self._joint = m.joint("door_joint").id
        self._qadr = m.jnt_qposadr[self._joint]
        self._dof = m.jnt_dofadr[self._joint]
        self._handle = m.geom("door_handle").id
        self._site = m.site("door_grasp").id
        self._pads = tuple(m.geom(g).id for g in world.names.pad_geoms)
        self._handle_pos0 = m.geom_pos[self._handle].copy()
        self._site_pos0 = m.site_pos[self._site].copy()
        self._params = {
            "handle_offset": 0.0,
            "frictionloss": float(m.dof_frictionloss[self._dof]),
            "damping": float(m.dof_damping[self._dof]),
        }
        self.reset_expert()

    def _apply_params(self, world: World) -> None:
        m = world.model
        p = self._params
        shift = np.array([0.0, p["handle_offset"], 0.0])
        m.geom_pos[self._handle] = self._handle_pos0 + shift
        m.site_pos[self._site] = self._site_pos0 + shift
        m.dof_frictionloss[self._dof] = p["frictionloss"]
        m.dof_damping[self._dof] = p["damping"]

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        d = world.data
        x = rng.uniform(*self.FRAME_X)
        y = rng.uniform(*self.FRAME_Y)
        yaw = rng.uniform(*self.FRAME_YAW)
        self._params = {
            "handle_offset": float(rng.uniform(*self.HANDLE_OFFSET)),
            "frictionloss": float(rng.uniform(*self.FRICTIONLOSS)),
            "damping": float(rng.uniform(*self.DAMPING)),
        }
        self._apply_params(world)
        d.mocap_pos[self._frame_mocap] = [x, y, 0.0]
        d.mocap_quat[self._frame_mocap] = yaw_quat(yaw)
        d.qpos[self._qadr] = 0.0
        d.qvel[self._dof] = 0.0
        world.forward()
        self.reset_expert()

    def frame_pose(self, world: World) -> tuple[np.ndarray, float]:
        """Door frame origin [m] and yaw [rad]."""
        d = world.data
        q = d.mocap_quat[self._frame_mocap]
        return d.mocap_pos[self._frame_mocap].copy(), float(2 * np.arctan2(q[3], q[0]))

    def opening(self, world: World) -> float:
        return float(world.data.qpos[self._qadr])

    def privileged_state(self, world: World) -> dict[str, Any]:
        """``opening`` and ``opening_speed``: the door joint's position [m or rad] and velocity;
        ``frictionloss`` and ``damping``: the joint's drawn friction and damping as the model
        carries them; ``handle_offset`` [m]: the handle's drawn shift along the door;
        ``handle_pos`` (3): the handle geom's centre; ``grasp_pos`` (3), ``grasp_quat`` (4):
        the grasp site's pose (where the expert closes the hand)."""
        m, d = world.model, world.data
        grasp_pos, grasp_quat = self.grasp_pose(world)
        return {
            "opening": self.opening(world),
            "opening_speed": float(d.qvel[self._dof]),
            "frictionloss": float(m.dof_frictionloss[self._dof]),
            "damping": float(m.dof_damping[self._dof]),
            "handle_offset": float(self._params["handle_offset"]),
            "handle_pos": d.geom_xpos[self._handle].copy(),
            "grasp_pos": grasp_pos,
            "grasp_quat": grasp_quat,
        }

    # --- visible state ----------------------------------------------------------------------
    STATE_FIELDS = (("frame_pos", 3), ("frame_yaw", 2), ("handle_pos", 3), ("opening", 1))

    def visible_state(self, world: World) -> np.ndarray:
        pos, yaw = self.frame_pose(world)
        return np.concatenate(
            [pos, [np.cos(yaw), np.sin(yaw)], world.data.site_xpos[self._site], [self.opening(world)]]
        ).astype(np.float32)

    # --- evaluation -------------------------------------------------------------------------
    def evaluate(self, world: World) -> dict[str, Any]:
        q = self.opening(world)
        tcp, _ = world.ee_pose()
        touching = sum(geoms_touching(world, p, self._handle) for p in self._pads)
        return {
            "success": bool(q >= self.SUCCESS_OPENING),
            "opening": q,
            "open_fraction": float(np.clip(q / self.SUCCESS_OPENING, 0.0, 1.0)),
            "grasped": is_grasped(world, self._handle),
            "pads_on_handle": int(touching),
            "tcp_to_handle": float(np.linalg.norm(tcp - world.data.site_xpos[self._site])),
        }

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        if metrics["success"]:
            return 6.0
        reach = 1.0 - np.tanh(10.0 * metrics["tcp_to_handle"])
        return float(reach + float(metrics["grasped"]) + 3.0 * metrics["open_fraction"])

    # --- expert -----------------------------------------------------------------------------
    def grasp_pose(self, world: World, ahead: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the grasp site, now or when the door is ``ahead`` further open."""
        d = world.data
        pos = d.site_xpos[self._site].copy()
        quat = mat_to_quat(d.site_xmat[self._site])
        if ahead:
            axis = d.xaxis[self._joint].copy()
            if self.JOINT_TYPE == "slide":
                pos = pos + axis * ahead
            else:
                rot = axis_angle_quat(axis, ahead)
                anchor = d.xanchor[self._joint].copy()
                pos = anchor + quat_rotate(rot, pos - anchor)
                quat = quat_mul(rot, quat)
        return pos, quat

    def _hand_quat(self, site_quat: np.ndarray) -> np.ndarray:
        """The grasp site orientation or its half-turn about the approach axis (the gripper is
        symmetric), whichever has the yaw closer to ``PREFERRED_YAW``, where the last wrist
        joint is mid-range."""
        off = wrap_angle(quat_yaw(site_quat) - self.PREFERRED_YAW)
        return site_quat if abs(off) <= np.pi / 2 else quat_mul(site_quat, np.array([0.0, 0.0, 0.0, 1.0]))

    def expert_action(self, world: World) -> np.ndarray:
        d = world.data
        target = d.mocap_pos[world.mocap_id].copy()
        target_q = d.mocap_quat[world.mocap_id].copy()
        site_p, site_q = self.grasp_pose(world)
        hand_q = self._hand_quat(site_q)
        q = self.opening(world)
        phase = self.expert_phase

        if phase == "reach":
            goal = site_p + np.array([0.0, 0.0, self.PREGRASP_HEIGHT])
            act = pose_action(world, goal, hand_q, close=False)
            turned = abs(np.dot(target_q, hand_q)) > np.cos(self.ORIENT_TOL / 2)
            if self._reached(world, goal, self.PREGRASP_TOL) and turned:
                self._advance()
        elif phase == "descend":
            act = pose_action(world, site_p, hand_q, close=False, speed=0.6)
            if self._reached(world, site_p, self.GRASP_TOL):
                self._advance()
        elif phase == "grasp":  # close on the grasp site, kept on it (closed loop)
            act = pose_action(world, site_p, hand_q, close=True)
            self._count_grip(world)
            if self._counter >= self.GRASP_STEPS:
                # Keep the hand on the grasp site, turned as it grasped, while pulling.
                self._rel_quat = quat_mul(quat_conj(site_q), hand_q)
                self._advance()
        elif phase == "pull":
            # The goal leads the door by PULL_LEAD: the pull force stays bounded if the door lags,
            # and the door still reaches the target when the handle has crept in the grasp.
            # A hand pushed off the path (executed noise) comes back without slowing the pull.
            gp, gq = self.grasp_pose(world, self.PULL_LEAD)
            goal_q = quat_mul(gq, self._rel_quat) if self.follow_yaw else target_q
            turn = d.xaxis[self._joint] if self.JOINT_TYPE == "hinge" else None
            act = path_action(world, gp, goal_q, gp - site_p, turn, self.PULL_SPEED)
            self._counter = 0 if is_grasped(world, self._handle) else self._counter + 1
            if q >= self.EXPERT_TARGET:
                self._advance()
            elif self._counter > self.LOST_STEPS:
                # The handle slipped out: open, go back over it where the door now is (reach
                # and descend aim at the current grasp site) and grasp again from this opening.
                self._goto("reach")
        elif phase == "release":
            act = pose_action(world, target, target_q, close=False)
            self._counter += 1
            if self._counter >= self.RELEASE_STEPS:
                self._advance()
        else:  # retreat upwards, then hold
            goal = np.array([target[0], target[1], site_p[2] + 0.12])
            act = pose_action(world, goal, target_q, close=False, speed=0.6)
        return act

    # --- internal state ---------------------------------------------------------------------
    def reset_expert(self) -> None:
        super().reset_expert()
        self._rel_quat = np.array([1.0, 0.0, 0.0, 0.0])

    def get_state(self) -> dict[str, Any]:
        return {
            **super().get_state(),
            "rel_quat": self._rel_quat.tolist(),
            "params": dict(self._params),
        }

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._rel_quat = np.array(state["rel_quat"], dtype=float)
        self._params = {k: float(v) for k, v in state["params"].items()}
        self._apply_params(world)
        world.forward()  # the handle's place on the door is part of the model


def path_action(world: World, pos: np.ndarray, quat: np.ndarray, along: np.ndarray, axis: np.ndarray | None,
                speed: float) -> np.ndarray:
    """Closing-gripper action towards (pos, quat) that moves along the direction ``along`` and
    turns about the unit ``axis`` (None: no turn along the path) at most ``speed`` of the
    per-step limits, and takes out the rest of the error, off the path (a hand pushed aside),
    at up to the full limits: the correction does not slow the pull."""
    act = pose_action(world, pos, quat, close=True, speed=np.inf)
    for part, u in ((act[:3], along), (act[3:6], axis)):
        u = np.zeros(3) if u is None else np.asarray(u, dtype=float) / np.linalg.norm(u)
        par = float(part @ u)
        off = part - par * u
        part[:] = off / max(1.0, float(np.linalg.norm(off))) + np.clip(par, -speed, speed) * u
    act[:6] = np.clip(act[:6], -1.0, 1.0)
    return act


def add_grasp_site(door: mujoco.MjsBody, pos, hand_yaw: float) -> None:
    """The grasp site at ``pos`` (door body frame) with the hand orientation of yaw ``hand_yaw``
    (radians, in the door body frame) pointing down."""
    door.add_site(name="door_grasp", pos=list(pos), quat=gripper_down_quat(hand_yaw).tolist(),
                  size=[0.004, 0, 0], rgba=[1, 0, 0, 0])
