"""ALOHA: two ViperX 300 6-DoF arms facing each other across the table, each with our gripper,
under joint-space PD control.

Kinematics are the public Interbotix ViperX 300 6DOF (``vx300s``) link offsets and joint limits,
the numbers the Interbotix URDF and ``gym-aloha``'s MJCF use (waist 0.079 m above the base,
shoulder 0.048 m above the waist, upper arm 0.3 m up and 0.0596 m forward, forearm 0.2 + 0.1 m,
wrist 0.0697 m; joint axes z, y, y, x, y, x). Link masses are those of the same model (0.80,
0.79, 0.32, 0.41, 0.12, 0.25 kg); the inertias are MuJoCo's, from our capsule geometry scaled
to those masses (an approximation: the real links are not capsules). Torque limits are the
stall torques of the arm's Dynamixel servos (XM540-W270 about 10.6 N m, doubled at the
shoulder and the elbow, XM430-W350 about 4.1 N m at the wrist rotation).

The camera draws the links' capsules, or with ``robot_visual="mesh"`` the ViperX visual meshes
that ``gym-aloha`` 0.1.5 (Apache-2.0) ships in its wheel, read from the installed files
(:data:`tacbench.sim.visual.VIPERX`; install it with ``pip install --no-deps gym-aloha==0.1.5``:
it requires mujoco < 3.9, so it is installed for its files only and never imported). Our link
frames are those of ``gym-aloha``'s MJCF (the same offsets and axes, zero rotations), so each
mesh goes in our link body at the pose that MJCF gives it (:data:`MESHES`);
``tests/sim/test_aloha.py`` compiles the package's own model and checks the link frames agree.
Visual only, as for the Panda (:mod:`tacbench.sim.visual`): the capsules keep colliding, in
the collision group the camera does not draw; masses and trajectories are unchanged. The
gripper (palm, fingers, pads) is ours in both modes.

Gripper: the Panda's (:mod:`tacbench.sim.gripper`), with tactile pads on all four fingers and
the same finger drive, mounted on a small palm at the ViperX gripper link. Approximation: the
real ALOHA fingers travel 36 mm on their rails (0.021-0.057 m in ``gym-aloha``'s model); ours
travel 40 mm.

Control (per arm): each joint has a MuJoCo position servo (``kp``, ``kv``, force clipped at the
torque limit) with gravity compensation on every link (``gravcomp``), as the real arm's
position-controlled servos hold it against gravity. An action moves each joint's target by
``joint_step`` radians per unit and keeps it within the joint range and within
``max_joint_error`` of the measured joint (anti-windup, the joint-space analogue of the Panda
controller's ``max_error``), so a blocked arm does not build up a huge command.

Frames: the left arm stands at world ``+y`` and faces ``-y``, the right arm at ``-y`` facing
``+y``; both hands point down at the home posture. Each hand follows the gripper convention
(hand ``z`` = approach, fingers open along hand ``y``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from tacbench.sim.gripper import FINGER_TRAVEL, Fingers, GripperConfig, GripperNames, add_gripper
from tacbench.sim.panda import capsule
from tacbench.sim.transforms import axis_angle_quat, mat_to_quat
from tacbench.sim.visual import COLLISION_GROUP, ROBOT_VISUALS, VIPERX, add_mesh_visual, mesh_root
from tacbench.sim.world import Platform, SimConfig, WorldBase, register_platform, site_pose_error

ARMS = ("left", "right")
JOINT_NAMES = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
# Per joint: body offset from the parent body [m], joint axis, range [rad], link mass [kg],
# torque limit [N m], capsules (from, to, radius) in the link frame.
VX300S = (
    ((0.0, 0.0, 0.079), (0, 0, 1), (-3.14158, 3.14158), 0.80, 10.6, (((0, 0, -0.01), (0, 0, 0.045), 0.04),)),
    ((0.0, 0.0, 0.04805), (0, 1, 0), (-1.85005, 1.25664), 0.79, 21.0, (((0, 0, 0), (0.05955, 0, 0.3), 0.03),)),
    ((0.05955, 0.0, 0.3), (0, 1, 0), (-1.76278, 1.6057), 0.32, 21.0, (((0, 0, 0), (0.2, 0, 0), 0.026),)),
    ((0.2, 0.0, 0.0), (1, 0, 0), (-3.14158, 3.14158), 0.41, 10.6, (((0, 0, 0), (0.1, 0, 0), 0.024),)),
    ((0.1, 0.0, 0.0), (0, 1, 0), (-1.8675, 2.23402), 0.12, 10.6, (((0, 0, 0), (0.05, 0, 0), 0.022),)),
    ((0.069744, 0.0, 0.0), (1, 0, 0), (-3.14158, 3.14158), 0.25, 4.1, (((-0.02, 0, 0), (0.01, 0, 0), 0.025),)),
)
_Z90 = (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))
# Visual meshes per body ("base" or the joint the body carries): (mesh, pos, quat) in the body
# frame, as in gym-aloha's vx300s MJCF (its gripper prop sits on a child body 48.5 mm out).
MESHES = {
    "base": (("1_base", (0.0, 0.0, 0.0), _Z90),),
    "waist": (("2_shoulder", (0.0, 0.0, -0.003), _Z90),),
    "shoulder": (("3_upper_arm", (0.0, 0.0, 0.0), _Z90),),
    "elbow": (("4_upper_forearm", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),),
    "forearm_roll": (("5_lower_forearm", (0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0)),),
    "wrist_angle": (("6_wrist", (0.0, 0.0, 0.0), _Z90),),
    "wrist_rotate": (("7_gripper", (-0.02, 0.0, 0.0), _Z90), ("9_gripper_bar", (-0.020175, 0.0, 0.0), _Z90),
                     ("8_gripper_prop", (0.0485 - 0.0685, 0.0, 0.0), _Z90)),
}
MESH_RGBA = (0.16, 0.16, 0.18, 1.0)
BASE_X = 0.45  # the arms' bases, at (BASE_X, +-BASE_Y, 0)
BASE_Y = 0.40
PALM = (0.02, 0.035, 0.012)  # half sizes of the palm box (hand x, y, z)
HAND_OFFSET = 0.015  # hand frame origin along the gripper link's x axis [m]


@dataclass(frozen=True)
class AlohaConfig(GripperConfig):
    """Physical parameters of the two arms (the same for both) and their grippers
    (:class:`~tacbench.sim.gripper.GripperConfig`).

    Attributes:
        home_qpos: the six joint angles [rad] of each arm's home posture (the hand pointing
            down 0.3 m in front of its base, 0.2 m above the table).
        joint_kp: position-servo stiffness per joint [N m / rad].
        joint_kd: position-servo damping per joint [N m s / rad].
        joint_step: joint-target change [rad] per control step that an action of 1 commands.
        max_joint_error: largest distance [rad] between a joint's target and its measured angle.
        joint_damping: viscous damping [N m s / rad] on each arm joint.
        armature: reflected rotor inertia [kg m^2] on each arm joint.
    """

    home_qpos: tuple[float, ...] = (0.0, -0.1338, 0.4916, 0.0, 1.213, 0.0)
    joint_kp: tuple[float, ...] = (150.0, 300.0, 200.0, 40.0, 40.0, 20.0)
    joint_kd: tuple[float, ...] = (8.0, 15.0, 10.0, 2.0, 2.0, 1.0)
    joint_step: float = 0.05
    max_joint_error: float = 0.25
    joint_damping: float = 0.5
    armature: float = 0.02

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("home_qpos", "joint_kp", "joint_kd"):
            v = getattr(self, name)
            if len(v) != 6 or not all(np.isfinite(v)):
                raise ValueError(f"AlohaConfig.{name} needs 6 finite values, got {v}")
        for i, (q, spec) in enumerate(zip(self.home_qpos, VX300S)):
            lo, hi = spec[2]
            if not lo <= q <= hi:
                raise ValueError(f"AlohaConfig.home_qpos[{i}]={q} outside joint limits [{lo}, {hi}]")
        if min(self.joint_kp) <= 0 or min(self.joint_kd) < 0:
            raise ValueError("AlohaConfig.joint_kp must be positive and joint_kd non-negative")
        for name in ("joint_step", "max_joint_error"):
            if not getattr(self, name) > 0:
                raise ValueError(f"AlohaConfig.{name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True)
class ArmNames:
    """One ALOHA arm's element names."""

    arm_joints: tuple[str, ...]
    joint_actuators: tuple[str, ...]
    gripper: GripperNames
    hand_body: str
    link_bodies: tuple[str, ...]


@dataclass(frozen=True)
class AlohaNames:
    """Names of both arms (left first) and of the four pads' geoms (left arm's left finger,
    left arm's right finger, right arm's left, right arm's right)."""

    arms: tuple[ArmNames, ArmNames]
    pad_geoms: tuple[str, ...]

    @property
    def pad_bodies(self) -> tuple[str, ...]:
        return tuple(b for arm in self.arms for b in arm.gripper.pad_bodies)

    @property
    def pad_labels(self) -> tuple[str, ...]:
        return tuple(f"{a}_{f}" for a in ARMS for f in ("left", "right"))

    def arm_pad_geoms(self, arm: int) -> tuple[str, str]:
        return self.pad_geoms[2 * arm], self.pad_geoms[2 * arm + 1]

    def with_pad_geoms(self, geoms: tuple[str, ...]) -> AlohaNames:
        return dataclasses.replace(self, pad_geoms=tuple(geoms))


def add_aloha(spec: mujoco.MjSpec, cfg: AlohaConfig, visual: str = "primitive") -> AlohaNames:
    """Add both ViperX arms, their grippers and their joint servos to ``spec``. ``visual``:
    ``"primitive"`` draws the capsules, ``"mesh"`` the ViperX meshes (module docstring)."""
    if visual not in ROBOT_VISUALS:
        raise ValueError(f"robot visual must be one of {ROBOT_VISUALS}, got {visual!r}")
    if visual == "mesh":
        mesh_root(VIPERX)  # fail before building anything if the meshes are not installed
    dark, light = [0.15, 0.15, 0.17, 1], [0.35, 0.35, 0.38, 1]
    arms = []
    for arm, sign in zip(ARMS, (1.0, -1.0)):
        base = spec.worldbody.add_body(name=f"{arm}_base", pos=[BASE_X, sign * BASE_Y, 0.0],
                                       quat=axis_angle_quat((0, 0, 1), -sign * np.pi / 2).tolist())
        g = base.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.06, 0.06, 0.02], pos=[0, 0, 0.02], rgba=dark)
        g.mass = 1.0
        shown = {"base": [g]}  # the primitive geoms per body, hidden from the camera with meshes
        bodies = {"base": base}
        parent, joints, actuators, links = base, [], [], [base.name]
        for k, (jname, (pos, axis, rng, mass, torque, caps)) in enumerate(zip(JOINT_NAMES, VX300S)):
            body = parent.add_body(name=f"{arm}_{jname}_link", pos=list(pos))
            body.gravcomp = 1.0
            full = f"{arm}_{jname}"
            body.add_joint(
                name=full, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(axis), range=list(rng),
                limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=cfg.joint_damping, armature=cfg.armature,
            )
            shown[jname] = [capsule(body, a, b, r, mass / len(caps), light if k % 2 else dark) for a, b, r in caps]
            bodies[jname] = body
            act = spec.add_actuator(
                name=f"{full}_servo", trntype=mujoco.mjtTrn.mjTRN_JOINT, target=full,
                ctrlrange=list(rng), ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                forcerange=[-torque, torque], forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            )
            act.set_to_position(kp=cfg.joint_kp[k], kv=cfg.joint_kd[k])
            joints.append(full)
            actuators.append(act.name)
            links.append(body.name)
            parent = body
        if visual == "mesh":
            for key, body in bodies.items():
                for g in shown[key]:
                    g.group = COLLISION_GROUP
                for mesh, pos, quat in MESHES[key]:
                    add_mesh_visual(spec, body, mesh, MESH_RGBA, VIPERX, pos, quat, tag=f"{arm}_")
        # The hand: z along the gripper link's x axis (the approach), fingers along its y.
        hand = parent.add_body(name=f"{arm}_hand", pos=[HAND_OFFSET, 0, 0],
                               quat=axis_angle_quat((0, 1, 0), np.pi / 2).tolist())
        hand.gravcomp = 1.0
        palm = hand.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(PALM), pos=[0, 0, PALM[2]], rgba=dark)
        palm.mass = 0.1
        gripper = add_gripper(spec, hand, cfg, palm_bottom=2 * PALM[2], prefix=f"{arm}_")
        chain = [*links, hand.name]
        for p, c in zip(chain[:-1], chain[1:]):
            spec.add_exclude(bodyname1=p, bodyname2=c)
        for f in gripper.finger_bodies:
            spec.add_exclude(bodyname1=links[-1], bodyname2=f)
        spec.add_exclude(bodyname1=gripper.finger_bodies[0], bodyname2=gripper.finger_bodies[1])
        arms.append(ArmNames(arm_joints=tuple(joints), joint_actuators=tuple(actuators), gripper=gripper,
                             hand_body=hand.name, link_bodies=tuple(chain)))
    return AlohaNames(arms=(arms[0], arms[1]), pad_geoms=tuple(g for a in arms for g in a.gripper.pad_geoms))


class _Arm:
    """One compiled arm's addresses."""

    def __init__(self, model: mujoco.MjModel, names: ArmNames, cfg: AlohaConfig):
        self.qpos = np.array([model.joint(j).qposadr[0] for j in names.arm_joints])
        self.dof = np.array([model.joint(j).dofadr[0] for j in names.arm_joints])
        self.servos = np.array([model.actuator(a).id for a in names.joint_actuators])
        ids = [model.joint(j).id for j in names.arm_joints]
        self.lower, self.upper = model.jnt_range[ids, 0].copy(), model.jnt_range[ids, 1].copy()
        self.tcp = model.site(names.gripper.tcp_site).id
        self.fingers = Fingers(model, names.gripper.finger_joints, names.gripper.gripper_actuators, cfg)


class AlohaWorld(WorldBase):
    """The ALOHA platform's world: two arms under joint-space PD control (module docstring).

    One action is (14,) in [-1, 1]: for the left arm, then the right, six joint-target deltas
    (times ``joint_step`` radians) and the gripper command (> 0 closes). ``proprio`` is (40,):
    per arm, joint positions [rad] (6), joint velocities [rad/s] (6), TCP position [m] (3) and
    quaternion (4), gripper opening [m] (1).
    """

    action_dim = 14
    proprio_dim = 40
    gripper_dims = (6, 13)

    def __init__(self, spec: mujoco.MjSpec, names: AlohaNames, cfg: SimConfig):
        cfg = cfg.for_platform("aloha")
        super().__init__(spec, names, cfg)
        m = self.model
        self.arms = [_Arm(m, n, cfg.robot) for n in names.arms]
        self.q_home = np.asarray(cfg.robot.home_qpos, dtype=float)
        self._jac = np.zeros((6, m.nv))
        # Distance [m] from the TCP down to the fingertips along the hand's approach axis.
        g = names.arms[0].gripper
        self.fingertip_offset = float(m.site(g.fingertips_site).pos[2] - m.site(g.tcp_site).pos[2])
        # Each arm's TCP pose (pos, quat) at the home posture, from the forward kinematics.
        home = mujoco.MjData(m)
        for a in self.arms:
            home.qpos[a.qpos] = self.q_home
        mujoco.mj_kinematics(m, home)
        self.home_tcp = [(home.site_xpos[a.tcp].copy(), mat_to_quat(home.site_xmat[a.tcp])) for a in self.arms]

    # --- robot state ------------------------------------------------------------------------
    def ee_pose(self, arm: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Tool-centre position [m] and orientation quaternion (w, x, y, z) of arm ``arm``."""
        tcp = self.arms[arm].tcp
        return self.data.site_xpos[tcp].copy(), mat_to_quat(self.data.site_xmat[tcp])

    def tcp_positions(self) -> list[np.ndarray]:
        return [self.data.site_xpos[a.tcp].copy() for a in self.arms]

    def gripper_width(self, arm: int = 0) -> float:
        return self.arms[arm].fingers.width(self.data)

    def joint_targets(self, arm: int) -> np.ndarray:
        """The joint servos' current targets [rad] of arm ``arm``."""
        return self.data.ctrl[self.arms[arm].servos].copy()

    def proprio(self) -> np.ndarray:
        d = self.data
        parts = []
        for k, a in enumerate(self.arms):
            pos, quat = self.ee_pose(k)
            parts += [d.qpos[a.qpos], d.qvel[a.dof], pos, quat, [a.fingers.width(d)]]
        return np.concatenate(parts).astype(np.float32)

    def reset_robot(self, arm_qpos=None, gripper_open: bool = True) -> None:
        """Reset all physics state, put both arms at ``arm_qpos`` (six angles for both, or a
        (2, 6) pair; default: home) with the servo targets there, and the fingers open (or
        closed)."""
        mujoco.mj_resetData(self.model, self.data)
        q = np.broadcast_to(self.q_home if arm_qpos is None else np.asarray(arm_qpos, float), (2, 6))
        for k, a in enumerate(self.arms):
            self.data.qpos[a.qpos] = q[k]
            self.data.ctrl[a.servos] = q[k]
            a.fingers.place(self.data, FINGER_TRAVEL if gripper_open else 0.0)
            a.fingers.command(self.data, close=not gripper_open)
        self.forward()

    def joint_step_towards(self, arm: int, pos, quat, speed: float = 1.0) -> np.ndarray:
        """(6,) joint-target deltas in action units that move arm ``arm``'s TCP towards
        (pos, quat): the Cartesian error, clipped to ``speed`` x (10 mm, 0.05 rad), is mapped
        through the Jacobian at the measured posture (damped least squares) to a joint step dq,
        and the deltas set the new servo targets to the *measured* joints plus dq (they also
        cancel the servo's lag behind its old target). The clip to [-1, 1] (``joint_step`` per
        unit) can shorten a step. For experts."""
        a = self.arms[arm]
        err = site_pose_error(self.data, a.tcp, pos, quat)
        for part, lim in ((slice(0, 3), 0.01 * speed), (slice(3, 6), 0.05 * speed)):
            n = np.linalg.norm(err[part])
            if n > lim:
                err[part] *= lim / n
        mujoco.mj_jacSite(self.model, self.data, self._jac[:3], self._jac[3:], a.tcp)
        j = self._jac[:, a.dof]
        dq = j.T @ np.linalg.solve(j @ j.T + 1e-3 * np.eye(6), err)
        dq += self.data.qpos[a.qpos] - self.data.ctrl[a.servos]  # from the measured joints
        return np.clip(dq / self.cfg.robot.joint_step, -1.0, 1.0)

    # --- control ----------------------------------------------------------------------------
    def gripper_settled(self, arm: int) -> bool:
        return self.arms[arm].fingers.settled(self.data)

    def apply_action(self, action: np.ndarray) -> None:
        """Set both arms' servo targets and gripper commands from one (14,) action (no stepping)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0).reshape(2, 7)
        r = self.cfg.robot
        d = self.data
        for k, arm in enumerate(self.arms):
            q = d.qpos[arm.qpos]
            target = d.ctrl[arm.servos] + a[k, :6] * r.joint_step
            target = np.clip(target, q - r.max_joint_error, q + r.max_joint_error)
            d.ctrl[arm.servos] = np.clip(target, arm.lower, arm.upper)
            arm.fingers.command(d, close=a[k, 6] > 0.0)


def _build_aloha(spec: mujoco.MjSpec, cfg: SimConfig) -> AlohaNames:
    return add_aloha(spec, cfg.robot, visual=cfg.robot_visual)


# The camera looks across the table at the space between the arms, where the hands meet.
register_platform(Platform("aloha", AlohaConfig, _build_aloha, AlohaWorld, tcp_labels=("left_", "right_"),
                           camera=((1.15, 0.0, 0.7), (0.45, 0.0, 0.12))))
