"""Franka Emika Panda arm with a parallel-jaw gripper, built with ``mujoco.MjSpec``.

Kinematics come from the public modified Denavit-Hartenberg table of the Panda (Franka's
documentation): link offsets a, d, twists alpha, and joint limits. Masses are the approximate
published link masses; inertias are inferred by MuJoCo from the capsule collision geometry
scaled to those masses (an approximation: the real links are not capsules).
The camera draws these capsules, or with ``visual="mesh"`` the Franka visual meshes on the same
link frames (:mod:`tacbench.sim.visual`; the physics is the same either way).

The gripper is ours (:mod:`tacbench.sim.gripper`, shared with the ALOHA arms): a box palm and two
fingers on prismatic joints, each driven by a speed- and force-limited actuator with a shared
command. Each finger carries a *pad* on its inner face whose size comes from the tactile sensor;
the pad frame is the mounting point for that sensor.

The default finger speed is the Franka Hand's: libfranka's ``Gripper::move(width, speed)`` takes the
opening-width rate in m/s, and frankx's ``Gripper::max_speed`` is 0.1 m/s of width, i.e.
0.05 m/s per finger (https://pantor.github.io/frankx/gripper_8hpp_source.html); comparable
electric grippers close their stroke in about 0.7 s (DH-Robotics PGC 140: 50 mm in 0.7 s).
Closing the full 40 mm per finger therefore takes 0.8 s (16 control steps at 20 Hz), and a pad
meets an object at 50 mm/s, not at the metres per second an unlimited position servo reaches.
Approximations: the real hand's two fingers are coupled by one motor and a rack; here they are
two joints given the same command, and neither the motor's acceleration limit nor the real
grasp controller's force ramp is modelled.

Frames: hand ``z`` is the approach direction (pointing down at the home posture), fingers open
along hand ``y``; the TCP and pad frames are :mod:`tacbench.sim.gripper`'s.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import mujoco
import numpy as np

from tacbench.sim.gripper import GripperConfig, add_gripper
from tacbench.sim.transforms import axis_angle_quat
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
# Colours of the visual meshes (robot_visual="mesh"): white links, the dark wrist flange.
MESH_RGBA = {name: (0.93, 0.93, 0.95, 1.0) for name in MESH_NAMES} | {"link7": (0.25, 0.25, 0.27, 1.0)}


@dataclass(frozen=True)
class PandaConfig(GripperConfig):
    """Physical parameters of the arm and gripper (the gripper's: :class:`GripperConfig`).

    Attributes:
        home_qpos: joint angles [rad] of the home posture (gripper pointing down over the table).
        joint_damping: viscous damping [N m s / rad] on each arm joint.
        armature: reflected rotor inertia [kg m^2] on each arm joint.
    """

    home_qpos: tuple[float, ...] = (0.0, -0.35, 0.0, -2.45, 0.0, 2.1, np.pi / 4)
    joint_damping: float = 2.0
    armature: float = 0.1

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.home_qpos) != 7:
            raise ValueError(f"PandaConfig.home_qpos needs 7 joint angles, got {len(self.home_qpos)}")
        for i, (q, (lo, hi)) in enumerate(zip(self.home_qpos, JOINT_LIMITS)):
            if not lo <= q <= hi:
                raise ValueError(f"PandaConfig.home_qpos[{i}]={q} outside joint limits [{lo}, {hi}]")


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
    fingertips_site: str = "fingertips"
    pad_labels: tuple[str, ...] = ("left", "right")

    def with_pad_geoms(self, geoms: tuple[str, ...]) -> RobotNames:
        """The same names with other pad geoms (a tactile sensor's gels), in ``pad_bodies`` order."""
        return dataclasses.replace(self, pad_geoms=tuple(geoms))


def capsule(body: mujoco.MjsBody, a, b, r: float, mass: float, rgba) -> mujoco.MjsGeom:
    """A capsule geom from point ``a`` to ``b`` (body frame) of radius ``r`` and ``mass``."""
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
    white, dark = [0.93, 0.93, 0.95, 1], [0.2, 0.2, 0.22, 1]
    shown = []  # the arm's and palm's primitive geoms, drawn only in primitive mode
    base = spec.worldbody.add_body(name="panda_link0", pos=list(base_pos))
    shown.append(capsule(base, (0, 0, 0.0), (0, 0, 0.13), 0.07, 2.8, white))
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
            shown.append(capsule(body, ca, cb, r, LINK_MASSES[i] / len(caps), dark if (i == 6 and j == 0) else white))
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

    gripper = add_gripper(spec, hand, cfg, palm_bottom=0.06)

    # Exclude contacts between adjacent links (they overlap at the joints by construction).
    chain = ["panda_link0", *links, "panda_hand"]
    for p, c in zip(chain[:-1], chain[1:]):
        spec.add_exclude(bodyname1=p, bodyname2=c)
    spec.add_exclude(bodyname1="panda_link7", bodyname2="finger_left")
    spec.add_exclude(bodyname1="panda_link7", bodyname2="finger_right")
    spec.add_exclude(bodyname1="finger_left", bodyname2="finger_right")

    return RobotNames(
        arm_joints=tuple(joints),
        finger_joints=gripper.finger_joints,
        gripper_actuators=gripper.gripper_actuators,
        tcp_site=gripper.tcp_site,
        pad_sites=gripper.pad_sites,
        pad_bodies=gripper.pad_bodies,
        pad_geoms=gripper.pad_geoms,
        hand_body="panda_hand",
        link_bodies=tuple(chain),
        fingertips_site=gripper.fingertips_site,
    )
