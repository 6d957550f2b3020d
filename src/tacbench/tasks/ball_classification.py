"""Ball Classification: squeeze visually identical balls and sort them by stiffness."""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.tasks.base import (
    Task,
    geoms_touching,
    gripper_down_quat,
    is_grasped,
    pad_indentation,
    pose_action,
    set_free_body,
)
from tacbench.tasks.registry import register_task

CLASSES = ("soft", "hard")
_REFERENCE_CACHE: dict[tuple, float] = {}  # rigid-ball indentation [m] per pad model


def _pad_geoms(spec: mujoco.MjSpec) -> list[str]:
    """Names of the two finger-pad collision geoms in the scene spec: the tactile gels when a
    sensor is mounted (tacbench.envs.touch), the plain pad colliders otherwise (sim.panda)."""
    for names in (("tactile_left_gel", "tactile_right_gel"), ("pad_left_geom", "pad_right_geom")):
        if all(spec.geom(n) is not None for n in names):
            return list(names)
    raise RuntimeError("ball_classification: finger pad geoms not found in the scene")


def combined_timeconst(pad_tc: float, ball_tc: float) -> float:
    """Contact time constant [s] of pad and ball in series. MuJoCo's contact stiffness scales
    as 1 / timeconst^2, so two springs in series (compliances adding) combine as
    sqrt(tc_pad^2 + tc_ball^2)."""
    return float(np.hypot(pad_tc, ball_tc))


@register_task
class BallClassification(Task):
    """Squeeze two balls that look the same, tell soft from hard by touch, and sort each into
    the bin of its class.

    **Task**: two spheres of diameter 30 mm and mass 50 g each, with the same colour (yellow),
    size, mass and friction, lie on the table. Each ball is *soft* or *hard*, a hidden class
    that changes only its contact compliance. Two open bins stand on the table, each 130 x 130 mm
    inside with 6 mm thick, 18 mm high walls: a blue one for soft balls, a red one for hard
    balls (coloured walls and floor inlay). The 30 mm diameter fits every sensor's pads: the
    ball's equator is on the pad while the fingertips clear the table and the palm clears the
    ball's top (for the 16 mm long GelSight Mini pad too).

    **Physics of the hidden property** (an approximation): the ball's compliance is a
    ``solref`` time constant ``tc_ball`` (soft 12-16 ms, hard 1-3 ms). The pad-ball contacts are
    explicit MuJoCo contact pairs (replacing the automatic ones) with the pad's friction and
    ``solimp`` and the time constant ``sqrt(tc_pad^2 + tc_ball^2)`` (:func:`combined_timeconst`),
    ``tc_pad`` being the sensor's own gel softness: MuJoCo's contact stiffness scales as
    1/tc^2, so this is the gel and the ball as two springs in series, and the penetration
    stands for their combined deformation. A hard ball is thus indented about as deeply as a
    rigid object (0.46-0.90 mm at the 20 N grip depending on the sensor's gel), a soft one
    1.6-2.9x deeper, with a wider contact patch (measured per sensor by
    ``benchmarks/investigations/ball_separability.py``). Against the table and the bins both classes use the
    scene's stiff default contact: under its own weight (0.5 N) a soft ball would sink only
    about 0.1 mm deeper, far below a camera pixel (about 3 mm), but even that flipped a few edge
    pixels of the workspace image, so the support contact is kept identical and only the grip
    reveals the class. The fingers close at 50 mm/s (the Franka Hand's rate,
    ``sim/gripper.py``), and a squeeze overlaps the soft ball by at most 1.89 mm inside a physics
    step and 1.85 mm at the observations (GelSight Mini, the expert, 5 seeds:
    ``benchmarks/investigations/finger_speed.py``), so what the pads show is the settled squeeze.
    Known artefact: a soft ball indented deeper than the FlexiTac's 1 mm film also presses on the
    finger behind it (up to 0.16 mm, measured with the earlier, faster finger drive; not
    re-measured).

    **Randomizations** (episode seed): each ball's class independently (soft or hard with
    probability 1/2, so both may share a class); its ``tc_ball`` uniformly in its class's range;
    ball centres x in [0.42, 0.58] m, y in [-0.10, 0.10] m, at least 100 mm apart; the side of
    the soft bin (y = +0.24 m or -0.24 m; the hard bin on the other side); both bins' centre x
    in [0.42, 0.50] m.

    **Success**: every ball rests in the bin of its class (centre inside the bin's inner
    footprint, below 30 mm, speed below 5 cm/s, no pad touching it), the gripper is open (width
    above 60 mm); held for 0.5 s.

    **Dense reward** (per control step; ``REWARD_RANGE`` (0, 10)): 10 while the success
    predicate holds at that instant; else, with both balls sorted (each resting in the bin of
    its true class as the success predicate counts it), 8 + min(w / 80 mm, 1), in [8, 9], w
    the gripper opening [m]; else 4 n + b, n the number of sorted balls (0 or 1): in [0, 3]
    or [4, 7], with b in [0, 3] the best progress term among the unsorted balls: reaching
    1 - tanh(5 d), in (0, 1], d [m] the TCP-to-ball distance, or, while that ball is grasped
    (both pads), 2 + (1 - tanh(5 d)), in (2, 3], d [m] its distance to its correct bin's centre
    at resting height. The class (hence the correct bin) is the hidden truth, so a ball carried
    to the wrong bin earns less as it goes. Audit: monotone along the expert's phases, no
    farming, the zero action earns about 1 % of the largest return: ``rl_tuned``.

    **Expert** (named phases, ball A then ball B): reach above the ball, descend, squeeze
    (close, then hold 0.4 s once the fingers have settled on the ball, averaging the pad
    indentation over the last 3 of those control steps), lift, transport above a free slot of
    the bin its *reading* decides, place (ball 2 mm above the table; the open fingers fit inside
    the walls), release, raise; then hold, gripper open. The
    reading is the ball's indentation into the pads from MuJoCo's contacts
    (:func:`pad_indentation`: the peak of the depth map behind the tactile observation); the
    expert calls the ball soft above ``SOFT_RATIO`` (1.35) times its sensor calibration, the
    indentation of a rigid ball of the same size on the same pads
    (:meth:`reference_indentation`, measured once per pad model). It never reads the hidden
    class or the ball's compliance. A squeeze that does not end with both pads on the ball is
    retried.

    **Touch phase**: the squeeze. The balls render identically and rest alike on the table, so
    no camera image tells them apart; only the indentation under the grip (depth and size of the
    contact patch in the optical images, pressure spread on the FlexiTac taxels) shows the class.
    The gripper opening in ``proprio`` also narrows by twice the extra indentation (1-2 mm) while
    squeezing a soft ball: a proprioceptive (haptic) cue, also invisible to the camera.

    **State** (``obs_state``): ``ball_a_pos`` and ``ball_b_pos`` (3 each), the balls' centres
    (spheres of one colour: no orientation to see), ``soft_bin_pos`` and ``hard_bin_pos``
    (3 each), the blue and the red bin's centres. Excluded: each ball's class and compliance,
    which only the squeeze reveals.
    """

    name = "ball_classification"
    max_episode_steps = 300
    REWARD_RANGE = (0.0, 10.0)
    rl_tuned = True
    success_hold_s = 0.5
    EXPERT_PHASES = ("reach", "descend", "squeeze", "lift", "transport", "place", "release", "raise", "done")

    RADIUS = 0.015
    MASS = 0.05
    BALL_RGBA = (0.88, 0.82, 0.22, 1.0)
    FRICTION = (1.0, 0.005, 0.0005)  # sliding, torsional, rolling (rolling settles the balls)
    SOFT_TC, HARD_TC = (0.012, 0.016), (0.001, 0.003)
    X_RANGE, Y_RANGE = (0.42, 0.58), (-0.10, 0.10)
    MIN_SEPARATION = 0.10
    BIN_Y = 0.24
    BIN_X_RANGE = (0.42, 0.50)
    BIN_INNER = (0.13, 0.13)  # inner size (x, y) [m]
    WALL_T, WALL_H = 0.006, 0.018
    SLOT_DX = 0.032  # ball slots in a bin at centre x -+ this
    BIN_RGBA: ClassVar[dict[str, tuple[float, ...]]] = {"soft": (0.2, 0.4, 0.9, 1.0), "hard": (0.9, 0.25, 0.2, 1.0)}
    CARRY_Z = 0.09  # TCP height while carrying [m] (ball clears the walls and the other ball)
    SQUEEZE_STEPS, READ_STEPS = 8, 3
    # The expert calls a ball soft when its indentation exceeds this multiple of the reference
    # indentation of a rigid ball on the same pads (the sensor's calibration, see
    # reference_indentation): hard balls read 1.0-1.12x, soft ones 1.65x or more.
    SOFT_RATIO = 1.35
    REST_Z, SPEED_TOL, OPEN_WIDTH = 0.030, 0.05, 0.06
    # Expert: the hand at a waypoint, at the grasp (and the ball over its slot), at the place
    # pose [m].
    REACH_TOL, ALIGN_TOL, PLACE_TOL = 0.01, 0.004, 0.003

    # --- scene ------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        pads = _pad_geoms(spec)
        for name, x in (("ball_a", 0.5), ("ball_b", 0.6)):
            body = spec.worldbody.add_body(name=name, pos=[x, 0.0, self.RADIUS])
            body.add_freejoint(name=f"{name}_joint")
            g = body.add_geom(
                name=f"{name}_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[self.RADIUS, 0, 0],
                rgba=list(self.BALL_RGBA), friction=list(self.FRICTION), condim=6,
            )
            g.mass = self.MASS
            # Against the table and the bins: the scene's stiff default contact and the ball's
            # friction (priority above theirs), the same for both classes.
            g.priority = 1
            # Pad-ball contacts: explicit pairs (they replace the automatic contact of these
            # geoms) with the pad's friction and solimp and a series combination of the pad's
            # and the ball's compliance, set per episode in _apply_props.
            for pad in pads:
                pg = spec.geom(pad)
                spec.add_pair(
                    name=f"{pad}_{name}", geomname1=pad, geomname2=f"{name}_geom", condim=pg.condim,
                    friction=[pg.friction[0], pg.friction[0], pg.friction[1], pg.friction[2], pg.friction[2]],
                    solref=list(pg.solref), solimp=list(pg.solimp),
                )
        hx, hy = self.BIN_INNER[0] / 2, self.BIN_INNER[1] / 2
        t, h = self.WALL_T, self.WALL_H
        for cls, sign in (("soft", 1.0), ("hard", -1.0)):
            body = spec.worldbody.add_body(name=f"bin_{cls}", mocap=True, pos=[0.46, sign * self.BIN_Y, 0.0])
            rgba = list(self.BIN_RGBA[cls])
            walls = (
                ((hx + t / 2, 0.0), (t / 2, hy + t)),
                ((-hx - t / 2, 0.0), (t / 2, hy + t)),
                ((0.0, hy + t / 2), (hx, t / 2)),
                ((0.0, -hy - t / 2), (hx, t / 2)),
            )
            for k, ((px, py), (sx, sy)) in enumerate(walls):
                body.add_geom(name=f"bin_{cls}_wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx, sy, h / 2],
                              pos=[px, py, h / 2], rgba=rgba, friction=[0.6, 0.005, 0.0001])
            # Coloured floor inlay: visual only (the balls rest on the table).
            floor = [0.5 * c + 0.5 * w for c, w in zip(rgba[:3], (0.55, 0.45, 0.36))] + [1.0]
            body.add_geom(name=f"bin_{cls}_floor", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, 0.0005],
                          pos=[0, 0, 0.0005], rgba=floor, contype=0, conaffinity=0)

    def bind(self, world: World) -> None:
        m = world.model
        self._ball_joints = [m.joint(f"ball_{k}_joint").id for k in "ab"]
        self._ball_bodies = [m.body(f"ball_{k}").id for k in "ab"]
        self._ball_geoms = [m.geom(f"ball_{k}_geom").id for k in "ab"]
        self._bin_mocap = {c: m.body(f"bin_{c}").mocapid[0] for c in CLASSES}
        self._pads = tuple(m.geom(g).id for g in world.names.pad_geoms)
        self._pad_tc = float(m.geom_solref[self._pads[0], 0])
        self._pairs = [[m.pair(f"{m.geom(p).name}_ball_{k}").id for p in self._pads] for k in "ab"]
        self._fingertip_offset = world.fingertip_offset
        self._reference = 0.0
        self._reference = self.reference_indentation(world)
        self._props = {"classes": ["hard", "hard"], "timeconst": [self.HARD_TC[0]] * 2}
        self._apply_props(world)
        self.reset_expert()

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        classes = [CLASSES[int(i)] for i in rng.integers(0, 2, size=2)]
        tcs = [float(rng.uniform(*(self.SOFT_TC if c == "soft" else self.HARD_TC))) for c in classes]
        while True:
            xy = rng.uniform([self.X_RANGE[0], self.Y_RANGE[0]], [self.X_RANGE[1], self.Y_RANGE[1]], size=(2, 2))
            if np.linalg.norm(xy[0] - xy[1]) >= self.MIN_SEPARATION:
                break
        soft_side = 1.0 if rng.uniform() < 0.5 else -1.0
        bin_x = rng.uniform(*self.BIN_X_RANGE)
        d = world.data
        d.mocap_pos[self._bin_mocap["soft"]] = [bin_x, soft_side * self.BIN_Y, 0.0]
        d.mocap_pos[self._bin_mocap["hard"]] = [bin_x, -soft_side * self.BIN_Y, 0.0]
        for c in CLASSES:
            d.mocap_quat[self._bin_mocap[c]] = [1.0, 0.0, 0.0, 0.0]
        self._props = {"classes": classes, "timeconst": tcs}
        self._apply_props(world)
        for joint, p in zip(self._ball_joints, xy):
            set_free_body(world, joint, [p[0], p[1], self.RADIUS], [1.0, 0.0, 0.0, 0.0])
        world.forward()
        self.reset_expert()

    def _apply_props(self, world: World) -> None:
        """Write the hidden classes' compliance into the model (the only place they act)."""
        m = world.model
        for pairs, tc in zip(self._pairs, self._props["timeconst"]):
            for pair in pairs:
                m.pair_solref[pair] = [combined_timeconst(self._pad_tc, tc), 1.0]

    def privileged_state(self, world: World) -> dict[str, Any]:
        """``ball_pos`` (2, 3): the balls' centres (ball A first); ``ball_class`` (2,): their
        hidden classes ('soft' or 'hard'); ``ball_timeconst`` (2,): their compliance time
        constants [s]; ``soft_bin_pos``, ``hard_bin_pos`` (3): the bins' centres;
        ``reference_indentation`` [m]: the expert's calibration (a rigid ball's indentation on
        these pads). The expert itself never reads the classes or the compliances."""
        return {
            "ball_pos": np.array([world.data.xpos[b] for b in self._ball_bodies]),
            "ball_class": np.array(self._props["classes"]),
            "ball_timeconst": np.array(self._props["timeconst"], dtype=float),
            "soft_bin_pos": self._bin_pos(world, "soft"),
            "hard_bin_pos": self._bin_pos(world, "hard"),
            "reference_indentation": float(self._reference),
        }

    # --- visible state ----------------------------------------------------------------------
    STATE_FIELDS = (("ball_a_pos", 3), ("ball_b_pos", 3), ("soft_bin_pos", 3), ("hard_bin_pos", 3))

    def visible_state(self, world: World) -> np.ndarray:
        balls = [world.data.xpos[b] for b in self._ball_bodies]
        return np.concatenate([*balls, *(self._bin_pos(world, c) for c in CLASSES)]).astype(np.float32)

    # --- evaluation -------------------------------------------------------------------------
    def _bin_pos(self, world: World, cls: str) -> np.ndarray:
        return world.data.mocap_pos[self._bin_mocap[cls]].copy()

    def _in_bin(self, pos: np.ndarray, bin_pos: np.ndarray) -> bool:
        off = np.abs(pos[:2] - bin_pos[:2])
        return bool(off[0] < self.BIN_INNER[0] / 2 and off[1] < self.BIN_INNER[1] / 2)

    def _ball_speed(self, world: World, i: int) -> float:
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(world.model, world.data, mujoco.mjtObj.mjOBJ_BODY, self._ball_bodies[i], vel, 0)
        return float(np.linalg.norm(vel[3:]))

    def evaluate(self, world: World) -> dict[str, Any]:
        d = world.data
        sorted_ok, grasped, touching = [], [], False
        for i, (body, geom) in enumerate(zip(self._ball_bodies, self._ball_geoms)):
            pos = d.xpos[body]
            touch = any(geoms_touching(world, p, geom) for p in self._pads)
            touching = touching or touch
            grasped.append(is_grasped(world, geom))
            goal = self._bin_pos(world, self._props["classes"][i])
            sorted_ok.append(
                self._in_bin(pos, goal) and pos[2] < self.REST_Z and not touch
                and self._ball_speed(world, i) < self.SPEED_TOL
            )
        width = world.gripper_width()
        return {
            "success": bool(all(sorted_ok) and not touching and width > self.OPEN_WIDTH),
            "n_sorted": int(sum(sorted_ok)),
            "ball_sorted": [bool(s) for s in sorted_ok],
            "ball_grasped": grasped,
            "pad_indentation_mm": float(1e3 * max(pad_indentation(world, self._pads, g).mean()
                                                   for g in self._ball_geoms)),
        }

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        if metrics["success"]:
            return 10.0
        n = metrics["n_sorted"]
        if n == 2:
            return float(8.0 + min(world.gripper_width() / 0.08, 1.0))
        tcp, _ = world.ee_pose()
        best = 0.0
        for i, body in enumerate(self._ball_bodies):
            if metrics["ball_sorted"][i]:
                continue
            pos = world.data.xpos[body]
            if metrics["ball_grasped"][i]:
                goal = self._bin_pos(world, self._props["classes"][i])
                goal[2] = self.RADIUS
                term = 2.0 + 1.0 - np.tanh(5.0 * np.linalg.norm(pos - goal))
            else:
                term = 1.0 - np.tanh(5.0 * np.linalg.norm(tcp - pos))
            best = max(best, float(term))
        return float(4.0 * n + best)

    # --- expert -----------------------------------------------------------------------------
    def classify_reading(self, indentation: float) -> str:
        """The expert's decision from a tactile reading (mean pad indentation [m])."""
        return "soft" if indentation > self.SOFT_RATIO * self._reference else "hard"

    def reference_indentation(self, world: World) -> float:
        """The sensor calibration the expert uses: the indentation [m] of a *rigid* ball of the
        same size and mass on these pads under the expert's own squeeze (pad compliance only).

        Measured once per pad model by running the expert's reach-descend-squeeze on a rigid
        ball in this world (then the physics is reset; env.reset places everything anew), and
        cached. Gel softness differs per sensor (0.5-0.9 mm for a rigid ball), so a fixed
        threshold in millimetres would not suit all of them; a ratio to this reference does."""
        m = world.model
        pad = self._pads[0]
        key = (type(self).__name__, self.RADIUS, self.MASS, repr(world.cfg), tuple(m.geom_solref[pad]),
               tuple(m.geom_solimp[pad]), tuple(m.geom_size[pad]), tuple(m.geom_friction[pad]))
        if key in _REFERENCE_CACHE:
            return _REFERENCE_CACHE[key]
        world.reset_robot()
        self._props = {"classes": ["hard", "hard"], "timeconst": [0.0, 0.0]}
        self._apply_props(world)
        set_free_body(world, self._ball_joints[0], [0.5, 0.0, self.RADIUS], [1.0, 0.0, 0.0, 0.0])
        set_free_body(world, self._ball_joints[1], [0.35, -0.15, self.RADIUS], [1.0, 0.0, 0.0, 0.0])
        world.forward()
        self.reset_expert()
        reading = float("nan")
        for _ in range(150):
            world.apply_action(self.expert_action(world))
            if not world.step():
                break
            if not np.isnan(self._readings[0]):
                reading = self._readings[0]
                break
        world.reset_robot()
        self.reset_expert()
        if not reading > 0:
            raise RuntimeError("ball_classification: the reference squeeze did not grasp the ball")
        _REFERENCE_CACHE[key] = reading
        return reading

    def _grasp_z(self) -> float:
        """TCP height for grasping a ball on the table: at the ball centre, or higher so that
        the fingertips stay 2.5 mm above the table and the palm 2 mm above the ball."""
        r, off = self.RADIUS, self._fingertip_offset
        return max(r, off + 0.0025, 2 * r - off + 0.002)

    def expert_action(self, world: World) -> np.ndarray:
        d = world.data
        target = d.mocap_pos[world.mocap_id]
        down = gripper_down_quat(0.0)
        i = self._ball
        ball = d.xpos[self._ball_bodies[i]].copy()
        tcp = world.ee_pose()[0]
        phase = self.expert_phase

        def hold(close):
            return pose_action(world, target.copy(), down, close=close)

        if phase == "reach":
            goal = np.array([ball[0], ball[1], self._grasp_z() + 0.07])
            act = pose_action(world, goal, down, close=False)
            if self._reached(world, goal, self.REACH_TOL) and world.gripper_width() > 0.07:
                self._advance()
        elif phase == "descend":
            goal = np.array([ball[0], ball[1], self._grasp_z()])
            act = pose_action(world, goal, down, close=False, speed=0.7)
            if self._reached(world, goal, self.ALIGN_TOL):
                self._advance()
        elif phase == "squeeze":
            act = hold(close=True)
            counted = self._count_grip(world)
            if counted and self._counter > self.SQUEEZE_STEPS - self.READ_STEPS:
                # the reading (READ_STEPS counted steps): mean over both pads of the ball's indentation
                self._reading_sum += float(pad_indentation(world, self._pads, self._ball_geoms[i]).mean())
            if self._counter >= self.SQUEEZE_STEPS:
                if is_grasped(world, self._ball_geoms[i]):
                    reading = self._reading_sum / self.READ_STEPS
                    self._readings[i] = reading
                    self._decisions[i] = self.classify_reading(reading) if self._reference > 0 else "hard"
                    self._advance()
                else:
                    self._goto("reach")
                self._reading_sum = 0.0
        elif phase == "lift":
            goal = np.array([target[0], target[1], self.CARRY_Z])
            act = pose_action(world, goal, down, close=True)
            if self._reached(world, goal, self.REACH_TOL):
                self._advance()
        elif phase == "transport":
            goal = np.array([*self._slot_xy(world), self.CARRY_Z])
            in_hand = tcp - ball
            goal[:2] += in_hand[:2]
            act = pose_action(world, goal, down, close=True)
            if (self._reached(world, goal, self.ALIGN_TOL)
                    and np.linalg.norm(ball[:2] + in_hand[:2] - goal[:2]) < self.ALIGN_TOL):
                self._advance()
        elif phase == "place":
            # ball bottom 2 mm above the table (the open fingers fit inside the bin's walls)
            in_hand = tcp - ball
            goal = np.array([target[0], target[1], self.RADIUS + 0.002 + in_hand[2]])
            act = pose_action(world, goal, down, close=True, speed=0.8)
            if self._reached(world, goal, self.PLACE_TOL):
                self._advance()
        elif phase == "release":
            act = hold(close=False)
            self._counter += 1
            if self._counter >= 8:
                self._placed[self._decisions[i]] += 1
                self._advance()
        elif phase == "raise":
            goal = np.array([target[0], target[1], self.CARRY_Z])
            act = pose_action(world, goal, down, close=False)
            if self._reached(world, goal, self.REACH_TOL):
                if self._ball + 1 < len(self._ball_bodies):
                    self._ball += 1
                    self._goto("reach")
                else:
                    self._advance()
        else:  # done: hold open
            act = hold(close=False)
        return act

    def _slot_xy(self, world: World) -> np.ndarray:
        cls = self._decisions[self._ball]
        pos = self._bin_pos(world, cls)
        slot = self._placed[cls]
        return pos[:2] + np.array([(-1.0 if slot == 0 else 1.0) * self.SLOT_DX, 0.0])

    # --- internal state ---------------------------------------------------------------------
    def reset_expert(self) -> None:
        super().reset_expert()
        self._ball = 0
        self._reading_sum = 0.0
        self._readings = [float("nan")] * 2
        self._decisions = [""] * 2
        self._placed = {c: 0 for c in CLASSES}

    @property
    def expert_readings(self) -> list[float]:
        """The expert's tactile readings [m] per ball (NaN before its squeeze)."""
        return list(self._readings)

    @property
    def expert_decisions(self) -> list[str]:
        """The expert's decided class per ball ('' before its squeeze)."""
        return list(self._decisions)

    def get_state(self) -> dict[str, Any]:
        return {
            **super().get_state(),
            "props": {"classes": list(self._props["classes"]), "timeconst": list(self._props["timeconst"])},
            "ball": self._ball,
            "reading_sum": self._reading_sum,
            "readings": list(self._readings),
            "decisions": list(self._decisions),
            "placed": dict(self._placed),
        }

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._props = {"classes": list(state["props"]["classes"]), "timeconst": list(state["props"]["timeconst"])}
        self._apply_props(world)
        self._ball = int(state["ball"])
        self._reading_sum = float(state["reading_sum"])
        self._readings = [float(r) for r in state["readings"]]
        self._decisions = list(state["decisions"])
        self._placed = {c: int(v) for c, v in state["placed"].items()}
