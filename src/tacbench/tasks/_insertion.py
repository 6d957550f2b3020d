"""Shared machinery of the insertion family: a connector held in the gripper, a socket on the
table, an in-hand pose randomised as in TacSL, and a phased, compliant expert.

Frames: the connector ("plug") body frame has its origin at the plug's insertion tip centre
and its z axis pointing from the tip back along the plug (so when inserted, plug z = socket z =
world up). The socket body is a mocap body (fixed in the world, placed at reset) whose origin is
the centre of the hole's mouth, z up.
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.sim.transforms import (
    pose_inv,
    pose_mul,
    quat_conj,
    quat_mul,
    quat_tilt,
    quat_to_mat,
    quat_yaw,
    rotvec_to_quat,
    wrap_angle,
    yaw_quat,
)
from tacbench.tasks.base import Task, geoms_touching, gripper_down_quat, place_in_grasp, pose_action


class InsertionTask(Task):
    """Base class; subclasses define the connector and socket geometry (see their docstrings).

    Subclass attributes (metres, radians):
        PLUG_NAME, SOCKET_NAME: body names of the connector (a free body; its joint is
            ``<PLUG_NAME>_joint``) and of the socket (a mocap body).
        SOCKET_TOP: height of the socket mouth above the table.
        SOCKET_DEPTH: depth of the hole.
        SUCCESS_DEPTH: insertion depth that counts as inserted.
        GRASP_HALF_WIDTH: half the plug's width between the pads (finger opening at grasp).
        PLUG_PROTRUSION: (low, high) length [m] by which the plug tip sticks out beyond the
            fingertips (the grasp point therefore follows the pad length of the sensor).
        INHAND_X: (low, high) plug offset along the pad width (hand x).
        INHAND_TILT: (low, high) plug tilt about the closing axis (hand y).
        SYMMETRY: equivalent plug yaws about the socket axis: 0 = any (round), 1 = keyed,
            2 = half-turn symmetric.
        SOCKET_X, SOCKET_Y, SOCKET_YAW: socket pose ranges.
        START_OFFSET_XY, START_HEIGHT: start of the plug tip relative to the socket mouth.
        HAND_YAW: half-range of the hand's yaw at the start (about zero for a round socket);
            HAND_YAW_KEYED: the same about the insertion yaw for a keyed or symmetric one.
        LATERAL_TOL: largest distance of the tip from the socket axis that counts as inserted.
        ALIGN_HEIGHT: tip height over the mouth the expert aligns at before going down;
            ALIGN_TOL, AXIS_TOL: how close to that point and to the socket axis it must get.
        PRESS_LEAD: how far [m] the expert's target leads the hand downwards while pressing
            (about 20 N with the default gains).

    **Dense reward** (per control step, from the true poses; ``REWARD_RANGE`` (-0.5, 5)): 5
    while the success predicate holds at that instant; otherwise ``a + h a + 2 p + 0.5 u - 0.5``,
    in (-0.5, 4), with, for the plug tip in the socket frame:

    * alignment a = 1 - tanh(20 e) in (0, 1], e [m] the tip's distance from the socket axis
      (0.5 at 27 mm);
    * height h = 1 - tanh(20 max(-z, 0)) in (0, 1], z [m] the tip's depth below the mouth's
      plane (h = 1 at or below the plane, 0.76 at the expert's 12 mm align height), paid only
      as ``h a``;
    * depth p = clip(z / SUCCESS_DEPTH, 0, 1) in [0, 1], weight 2, paid only while the tip is
      in the hole (e < ``LATERAL_TOL``, the success predicate's lateral tolerance);
    * uprightness u = 1 - tanh(5 theta) in (0, 1], theta [rad] the angle between the plug and
      socket axes, weight 0.5.

    The depth gate fixes a flaw the reward audit found (``benchmarks/reward_audit.py``): p was
    the tip's depth below the mouth's *plane*, ungated, and the table lies 30 mm below the mouth
    (50 mm for the bulb), so a connector dropped anywhere on it earned at least 1.5 per step and
    one held upright beside the socket below its mouth 2.57 (tip 45 mm off the axis), more than
    the expert earns aligning the tip 12 mm over the mouth (1.76); the zero action collected
    20-56 % of the largest return. Gated, the same two states earn 0.57 and 1.76, and the shaping
    rises along the expert's path: aligned over the mouth, at the mouth (2), inside (up to 4),
    success (5). The audit then found a second way to farm: a connector dropped onto the socket's
    top near the mouth still earned about 1.4 per step (the zero action, which opens the hand,
    14-32 % of the largest return). So the approach terms are paid only while a pad touches the
    connector; a dropped connector earns the floor, -0.5, wherever it lies. With both fixes the
    family passes the audit and is ``rl_tuned`` (zero action -75 to -125 per episode; best
    farming 290 of the expert's 684-686 for peg, plug and USB, 558 of 1018 for blind insertion,
    989 of 1430 for the bulb; benchmarks/RESULTS.md).

    **State** (``obs_state``): ``socket_pos`` (3), the socket mouth's centre; a keyed or
    half-turn symmetric socket (``SYMMETRY`` 1 or 2) adds ``socket_yaw`` (2), (cos, sin) of
    ``SYMMETRY`` x its yaw (a round socket looks the same at every yaw). The connector's pose is
    excluded: it would reveal the in-hand offset and tilt, which only touch can tell.
    """

    max_episode_steps = 150
    REWARD_RANGE = (-0.5, 5.0)
    PLUG_NAME: ClassVar[str] = "plug"
    SOCKET_NAME: ClassVar[str] = "socket"
    rl_tuned = True
    EXPERT_PHASES = ("align", "approach", "insert", "search", "hold")
    SOCKET_TOP: ClassVar[float] = 0.03
    SOCKET_DEPTH: ClassVar[float] = 0.02
    SUCCESS_DEPTH: ClassVar[float] = 0.01
    GRASP_HALF_WIDTH: ClassVar[float] = 0.006
    PLUG_PROTRUSION: ClassVar[tuple[float, float]] = (0.017, 0.024)
    INHAND_X: ClassVar[tuple[float, float]] = (-0.002, 0.002)
    INHAND_TILT: ClassVar[tuple[float, float]] = (-0.17, 0.17)
    SYMMETRY: ClassVar[int] = 0
    SOCKET_X: ClassVar[tuple[float, float]] = (0.48, 0.58)
    SOCKET_Y: ClassVar[tuple[float, float]] = (-0.10, 0.10)
    SOCKET_YAW: ClassVar[tuple[float, float]] = (-np.pi / 4, np.pi / 4)
    START_OFFSET_XY: ClassVar[float] = 0.02
    START_HEIGHT: ClassVar[tuple[float, float]] = (0.04, 0.07)
    SETTLE_STEPS: ClassVar[int] = 6
    HAND_YAW: ClassVar[float] = 0.3
    HAND_YAW_KEYED: ClassVar[float] = 0.15
    LATERAL_TOL: ClassVar[float] = 0.003
    ALIGN_HEIGHT: ClassVar[float] = 0.012
    ALIGN_TOL: ClassVar[float] = 0.002
    AXIS_TOL: ClassVar[float] = 0.01
    PRESS_LEAD: ClassVar[float] = 0.004
    # Whether the expert reads the true in-hand pose (True) or assumes the nominal grasp (False:
    # what a policy without touch can assume, since the fingers hide the grasp from the camera).
    privileged_inhand: bool = True

    # --- to be provided by subclasses -------------------------------------------------------
    def build_plug(self, body: mujoco.MjsBody) -> None:
        raise NotImplementedError

    def build_socket(self, spec: mujoco.MjSpec, body: mujoco.MjsBody) -> None:
        raise NotImplementedError

    # --- scene ------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        plug = spec.worldbody.add_body(name=self.PLUG_NAME, pos=[0.5, 0.0, 0.2])
        plug.add_freejoint(name=f"{self.PLUG_NAME}_joint")
        self.build_plug(plug)
        socket = spec.worldbody.add_body(name=self.SOCKET_NAME, mocap=True, pos=[0.5, 0.0, self.SOCKET_TOP])
        self.build_socket(spec, socket)

    def bind(self, world: World) -> None:
        m = world.model
        self._plug_joint = m.joint(f"{self.PLUG_NAME}_joint").id
        self._plug_body = m.body(self.PLUG_NAME).id
        self._socket_body = m.body(self.SOCKET_NAME).id
        self._socket_mocap = m.body(self.SOCKET_NAME).mocapid[0]
        self._plug_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == self._plug_body]
        self._socket_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == self._socket_body]
        self._pads = tuple(m.geom(g).id for g in world.names.pad_geoms)
        self._fingertip_offset = world.fingertip_offset
        self.reset_expert()

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        sx, sy, syaw = self._place_socket(world, rng)
        grasp_z = world.fingertip_offset + rng.uniform(*self.PLUG_PROTRUSION)
        inhand_x = rng.uniform(*self.INHAND_X)
        tilt = rng.uniform(*self.INHAND_TILT)
        off = rng.uniform(-self.START_OFFSET_XY, self.START_OFFSET_XY, size=2)
        height = rng.uniform(*self.START_HEIGHT)
        # Hand yaw: the one closest to zero that presents the plug in its socket orientation.
        hand_yaw = self._nearest_insert_yaw(syaw, 0.0)
        hand_yaw += (rng.uniform(-self.HAND_YAW_KEYED, self.HAND_YAW_KEYED) if self.SYMMETRY != 0
                     else rng.uniform(-self.HAND_YAW, self.HAND_YAW))
        tcp = np.array([sx + off[0], sy + off[1], self.SOCKET_TOP + height + grasp_z])
        world.solve_ik(tcp, gripper_down_quat(hand_yaw))

        # Plug in the hand: plug z = -hand z tilted about hand y; the tip grasp_z below the
        # grasp point, which sits inhand_x along the pad width from the TCP.
        tcp_pos, tcp_quat = world.ee_pose()
        rel_q = quat_mul(rotvec_to_quat(np.array([0.0, tilt, 0.0])), np.array([0.0, 1.0, 0.0, 0.0]))
        tip_in_hand = np.array([inhand_x, 0.0, 0.0]) + quat_to_mat(rel_q) @ np.array([0.0, 0.0, -grasp_z])
        pos, quat = pose_mul(tcp_pos, tcp_quat, tip_in_hand, rel_q)
        place_in_grasp(world, self._plug_joint, pos, quat, self.GRASP_HALF_WIDTH, self.SETTLE_STEPS)
        self.reset_expert()
        self._inhand = {"grasp_z": grasp_z, "x": inhand_x, "tilt": tilt}

    def _place_socket(self, world: World, rng: np.random.Generator) -> tuple[float, float, float]:
        """Draw the socket's x, y and yaw from SOCKET_X/Y/YAW and move it there (mocap)."""
        sx, sy = rng.uniform(*self.SOCKET_X), rng.uniform(*self.SOCKET_Y)
        syaw = rng.uniform(*self.SOCKET_YAW)
        world.data.mocap_pos[self._socket_mocap] = [sx, sy, self.SOCKET_TOP]
        world.data.mocap_quat[self._socket_mocap] = yaw_quat(syaw)
        return sx, sy, syaw

    def nominal_inhand(self) -> tuple[np.ndarray, np.ndarray]:
        """Plug tip pose in the hand frame for the centre of the in-hand randomisation."""
        grasp_z = self._fingertip_offset + 0.5 * (self.PLUG_PROTRUSION[0] + self.PLUG_PROTRUSION[1])
        return np.array([0.0, 0.0, grasp_z]), np.array([0.0, 1.0, 0.0, 0.0])

    def _nearest_insert_yaw(self, socket_yaw: float, current: float) -> float:
        if self.SYMMETRY == 0:
            return current
        return float(current + wrap_angle(socket_yaw - current, 2 * np.pi / self.SYMMETRY))

    # --- visible state ----------------------------------------------------------------------
    # Keyed and half-turn symmetric subclasses (SYMMETRY 1, 2) declare ("socket_yaw", 2) after it.
    STATE_FIELDS: ClassVar[tuple[tuple[str, int], ...]] = (("socket_pos", 3),)

    def visible_state(self, world: World) -> np.ndarray:
        pos, quat = self._socket_pose(world)
        parts = [pos]
        if self.SYMMETRY:
            yaw = self.SYMMETRY * quat_yaw(quat)
            parts.append([np.cos(yaw), np.sin(yaw)])
        return np.concatenate(parts).astype(np.float32)

    # --- evaluation -------------------------------------------------------------------------
    def _plug_pose(self, world: World):
        d = world.data
        return d.xpos[self._plug_body].copy(), d.xquat[self._plug_body].copy()

    def _expert_plug_pose(self, world: World):
        """The plug pose the expert acts on: true, or the hand pose times the nominal grasp."""
        if self.privileged_inhand:
            return self._plug_pose(world)
        tcp_p, tcp_q = world.ee_pose()
        return pose_mul(tcp_p, tcp_q, *self.nominal_inhand())

    def _socket_pose(self, world: World):
        d = world.data
        return d.mocap_pos[self._socket_mocap].copy(), d.mocap_quat[self._socket_mocap].copy()

    def _tip_in_socket(self, world: World, expert: bool = False) -> np.ndarray:
        """Plug tip position in the socket frame [m] (z < 0 = inside the hole); ``expert``: as
        the expert believes it to be."""
        tip, _ = self._expert_plug_pose(world) if expert else self._plug_pose(world)
        spos, squat = self._socket_pose(world)
        ip, iq = pose_inv(spos, squat)
        return pose_mul(ip, iq, tip, np.array([1.0, 0, 0, 0]))[0]

    def _axis_error(self, world: World, expert: bool = False) -> float:
        """Angle [rad] between the plug axis and the socket axis."""
        _, q = self._expert_plug_pose(world) if expert else self._plug_pose(world)
        _, sq = self._socket_pose(world)
        return quat_tilt(quat_mul(quat_conj(sq), q))

    def privileged_state(self, world: World) -> dict[str, Any]:
        """``plug_pos`` (3), ``plug_quat`` (4): the connector's true pose (its frame at the
        insertion tip); ``socket_pos`` (3), ``socket_quat`` (4): the socket mouth's pose;
        ``tip_in_socket`` (3): the tip in the socket frame [m] (z < 0: inside the hole);
        ``axis_error`` [rad]: the angle between the plug and socket axes. The in-hand offsets
        drawn at reset are in :meth:`get_state` (``inhand``)."""
        plug_pos, plug_quat = self._plug_pose(world)
        socket_pos, socket_quat = self._socket_pose(world)
        return {"plug_pos": plug_pos, "plug_quat": plug_quat, "socket_pos": socket_pos, "socket_quat": socket_quat,
                "tip_in_socket": self._tip_in_socket(world), "axis_error": self._axis_error(world)}

    def _depth_lateral(self, world: World) -> tuple[float, float]:
        """How deep [m] the tip is below the socket mouth and how far [m] off its axis."""
        tip = self._tip_in_socket(world)
        return float(-tip[2]), float(np.linalg.norm(tip[:2]))

    def evaluate(self, world: World) -> dict[str, Any]:
        depth, lateral = self._depth_lateral(world)
        in_hand = self._plug_in_hand(world)
        return {
            "success": bool(depth >= self.SUCCESS_DEPTH and lateral < self.LATERAL_TOL),
            "insertion_depth": depth,
            "lateral_error": lateral,
            "axis_error": self._axis_error(world),
            "plug_in_hand": bool(in_hand),
        }

    def _plug_in_hand(self, world: World) -> bool:
        """Whether a pad touches the connector."""
        return any(geoms_touching(world, p, g) for p in self._pads for g in self._plug_geoms)

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        return 5.0 if metrics["success"] else self.approach_reward(metrics)

    def approach_reward(self, metrics: dict[str, Any]) -> float:
        """``a + h a + 2 p + 0.5 u - 0.5`` of the class docstring, in (-0.5, 4), while a pad
        touches the connector, else -0.5; the depth counts only in the hole (lateral error below
        ``LATERAL_TOL``)."""
        if not metrics["plug_in_hand"]:
            return -0.5
        lateral = metrics["lateral_error"]
        align = 1.0 - np.tanh(20.0 * lateral)
        height = 1.0 - np.tanh(20.0 * max(-metrics["insertion_depth"], 0.0))
        in_hole = lateral < self.LATERAL_TOL
        depth = np.clip(metrics["insertion_depth"] / self.SUCCESS_DEPTH, 0.0, 1.0) if in_hole else 0.0
        upright = 1.0 - np.tanh(5.0 * metrics["axis_error"])
        return float(align + height * align + 2.0 * depth + 0.5 * upright - 0.5)

    # --- expert -----------------------------------------------------------------------------
    def _hand_goal(self, world: World, tip_goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hand (TCP) pose that puts the plug tip at ``tip_goal`` (world) with the plug axis along
        the socket axis, given the plug's current pose in the hand (privileged)."""
        tcp_p, tcp_q = world.ee_pose()
        plug_p, plug_q = self._expert_plug_pose(world)
        ip, iq = pose_inv(tcp_p, tcp_q)
        rel_p, rel_q = pose_mul(ip, iq, plug_p, plug_q)  # plug in the hand frame
        _, squat = self._socket_pose(world)
        # Desired plug orientation: socket orientation, yaw as close as allowed to the current one.
        cur_yaw = quat_yaw(plug_q)
        syaw = quat_yaw(squat)
        yaw = self._nearest_insert_yaw(syaw, cur_yaw) if self.SYMMETRY else cur_yaw
        plug_goal_q = yaw_quat(yaw)
        inv_rp, inv_rq = pose_inv(rel_p, rel_q)
        return pose_mul(tip_goal, plug_goal_q, inv_rp, inv_rq)

    def expert_action(self, world: World) -> np.ndarray:
        spos, _ = self._socket_pose(world)
        tip = self._tip_in_socket(world, expert=True)
        phase = self.expert_phase

        def towards(tip_goal, speed=1.0):
            pos, quat = self._hand_goal(world, tip_goal)
            return pose_action(world, pos, quat, close=True, speed=speed)

        tcp_pos, _ = world.ee_pose()
        if phase == "align":
            goal = spos + np.array([0.0, 0.0, self.ALIGN_HEIGHT])
            act = towards(goal)
            aligned = np.linalg.norm(tip - np.array([0, 0, self.ALIGN_HEIGHT])) < self.ALIGN_TOL
            if aligned and self._axis_error(world, True) < self.AXIS_TOL:
                self._advance()
        elif phase == "approach":
            act = towards(spos + np.array([0.0, 0.0, 0.001]), speed=0.4)
            if tip[2] < 0.002 and np.linalg.norm(tip[:2]) < 0.0015:
                self._advance()
        elif phase in ("insert", "search"):
            depth = -tip[2]
            xy = self._search_xy(0.004) if phase == "search" else np.zeros(2)
            act = self._press(world, spos + np.array([xy[0], xy[1], -self.SOCKET_DEPTH * 0.8]), tcp_pos, depth)
            if depth >= self.SUCCESS_DEPTH + 0.002:
                self._goto("hold")
            elif phase == "insert" and self._counter > 8:
                self._goto("search")
        else:  # hold in place
            act = pose_action(world, world.data.mocap_pos[world.mocap_id].copy(),
                              world.data.mocap_quat[world.mocap_id].copy(), close=True)
        return act

    def _search_xy(self, max_radius: float) -> np.ndarray:
        """The next offset [m] of the search: an Archimedean spiral around the hole axis (its
        radius grows 0.125 mm a step up to ``max_radius``, 0.9 rad a step)."""
        self._search_t += 1.0
        r = min(0.0005 * self._search_t / 4.0, max_radius)
        ang = 0.9 * self._search_t
        return np.array([np.cos(ang), np.sin(ang)]) * r

    def _press(self, world: World, tip_goal: np.ndarray, tcp_pos: np.ndarray, depth: float) -> np.ndarray:
        """The action that moves the tip towards ``tip_goal`` while pressing at most PRESS_LEAD
        ahead of the measured pose (about 20 N); counts the steps without progress in depth
        (``_counter``, reset when the depth beats its best by 0.5 mm)."""
        pos, quat = self._hand_goal(world, tip_goal)
        step = pos - tcp_pos
        step[2] = max(step[2], -self.PRESS_LEAD)
        act = pose_action(world, tcp_pos + step, quat, close=True, speed=0.4)
        if depth > self._best_depth + 0.0005:
            self._best_depth = depth
            self._counter = 0
        else:
            self._counter += 1
        return act

    def reset_expert(self) -> None:
        super().reset_expert()
        self._search_t = 0.0
        self._best_depth = -np.inf

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "search_t": self._search_t, "best_depth": self._best_depth,
                "inhand": dict(self._inhand)}

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._search_t = float(state["search_t"])
        self._best_depth = float(state["best_depth"])
        self._inhand = dict(state["inhand"])


def add_ring_socket(
    body: mujoco.MjsBody, hole_radius: float, depth: float, outer: float, sides: int = 16, rgba=(0.3, 0.35, 0.45, 1)
) -> None:
    """A socket block whose round hole is a regular ``sides``-gon with inscribed radius
    ``hole_radius`` [m] (the clearance is measured to the flat faces), mouth at the body origin."""
    thick = outer - hole_radius
    half_t = np.tan(np.pi / sides) * outer
    for k in range(sides):
        a = 2 * np.pi * k / sides
        r = hole_radius + thick / 2
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX, size=[thick / 2, half_t, depth / 2],
            pos=[r * np.cos(a), r * np.sin(a), -depth / 2], quat=yaw_quat(a).tolist(), rgba=list(rgba),
            friction=[0.3, 0.005, 0.0001],
        )
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[outer, 0.005, 0], pos=[0, 0, -depth - 0.005], rgba=list(rgba)
    )


def add_slot(body: mujoco.MjsBody, centre, size, depth: float, frame: float, rgba) -> None:
    """Four wall boxes bounding a rectangular slot of ``size`` (x, y) [m] centred at ``centre``
    (x, y) in the socket frame, each wall ``frame`` thick, from the mouth (z = 0) down to -depth."""
    cx, cy = centre
    sx, sy = size[0] / 2, size[1] / 2
    walls = (
        ((cx + sx + frame / 2, cy), (frame / 2, sy + frame)),
        ((cx - sx - frame / 2, cy), (frame / 2, sy + frame)),
        ((cx, cy + sy + frame / 2), (sx, frame / 2)),
        ((cx, cy - sy - frame / 2), (sx, frame / 2)),
    )
    for (px, py), (hx, hy) in walls:
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, depth / 2], pos=[px, py, -depth / 2], rgba=list(rgba),
            friction=[0.3, 0.005, 0.0001],
        )
