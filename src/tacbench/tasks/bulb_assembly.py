"""Bulb Assembly: seat a light bulb held in the gripper into a lamp socket, then let go."""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.sim.transforms import quat_mul, quat_to_mat, rotvec_to_quat, yaw_quat
from tacbench.tasks._insertion import InsertionTask
from tacbench.tasks.base import gripper_down_quat, place_in_grasp, pose_action
from tacbench.tasks.registry import register_task


@register_task
class BulbAssembly(InsertionTask):
    """Seat the light bulb held in the gripper into the lamp socket and release it.

    **Task**: a 36 g bulb (bulb frame: origin at the centre of the base's bottom face, z up its
    axis): a glass sphere (diameter 32 mm, 15 g, centre 50 mm above the bottom; the pads grasp
    it), a white neck (diameter 19 mm, 8 g) and a brass base (diameter 20.0 mm, 18 mm tall, 12 g,
    a 13 x 13 mm flat bottom plate, and a groove of diameter 18.4 mm from 10.3 to 13.0 mm
    above the bottom). The fixed lamp holder: a brass sleeve (outer diameter 26 mm) whose
    16-sided bore has an inscribed diameter of 21.0 mm (0.5 mm radial clearance), 16 mm deep
    with a flat floor, mouth 50 mm above the table, on a ceramic holder (diameter 50 mm, 28 mm
    tall). Three spring-loaded detent balls (diameter 3 mm, 120 deg apart, centres 5 mm below the
    mouth, on radial slides: 3 N preload, 1000 N/m, 1.5 mm travel) reach 0.5 mm into the base's
    path. The bulb therefore does not drop in: it rests on the balls at 4.4 mm depth under its own
    weight and needs about 12 N to push past them (measured with a free bulb); seated, the balls
    click into the groove, press the bulb onto the floor, and hold it against about 8 N of pull.

    *Approximations*: the E27 thread is replaced by this push-and-click detent (no screw-in
    turn is needed; the skill kept is aligning, pushing past a resistance, and feeling the click
    and the floor). The detent slides carry 0.5 kg of reflected inertia (armature), far more than
    a real plunger, so that the click settles within a physics step without tunnelling; a faster
    real snap would be felt as a sharper pulse.

    **Randomizations** (episode seed): socket x in [0.48, 0.58] m, y in [-0.10, 0.10] m, yaw in
    [-pi, pi) (the 16-sided bore and the detent positions); in-hand pose: glass centre +-3 mm
    along the pad width, its top 1-3 mm below the palm (the pads sit where the sensor puts
    them), bulb axis tilted 0 to 0.15 rad (8.6 deg) from the hand axis in a uniformly random
    direction; start of the base bottom +-20 mm beside and 30-60 mm above the mouth; hand yaw
    +-0.3 rad.

    **Success**: base bottom at least 15.5 mm below the mouth (past the detents, within 0.5 mm
    of the floor), within 1.5 mm of the bore axis, bulb axis within 0.04 rad of vertical, neither
    pad touching the bulb (the gripper has let go), bulb speed below 2 cm/s; held for 0.5 s.

    **Dense reward** (per control step; ``REWARD_RANGE`` (-0.5, 8)): 8 while the success
    predicate holds at that instant; else, once seated (base at least 15.5 mm deep, within 1.5
    mm of the bore axis, axis within 0.04 rad of vertical), 5 + min(w / 80 mm, 1) + (1 if
    neither pad touches the bulb), in [5, 7], w the gripper opening [m] (about 5.4 while the
    grip holds the 32 mm glass, up to 7 released with the bulb still moving); before that the
    insertion family's ``a + h a + 2 p + 0.5 u - 0.5``
    (:class:`~tacbench.tasks._insertion.InsertionTask`), in (-0.5, 4), with e, z measured at the
    base's bottom centre, p = clip(z / 15.5 mm, 0, 1) and theta the bulb axis's angle from
    vertical; the depth counts only within 1.5 mm of the bore axis (``LATERAL_TOL``), which fixes
    the family's flaw (a dropped bulb had earned at least 1.5 per step, and one held upright
    beside the holder below the mouth 2.55, more than one aligned 8 mm over the mouth, 1.84).

    **Expert** (phases align, insert, search, seat, release, retreat): reads the true bulb pose
    and the socket pose; turns the hand so the bulb axis is vertical and puts the base 8 mm over
    the mouth on the bore axis; presses down compliantly (target at most 4 mm below the hand,
    about 20 N), spiralling around the axis if the depth stops increasing; once the base is on
    the floor it keeps pressing 3 steps, opens the gripper (8 steps) and backs out along the hand
    axis.

    **Touch phase**: the in-hand tilt and offset of the glass (hidden between the fingers) are
    observable only by touch, and must be corrected to within about 0.04 rad for the base to
    enter (the same expert assuming the nominal grasp seats 2 of 20 episodes); once inside, the
    base, the detents and the floor are hidden by the glass and the sleeve: the resistance of the
    detents, the click and the floor are felt as normal force and shear on the pads.

    **State** (``obs_state``): ``socket_pos`` (3), the lamp socket mouth's centre (the round
    bore looks the same at every yaw; the detents are hidden inside the sleeve). Excluded: the
    bulb's pose, which would reveal its in-hand offset and tilt (touch only).
    """

    name = "bulb_assembly"
    max_episode_steps = 200
    REWARD_RANGE = (-0.5, 8.0)
    EXPERT_PHASES = ("align", "insert", "search", "seat", "release", "retreat")

    # Bulb geometry (bulb frame: origin at the centre of the base's bottom face, z along the axis).
    BASE_RADIUS: ClassVar[float] = 0.010
    BASE_HEIGHT: ClassVar[float] = 0.018
    FOOT_HALF: ClassVar[float] = 0.0065  # half side of the square bottom plate
    GROOVE: ClassVar[tuple[float, float]] = (0.0103, 0.013)  # z range on the base, m
    NECK_RADIUS: ClassVar[float] = 0.0095
    GLASS_RADIUS: ClassVar[float] = 0.016
    GLASS_Z: ClassVar[float] = 0.050
    # Socket geometry (socket frame: origin at the centre of the mouth, z up).
    SOCKET_TOP = 0.05
    SOCKET_DEPTH = 0.016
    HOLE_RADIUS: ClassVar[float] = 0.0105
    SLEEVE_OUTER: ClassVar[float] = 0.013
    HOLDER_RADIUS: ClassVar[float] = 0.025
    SUCCESS_DEPTH = 0.0155
    # Detents: three balls whose innermost point reaches BALL_REACH from the axis (0.5 mm into
    # the base), BALL_DEPTH below the mouth, pushed inwards by BALL_PRELOAD at rest (stiffness
    # BALL_STIFFNESS, travel BALL_TRAVEL). Seated, each ball sits in the base's groove, 0.7 mm
    # above its lower edge, and pushes the bulb down onto the floor.
    BALL_RADIUS: ClassVar[float] = 0.0015
    BALL_REACH: ClassVar[float] = 0.0095
    BALL_DEPTH: ClassVar[float] = 0.005
    BALL_PRELOAD: ClassVar[float] = 3.0
    BALL_STIFFNESS: ClassVar[float] = 1000.0
    BALL_TRAVEL: ClassVar[float] = 0.0015
    GROOVE_RADIUS: ClassVar[float] = 0.0092
    LATERAL_TOL: ClassVar[float] = 0.0015
    UPRIGHT_TOL: ClassVar[float] = 0.04
    SPEED_TOL: ClassVar[float] = 0.02
    GRASP_HALF_WIDTH = GLASS_RADIUS
    # In-hand randomisation (hand frame: x along the pad width, z along the fingers). The glass
    # centre sits GLASS_RADIUS + INHAND_GAP below the palm (the glass cannot go higher).
    INHAND_X = (-0.003, 0.003)
    INHAND_GAP: ClassVar[tuple[float, float]] = (0.001, 0.003)
    INHAND_TILT = (0.0, 0.15)
    SOCKET_YAW = (-np.pi, np.pi)
    START_OFFSET_XY = 0.02
    START_HEIGHT = (0.03, 0.06)
    # Expert.
    ALIGN_HEIGHT: ClassVar[float] = 0.008
    ALIGN_LATERAL_TOL: ClassVar[float] = 0.0004  # base on the bore axis before pressing [m]
    AXIS_TOL = 0.008
    ALIGN_STEPS: ClassVar[int] = 60  # press anyway after this many steps of aligning
    SEAT_STEPS: ClassVar[int] = 3
    RELEASE_STEPS: ClassVar[int] = 8

    PLUG_NAME = "bulb"
    SOCKET_NAME = "lamp_socket"

    # --- scene ------------------------------------------------------------------------------
    def build_plug(self, body: mujoco.MjsBody) -> None:
        cyl, box = mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX
        brass = [0.78, 0.68, 0.42, 1]
        fric = [0.3, 0.005, 0.0001]
        # The side cylinder starts 0.5 mm above the bottom so that the flat bottom plate (box-box:
        # several contacts) and not a single cylinder contact carries the bulb on the floor. The
        # side has a groove (GROOVE, radius GROOVE_RADIUS) where the socket's detent balls click in.
        g_lo, g_hi = self.GROOVE
        for name, r, z0, z1, mass in (("bulb_base_low", self.BASE_RADIUS, 0.0005, g_lo, 0.007),
                                      ("bulb_groove", self.GROOVE_RADIUS, g_lo, g_hi, 0.001),
                                      ("bulb_base_high", self.BASE_RADIUS, g_hi, self.BASE_HEIGHT, 0.004)):
            g = body.add_geom(name=name, type=cyl, size=[r, (z1 - z0) / 2, 0], pos=[0, 0, (z0 + z1) / 2],
                              rgba=brass if name != "bulb_groove" else [0.6, 0.52, 0.3, 1], friction=fric)
            g.mass = mass
        g = body.add_geom(name="bulb_foot", type=box, size=[self.FOOT_HALF, self.FOOT_HALF, 0.002],
                          pos=[0, 0, 0.002], rgba=[0.15, 0.15, 0.15, 1], friction=fric)
        g.mass = 0.001
        neck_lo, neck_hi = self.BASE_HEIGHT - 0.001, self.GLASS_Z - self.GLASS_RADIUS + 0.004
        g = body.add_geom(name="bulb_neck", type=cyl, size=[self.NECK_RADIUS, (neck_hi - neck_lo) / 2, 0],
                          pos=[0, 0, (neck_lo + neck_hi) / 2], rgba=[0.95, 0.95, 0.93, 1], friction=fric)
        g.mass = 0.008
        g = body.add_geom(name="bulb_glass", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[self.GLASS_RADIUS, 0, 0],
                          pos=[0, 0, self.GLASS_Z], rgba=[1.0, 0.96, 0.8, 0.85], friction=[0.8, 0.01, 0.0001],
                          condim=4)
        g.mass = 0.015

    def build_socket(self, spec: mujoco.MjSpec, body: mujoco.MjsBody) -> None:
        box, cyl = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER
        brass = [0.72, 0.6, 0.32, 1]
        fric = [0.3, 0.005, 0.0001]
        sides, r_in, r_out, depth = 16, self.HOLE_RADIUS, self.SLEEVE_OUTER, self.SOCKET_DEPTH
        half_t = np.tan(np.pi / sides) * r_out
        for k in range(sides):
            a = 2 * np.pi * k / sides
            r = (r_in + r_out) / 2
            body.add_geom(type=box, size=[(r_out - r_in) / 2, half_t, depth / 2],
                          pos=[r * np.cos(a), r * np.sin(a), -depth / 2], quat=yaw_quat(a).tolist(),
                          rgba=brass, friction=fric)
        # Spring-loaded detent balls on radial slides, protruding into the bore (the thread's stand-in).
        for k in range(3):
            a = 2 * np.pi * k / 3 + np.pi / 16  # between two wall facets' centres
            r0 = self.BALL_REACH + self.BALL_RADIUS
            ball = body.add_body(name=f"detent_{k}", pos=[r0 * np.cos(a), r0 * np.sin(a), -self.BALL_DEPTH],
                                 quat=yaw_quat(a).tolist())
            ball.add_joint(name=f"detent_{k}_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0],
                           range=[0.0, self.BALL_TRAVEL], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                           stiffness=self.BALL_STIFFNESS, springref=-self.BALL_PRELOAD / self.BALL_STIFFNESS,
                           damping=2.0, armature=0.5,
                           # Stiff travel stops: a light slide under a 3 N preload would sink
                           # millimetres into a default (soft) joint limit.
                           solref_limit=[0.004, 1.0], solimp_limit=[0.999, 0.9999, 0.001, 0.5, 2.0])
            g = ball.add_geom(name=f"detent_{k}_ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[self.BALL_RADIUS, 0, 0],
                              rgba=[0.8, 0.8, 0.82, 1], friction=[0.15, 0.005, 0.0001], priority=2,
                              solimp=[0.999, 0.9999, 0.001, 0.5, 2.0])
            g.mass = 0.002
        # Flat floor (a box, so the bulb's bottom plate rests on several contacts).
        body.add_geom(type=box, size=[0.009, 0.009, 0.003], pos=[0, 0, -depth - 0.003],
                      rgba=[0.2, 0.2, 0.2, 1], friction=fric)
        # Ceramic holder from the table up to the underside of the floor.
        holder_h = self.SOCKET_TOP - self.SOCKET_DEPTH - 0.006
        body.add_geom(type=cyl, size=[self.HOLDER_RADIUS, holder_h / 2, 0],
                      pos=[0, 0, -self.SOCKET_TOP + holder_h / 2], rgba=[0.93, 0.92, 0.88, 1], friction=fric)

    def bind(self, world: World) -> None:
        super().bind(world)
        # Palm underside along the hand axis, in the TCP frame (negative: above the TCP).
        m = world.model
        hand = m.body(world.names.hand_body).id
        tcp_z = m.site_pos[world.tcp_id][2]
        palm = max(m.geom_pos[g][2] + m.geom_size[g][2] for g in range(m.ngeom)
                   if m.geom_bodyid[g] == hand and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX)
        self._palm_z = float(palm - tcp_z)

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        sx, sy, syaw = self._place_socket(world, rng)
        cx, gap = rng.uniform(*self.INHAND_X), rng.uniform(*self.INHAND_GAP)
        cz = self._palm_z + self.GLASS_RADIUS + gap
        tilt = rng.uniform(*self.INHAND_TILT)
        tilt_dir = rng.uniform(-np.pi, np.pi)
        off = rng.uniform(-self.START_OFFSET_XY, self.START_OFFSET_XY, size=2)
        height = rng.uniform(*self.START_HEIGHT)
        hand_yaw = rng.uniform(-self.HAND_YAW, self.HAND_YAW)

        # Bulb in the hand frame: axis = -hand z tilted about a horizontal hand axis; the glass
        # centre at (cx, 0, pad-centre + cz) between the pads; the base bottom below it.
        axis = np.array([np.cos(tilt_dir), np.sin(tilt_dir), 0.0])
        rel_q = quat_mul(rotvec_to_quat(tilt * axis), np.array([0.0, 1.0, 0.0, 0.0]))
        centre = np.array([cx, 0.0, cz])
        tip_in_hand = centre + quat_to_mat(rel_q) @ np.array([0.0, 0.0, -self.GLASS_Z])
        hand_q = gripper_down_quat(hand_yaw)
        tip_goal = np.array([sx + off[0], sy + off[1], self.SOCKET_TOP + height])
        world.solve_ik(tip_goal - quat_to_mat(hand_q) @ tip_in_hand, hand_q)

        tcp_pos, tcp_quat = world.ee_pose()
        place_in_grasp(world, self._plug_joint, tcp_pos + quat_to_mat(tcp_quat) @ tip_in_hand,
                       quat_mul(tcp_quat, rel_q), self.GRASP_HALF_WIDTH, self.SETTLE_STEPS)
        self.reset_expert()
        self._inhand = {"x": float(cx), "gap": float(gap), "z": float(cz), "tilt": float(tilt),
                        "tilt_dir": float(tilt_dir)}

    def nominal_inhand(self) -> tuple[np.ndarray, np.ndarray]:
        """Base-bottom pose in the hand frame for the centre of the in-hand randomisation (axis
        along the hand axis, glass centred on the pads)."""
        cz = self._palm_z + self.GLASS_RADIUS + 0.5 * (self.INHAND_GAP[0] + self.INHAND_GAP[1])
        return np.array([0.0, 0.0, cz + self.GLASS_Z]), np.array([0.0, 1.0, 0.0, 0.0])

    # --- evaluation -------------------------------------------------------------------------
    def evaluate(self, world: World) -> dict[str, Any]:
        depth, lateral = self._depth_lateral(world)
        axis_err = self._axis_error(world)
        in_hand = self._plug_in_hand(world)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(world.model, world.data, mujoco.mjtObj.mjOBJ_BODY, self._plug_body, vel, 0)
        speed = float(np.linalg.norm(vel[3:]))
        seated = depth >= self.SUCCESS_DEPTH and lateral < self.LATERAL_TOL and axis_err < self.UPRIGHT_TOL
        return {
            "success": bool(seated and not in_hand and speed < self.SPEED_TOL),
            "seated": bool(seated),
            "insertion_depth": depth,
            "lateral_error": lateral,
            "axis_error": axis_err,
            "plug_in_hand": bool(in_hand),
            "bulb_speed": speed,
        }

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        if metrics["success"]:
            return 8.0
        if metrics["seated"]:
            return float(5.0 + min(world.gripper_width() / 0.08, 1.0) + (0.0 if metrics["plug_in_hand"] else 1.0))
        return self.approach_reward(metrics)

    # --- expert -----------------------------------------------------------------------------
    def expert_action(self, world: World) -> np.ndarray:
        spos, _ = self._socket_pose(world)
        tip = self._tip_in_socket(world, expert=True)
        depth = -tip[2]
        tcp_pos, _ = world.ee_pose()
        d = world.data
        phase = self.expert_phase

        if phase == "align":
            goal = spos + np.array([0.0, 0.0, self.ALIGN_HEIGHT])
            pos, quat = self._hand_goal(world, goal)
            if np.linalg.norm(tip[:2]) < 0.002:
                # Near the goal, offset the target by the controller's steady lateral lag (the
                # impedance spring balancing the posture torque) so the base itself gets there.
                pos[:2] += (d.mocap_pos[world.mocap_id] - tcp_pos)[:2]
            act = pose_action(world, pos, quat, close=True)
            self._counter += 1
            close_enough = (np.linalg.norm(tip[:2]) < self.ALIGN_LATERAL_TOL
                            and abs(tip[2] - self.ALIGN_HEIGHT) < self.ALIGN_TOL
                            and self._axis_error(world, True) < self.AXIS_TOL)
            if close_enough or self._counter > self.ALIGN_STEPS:
                self._advance()
        elif phase in ("insert", "search", "seat"):
            xy = self._search_xy(0.003) if phase == "search" else np.zeros(2)  # the base around the bore axis
            act = self._press(world, spos + np.array([xy[0], xy[1], -self.SOCKET_DEPTH - 0.004]), tcp_pos, depth)
            if phase == "seat":  # keep pressing on the floor for a few steps: the seat is felt
                self._seat_t += 1
                if self._seat_t >= self.SEAT_STEPS:
                    self._goto("release")
            elif depth >= self.SOCKET_DEPTH - 0.0005:  # bottomed out on the floor
                self._goto("seat")
            elif phase == "insert" and self._counter > 8:
                self._goto("search")
        elif phase == "release":
            # Stop pressing (target back at the hand) and open.
            act = pose_action(world, tcp_pos, d.mocap_quat[world.mocap_id].copy(), close=False)
            self._counter += 1
            if self._counter >= self.RELEASE_STEPS:
                self._advance()
        else:  # retreat: back out along the hand's approach axis, then hold high
            hand_z = world.data.site_xmat[world.tcp_id].reshape(3, 3)[:, 2]
            if tcp_pos[2] < spos[2] + 0.16:
                goal = tcp_pos - 0.02 * hand_z
            else:
                goal = d.mocap_pos[world.mocap_id].copy()
            act = pose_action(world, goal, d.mocap_quat[world.mocap_id].copy(), close=False, speed=0.6)
        return act

    def reset_expert(self) -> None:
        super().reset_expert()
        self._seat_t = 0

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "seat_t": self._seat_t}

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._seat_t = int(state["seat_t"])
