"""Franka Emika Panda arm with a parallel-jaw gripper, built with ``mujoco.MjSpec``.

Kinematics come from the public modified Denavit-Hartenberg table of the Panda (Franka's
documentation): link offsets a, d, twists alpha, and joint limits. Masses are the approximate
published link masses; inertias are inferred by MuJoCo from the capsule collision geometry
scaled to those masses (an approximation: the real links are not capsules).
The camera draws these capsules, or with ``visual="mesh"`` the Franka visual meshes on the same
link frames (:mod:`tacbench.sim.visual`; the physics is the same either way).

The gripper is ours: a box palm and two fingers on prismatic joints, each driven by a speed- and
force-limited actuator with a shared command. Each finger carries a *pad* on its inner face whose
size comes from the tactile sensor; the pad frame is the mounting point for that sensor.

Finger drive (a model of a speed-limited, current-limited gripper motor): each finger actuator is a
MuJoCo ``intvelocity`` servo. The command is a finger velocity ``+-finger_speed``; the actuator
integrates it into a position setpoint (its activation, clamped to the finger travel) and drives
the finger to it with a stiff PD servo whose force is clipped to ``grip_force``. A free finger so
moves at ``finger_speed``; a finger blocked by an object keeps its setpoint running ahead until
the squeeze reaches ``grip_force`` (at 0.05 m/s and kp = 20000 N/m that takes 20 ms, plus the
time the gel takes to compress). :meth:`tacbench.sim.world.World.apply_action` keeps the setpoint
within ``grip_force / kp`` of the finger at every control step (anti-windup, as a real servo
drive limits its following error), so opening starts at once whatever the squeeze was.

The default speed is the Franka Hand's: libfranka's ``Gripper::move(width, speed)`` takes the
opening-width rate in m/s, and frankx's ``Gripper::max_speed`` is 0.1 m/s of width, i.e.
0.05 m/s per finger (https://pantor.github.io/frankx/gripper_8hpp_source.html); comparable
electric grippers close their stroke in about 0.7 s (DH-Robotics PGC 140: 50 mm in 0.7 s).
Closing the full 40 mm per finger therefore takes 0.8 s (16 control steps at 20 Hz), and a pad
meets an object at 50 mm/s, not at the metres per second an unlimited position servo reaches.
Approximations: the real hand's two fingers are coupled by one motor and a rack; here they are
two joints given the same command (see the actuator comment below), and neither the motor's
acceleration limit nor the real grasp controller's force ramp is modelled.

Frames:
- hand frame ``z`` is the approach direction (pointing down at the home posture), fingers open
  along hand ``y``; the tool centre point (site ``tcp``) lies between the pad centres.
- pad frame (sites ``pad_left`` / ``pad_right``): origin at the centre of the pad's contact
  surface, ``z`` is the outward normal (pointing at the other finger), ``y`` runs along the
  finger towards its tip, ``x = y cross z``. The two pad frames are mirror images through the
  hand's x-z plane, so the same object feature lands at the same pad ``y`` on both pads and at
  mirrored pad ``x``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from tacbench.sim.transforms import axis_angle_quat, mat_to_quat
from tacbench.sim.visual import COLLISION_GROUP, MESH_NAMES, ROBOT_VISUALS, add_mesh_visual, mesh_root

# Modified DH parameters (a_{i-1} [m], d_i [m], alpha_{i-1} [rad]) for joints 1..7 and the flange.
DH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
)
FLANGE_D = 0.107
JOINT_LIMITS = (
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
)
TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
LINK_MASSES = (4.97, 0.646, 3.228, 3.587, 1.225, 1.666, 0.735)
# Capsules per link, (from, to, radius) in the link frame, tracing the real link's envelope.
LINK_CAPSULES = (
    (((0, 0, -0.19), (0, 0, -0.05), 0.06),),
    (((0, 0, -0.06), (0, 0, 0.06), 0.06), ((0, 0, 0), (0, -0.19, 0), 0.06)),
    (((0, 0, -0.12), (0, 0, -0.0), 0.06), ((0, 0, 0), (0.0825, 0, 0), 0.055)),
    (((0, 0, -0.05), (0, 0, 0.05), 0.055), ((0, 0, 0), (-0.0825, 0.09, 0), 0.055)),
    (((0, 0, -0.26), (0, 0, -0.11), 0.05), ((0, 0.07, -0.24), (0, 0.07, -0.12), 0.025)),
    (((0, 0, -0.05), (0, 0, 0.03), 0.05), ((0, 0, 0), (0.088, 0, 0), 0.045)),
    (((0, 0, -0.02), (0, 0, 0.07), 0.045),),
)
HAND_MASS = 0.73
FINGER_MASS = 0.015
FINGER_TRAVEL = 0.04  # metres per finger (0.08 m maximum opening)
FINGER_KP = 20000.0  # finger servo stiffness [N/m]
# Colours of the visual meshes (robot_visual="mesh"): white links, the dark wrist flange.
MESH_RGBA = {name: (0.93, 0.93, 0.95, 1.0) for name in MESH_NAMES} | {"link7": (0.25, 0.25, 0.27, 1.0)}


@dataclass(frozen=True)
class PandaConfig:
    """Physical parameters of the arm and gripper.

    Attributes:
        pad_size: (width, length) of each finger pad's sensing surface in metres; set from the
            tactile sensor. Width runs across the finger (pad x), length along it (pad y).
        pad_thickness: thickness of the pad (gel plus backing) in metres.
        home_qpos: joint angles [rad] of the home posture (gripper pointing down over the table).
        grip_force: maximum squeeze force [N] of each finger.
        finger_speed: largest speed [m/s] of each finger (the Franka Hand's 0.05 m/s; see the
            module docstring).
        joint_damping: viscous damping [N m s / rad] on each arm joint.
        armature: reflected rotor inertia [kg m^2] on each arm joint.
        pad_friction: sliding, torsional and rolling friction of the pads.
        pad_solref, pad_solimp: MuJoCo contact softness of the pads (how far objects sink in).
        pad_collider: add a plain box collider on each pad. False when a tactile sensor mounts
            its own gel geom there (``tacbench.envs.touch``).
    """

    pad_size: tuple[float, float] = (0.020, 0.025)
    pad_thickness: float = 0.004
    home_qpos: tuple[float, ...] = (0.0, -0.35, 0.0, -2.45, 0.0, 2.1, np.pi / 4)
    grip_force: float = 20.0
    finger_speed: float = 0.05
    joint_damping: float = 2.0
    armature: float = 0.1
    pad_friction: tuple[float, float, float] = (1.2, 0.02, 0.0001)
    pad_solref: tuple[float, float] = (0.01, 1.0)
    pad_solimp: tuple[float, ...] = (0.95, 0.99, 0.001, 0.5, 2.0)
    pad_collider: bool = True

    def __post_init__(self) -> None:
        if len(self.pad_size) != 2 or min(self.pad_size) <= 0:
            raise ValueError(f"PandaConfig.pad_size must be two positive lengths, got {self.pad_size}")
        if self.pad_thickness <= 0:
            raise ValueError(f"PandaConfig.pad_thickness must be positive, got {self.pad_thickness}")
        if len(self.home_qpos) != 7:
            raise ValueError(f"PandaConfig.home_qpos needs 7 joint angles, got {len(self.home_qpos)}")
        for i, (q, (lo, hi)) in enumerate(zip(self.home_qpos, JOINT_LIMITS)):
            if not lo <= q <= hi:
                raise ValueError(f"PandaConfig.home_qpos[{i}]={q} outside joint limits [{lo}, {hi}]")
        if self.grip_force <= 0:
            raise ValueError(f"PandaConfig.grip_force must be positive, got {self.grip_force}")
        if not 0 < self.finger_speed <= 1.0:
            raise ValueError(f"PandaConfig.finger_speed must be in (0, 1] m/s, got {self.finger_speed}")


@dataclass(frozen=True)
class RobotNames:
    """Names of the model elements a controller or sensor needs; the robot interface."""

    arm_joints: tuple[str, ...]
    finger_joints: tuple[str, str]
    gripper_actuators: tuple[str, str]
    tcp_site: str
    pad_sites: tuple[str, str]
    pad_bodies: tuple[str, str]
    pad_geoms: tuple[str, str]
    hand_body: str
    link_bodies: tuple[str, ...] = field(default=())


def _capsule(body: mujoco.MjsBody, a, b, r: float, mass: float, rgba) -> mujoco.MjsGeom:
    g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, 0, 0], rgba=rgba)
    g.fromto = [*a, *b]
    g.mass = mass
    return g


def add_panda(spec: mujoco.MjSpec, cfg: PandaConfig, base_pos=(0.0, 0.0, 0.0), visual: str = "primitive") -> RobotNames:
    """Add the Panda and its gripper to ``spec`` (radians, metres). Returns element names.

    ``visual``: ``"primitive"`` draws the collision capsules and boxes; ``"mesh"`` draws the
    Franka visual meshes on the arm and the hand instead (:mod:`tacbench.sim.visual`; needs
    ``gymnasium-robotics``) and hides the arm's and palm's collision geoms from the camera. The
    physics (geoms that collide, masses, inertias) is the same either way.
    """
    if visual not in ROBOT_VISUALS:
        raise ValueError(f"robot visual must be one of {ROBOT_VISUALS}, got {visual!r}")
    if visual == "mesh":
        mesh_root()  # fail before building anything if the meshes are not installed
    white, grey, dark = [0.93, 0.93, 0.95, 1], [0.6, 0.6, 0.65, 1], [0.2, 0.2, 0.22, 1]
    shown = []  # the arm's and palm's primitive geoms, drawn only in primitive mode
    base = spec.worldbody.add_body(name="panda_link0", pos=list(base_pos))
    shown.append(_capsule(base, (0, 0, 0.0), (0, 0, 0.13), 0.07, 2.8, white))
    shown.append(base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.1, 0.01, 0], pos=[0, 0, 0.01], rgba=dark))

    parent = base
    joints, links, link_specs = [], [], [base]
    for i, ((a, d, alpha), (lo, hi)) in enumerate(zip(DH, JOINT_LIMITS)):
        pos = [a, -np.sin(alpha) * d, np.cos(alpha) * d]
        body = parent.add_body(name=f"panda_link{i + 1}", pos=pos, quat=axis_angle_quat((1, 0, 0), alpha).tolist())
        body.gravcomp = 1.0
        name = f"panda_joint{i + 1}"
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 0, 1],
            range=[lo, hi],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=cfg.joint_damping,
            armature=cfg.armature,
            actfrcrange=[-TORQUE_LIMITS[i], TORQUE_LIMITS[i]],
            actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        caps = LINK_CAPSULES[i]
        for j, (ca, cb, r) in enumerate(caps):
            shown.append(_capsule(body, ca, cb, r, LINK_MASSES[i] / len(caps), dark if (i == 6 and j == 0) else white))
        joints.append(name)
        links.append(body.name)
        link_specs.append(body)
        parent = body

    # Flange and hand: the real hand is mounted rotated by -45 deg about the flange axis.
    hand = parent.add_body(name="panda_hand", pos=[0, 0, FLANGE_D],
                           quat=axis_angle_quat((0, 0, 1), -np.pi / 4).tolist())
    hand.gravcomp = 1.0
    palm = hand.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025, 0.09, 0.03], pos=[0, 0, 0.03], rgba=white)
    palm.mass = HAND_MASS
    flange = hand.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.035, 0.012, 0], pos=[0, 0, 0.0], rgba=dark)
    flange.mass = 0.05
    shown += [palm, flange]
    if visual == "mesh":
        for g in shown:
            g.group = COLLISION_GROUP
        for k, body in enumerate([*link_specs, hand]):
            add_mesh_visual(spec, body, MESH_NAMES[k], MESH_RGBA[MESH_NAMES[k]])

    pad_w, pad_l = cfg.pad_size
    finger_len = pad_l + 0.012  # pad plus a margin at the tip and the root
    finger_w = pad_w + 0.006
    finger_t = 0.012
    palm_bottom = 0.06
    names_pad_sites, names_pad_bodies, names_pad_geoms, finger_joints = [], [], [], []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        finger = hand.add_body(name=f"finger_{side}", pos=[0, 0, palm_bottom])
        finger.gravcomp = 1.0
        jname = f"finger_joint_{side}"
        finger.add_joint(
            name=jname,
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0.0, FINGER_TRAVEL],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=5.0,
            armature=0.05,
        )
        finger_joints.append(jname)
        # Finger centre line at |y| = pad_thickness + finger_t / 2 from the closing plane at q = 0.
        y_out = sign * (cfg.pad_thickness + finger_t / 2)
        g = finger.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[finger_w / 2, finger_t / 2, finger_len / 2],
            pos=[0, y_out, finger_len / 2],
            rgba=grey,
        )
        g.mass = FINGER_MASS
        # Pad body: frame at the pad's contact surface; z = outward normal (towards -sign*y of
        # the hand), y = along the finger (hand +z), x = y cross z.
        z_axis = np.array([0.0, -sign, 0.0])
        y_axis = np.array([0.0, 0.0, 1.0])
        x_axis = np.cross(y_axis, z_axis)
        quat = mat_to_quat(np.stack([x_axis, y_axis, z_axis], axis=1))
        pad_centre = [0.0, 0.0, 0.006 + pad_l / 2]
        pad = finger.add_body(name=f"pad_{side}", pos=pad_centre, quat=quat.tolist())
        pad.gravcomp = 1.0
        if cfg.pad_collider:
            pg = pad.add_geom(
                name=f"pad_{side}_geom",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[pad_w / 2, pad_l / 2, cfg.pad_thickness / 2],
                pos=[0, 0, -cfg.pad_thickness / 2],
                rgba=[0.15, 0.15, 0.15, 1],
                friction=list(cfg.pad_friction),
                condim=4,
                priority=1,
                solref=list(cfg.pad_solref),
                solimp=list(cfg.pad_solimp),
            )
            pg.mass = 0.002
        pad.add_site(name=f"pad_{side}", size=[0.002, 0, 0], rgba=[1, 0, 0, 0.0])
        names_pad_sites.append(f"pad_{side}")
        names_pad_bodies.append(pad.name)
        names_pad_geoms.append(f"pad_{side}_geom")

    tcp_z = palm_bottom + 0.006 + pad_l / 2
    hand.add_site(name="tcp", pos=[0, 0, tcp_z], size=[0.004, 0, 0], rgba=[0, 1, 0, 0.0])
    hand.add_site(name="fingertips", pos=[0, 0, palm_bottom + finger_len], size=[0.002, 0, 0], rgba=[0, 1, 0, 0.0])

    # One speed- and force-limited actuator per finger (the module docstring), both given the
    # same command: the squeeze forces balance whatever the object's position (the real hand's
    # mechanical coupling also centres the fingers; here only friction with the support keeps an
    # object from shifting).
    actuators = []
    for jname in finger_joints:
        act = spec.add_actuator(
            name=f"gripper_{jname.rsplit('_', 1)[1]}",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            target=jname,
            ctrlrange=[-cfg.finger_speed, cfg.finger_speed],
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-cfg.grip_force, cfg.grip_force],
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            actrange=[0.0, FINGER_TRAVEL],
            actlimited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
        act.set_to_intvelocity(kp=FINGER_KP, kv=100.0)
        actuators.append(act.name)

    # Exclude contacts between adjacent links (they overlap at the joints by construction).
    chain = ["panda_link0", *links, "panda_hand"]
    for p, c in zip(chain[:-1], chain[1:]):
        spec.add_exclude(bodyname1=p, bodyname2=c)
    spec.add_exclude(bodyname1="panda_link7", bodyname2="finger_left")
    spec.add_exclude(bodyname1="panda_link7", bodyname2="finger_right")
    spec.add_exclude(bodyname1="finger_left", bodyname2="finger_right")

    return RobotNames(
        arm_joints=tuple(joints),
        finger_joints=(finger_joints[0], finger_joints[1]),
        gripper_actuators=(actuators[0], actuators[1]),
        tcp_site="tcp",
        pad_sites=(names_pad_sites[0], names_pad_sites[1]),
        pad_bodies=(names_pad_bodies[0], names_pad_bodies[1]),
        pad_geoms=(names_pad_geoms[0], names_pad_geoms[1]),
        hand_body="panda_hand",
        link_bodies=tuple(chain),
    )
