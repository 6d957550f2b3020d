"""The MuJoCo world: table scene, Panda, impedance controller, cameras, stepping and state.

Knows nothing about tasks or learning: a task adds bodies to the ``mujoco.MjSpec`` returned by
:func:`new_scene` before the :class:`World` compiles it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from tacbench._checks import integer, real
from tacbench.sim import controller as ctl
from tacbench.sim.panda import FINGER_KP, FINGER_TRAVEL, PandaConfig, RobotNames, add_panda
from tacbench.sim.transforms import mat_to_quat
from tacbench.sim.visual import ROBOT_VISUALS

WORKSPACE_CAMERA = "workspace"
_UNSTABLE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
)


@dataclass(frozen=True)
class SimConfig:
    """Physics, control-rate and camera settings.

    Attributes:
        timestep: physics step [s].
        control_hz: policy/control rate [Hz]; one env step runs ``substeps`` physics steps.
        impratio: ratio of frictional to normal constraint impedance (elliptic cone).
        noslip_iterations: extra no-slip solver iterations (0 = off).
        camera_size: (height, width) of the workspace camera image in pixels.
        robot: arm and gripper parameters.
        controller: impedance controller gains and limits.
        robot_visual: how the camera draws the arm and the hand: ``"primitive"`` (the collision
            capsules and boxes, the default) or ``"mesh"`` (the Franka visual meshes, which need
            ``pip install 'tacbench[visual]'``; :mod:`tacbench.sim.visual`). Visual only: the
            physics is bit-identical either way. The default stays ``"primitive"`` when the meshes
            are installed, so an installed extra never changes an unchanged command's images.
    """

    timestep: float = 0.002
    control_hz: float = 20.0
    impratio: float = 10.0
    noslip_iterations: int = 0
    camera_size: tuple[int, int] = (224, 224)
    robot: PandaConfig = field(default_factory=PandaConfig)
    controller: ctl.ControllerConfig = field(default_factory=ctl.ControllerConfig)
    robot_visual: str = "primitive"

    def __post_init__(self) -> None:
        real("SimConfig.timestep", self.timestep, 0.0, low_open=True)
        real("SimConfig.control_hz", self.control_hz, 0.0, low_open=True)
        real("SimConfig.impratio", self.impratio, 0.0, low_open=True)
        integer("SimConfig.noslip_iterations", self.noslip_iterations, 0)
        size = self.camera_size
        if not isinstance(size, (tuple, list)) or len(size) != 2:
            raise ValueError(f"SimConfig.camera_size must be (height, width), got {size!r}")
        for i, n in enumerate(size):
            integer(f"SimConfig.camera_size[{i}]", n, 1)
        if self.robot_visual not in ROBOT_VISUALS:
            raise ValueError(f"SimConfig.robot_visual must be one of {ROBOT_VISUALS}, got {self.robot_visual!r}")
        if not isinstance(self.robot, PandaConfig):
            raise ValueError(f"SimConfig.robot must be a PandaConfig, got {type(self.robot).__name__}")
        if not isinstance(self.controller, ctl.ControllerConfig):
            raise ValueError(f"SimConfig.controller must be a ControllerConfig, got {type(self.controller).__name__}")
        ratio = 1.0 / (self.control_hz * self.timestep)
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"SimConfig: 1/(control_hz*timestep) must be a whole number of substeps, got {ratio:.4f}"
            )

    @property
    def substeps(self) -> int:
        return int(round(1.0 / (self.control_hz * self.timestep)))


def _look_at_quat(eye, target, up=(0.0, 0.0, 1.0)) -> list[float]:
    """Quaternion of a MuJoCo camera at ``eye`` looking at ``target`` (camera looks along -z)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    cam_up = np.cross(back, right)
    return mat_to_quat(np.stack([right, cam_up, back], axis=1)).tolist()


def new_scene(cfg: SimConfig) -> tuple[mujoco.MjSpec, RobotNames]:
    """A spec holding the table, lights, workspace camera, Panda and impedance actuators."""
    spec = mujoco.MjSpec()
    spec.modelname = "tacbench"
    spec.compiler.degree = False
    opt = spec.option
    opt.timestep = cfg.timestep
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = cfg.impratio
    opt.noslip_iterations = cfg.noslip_iterations
    # Stiff contacts for rigid parts (timeconst 2.5 physics steps, hard impedance): a soft
    # default lets a 20 N press sink a millimetre into a table, which a sub-millimetre insertion
    # would notice. Compliant parts (the gel pads) set their own solref.
    spec.default.geom.solref = [max(0.005, 2.5 * cfg.timestep), 1.0]
    spec.default.geom.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]
    h, w = cfg.camera_size
    spec.visual.global_.offwidth = max(640, w)
    spec.visual.global_.offheight = max(480, h)
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 512
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]

    wb = spec.worldbody
    wb.add_light(name="key", pos=[0.6, -0.6, 1.6], dir=[-0.2, 0.4, -1.0], castshadow=True, diffuse=[0.6, 0.6, 0.6])
    wb.add_light(name="fill", pos=[1.2, 0.8, 1.2], dir=[-0.6, -0.4, -0.6], castshadow=False, diffuse=[0.3, 0.3, 0.3])
    spec.add_texture(
        name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.32, 0.34, 0.36], rgb2=[0.28, 0.3, 0.32], width=256, height=256,
    )
    spec.add_material(name="floor", textures=["", "grid"], texrepeat=[8, 8])
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, -0.75], material="floor")
    # Table: top surface at z = 0; the robot base stands on it.
    wb.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.6, 0.7, 0.375], pos=[0.4, 0, -0.375],
        rgba=[0.55, 0.45, 0.36, 1], friction=[0.8, 0.005, 0.0001],
    )
    eye, target = (1.1, 0.0, 0.6), (0.5, 0.0, 0.1)
    wb.add_camera(name=WORKSPACE_CAMERA, pos=list(eye), quat=_look_at_quat(eye, target), fovy=45.0)

    names = add_panda(spec, cfg.robot, visual=cfg.robot_visual)
    ctl.add_impedance_actuators(spec, names.tcp_site, (0.4, 0, 0.3), (0, 1, 0, 0), cfg.controller)
    return spec, names


class World:
    """A compiled scene with the robot, its controller and the workspace camera.

    Physics state (qpos, qvel, controls, mocap target, applied forces, warm start) round-trips
    exactly through :meth:`get_state` / :meth:`set_state`.
    """

    def __init__(self, spec: mujoco.MjSpec, names: RobotNames, cfg: SimConfig):
        self.cfg = cfg
        self.names = names
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in names.arm_joints])
        self.arm_dof = np.array([m.joint(j).dofadr[0] for j in names.arm_joints])
        self.finger_qpos = np.array([m.joint(j).qposadr[0] for j in names.finger_joints])
        self.finger_dof = np.array([m.joint(j).dofadr[0] for j in names.finger_joints])
        self.arm_lower = m.jnt_range[[m.joint(j).id for j in names.arm_joints], 0].copy()
        self.arm_upper = m.jnt_range[[m.joint(j).id for j in names.arm_joints], 1].copy()
        self.tcp_id = m.site(names.tcp_site).id
        # Distance [m] from the TCP down to the fingertips along the hand's approach axis.
        self.fingertip_offset = float(m.site("fingertips").pos[2] - m.site(names.tcp_site).pos[2])
        self.mocap_id = m.body("ee_target").mocapid[0]
        self.gripper_ids = np.array([m.actuator(a).id for a in names.gripper_actuators])
        self.gripper_act = m.actuator_actadr[self.gripper_ids].copy()  # the finger setpoints
        self.camera_id = m.camera(WORKSPACE_CAMERA).id
        self.q_home = np.asarray(cfg.robot.home_qpos, dtype=float)
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(m, self._state_spec)
        self._jac = np.zeros((6, m.nv))
        self._minv_jt = np.zeros((6, m.nv))
        self._contacts: frozenset | None = None
        self._renderer = None

    # --- robot state ------------------------------------------------------------------------
    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Tool-centre position [m] and orientation quaternion (w, x, y, z), world frame."""
        return self.data.site_xpos[self.tcp_id].copy(), mat_to_quat(self.data.site_xmat[self.tcp_id])

    def gripper_width(self) -> float:
        """Distance between the two pad surfaces [m]."""
        return float(self.data.qpos[self.finger_qpos].sum())

    def proprio(self) -> np.ndarray:
        """(22,) float32: arm joint pos (7), arm joint vel (7), TCP pos (3), TCP quat (4), width (1)."""
        pos, quat = self.ee_pose()
        d = self.data
        return np.concatenate(
            [d.qpos[self.arm_qpos], d.qvel[self.arm_dof], pos, quat, [self.gripper_width()]]
        ).astype(np.float32)

    def reset_robot(self, arm_qpos=None, gripper_open: bool = True) -> None:
        """Reset all physics state (positions, velocities, solver warm start, time, mocap), place
        the arm (default: home posture) and target the current pose."""
        mujoco.mj_resetData(self.model, self.data)
        d = self.data
        d.qpos[self.arm_qpos] = self.q_home if arm_qpos is None else arm_qpos
        d.qpos[self.finger_qpos] = FINGER_TRAVEL if gripper_open else 0.0
        d.qvel[:] = 0.0
        self.command_gripper(close=not gripper_open)
        d.act[self.gripper_act] = d.qpos[self.finger_qpos]
        d.qfrc_applied[:] = 0.0
        self.forward()
        self.hold_current_pose()

    def solve_ik(self, pos, quat, iters: int = 100, tol: float = 1e-5) -> bool:
        """Set the arm joints so the TCP reaches (pos [m], quat w,x,y,z), by damped least squares
        from the current joints, within joint limits. For placing the robot at reset (it teleports
        the arm; velocities are zeroed). Returns whether the pose was reached within ``tol``."""
        m, d = self.model, self.data
        quat = np.asarray(quat, dtype=float)
        err = np.zeros(6)
        ok = False
        for _ in range(iters):
            mujoco.mj_kinematics(m, d)
            err[:3] = np.asarray(pos) - d.site_xpos[self.tcp_id]
            mujoco.mju_subQuat(err[3:], quat, mat_to_quat(d.site_xmat[self.tcp_id]))  # body frame of the TCP
            err[3:] = d.site_xmat[self.tcp_id].reshape(3, 3) @ err[3:]  # to world frame
            if np.linalg.norm(err) < tol:
                ok = True
                break
            mujoco.mj_jacSite(m, d, self._jac[:3], self._jac[3:], self.tcp_id)
            jac = self._jac[:, self.arm_dof]
            dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
            q = d.qpos[self.arm_qpos] + dq
            d.qpos[self.arm_qpos] = np.clip(q, self.arm_lower, self.arm_upper)
        d.qvel[:] = 0.0
        self.forward()
        return ok

    def hold_current_pose(self) -> None:
        """Point the controller target at the current TCP pose (after teleporting the arm)."""
        pos, quat = self.ee_pose()
        self.data.mocap_pos[self.mocap_id] = pos
        self.data.mocap_quat[self.mocap_id] = quat

    # --- control ----------------------------------------------------------------------------
    def command_gripper(self, close: bool) -> None:
        """Drive both fingers closed (or open) at the configured finger speed, with the finger
        setpoints kept within ``grip_force / kp`` of the fingers (anti-windup: a squeeze that
        has saturated does not leave the setpoint far inside the object, so opening starts at
        once). See :mod:`tacbench.sim.panda`."""
        d = self.data
        v = self.cfg.robot.finger_speed
        d.ctrl[self.gripper_ids] = -v if close else v
        q = d.qpos[self.finger_qpos]
        lead = self.cfg.robot.grip_force / FINGER_KP
        d.act[self.gripper_act] = np.clip(d.act[self.gripper_act], q - lead, q + lead)

    def gripper_settled(self) -> bool:
        """The last open or close motion has ended: both fingers have stopped, each blocked by
        an object (squeezing with at least 90% of the grip force) or at the end of its travel."""
        d = self.data
        robot = self.cfg.robot
        stopped = np.abs(d.qvel[self.finger_dof]) < 0.2 * robot.finger_speed
        squeezing = np.abs(d.actuator_force[self.gripper_ids]) >= 0.9 * robot.grip_force
        setpoint = d.act[self.gripper_act]
        at_end = (setpoint <= 1e-6) | (setpoint >= FINGER_TRAVEL - 1e-6)
        return bool((stopped & (squeezing | at_end)).all())

    def apply_action(self, action: np.ndarray) -> None:
        """Set controller targets from one (7,) action in [-1, 1] (no stepping)."""
        c = self.cfg.controller
        m, d = self.model, self.data
        a = np.clip(action, -1.0, 1.0)
        pos, quat = self.ee_pose()
        tpos, tquat = ctl.update_target(
            d.mocap_pos[self.mocap_id], d.mocap_quat[self.mocap_id], pos, quat,
            a[:3] * c.pos_limit, a[3:6] * c.rot_limit, c,
        )
        d.mocap_pos[self.mocap_id] = tpos
        d.mocap_quat[self.mocap_id] = tquat
        self.command_gripper(close=a[6] > 0.0)

        # Null-space posture torque, held over the substeps. M^-1 J^T from MuJoCo's factorised
        # inertia of the whole system (so the fingers' inertia is included).
        mujoco.mj_jacSite(m, d, self._jac[:3], self._jac[3:], self.tcp_id)
        mujoco.mj_solveM(m, d, self._minv_jt, self._jac)
        d.qfrc_applied[self.arm_dof] = ctl.posture_torque(
            d.qpos[self.arm_qpos], self.q_home, self._jac[:, self.arm_dof], self._minv_jt[:, self.arm_dof].T,
            self.arm_lower, self.arm_upper, c,
        )

    def step(self, nstep: int | None = None) -> bool:
        """Advance ``nstep`` physics steps (default: one control period). Returns False if the
        simulation became unstable (MuJoCo bad-state warnings or non-finite state)."""
        d = self.data
        warn = d.warning
        before = sum(warn[w].number for w in _UNSTABLE_WARNINGS)
        t0 = d.time
        mujoco.mj_step(self.model, d, nstep=self.cfg.substeps if nstep is None else nstep)
        # mj_step leaves derived quantities (poses, contacts) at the start of the last substep;
        # recompute them so observations match the state and a restored state behaves the same.
        mujoco.mj_forward(self.model, d)
        self._contacts = None
        after = sum(warn[w].number for w in _UNSTABLE_WARNINGS)
        return after == before and d.time > t0 and bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())

    def forward(self) -> None:
        """Recompute derived quantities after editing the state (e.g. placing objects)."""
        mujoco.mj_forward(self.model, self.data)
        self._contacts = None

    def contact_pairs(self) -> frozenset[tuple[int, int]]:
        """Geom id pairs (low, high) in contact now; computed once per step."""
        if self._contacts is None:
            c = self.data.contact
            g1, g2 = c.geom1, c.geom2
            self._contacts = frozenset(zip(np.minimum(g1, g2).tolist(), np.maximum(g1, g2).tolist()))
        return self._contacts

    # --- state ------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Full integration state (time, qpos, qvel, act, warm start, ctrl, applied forces, mocap)."""
        state = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, state, self._state_spec)
        return state

    def set_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=float)
        if state.shape != (self._state_size,):
            raise ValueError(f"physics state must have shape ({self._state_size},), got {state.shape}")
        mujoco.mj_setState(self.model, self.data, state, self._state_spec)
        mujoco.mj_forward(self.model, self.data)
        self._contacts = None

    # --- rendering --------------------------------------------------------------------------
    def render(self, camera: int | None = None) -> np.ndarray:
        """(H, W, 3) uint8 image from the workspace camera (or camera id ``camera``)."""
        if self._renderer is None:
            from tacbench.sim.render import CameraRenderer

            h, w = self.cfg.camera_size
            self._renderer = CameraRenderer(self.model, h, w)
        return self._renderer.render(self.data, self.camera_id if camera is None else camera)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
