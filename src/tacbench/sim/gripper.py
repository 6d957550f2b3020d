"""Our parallel-jaw gripper: two fingers with tactile pads and a speed- and force-limited drive.

One copy for every platform: the Panda's hand (:mod:`tacbench.sim.panda`) and each ALOHA arm
(:mod:`tacbench.sim.aloha`) mount the same fingers, pads and finger drive on their own palm.

Finger drive (a model of a speed-limited, current-limited gripper motor): each finger actuator is a
MuJoCo ``intvelocity`` servo. The command is a finger velocity ``+-finger_speed``; the actuator
integrates it into a position setpoint (its activation, clamped to the finger travel) and drives
the finger to it with a stiff PD servo whose force is clipped to ``grip_force``. A free finger so
moves at ``finger_speed``; a finger blocked by an object keeps its setpoint running ahead until
the squeeze reaches ``grip_force`` (at 0.05 m/s and kp = 20000 N/m that takes 20 ms, plus the
time the gel takes to compress). :meth:`Fingers.command` keeps the setpoint within
``grip_force / kp`` of the finger at every control step (anti-windup, as a real servo drive
limits its following error), so opening starts at once whatever the squeeze was.

Frames (in the hand body the gripper is mounted on):
- hand ``z`` is the approach direction, fingers open along hand ``y``; the tool centre point
  (site ``<prefix>tcp``) lies between the pad centres.
- pad frame (sites ``<prefix>pad_left`` / ``<prefix>pad_right``): origin at the centre of the
  pad's contact surface, ``z`` is the outward normal (pointing at the other finger), ``y`` runs
  along the finger towards its tip, ``x = y cross z``. The two pad frames are mirror images
  through the hand's x-z plane, so the same object feature lands at the same pad ``y`` on both
  pads and at mirrored pad ``x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from tacbench.sim.transforms import mat_to_quat

FINGER_MASS = 0.015
FINGER_TRAVEL = 0.04  # metres per finger (0.08 m maximum opening)
FINGER_KP = 20000.0  # finger servo stiffness [N/m]
SIDES = ("left", "right")


@dataclass(frozen=True)
class GripperConfig:
    """Parameters of the gripper, shared by every platform's robot config.

    Attributes:
        pad_size: (width, length) of each finger pad's sensing surface in metres; set from the
            tactile sensor. Width runs across the finger (pad x), length along it (pad y).
        pad_thickness: thickness of the pad (gel plus backing) in metres.
        grip_force: maximum squeeze force [N] of each finger.
        finger_speed: largest speed [m/s] of each finger (the Franka Hand's 0.05 m/s;
            :mod:`tacbench.sim.panda`).
        pad_friction: sliding, torsional and rolling friction of the pads.
        pad_solref, pad_solimp: MuJoCo contact softness of the pads (how far objects sink in).
        pad_collider: add a plain box collider on each pad. False when a tactile sensor mounts
            its own gel geom there (``tacbench.envs.touch``).
    """

    pad_size: tuple[float, float] = (0.020, 0.025)
    pad_thickness: float = 0.004
    grip_force: float = 20.0
    finger_speed: float = 0.05
    pad_friction: tuple[float, float, float] = (1.2, 0.02, 0.0001)
    pad_solref: tuple[float, float] = (0.01, 1.0)
    pad_solimp: tuple[float, ...] = (0.95, 0.99, 0.001, 0.5, 2.0)
    pad_collider: bool = True

    def __post_init__(self) -> None:
        name = type(self).__name__
        if len(self.pad_size) != 2 or min(self.pad_size) <= 0:
            raise ValueError(f"{name}.pad_size must be two positive lengths, got {self.pad_size}")
        if self.pad_thickness <= 0:
            raise ValueError(f"{name}.pad_thickness must be positive, got {self.pad_thickness}")
        if self.grip_force <= 0:
            raise ValueError(f"{name}.grip_force must be positive, got {self.grip_force}")
        if not 0 < self.finger_speed <= 1.0:
            raise ValueError(f"{name}.finger_speed must be in (0, 1] m/s, got {self.finger_speed}")


@dataclass(frozen=True)
class GripperNames:
    """Names of one gripper's model elements (left finger first)."""

    finger_bodies: tuple[str, str]
    finger_joints: tuple[str, str]
    gripper_actuators: tuple[str, str]
    tcp_site: str
    fingertips_site: str
    pad_sites: tuple[str, str]
    pad_bodies: tuple[str, str]
    pad_geoms: tuple[str, str]


def add_gripper(spec: mujoco.MjSpec, hand: mujoco.MjsBody, cfg: GripperConfig, palm_bottom: float,
                prefix: str = "") -> GripperNames:
    """Add two fingers with pads, the TCP and fingertip sites and the finger drives to ``hand``.

    ``cfg`` is the platform's robot config (a :class:`GripperConfig`). The fingers start at
    hand z = ``palm_bottom``; every element name starts with ``prefix``.
    """
    grey = [0.6, 0.6, 0.65, 1]
    pad_w, pad_l = cfg.pad_size
    finger_len = pad_l + 0.012  # pad plus a margin at the tip and the root
    finger_w = pad_w + 0.006
    finger_t = 0.012
    bodies, joints, pad_sites, pad_bodies, pad_geoms = [], [], [], [], []
    for side, sign in zip(SIDES, (1.0, -1.0)):
        finger = hand.add_body(name=f"{prefix}finger_{side}", pos=[0, 0, palm_bottom])
        finger.gravcomp = 1.0
        jname = f"{prefix}finger_joint_{side}"
        finger.add_joint(
            name=jname,
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0.0, FINGER_TRAVEL],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=5.0,
            armature=0.05,
        )
        bodies.append(finger.name)
        joints.append(jname)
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
        pad = finger.add_body(name=f"{prefix}pad_{side}", pos=pad_centre, quat=quat.tolist())
        pad.gravcomp = 1.0
        if cfg.pad_collider:
            pg = pad.add_geom(
                name=f"{prefix}pad_{side}_geom",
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
        pad.add_site(name=f"{prefix}pad_{side}", size=[0.002, 0, 0], rgba=[1, 0, 0, 0.0])
        pad_sites.append(f"{prefix}pad_{side}")
        pad_bodies.append(pad.name)
        pad_geoms.append(f"{prefix}pad_{side}_geom")

    tcp_z = palm_bottom + 0.006 + pad_l / 2
    hand.add_site(name=f"{prefix}tcp", pos=[0, 0, tcp_z], size=[0.004, 0, 0], rgba=[0, 1, 0, 0.0])
    hand.add_site(name=f"{prefix}fingertips", pos=[0, 0, palm_bottom + finger_len], size=[0.002, 0, 0],
                  rgba=[0, 1, 0, 0.0])

    # One speed- and force-limited actuator per finger (the module docstring), both given the
    # same command: the squeeze forces balance whatever the object's position (a real hand's
    # mechanical coupling also centres the fingers; here only friction with the support keeps an
    # object from shifting).
    actuators = []
    for side, jname in zip(SIDES, joints):
        act = spec.add_actuator(
            name=f"{prefix}gripper_{side}",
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
    return GripperNames(
        finger_bodies=(bodies[0], bodies[1]),
        finger_joints=(joints[0], joints[1]),
        gripper_actuators=(actuators[0], actuators[1]),
        tcp_site=f"{prefix}tcp",
        fingertips_site=f"{prefix}fingertips",
        pad_sites=(pad_sites[0], pad_sites[1]),
        pad_bodies=(pad_bodies[0], pad_bodies[1]),
        pad_geoms=(pad_geoms[0], pad_geoms[1]),
    )


class Fingers:
    """The finger drive of one compiled gripper: command, settle test, opening.

    Attributes: ``qpos`` and ``dof`` (the two finger joints' addresses), ``actuators`` (their
    ids) and ``act`` (the addresses of the finger setpoints in ``data.act``).
    """

    def __init__(self, model: mujoco.MjModel, finger_joints, actuators, cfg: GripperConfig):
        self.qpos = np.array([model.joint(j).qposadr[0] for j in finger_joints])
        self.dof = np.array([model.joint(j).dofadr[0] for j in finger_joints])
        self.actuators = np.array([model.actuator(a).id for a in actuators])
        self.act = model.actuator_actadr[self.actuators].copy()
        self.speed = float(cfg.finger_speed)
        self.grip_force = float(cfg.grip_force)

    def command(self, data: mujoco.MjData, close: bool) -> None:
        """Drive both fingers closed (or open) at the finger speed, the setpoints kept within
        ``grip_force / kp`` of the fingers (anti-windup: a squeeze that has saturated does not
        leave the setpoint far inside the object, so opening starts at once)."""
        data.ctrl[self.actuators] = -self.speed if close else self.speed
        q = data.qpos[self.qpos]
        lead = self.grip_force / FINGER_KP
        data.act[self.act] = np.clip(data.act[self.act], q - lead, q + lead)

    def settled(self, data: mujoco.MjData) -> bool:
        """The last open or close motion has ended: both fingers have stopped, each blocked by
        an object (squeezing with at least 90% of the grip force) or at the end of its travel."""
        stopped = np.abs(data.qvel[self.dof]) < 0.2 * self.speed
        squeezing = np.abs(data.actuator_force[self.actuators]) >= 0.9 * self.grip_force
        setpoint = data.act[self.act]
        at_end = (setpoint <= 1e-6) | (setpoint >= FINGER_TRAVEL - 1e-6)
        return bool((stopped & (squeezing | at_end)).all())

    def width(self, data: mujoco.MjData) -> float:
        """Distance between the two pad surfaces [m]."""
        return float(data.qpos[self.qpos].sum())

    def place(self, data: mujoco.MjData, opening: float) -> None:
        """Teleport both fingers to ``opening`` [m] each, setpoints with them (for resets)."""
        data.qpos[self.qpos] = opening
        data.act[self.act] = opening
