"""Operational-space impedance control of the end effector.

The control law, per physics substep, is the Cartesian impedance of the Franka controllers:

    tau = J^T (K e - D J qdot) + g(q) + N^T tau_posture + tau_limits

- ``K e - D J qdot`` is computed natively by MuJoCo: six position actuators with a *site*
  transmission from the tool-centre site to a mocap reference site (the target pose). Their
  length is the pose error (translation, and rotation vector) in the target frame, so their
  force is the spring-damper wrench; the damping is integrated implicitly (``implicitfast``),
  which keeps stiff gains stable at a 2 ms step. This runs in C at every substep.
- ``g(q)`` is gravity compensation (MuJoCo ``gravcomp`` on every robot body). Coriolis terms are
  not compensated (they are small at these speeds; an approximation).
- ``N^T tau_posture`` (null-space posture control towards the home posture, dynamically
  consistent projector ``N = I - Jbar J``) and ``tau_limits`` (repulsion from joint limits) are
  computed in Python once per control step and held over the substeps (zero-order hold). They
  are slow secondary objectives, so holding them for one control period is harmless.

Actions are deltas applied to the *target* pose, so a zero action holds the pose. The target is
kept within ``max_error`` of the measured pose, which bounds the contact force a blocked motion
can build up (``K * max_error``), as Franka's own controllers clip the error.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and limits of the impedance controller.

    Attributes:
        pos_limit: translation per control step [m] that an action of 1 commands.
        rot_limit: rotation per control step [rad] that an action of 1 commands.
        kp_pos: translational stiffness [N/m].
        kd_pos: translational damping [N s/m].
        kp_rot: rotational stiffness [N m/rad].
        kd_rot: rotational damping [N m s/rad].
        max_error: largest distance [m] between target and measured position.
        max_rot_error: largest angle [rad] between target and measured orientation.
        kp_null: null-space posture stiffness [N m/rad].
        limit_margin: joint-limit repulsion starts this far [rad] from a limit.
        k_limit: joint-limit repulsion stiffness [N m/rad].
        workspace_low: lower corner [m] of the box the target position is kept in.
        workspace_high: upper corner [m] of that box.
    """

    pos_limit: float = 0.01
    rot_limit: float = 0.05
    kp_pos: float = 5000.0
    kd_pos: float = 450.0
    kp_rot: float = 80.0
    kd_rot: float = 6.0
    max_error: float = 0.03
    max_rot_error: float = 0.3
    kp_null: float = 5.0
    limit_margin: float = 0.15
    k_limit: float = 50.0
    workspace_low: tuple[float, float, float] = (0.15, -0.5, -0.01)
    workspace_high: tuple[float, float, float] = (0.85, 0.5, 0.8)

    def __post_init__(self) -> None:
        for name in ("pos_limit", "rot_limit", "kp_pos", "kd_pos", "kp_rot", "kd_rot", "max_error", "max_rot_error"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ControllerConfig.{name} must be positive, got {getattr(self, name)}")
        if any(lo >= hi for lo, hi in zip(self.workspace_low, self.workspace_high)):
            raise ValueError("ControllerConfig.workspace_low must be below workspace_high on every axis")


def update_target(
    target_pos: np.ndarray,
    target_quat: np.ndarray,
    ee_pos: np.ndarray,
    ee_quat: np.ndarray,
    dpos: np.ndarray,
    drot: np.ndarray,
    cfg: ControllerConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Apply a delta to one target pose, keeping it near the measured pose and in the workspace.

    Shapes: positions (3,) [m], quaternions (4,), deltas (3,). The rotation delta is a world
    frame rotation vector, applied on the left: q_target <- exp(drot) * q_target. Runs once per
    control step, so it uses MuJoCo's C quaternion routines rather than numpy broadcasting.
    """
    err = target_pos + dpos - ee_pos
    dist = float(np.sqrt(err @ err))
    if dist > cfg.max_error:
        err *= cfg.max_error / dist
    pos = np.minimum(np.maximum(ee_pos + err, cfg.workspace_low), cfg.workspace_high)

    dq = np.empty(4)
    quat = np.empty(4)
    angle = float(np.sqrt(drot @ drot))
    if angle > 0.0:
        mujoco.mju_axisAngle2Quat(dq, drot / angle, angle)
        mujoco.mju_mulQuat(quat, dq, target_quat)
    else:
        quat[:] = target_quat
    rot_err = np.empty(3)
    mujoco.mju_subQuat(rot_err, quat, ee_quat)  # quat = ee_quat * exp(rot_err), body frame
    ang = float(np.sqrt(rot_err @ rot_err))
    if ang > cfg.max_rot_error:
        mujoco.mju_axisAngle2Quat(dq, rot_err / ang, cfg.max_rot_error)
        mujoco.mju_mulQuat(quat, ee_quat, dq)
    mujoco.mju_normalize4(quat)
    return pos, quat


def posture_torque(
    q: np.ndarray,
    q_home: np.ndarray,
    jac: np.ndarray,
    minv_jt: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    cfg: ControllerConfig,
) -> np.ndarray:
    """Null-space posture torque plus joint-limit repulsion for one arm, (n,) [N m].

    The posture torque is projected with the dynamically consistent null-space projector,
    N^T = I - J^T Lambda J M^-1 with Lambda = (J M^-1 J^T)^-1, so it causes no end-effector
    acceleration.

    Args:
        q: (n,) joint angles [rad]; q_home: (n,) posture target.
        jac: (6, n) end-effector Jacobian; minv_jt: (n, 6) = M^-1 J^T.
        lower, upper: (n,) joint limits [rad].
    """
    tau = cfg.kp_null * (q_home - q)
    op_inv = jac @ minv_jt  # J M^-1 J^T, (6, 6), symmetric positive (semi)definite
    # Cholesky solve in C (runs every control step); mindiag regularises near singularities.
    mujoco.mju_cholFactor(op_inv, 1e-6)
    y = np.empty(6)
    mujoco.mju_cholSolve(y, op_inv, minv_jt.T @ tau)
    tau -= jac.T @ y
    tau += cfg.k_limit * (np.maximum(0.0, (lower + cfg.limit_margin) - q)
                          - np.maximum(0.0, q - (upper - cfg.limit_margin)))
    return tau


def add_impedance_actuators(
    spec: mujoco.MjSpec, site: str, target_body_pos, target_body_quat, cfg: ControllerConfig
) -> tuple[str, str]:
    """Add the mocap target and six Cartesian spring-damper actuators to ``spec``.

    Returns the names of (mocap body, reference site).
    """
    body = spec.worldbody.add_body(name="ee_target", mocap=True, pos=list(target_body_pos), quat=list(target_body_quat))
    body.add_site(name="ee_target_site", size=[0.005, 0, 0], rgba=[0, 0.6, 1, 0.0])
    for i, axis in enumerate("xyz"):
        gear = [0.0] * 6
        gear[i] = 1.0
        act = spec.add_actuator(
            name=f"imp_pos_{axis}", trntype=mujoco.mjtTrn.mjTRN_SITE, target=site, refsite="ee_target_site", gear=gear
        )
        act.set_to_position(kp=cfg.kp_pos, kv=cfg.kd_pos)
    for i, axis in enumerate("xyz"):
        gear = [0.0] * 6
        gear[3 + i] = 1.0
        act = spec.add_actuator(
            name=f"imp_rot_{axis}", trntype=mujoco.mjtTrn.mjTRN_SITE, target=site, refsite="ee_target_site", gear=gear
        )
        act.set_to_position(kp=cfg.kp_rot, kv=cfg.kd_rot)
    return body.name, "ee_target_site"
