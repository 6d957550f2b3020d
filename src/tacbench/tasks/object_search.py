"""Object Search: find an object hidden from the camera by touch, then grasp and lift it."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.sim.transforms import yaw_quat
from tacbench.tasks.base import Task, gripper_down_quat, is_grasped, pose_action, set_free_body
from tacbench.tasks.registry import register_task


@register_task
class ObjectSearch(Task):
    """Find a cylinder behind an opaque screen by sweeping the hand over the search area, then
    grasp it and lift it.

    **Task**: an upright cylinder (diameter 40 mm, height 40 mm, 60 g, friction 1.0) stands
    somewhere in a 200 x 200 mm search area on the table. An opaque screen (10 mm thick,
    500 mm wide, 340 mm tall, its inner face at x = 0.700 m) stands on the table between the
    workspace camera and the area. It hides the area's table top, and anything on it up to
    above the lifted object's height, from the camera: the rendered image does not change by a
    single pixel value when the object moves anywhere in the area (tested). The occlusion is by
    a cover; the lights are on, and the camera still sees the arm above the screen. The hand
    stays at x < 0.63 m, clear of the screen.

    **Randomizations** (all from the episode seed): cylinder centre x in [0.40, 0.60] m,
    y in [-0.10, 0.10] m (the area: 2.5 times the gripper's 80 mm opening each way; no yaw: the
    cylinder is round); robot start: TCP x in [0.33, 0.43] m, y in [-0.08, 0.08] m, z in
    [0.15, 0.22] m, gripper pointing down, yaw in [-0.3, 0.3] rad.

    **Success**: the cylinder's bottom at least 50 mm above the table while both finger pads
    touch it, held for 0.5 s.

    **Dense reward** (per control step; ``REWARD_RANGE`` (0, 6)): 6 while the success
    predicate holds at that instant; otherwise, in [0, 4), reaching 1 - tanh(5 d), in (0, 1],
    with d [m] the TCP-to-cylinder-centre distance (the hidden cylinder's true position: the
    reward knows where it is), and while grasped (both pads touch it) +1 and
    + 2 min(max(lift, 0) / 50 mm, 1), lift [m] the cylinder bottom's height above the table. The
    sweep passes beside the object before it touches it, so the reward is not monotone along
    the expert's path (Spearman rank correlation with time 0.92 on seed 0, 0.65-0.98 over seeds
    0-49), but by the expert's phases it is (the mean falls by at most 0.05 from one phase to
    the next, the hand rising to go over the cylinder); no farming, the zero action earns about
    2 % of the largest return: ``rl_tuned``.

    **Expert** (phases approach, lower, sweep, touch, probe, rise, over, descend, grasp, lift,
    hold, retreat): it knows the search area, the cylinder's size and its own hand, and never
    reads the cylinder's pose (tested: its actions until the first touch are the same wherever
    the cylinder is). With the gripper closed it lowers the fingers beside the area, where no
    object can be, to a height where they would hit the cylinder and the palm would pass over
    it (fingertips 4-16 mm above the table, by the finger length of the sensor), and sweeps a
    boustrophedon of four passes along x, from x = 0.35 to 0.60 m at y = -80, -27, 27, 80 mm,
    at 6 mm per control step: the closed fingers (26-32 mm across) plus the cylinder's diameter
    make a band 66-72 mm wide, so the passes overlap. It feels the object by touch: MuJoCo
    contacts between a geom of the hand (palm, fingers, pads) and any geom that is neither the
    robot nor the table, overlapping by at least 10 um (MuJoCo's normals of zero-depth
    box-cylinder contacts are unreliable). From such a contact it reads only the contact's
    position and normal (where and in which direction the force acts, what a touch-sensitive
    finger reports): the centre estimate is the contact point plus the radius along the
    horizontal normal. The first touch knocks the cylinder, so the expert stops (3 steps), then
    creeps along that normal at 2.5 mm per step until it feels the cylinder again (at most 12
    steps; an estimate more than 30 mm from the first is rejected as a bad contact) and takes
    that gentle contact's estimate. It rises, moves over the estimate, opens, descends, closes
    (then holds 0.4 s once the fingers have settled), and lifts by 75 mm only if both pads
    touch the cylinder; otherwise it retreats upwards and sweeps again.

    **Touch phase**: the whole search and the grasp: the camera never sees the cylinder, so it
    is found only by contact, and the grasp is confirmed by the pads.

    **State** (``obs_state``): ``screen_pos`` (3), the centre of the opaque screen (fixed: the
    visible scene does not change between episodes; the robot's start is in ``proprio``).
    Excluded: the cylinder's pose, hidden behind the screen for the whole episode.
    """

    name = "object_search"
    max_episode_steps = 320
    REWARD_RANGE = (0.0, 6.0)
    rl_tuned = True
    success_hold_s = 0.5
    EXPERT_PHASES = (
        "approach", "lower", "sweep", "touch", "probe", "rise", "over", "descend", "grasp", "lift", "hold", "retreat",
    )

    RADIUS, HEIGHT, MASS = 0.020, 0.040, 0.06
    X_RANGE, Y_RANGE = (0.40, 0.60), (-0.10, 0.10)
    START_X, START_Y, START_Z, START_YAW = (0.33, 0.43), (-0.08, 0.08), (0.15, 0.22), (-0.3, 0.3)
    SUCCESS_LIFT = 0.05  # cylinder bottom above the table [m]
    LIFT = 0.075  # how far the expert raises the hand after the grasp [m]
    SCREEN_X, SCREEN_HEIGHT, SCREEN_HALF_WIDTH, SCREEN_THICKNESS = 0.70, 0.34, 0.25, 0.01
    # The expert's sweep: passes along x at these y [m], from x = SWEEP_X[0] to SWEEP_X[1].
    SWEEP_Y = (-0.08, -0.027, 0.027, 0.08)
    SWEEP_X = (0.35, 0.60)
    SWEEP_YAW = 0.0  # hand yaw while sweeping and grasping [rad]
    SWEEP_SPEED = 0.006  # [m per control step]
    FEEL_DEPTH = 1e-5  # [m]
    # The slow second touch: speed [m per step], longest try [steps], largest plausible shift [m].
    PROBE_SPEED, PROBE_STEPS, PROBE_GATE = 0.0025, 12, 0.03
    # The hand at a waypoint at the safe height or after the lift, at the working height, over
    # the estimate [m]; its orientation [rad].
    MOVE_TOL, WORK_TOL, OVER_TOL, ORIENT_TOL = 0.005, 0.003, 0.004, 0.03

    # --- scene ------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        body = spec.worldbody.add_body(name="search_object", pos=[0.5, 0.0, self.HEIGHT / 2])
        body.add_freejoint(name="search_object_joint")
        g = body.add_geom(
            name="search_object_geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[self.RADIUS, self.HEIGHT / 2, 0],
            rgba=[0.9, 0.55, 0.1, 1], friction=[1.0, 0.01, 0.0001], condim=4,
        )
        g.mass = self.MASS
        h = self.SCREEN_HEIGHT / 2
        spec.worldbody.add_geom(
            name="search_screen", type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[self.SCREEN_THICKNESS / 2, self.SCREEN_HALF_WIDTH, h],
            pos=[self.SCREEN_X + self.SCREEN_THICKNESS / 2, 0.0, h], rgba=[0.25, 0.3, 0.38, 1],
        )

    def bind(self, world: World) -> None:
        m = world.model
        self._obj_joint = m.joint("search_object_joint").id
        self._obj_body = m.body("search_object").id
        self._obj_geom = m.geom("search_object_geom").id
        self._screen_geom = m.geom("search_screen").id
        hand = m.body(world.names.hand_body).id
        robot_roots = {m.body(b).id for b in world.names.link_bodies}

        def under(body: int, root: int) -> bool:
            while body != 0:
                if body == root:
                    return True
                body = m.body_parentid[body]
            return False

        robot = [b for b in range(m.nbody) if any(under(b, r) for r in robot_roots)]
        self._hand_geoms = np.array([g for g in range(m.ngeom) if under(m.geom_bodyid[g], hand)])
        # What the expert may assume it knows without seeing: its own body and the table.
        self._known_geoms = np.array(
            [g for g in range(m.ngeom) if m.geom_bodyid[g] in robot] + [m.geom("table").id, m.geom("floor").id]
        )
        self._pads = tuple(m.geom(g).id for g in world.names.pad_geoms)
        fo = world.fingertip_offset
        # Fingertips low enough that the fingers hit the cylinder, the palm (2 * fo above the
        # fingertips) high enough to pass over it.
        tip_z = max(0.004, self.HEIGHT + 0.004 - 2 * fo)
        self._z_work = tip_z + fo
        self._z_safe = self.HEIGHT + 0.015 + fo
        pts = []
        for k, y in enumerate(self.SWEEP_Y):
            xs = self.SWEEP_X if k % 2 == 0 else self.SWEEP_X[::-1]
            pts += [(xs[0], y), (xs[1], y)]
        self._path = np.array(pts)
        self._path_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self._path, axis=0), axis=1))])
        self.reset_expert()

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        xy = rng.uniform([self.X_RANGE[0], self.Y_RANGE[0]], [self.X_RANGE[1], self.Y_RANGE[1]])
        start = rng.uniform([self.START_X[0], self.START_Y[0], self.START_Z[0]],
                            [self.START_X[1], self.START_Y[1], self.START_Z[1]])
        yaw = rng.uniform(*self.START_YAW)
        world.solve_ik(start, gripper_down_quat(yaw))
        world.hold_current_pose()
        set_free_body(world, self._obj_joint, [xy[0], xy[1], self.HEIGHT / 2], yaw_quat(0.0))
        world.forward()
        self.reset_expert()

    def privileged_state(self, world: World) -> dict[str, Any]:
        """``object_pos`` (3): the hidden cylinder's centre, which the expert never reads (it
        finds the cylinder by touch)."""
        return {"object_pos": self._object_pos(world)}

    # --- visible state ----------------------------------------------------------------------
    STATE_FIELDS = (("screen_pos", 3),)

    def visible_state(self, world: World) -> np.ndarray:
        return world.data.geom_xpos[self._screen_geom].astype(np.float32)

    # --- evaluation -------------------------------------------------------------------------
    def _object_pos(self, world: World) -> np.ndarray:
        return world.data.xpos[self._obj_body].copy()

    def evaluate(self, world: World) -> dict[str, Any]:
        pos = self._object_pos(world)
        lift = float(pos[2] - self.HEIGHT / 2)
        grasped = is_grasped(world, self._obj_geom)
        return {
            "success": bool(grasped and lift >= self.SUCCESS_LIFT),
            "grasped": bool(grasped),
            "lift_height": lift,
            "hand_object_distance": float(np.linalg.norm(world.ee_pose()[0] - pos)),
            "touching": bool(self._felt_contacts(world)[0].size),
        }

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        if metrics["success"]:
            return 6.0
        reach = 1.0 - np.tanh(5.0 * metrics["hand_object_distance"])
        if not metrics["grasped"]:
            return float(reach)
        return float(reach + 1.0 + 2.0 * np.clip(metrics["lift_height"] / self.SUCCESS_LIFT, 0.0, 1.0))

    # --- touch, as the expert feels it --------------------------------------------------------
    def _felt_contacts(self, world: World) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3) and normals (n, 3, pointing from the hand into the touched thing) of
        the contacts between the hand and anything that is neither the robot nor the table. Only
        contact data: no object pose."""
        c = world.data.contact
        g1, g2 = np.asarray(c.geom1), np.asarray(c.geom2)
        hand1, hand2 = np.isin(g1, self._hand_geoms), np.isin(g2, self._hand_geoms)
        other1, other2 = ~np.isin(g1, self._known_geoms), ~np.isin(g2, self._known_geoms)
        # A contact counts once the surfaces overlap by FEEL_DEPTH: MuJoCo's normals of touching
        # (zero-depth) box-cylinder contacts can point anywhere.
        sel = ((hand1 & other2) | (hand2 & other1)) & (np.asarray(c.dist) < -self.FEEL_DEPTH)
        if not sel.any():
            return np.zeros((0, 3)), np.zeros((0, 3))
        normals = np.asarray(c.frame)[sel, :3].copy()
        normals[~hand1[sel]] *= -1.0  # MuJoCo's normal points from geom1 to geom2
        return np.asarray(c.pos)[sel].copy(), normals

    def _estimate_from_contact(self, world: World) -> tuple[np.ndarray, np.ndarray] | None:
        """Cylinder centre (x, y) from the felt contacts, each contact point plus the radius along
        its horizontal normal, averaged, and the mean horizontal normal (unit); None if nothing
        with a horizontal normal is felt."""
        pos, normals = self._felt_contacts(world)
        ests, dirs = [], []
        for p, n in zip(pos, normals):
            h = np.linalg.norm(n[:2])
            if h > 0.5:
                ests.append(p[:2] + self.RADIUS * n[:2] / h)
                dirs.append(n[:2] / h)
        if not ests:
            return None
        mean_dir = np.mean(dirs, axis=0)
        return np.mean(ests, axis=0), mean_dir / max(np.linalg.norm(mean_dir), 1e-9)

    # --- expert -----------------------------------------------------------------------------
    def _path_point(self, s: float) -> np.ndarray:
        s = float(np.clip(s, 0.0, self._path_s[-1]))
        return np.array([np.interp(s, self._path_s, self._path[:, 0]), np.interp(s, self._path_s, self._path[:, 1])])

    def expert_action(self, world: World) -> np.ndarray:
        d = world.data
        target = d.mocap_pos[world.mocap_id].copy()
        tcp, tcp_q = world.ee_pose()
        quat = gripper_down_quat(self.SWEEP_YAW)  # the cylinder is round: one yaw for all
        phase = self.expert_phase

        def aligned(quat):
            return abs(float(np.dot(quat, tcp_q))) > np.cos(self.ORIENT_TOL / 2)

        def at(xy, z):
            return np.array([xy[0], xy[1], z])

        if phase == "approach":
            goal = at(self._path_point(self._sweep_s), self._z_safe)
            act = pose_action(world, goal, quat, close=True)
            if self._reached(world, goal, self.MOVE_TOL) and aligned(quat):
                self._advance()
        elif phase == "lower":
            goal = at(self._path_point(self._sweep_s), self._z_work)
            act = pose_action(world, goal, quat, close=True, speed=0.6)
            felt = self._estimate_from_contact(world)
            if felt is not None:
                self._touch(*felt)
            elif self._reached(world, goal, self.WORK_TOL):
                self._advance()
        elif phase == "sweep":
            felt = self._estimate_from_contact(world)
            if felt is not None:
                self._touch(*felt)
                act = pose_action(world, tcp, quat, close=True)
            else:
                self._sweep_s += self.SWEEP_SPEED
                if self._sweep_s >= self._path_s[-1]:  # nothing found: sweep again
                    self._sweep_s = 0.0
                    self._goto("retreat")
                    return pose_action(world, tcp, quat, close=True)
                goal = at(self._path_point(self._sweep_s), self._z_work)
                act = pose_action(world, goal, quat, close=True)
        elif phase == "touch":
            # Stop where the hand is and let the knocked object come to rest.
            act = pose_action(world, tcp, quat, close=True)
            self._counter += 1
            if self._counter >= 3:
                self._advance()
        elif phase == "probe":
            # Creep along the first contact's normal (2.5 mm per step) until the object is felt
            # again, now pushed gently, and localise it from that contact.
            felt = self._estimate_from_contact(world)
            # A knock moves the object by a centimetre or so; a far estimate is a bad contact.
            if felt is not None and np.linalg.norm(felt[0] - self._estimate) < self.PROBE_GATE:
                self._estimate = felt[0]
                self._advance()
                act = pose_action(world, tcp, quat, close=True)
            else:
                goal = np.array([*(target[:2] + self.PROBE_SPEED * self._normal), self._z_work])
                act = pose_action(world, goal, quat, close=True)
                self._counter += 1
                if self._counter >= self.PROBE_STEPS:  # lost it: go with the first estimate
                    self._advance()
        elif phase == "rise":
            goal = np.array([target[0], target[1], self._z_safe])
            act = pose_action(world, goal, quat, close=True)
            if self._reached(world, goal, self.MOVE_TOL):
                self._advance()
        elif phase == "over":
            goal = at(self._estimate, self._z_safe)
            act = pose_action(world, goal, quat, close=False)
            if self._reached(world, goal, self.OVER_TOL) and aligned(quat) and world.gripper_width() > 0.075:
                self._advance()
        elif phase == "descend":
            goal = at(self._estimate, self._z_work)
            act = pose_action(world, goal, quat, close=False, speed=0.6)
            if self._reached(world, goal, self.WORK_TOL):
                self._advance()
        elif phase == "grasp":
            act = pose_action(world, target, quat, close=True)
            self._count_grip(world)
            if self._counter >= 8:
                if is_grasped(world, self._obj_geom):  # both pads feel it (contact data)
                    self._advance()
                else:  # missed: search again from the start
                    self._retries += 1
                    self._sweep_s = 0.0
                    self._goto("retreat")
        elif phase == "lift":
            goal = np.array([target[0], target[1], self._z_work + self.LIFT])
            act = pose_action(world, goal, quat, close=True, speed=0.5)
            if self._reached(world, goal, self.MOVE_TOL):
                self._advance()
        elif phase == "hold":
            act = pose_action(world, target, quat, close=True)
        else:  # retreat: straight up, then start the sweep again
            goal = np.array([target[0], target[1], self._z_safe])
            act = pose_action(world, goal, quat, close=True)
            if self._reached(world, goal, self.MOVE_TOL):
                self._goto("approach")
        return act

    def _touch(self, est: np.ndarray, normal: np.ndarray) -> None:
        self._estimate = np.asarray(est, dtype=float).copy()
        self._normal = np.asarray(normal, dtype=float).copy()
        self._goto("touch")

    def reset_expert(self) -> None:
        super().reset_expert()
        self._sweep_s = 0.0
        self._estimate = np.zeros(2)
        self._normal = np.zeros(2)
        self._retries = 0

    def get_state(self) -> dict[str, Any]:
        return {**super().get_state(), "sweep_s": self._sweep_s, "estimate": self._estimate.copy(),
                "normal": self._normal.copy(), "retries": self._retries}

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        super().set_state(world, state)
        self._sweep_s = float(state["sweep_s"])
        self._estimate = np.array(state["estimate"], dtype=float)
        self._normal = np.array(state["normal"], dtype=float)
        self._retries = int(state["retries"])
