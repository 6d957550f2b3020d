"""Screw Nut Bolt: thread a held hex nut onto a fixed bolt by ratcheting the wrist."""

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
    quat_to_rotvec,
    quat_yaw,
    rotvec_to_quat,
    wrap_angle,
    yaw_quat,
)
from tacbench.tasks.base import Task, geoms_touching, gripper_down_quat, place_in_grasp, pose_action
from tacbench.tasks.registry import register_task

_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
_BOX = mujoco.mjtGeom.mjGEOM_BOX
_SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
_CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER


@register_task
class ScrewNutBolt(Task):
    """Thread the hex nut held in the gripper onto the fixed bolt, at least one full turn.

    **Task**: a fixed steel bolt stands on a washer (44 mm across, 6 mm high): a core of 15.0 mm
    diameter, cylindrical up to 52.5 mm above the table under a 2.5 mm domed cap (top at 55 mm),
    carrying a single-start right-hand thread of 5 mm pitch over 4 turns whose top end is 46 mm
    above the table. A brass hex nut (34 mm across flats, 14 mm high, 70 g, the inertia of a
    solid hex prism) is held between the pads.

    *How the thread is approximated* (primitive geometry and real contacts; no constraint,
    weld or scripted motion): the thread ridge is a chain of 64 capsules (radius 1.2 mm) along
    a helix of radius 8.5 mm (crest diameter 19.4 mm: an M20-sized bolt with a coarse pitch, a
    real M20 has 2.5 mm). The nut's internal thread is six spherical tabs (radius 1.2 mm, centres
    at radius 8.9 mm): two levels one pitch apart, each three tabs 120 degrees apart and 5/3 mm
    apart in height (the nut's own helix). The tabs clear the core by 0.2 mm and have about
    0.13 mm axial play in the groove; the nut's hexagonal bore (21.2 mm across flats) clears the
    crest by 0.9 mm. Tab and ridge centres are only 0.4 mm apart radially, so a tab resting on
    the ridge pushes along the axis (within 10 degrees) and could only pass it by moving 2 mm
    outwards, which the core forbids: the nut advances only by sliding its tabs along the ridge.
    Turning it clockwise (seen from above) screws it down 5 mm per turn; pressed down without
    turning it stops on the thread (5.3 degree lead angle, self-locking with the thread friction
    0.2); turned the other way it climbs off the thread's start. The nut's outside is a solid hex
    prism (three boxes, each spanning two opposite flats) that touches the hand and the table
    but not the bolt; its bore wall and tabs touch only the bolt (collision bits). Both are one
    rigid body, so this matches a solid nut with a threaded bore as long as nothing but the
    bolt can reach the bore (the fingers cannot). A thin-walled nut was tried first: the fingers of
    the earlier finger drive, which closed at about 2.7 m/s, passed through its 4 mm walls (the
    drive now closes at 50 mm/s, overlapping the nut by at most 0.66 mm inside a step:
    ``benchmarks/investigations/finger_speed.py``; the solid nut was kept). The pads touch only boxes (no
    SDF, mesh or height-field geoms anywhere), so every tactile sensor reads them. MuJoCo's SDF
    nut and bolt plugins were tried and rejected: scaled to this size they blew up.

    **Randomizations** (episode seed): bolt x in [0.46, 0.58] m, y in [-0.10, 0.10] m, yaw in
    [-pi, pi) (the angle of the thread's start); hand yaw in [-0.5, 0.5] rad (the pads on two
    flats, so the nut's yaw follows); in-hand pose: nut offset along the pad width +-2 mm, its
    centre 0-6 mm below the pads' centre, tilt +-0.05 rad about the closing axis; start of the
    nut centre +-15 mm beside the bolt axis and 45-65 mm above the engagement height.

    **Success**: the nut centre at least 10 mm (two pitches) below the engagement height (52.5
    mm above the table: the nut's height when its lowest tab rests on the top end of the
    ridge), within 1 mm of the bolt axis, tilted less than 0.1 rad, with no pad touching it;
    held for 0.5 s. Set on the thread without turning, a nut drops 0-5 mm below the engagement
    height (where its thread start meets the bolt's depends on their relative angle), so two
    pitches take at least one and at most two full turns along the thread.

    **Dense reward** (per control step; ``REWARD_RANGE`` (0, 8)): 8 while the success predicate
    holds at that instant; otherwise ``a + h a + 3 p + 0.5 u``, in [0, 5.5], with alignment
    a = 1 - tanh(lateral / 5 mm), in (0, 1], lateral [m] the nut centre's distance from the bolt
    axis; height h = 1 - tanh(max(-advance, 0) / 20 mm), in (0, 1], the nut centre's height
    above the engagement height (h = 1 at or below it), paid only as ``h a``; progress
    p = clip(advance / 10 mm, 0, 1), weight 3, but 0 while more than 2 mm off the axis; and
    uprightness u = 1 - tanh(5 tilt), in (0, 1], weight 0.5. A threaded nut still touched by a
    pad earns at most 5.5, so the release pays. Audit: monotone along the expert's phases up to
    success, no farming, the zero action earns about 0: ``rl_tuned``. (After success the expert
    may regrasp a nut already 10 mm down, short of its own 10.8 mm, and lose success, 8 to 5.4
    per step, for about 80 steps: the expert's doing, not the reward's.)

    **Expert** (phases align, descend, turn, release, return, regrasp, finish, retreat): reads
    the true nut pose in the hand and the bolt pose. It brings the nut upright to 12 mm above the
    engagement height on the bolt axis (within 0.1 mm), lowers it pressing lightly until its
    descent stops (seated on the thread), then ratchets: it turns the hand clockwise about the
    nut's axis to a yaw of -1.85 rad while pressing down (target 1.5 mm below the hand, about
    7 N), opens, turns back counter-clockwise to the largest yaw at most 1.35 rad that puts the
    pads on two flats (the nut yaw plus a multiple of 60 degrees: half a turn per grasp), closes
    and repeats until the nut is 10.8 mm down; then it lets go and lifts the hand. The two
    fingers are driven independently, so while turning it re-centres the hand on the nut along
    the closing axis, and it leads its target by the arm's tilt lag to keep the nut square.
    Episodes take 370-660 of the 800 control steps (18-33 s; measured with the earlier finger
    drive); with the current drive the expert's held success comes after 524 steps on average
    (26 s; sensor none, 50 seeds, benchmarks/RESULTS.md).

    **Touch phase**: seating and engagement. The tabs and the thread are hidden inside the nut
    and the fingers: whether the nut has caught the thread (its descent stopping on the ridge,
    then the resisting torque and the pull down while turning, as shear on the pads) and whether
    it sits square are felt, not seen; on each regrasp the pads close on two flats whose yaw
    must match the hand's.

    **State** (``obs_state``): ``bolt_pos`` (3), the bolt axis on the table, and ``bolt_yaw``
    (2), (cos, sin) of the bolt's yaw (the angle of the thread's start). Excluded: the nut's
    pose, which would reveal its in-hand offset and tilt, and whether it has caught the thread
    (touch only).
    """

    name = "screw_nut_bolt"
    max_episode_steps = 800
    REWARD_RANGE = (0.0, 8.0)
    rl_tuned = True
    success_hold_s = 0.5
    EXPERT_PHASES = ("align", "descend", "turn", "release", "return", "regrasp", "finish", "retreat")

    # Thread and bolt (bolt frame: origin on the table at the bolt axis, z up) [m].
    PITCH: ClassVar[float] = 0.005
    CORE_RADIUS: ClassVar[float] = 0.0075
    CORE_TOP: ClassVar[float] = 0.0525  # top of the core's cylinder
    CAP_HEIGHT: ClassVar[float] = 0.0025  # the domed cap (half-ellipsoid) above it
    RIDGE_RADIUS: ClassVar[float] = 0.0085  # helix radius of the ridge's centre line
    RIDGE_TUBE: ClassVar[float] = 0.0012
    THREAD_TOP: ClassVar[float] = 0.046  # height of the ridge's top end (centre line)
    THREAD_TURNS: ClassVar[float] = 4.0
    SEGMENTS_PER_TURN: ClassVar[int] = 16
    WASHER_RADIUS: ClassVar[float] = 0.022
    WASHER_HEIGHT: ClassVar[float] = 0.006
    THREAD_FRICTION: ClassVar[float] = 0.2
    # Nut (nut frame: origin at the centre of the nut, z along its axis) [m].
    NUT_AF: ClassVar[float] = 0.034  # across flats
    NUT_HEIGHT: ClassVar[float] = 0.014
    NUT_BORE: ClassVar[float] = 0.0106  # inscribed radius of the hexagonal bore
    NUT_MASS: ClassVar[float] = 0.07
    TAB_RADIUS: ClassVar[float] = 0.0089  # radius of the tabs' centres
    TAB_SIZE: ClassVar[float] = 0.0012
    N_TABS: ClassVar[int] = 3  # per level, 120 degrees apart
    TAB_LEVELS: ClassVar[int] = 2  # levels one pitch apart (two grooves hold the nut square)
    # Reset ranges.
    BOLT_X: ClassVar[tuple[float, float]] = (0.46, 0.58)
    BOLT_Y: ClassVar[tuple[float, float]] = (-0.10, 0.10)
    BOLT_YAW: ClassVar[tuple[float, float]] = (-np.pi, np.pi)
    HAND_YAW: ClassVar[tuple[float, float]] = (-0.5, 0.5)
    INHAND_X: ClassVar[tuple[float, float]] = (-0.002, 0.002)
    INHAND_Z: ClassVar[tuple[float, float]] = (0.0, 0.006)  # nut centre below the pad centre
    INHAND_TILT: ClassVar[tuple[float, float]] = (-0.05, 0.05)
    START_OFFSET_XY: ClassVar[float] = 0.015
    START_HEIGHT: ClassVar[tuple[float, float]] = (0.045, 0.065)
    SETTLE_STEPS: ClassVar[int] = 6
    # Success.
    # Two pitches: set on the thread without turning, the nut sits anywhere from 0 to one pitch
    # below the engagement height (where its thread start meets the bolt's depends on their
    # relative angle), so this takes at least one full turn (one to two turns).
    SUCCESS_ADVANCE: ClassVar[float] = 0.010
    LATERAL_TOL: ClassVar[float] = 0.001
    TILT_TOL: ClassVar[float] = 0.1
    # Expert.
    EXPERT_ADVANCE: ClassVar[float] = 0.0108
    YAW_LOW: ClassVar[float] = -1.85  # the clockwise end of each turn [rad]
    YAW_HIGH: ClassVar[float] = 1.35  # regrasp at the widest symmetric yaw at most this
    TURN_RATE: ClassVar[float] = 0.05  # [rad] per control step while turning
    PRESS: ClassVar[float] = 0.0015  # target lead below the measured pose while turning [m]
    GRASP_Z: ClassVar[float] = 0.004  # regrasp with the nut centre this far below the TCP
    HOVER: ClassVar[float] = 0.012  # nut centre above the engagement height before descending
    # Aligned before descending: nut centre to the hover point [m], off the bolt axis [m], tilt
    # [rad]; back over the nut before a regrasp: hand yaw [rad] and position [m].
    ALIGN_TOL, ALIGN_LATERAL_TOL, ALIGN_TILT_TOL = 0.0015, 0.0001, 0.01
    RETURN_YAW_TOL, RETURN_TOL = 0.01, 0.0004

    # --- geometry ---------------------------------------------------------------------------
    @property
    def engage_height(self) -> float:
        """Height [m] of the nut centre above the bolt frame when its lowest tab rests on the top
        end of the thread ridge (the highest position at which the thread holds the nut)."""
        reach = self.RIDGE_TUBE + self.TAB_SIZE
        radial = self.TAB_RADIUS - self.RIDGE_RADIUS
        return self.THREAD_TOP + float(np.sqrt(reach**2 - radial**2)) - self._tabs()[0][1]

    def _tabs(self) -> list[tuple[float, float]]:
        """(angle [rad], height [m]) of each tab centre in the nut frame, on the nut's own
        right-hand helix; the lowest first."""
        tabs = [(2 * np.pi * k / self.N_TABS, self.PITCH * (k / self.N_TABS + level))
                for level in range(self.TAB_LEVELS) for k in range(self.N_TABS)]
        mid = 0.5 * (tabs[0][1] + tabs[-1][1])
        return [(a, h - mid) for a, h in tabs]

    def build(self, spec: mujoco.MjSpec) -> None:
        steel, dark = [0.62, 0.64, 0.68, 1], [0.35, 0.37, 0.40, 1]
        thread_fric = [self.THREAD_FRICTION, 0.005, 0.0001]
        # The bolt touches the robot (bit 0) and the nut's thread side (bit 1), not its shell.
        bits = {"contype": 2, "conaffinity": 3}
        bolt = spec.worldbody.add_body(name="bolt", mocap=True, pos=[0.5, 0.0, 0.0])
        bolt.add_geom(name="bolt_washer", type=_CYLINDER, size=[self.WASHER_RADIUS, self.WASHER_HEIGHT / 2, 0],
                      pos=[0, 0, self.WASHER_HEIGHT / 2], rgba=dark, **bits)
        half = (self.CORE_TOP - self.WASHER_HEIGHT) / 2
        bolt.add_geom(name="bolt_core", type=_CYLINDER, size=[self.CORE_RADIUS, half, 0],
                      pos=[0, 0, self.WASHER_HEIGHT + half], rgba=steel, friction=thread_fric, **bits)
        bolt.add_geom(name="bolt_cap", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
                      size=[self.CORE_RADIUS, self.CORE_RADIUS, self.CAP_HEIGHT], pos=[0, 0, self.CORE_TOP],
                      rgba=steel, friction=thread_fric, **bits)
        n = round(self.SEGMENTS_PER_TURN * self.THREAD_TURNS)
        theta_end = 2 * np.pi * self.THREAD_TURNS
        z0 = self.THREAD_TOP - self.PITCH * self.THREAD_TURNS
        for i in range(n):
            pts = []
            for a in (theta_end * i / n, theta_end * (i + 1) / n):
                pts += [self.RIDGE_RADIUS * np.cos(a), self.RIDGE_RADIUS * np.sin(a), z0 + self.PITCH * a / (2 * np.pi)]
            g = bolt.add_geom(name=f"bolt_thread_{i}", type=_CAPSULE, size=[self.RIDGE_TUBE, 0, 0], rgba=steel,
                              friction=thread_fric, **bits)
            g.fromto = pts

        nut = spec.worldbody.add_body(name="nut", pos=[0.5, 0.2, 0.1])
        nut.add_freejoint(name="nut_joint")
        brass = [0.85, 0.66, 0.22, 1]
        apothem = self.NUT_AF / 2
        side = self.NUT_AF / np.sqrt(3)
        # Shell: three boxes, each spanning two opposite flats, whose union is the solid hex
        # prism. It carries the mass and is what the hand and the table touch; it does not
        # collide with the bolt (contype 4, conaffinity 1). Flats face 30 + 60 k degrees in the
        # nut frame, so a hand yaw equal to the nut's yaw (mod 60 degrees) closes the pads on two
        # opposite flats.
        for k in range(3):
            a = np.pi / 6 + k * np.pi / 3
            g = nut.add_geom(name=f"nut_shell_{k}", type=_BOX, size=[apothem, side / 2, self.NUT_HEIGHT / 2],
                             quat=yaw_quat(a).tolist(), rgba=brass, friction=[0.8, 0.01, 0.0001], condim=4,
                             contype=4, conaffinity=1)
            g.mass = (self.NUT_MASS - 1e-4 * (6 + len(self._tabs()))) / 3
        # Thread side: the hexagonal bore's wall (six boxes) and the tabs, which touch only the
        # bolt (contype 2, conaffinity 2); they lie inside the shell.
        thick = apothem - self.NUT_BORE
        for k in range(6):
            a = np.pi / 6 + k * np.pi / 3
            r = self.NUT_BORE + thick / 2
            g = nut.add_geom(name=f"nut_bore_{k}", type=_BOX, size=[thick / 2, side / 2, self.NUT_HEIGHT / 2],
                             pos=[r * np.cos(a), r * np.sin(a), 0], quat=yaw_quat(a).tolist(), rgba=brass,
                             friction=thread_fric, contype=2, conaffinity=2, group=3)
            g.mass = 1e-4
        for k, (b, h) in enumerate(self._tabs()):
            g = nut.add_geom(name=f"nut_tab_{k}", type=_SPHERE, size=[self.TAB_SIZE, 0, 0],
                             pos=[self.TAB_RADIUS * np.cos(b), self.TAB_RADIUS * np.sin(b), h], rgba=brass,
                             friction=thread_fric, contype=2, conaffinity=2, group=3)
            g.mass = 1e-4

    def bind(self, world: World) -> None:
        m = world.model
        self._nut_joint = m.joint("nut_joint").id
        self._nut_body = m.body("nut").id
        self._bolt_body = m.body("bolt").id
        self._bolt_mocap = m.body("bolt").mocapid[0]
        self._nut_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == self._nut_body and m.geom_contype[g] == 4]
        self._pads = tuple(m.geom(g).id for g in world.names.pad_geoms)
        self.reset_expert()
        self._inhand = {"x": 0.0, "z": 0.0, "tilt": 0.0}

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        d = world.data
        bx, by = rng.uniform(*self.BOLT_X), rng.uniform(*self.BOLT_Y)
        byaw = rng.uniform(*self.BOLT_YAW)
        d.mocap_pos[self._bolt_mocap] = [bx, by, 0.0]
        d.mocap_quat[self._bolt_mocap] = yaw_quat(byaw)
        hand_yaw = rng.uniform(*self.HAND_YAW)
        inhand_x = rng.uniform(*self.INHAND_X)
        inhand_z = rng.uniform(*self.INHAND_Z)
        tilt = rng.uniform(*self.INHAND_TILT)
        off = rng.uniform(-self.START_OFFSET_XY, self.START_OFFSET_XY, size=2)
        height = rng.uniform(*self.START_HEIGHT)
        nut_start = np.array([bx + off[0], by + off[1], self.engage_height + height])
        # Hand above the nut: nut centre inhand_z below the TCP along the hand's approach axis.
        world.solve_ik(nut_start + np.array([0.0, 0.0, inhand_z]), gripper_down_quat(hand_yaw))
        tcp_pos, tcp_quat = world.ee_pose()
        rel_q = quat_mul(rotvec_to_quat(np.array([0.0, tilt, 0.0])), np.array([0.0, 1.0, 0.0, 0.0]))
        pos, quat = pose_mul(tcp_pos, tcp_quat, np.array([inhand_x, 0.0, inhand_z]), rel_q)
        place_in_grasp(world, self._nut_joint, pos, quat, self.NUT_AF / 2, self.SETTLE_STEPS)
        self.reset_expert()
        self._inhand = {"x": float(inhand_x), "z": float(inhand_z), "tilt": float(tilt)}

    # --- evaluation -------------------------------------------------------------------------
    def _nut_pose(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        d = world.data
        return d.xpos[self._nut_body].copy(), d.xquat[self._nut_body].copy()

    def _bolt_pose(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        d = world.data
        return d.mocap_pos[self._bolt_mocap].copy(), d.mocap_quat[self._bolt_mocap].copy()

    def privileged_state(self, world: World) -> dict[str, Any]:
        """``nut_pos`` (3), ``nut_quat`` (4): the held nut's true pose (origin at its centre);
        ``bolt_pos`` (3), ``bolt_quat`` (4): the bolt's pose (origin on the table on its axis,
        yaw = the thread start's angle); ``nut_in_bolt`` (3): the nut centre in the bolt frame
        [m]; ``tilt`` [rad]: the nut axis's angle from the bolt axis. The in-hand grip drawn at
        reset is in :meth:`get_state` (``inhand``)."""
        nut_pos, nut_quat = self._nut_pose(world)
        bolt_pos, bolt_quat = self._bolt_pose(world)
        rel, tilt = self._nut_in_bolt(world)
        return {"nut_pos": nut_pos, "nut_quat": nut_quat, "bolt_pos": bolt_pos, "bolt_quat": bolt_quat,
                "nut_in_bolt": rel, "tilt": tilt}

    STATE_FIELDS = (("bolt_pos", 3), ("bolt_yaw", 2))

    def visible_state(self, world: World) -> np.ndarray:
        pos, quat = self._bolt_pose(world)
        yaw = quat_yaw(quat)
        return np.concatenate([pos, [np.cos(yaw), np.sin(yaw)]]).astype(np.float32)

    def _nut_in_bolt(self, world: World) -> tuple[np.ndarray, float]:
        """Nut centre in the bolt frame [m] and the nut's tilt from the bolt axis [rad]."""
        p, q = self._nut_pose(world)
        bp, bq = self._bolt_pose(world)
        ip, iq = pose_inv(bp, bq)
        rel_p, rel_q = pose_mul(ip, iq, p, q)
        return rel_p, quat_tilt(rel_q)

    def evaluate(self, world: World) -> dict[str, Any]:
        rel, tilt = self._nut_in_bolt(world)
        lateral = float(np.linalg.norm(rel[:2]))
        advance = float(self.engage_height - rel[2])
        touched = any(geoms_touching(world, p, g) for p in self._pads for g in self._nut_geoms)
        grasped = all(any(geoms_touching(world, p, g) for g in self._nut_geoms) for p in self._pads)
        threaded = advance >= self.SUCCESS_ADVANCE and lateral < self.LATERAL_TOL and tilt < self.TILT_TOL
        return {
            "success": bool(threaded and not touched),
            "advance": advance,
            "turns": advance / self.PITCH,
            "lateral_error": lateral,
            "tilt": tilt,
            "nut_in_hand": bool(grasped),
            "nut_touched": bool(touched),
        }

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        if metrics["success"]:
            return 8.0
        align = 1.0 - np.tanh(metrics["lateral_error"] / 0.005)
        height = 1.0 - np.tanh(max(-metrics["advance"], 0.0) / 0.02)
        on_axis = metrics["lateral_error"] < 0.002
        turns = np.clip(metrics["advance"] / self.SUCCESS_ADVANCE, 0.0, 1.0) if on_axis else 0.0
        upright = 1.0 - np.tanh(5.0 * metrics["tilt"])
        return float(align + height * align + 3.0 * turns + 0.5 * upright)

    # --- expert -----------------------------------------------------------------------------
    def _hand_goal(self, world: World, nut_goal: np.ndarray, nut_yaw: float, centre: bool = False):
        """Hand (TCP) pose that puts the nut centre at ``nut_goal`` upright with yaw ``nut_yaw``,
        given the nut's current pose in the hand (privileged); ``centre``: with the nut centred
        between the fingers."""
        tcp_p, tcp_q = world.ee_pose()
        p, q = self._nut_pose(world)
        ip, iq = pose_inv(tcp_p, tcp_q)
        rel_p, rel_q = pose_mul(ip, iq, p, q)
        if centre:
            # The two fingers are driven independently, so while the bolt holds the nut the hand
            # can drift along the closing axis (hand y), both pads still squeezing; re-centre.
            rel_p[1] = 0.0
        inv_p, inv_q = pose_inv(rel_p, rel_q)
        return pose_mul(nut_goal, yaw_quat(nut_yaw), inv_p, inv_q)

    def _grasp_yaw(self, nut_yaw: float) -> float:
        """The hand yaw that closes the pads on two flats: nut yaw + k * 60 degrees, the largest
        one not above YAW_HIGH."""
        step = np.pi / 3
        k = np.floor((self.YAW_HIGH - nut_yaw) / step)
        return float(nut_yaw + k * step)

    def expert_action(self, world: World) -> np.ndarray:
        d = world.data
        bp, _ = self._bolt_pose(world)
        rel, tilt = self._nut_in_bolt(world)
        nut_p, nut_q = self._nut_pose(world)
        nut_yaw = quat_yaw(nut_q)
        z_eng = bp[2] + self.engage_height
        axis = np.array([bp[0], bp[1]])
        tcp_pos, tcp_quat = world.ee_pose()
        hold_pos, hold_quat = d.mocap_pos[world.mocap_id].copy(), d.mocap_quat[world.mocap_id].copy()
        phase = self.expert_phase
        lateral = float(np.linalg.norm(rel[:2]))
        advance = self.engage_height - rel[2]

        if phase == "align":
            goal = np.array([axis[0], axis[1], z_eng + self.HOVER])
            pos, quat = self._hand_goal(world, goal, nut_yaw)
            act = pose_action(world, pos, quat, close=True)
            if (np.linalg.norm(nut_p - goal) < self.ALIGN_TOL and lateral < self.ALIGN_LATERAL_TOL
                    and tilt < self.ALIGN_TILT_TOL):
                self._advance()
        elif phase == "descend":
            goal = np.array([axis[0], axis[1], nut_p[2] - self.PRESS])
            pos, quat = self._hand_goal(world, goal, nut_yaw)
            act = pose_action(world, pos, quat, close=True, speed=0.3)
            self._counter += 1
            stalled = nut_p[2] > self._last_z - 0.0001
            self._last_z = float(nut_p[2])
            if nut_p[2] < z_eng + 0.0005 and stalled and self._counter > 2:
                self._goto("turn")
        elif phase == "turn":
            # Turn clockwise about the nut's axis while pressing down lightly; the thread sets the
            # descent. The yaw steps from the controller target (the measured pose lags it).
            hand_yaw, target_yaw = quat_yaw(tcp_quat), quat_yaw(hold_quat)
            hand_goal_yaw = max(target_yaw - self.TURN_RATE, self.YAW_LOW)
            goal = np.array([axis[0], axis[1], nut_p[2] - self.PRESS])
            pos, quat = self._hand_goal(world, goal, nut_yaw + wrap_angle(hand_goal_yaw - hand_yaw), centre=True)
            # While the wrist turns, the arm lags in tilt by a degree or two; lead the target by
            # the current tilt error (the yaw lag is handled above) so the nut stays square.
            lag = quat_to_rotvec(quat_mul(hold_quat, quat_conj(tcp_quat)))
            lag[2] = 0.0
            quat = quat_mul(rotvec_to_quat(0.7 * lag), quat)
            act = pose_action(world, pos, quat, close=True)
            if hand_yaw <= self.YAW_LOW + 0.02 or advance >= self.EXPERT_ADVANCE:
                self._goto("finish" if advance >= self.EXPERT_ADVANCE else "release")
        elif phase in ("release", "finish"):
            act = pose_action(world, hold_pos, hold_quat, close=False)
            self._counter += 1
            if world.gripper_width() > self.NUT_AF + 0.012 and self._counter >= 3:
                self._advance() if phase == "release" else self._goto("retreat")
        elif phase == "return":
            yaw = self._grasp_yaw(nut_yaw)
            goal = np.array([nut_p[0], nut_p[1], nut_p[2] + self.GRASP_Z])
            # Step the yaw counter-clockwise (the short way round can be the wrong way, through
            # the wrist's joint limit, when the turn back is near half a turn).
            target_yaw = quat_yaw(hold_quat)
            step_yaw = target_yaw + float(np.clip(yaw - target_yaw, -self.TURN_RATE, self.TURN_RATE))
            # Lead the target by the arm's steady offset so the pads end up centred on the nut
            # (an off-centre hand lets one pad strike the nut first).
            lead = np.clip(hold_pos - tcp_pos, -0.003, 0.003)
            act = pose_action(world, goal + lead, gripper_down_quat(step_yaw), close=False)
            yaw_err = abs(wrap_angle(quat_yaw(tcp_quat) - yaw))
            if yaw_err < self.RETURN_YAW_TOL and np.linalg.norm(tcp_pos - goal) < self.RETURN_TOL:
                self._advance()
        elif phase == "regrasp":
            act = pose_action(world, hold_pos, hold_quat, close=True)
            self._counter += 1
            if self._counter >= 5 and all(any(geoms_touching(world, p, g) for g in self._nut_geoms)
                                          for p in self._pads):
                self._goto("turn")
            elif self._counter > 15:  # missed the flats: open and try again
                self._goto("release")
        else:  # retreat: lift the open hand
            goal = np.array([hold_pos[0], hold_pos[1], z_eng + 0.08])
            act = pose_action(world, goal, hold_quat, close=False, speed=0.5)
        return act

    def reset_expert(self) -> None:
        super().reset_expert()
        self._last_z = np.inf

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "last_z": self._last_z, "inhand": dict(self._inhand)}

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._last_z = float(state["last_z"])
        self._inhand = dict(state["inhand"])
