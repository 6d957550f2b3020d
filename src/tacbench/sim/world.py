"""The MuJoCo world: table scene, Panda, impedance controller, cameras, stepping and state.

Knows nothing about tasks or learning: a task adds bodies to the ``mujoco.MjSpec`` returned by
:func:`new_scene` before the :class:`World` compiles it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from tacbench._checks import integer, real
from tacbench.sim import controller as ctl
from tacbench.sim.gripper import FINGER_TRAVEL, Fingers
from tacbench.sim.panda import PandaConfig, RobotNames, add_panda
from tacbench.sim.transforms import mat_to_quat
from tacbench.sim.visual import ROBOT_VISUALS

MAX_CAMERA_SIDE = 4096  # pixels per side of the workspace camera (SimConfig.camera_size)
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
        camera_size: (height, width) of the workspace camera image in pixels, each at most
            ``MAX_CAMERA_SIDE`` (4096).
        robot: the robot's parameters: a :class:`~tacbench.sim.PandaConfig` for the Panda
            tasks, an :class:`~tacbench.sim.AlohaConfig` for the ALOHA ones (``Task.platform``);
            None (the default) means the platform's defaults.
        controller: the Panda's impedance controller gains and limits.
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
    robot: Any = None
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
            if n > MAX_CAMERA_SIDE:
                raise ValueError(f"SimConfig.camera_size[{i}] must be at most {MAX_CAMERA_SIDE} pixels "
                                 f"(an offscreen buffer and a frame per step of that size), got {n}")
        if self.robot_visual not in ROBOT_VISUALS:
            raise ValueError(f"SimConfig.robot_visual must be one of {ROBOT_VISUALS}, got {self.robot_visual!r}")
        configs = tuple(p.config for p in PLATFORMS.values())
        if self.robot is not None and not isinstance(self.robot, configs):
            raise ValueError(f"SimConfig.robot must be None or one of {[c.__name__ for c in configs]}, "
                             f"got {type(self.robot).__name__}")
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

    def for_platform(self, platform: str) -> SimConfig:
        """This config with ``robot`` set for ``platform``: the platform's default config when
        ``robot`` is None; a robot config of another platform raises ValueError."""
        plat = get_platform(platform)
        if self.robot is None:
            return dataclasses.replace(self, robot=plat.config())
        if not isinstance(self.robot, plat.config):
            raise ValueError(f"platform {platform!r} needs SimConfig.robot to be a {plat.config.__name__} (or None), "
                             f"got {type(self.robot).__name__}")
        return self


@dataclass(frozen=True)
class Platform:
    """A robot platform: its config class, the builder that adds it to a scene spec (returning
    its names), and the :class:`WorldBase` subclass that drives it."""

    name: str
    config: type
    build: Callable[[mujoco.MjSpec, SimConfig], Any]
    world: type
    tcp_labels: tuple[str, ...] = ("",)  # one per arm: "" (one arm) or "left_", "right_"
    camera: tuple[tuple[float, float, float], tuple[float, float, float]] = ((1.1, 0.0, 0.6), (0.5, 0.0, 0.1))
    """The workspace camera's position and the point it looks at [m]."""


PLATFORMS: dict[str, Platform] = {}


def register_platform(platform: Platform) -> None:
    PLATFORMS[platform.name] = platform


def get_platform(name: str) -> Platform:
    """The platform registered as ``name``; unknown names raise ValueError listing the valid ones."""
    try:
        return PLATFORMS[name]
    except KeyError:
        raise ValueError(f"unknown robot platform {name!r}; valid: {sorted(PLATFORMS)}") from None


def _look_at_quat(eye, target, up=(0.0, 0.0, 1.0)) -> list[float]:
    """Quaternion of a MuJoCo camera at ``eye`` looking at ``target`` (camera looks along -z)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    cam_up = np.cross(back, right)
    return mat_to_quat(np.stack([right, cam_up, back], axis=1)).tolist()


def new_scene(cfg: SimConfig, platform: str = "panda") -> tuple[mujoco.MjSpec, Any]:
    """A spec holding the table, lights, workspace camera and the robot of ``platform`` (the
    Panda and its impedance actuators by default); returns it with the robot's names."""
    cfg = cfg.for_platform(platform)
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
    eye, target = get_platform(platform).camera
    wb.add_camera(name=WORKSPACE_CAMERA, pos=list(eye), quat=_look_at_quat(eye, target), fovy=45.0)

    return spec, get_platform(platform).build(spec, cfg)


def site_pose_error(data: mujoco.MjData, site: int, pos, quat) -> np.ndarray:
    """(6,) error from site ``site``'s pose to (pos, quat): translation [m] and rotation vector
    [rad], both in the world frame."""
    err = np.zeros(6)
    err[:3] = np.asarray(pos) - data.site_xpos[site]
    mujoco.mju_subQuat(err[3:], np.asarray(quat, dtype=float), mat_to_quat(data.site_xmat[site]))  # site frame
    err[3:] = data.site_xmat[site].reshape(3, 3) @ err[3:]  # to world frame
    return err


def solve_ik(model, data, site: int, qpos_adr, dof_adr, lower, upper, pos, quat, iters: int = 100,
             tol: float = 1e-5) -> bool:
    """Move the joints at ``qpos_adr`` / ``dof_adr`` (within ``lower``, ``upper``) so site
    ``site`` reaches (pos, quat), by damped least squares from the current joints; velocities
    are zeroed. Returns whether the pose was reached within ``tol`` (norm of the error)."""
    jac = np.zeros((6, model.nv))
    ok = False
    for _ in range(iters):
        mujoco.mj_kinematics(model, data)
        err = site_pose_error(data, site, pos, quat)
        if np.linalg.norm(err) < tol:
            ok = True
            break
        mujoco.mj_jacSite(model, data, jac[:3], jac[3:], site)
        j = jac[:, dof_adr]
        dq = j.T @ np.linalg.solve(j @ j.T + 1e-4 * np.eye(6), err)
        data.qpos[qpos_adr] = np.clip(data.qpos[qpos_adr] + dq, lower, upper)
    data.qvel[:] = 0.0
    return ok


def _build_panda(spec: mujoco.MjSpec, cfg: SimConfig) -> RobotNames:
    names = add_panda(spec, cfg.robot, visual=cfg.robot_visual)
    ctl.add_impedance_actuators(spec, names.tcp_site, (0.4, 0, 0.3), (0, 1, 0, 0), cfg.controller)
    return names


def make_world(spec: mujoco.MjSpec, names: Any, cfg: SimConfig, platform: str = "panda") -> WorldBase:
    """Compile ``spec`` (from :func:`new_scene` with the same ``platform``) into its world."""
    return get_platform(platform).world(spec, names, cfg.for_platform(platform))


class WorldBase:
    """A compiled scene: model and data, stepping, contacts, exact state, the workspace camera.
    Each platform's world (:class:`World` for the Panda, :class:`~tacbench.sim.aloha.AlohaWorld`)
    adds its robot's state, resets and action on top (``action_dim``, ``proprio_dim``,
    ``proprio()``, ``reset_robot()``, ``apply_action()``, ``ee_pose()``).

    Physics state (qpos, qvel, act, controls, mocap targets, applied forces, warm start)
    round-trips exactly through :meth:`get_state` / :meth:`set_state`.
    """

    action_dim: int = 0
    proprio_dim: int = 0
    gripper_dims: tuple[int, ...] = ()  # the action entries that command a gripper

    def __init__(self, spec: mujoco.MjSpec, names: Any, cfg: SimConfig):
        self.cfg = cfg
        self.names = names
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.camera_id = self.model.camera(WORKSPACE_CAMERA).id
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(self.model, self._state_spec)
        self._contacts: frozenset | None = None
        self._renderer = None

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


class World(WorldBase):
    """The Panda platform's world: the arm, its impedance controller (a mocap target) and the
    gripper, on :class:`WorldBase`. One action is (7,): TCP translation and rotation deltas and
    the gripper command (``tacbench.envs.TacBenchEnv``)."""

    action_dim = 7
    proprio_dim = 22
    gripper_dims = (6,)

    def __init__(self, spec: mujoco.MjSpec, names: RobotNames, cfg: SimConfig):
        cfg = cfg.for_platform("panda")
        super().__init__(spec, names, cfg)
        m = self.model
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in names.arm_joints])
        self.arm_dof = np.array([m.joint(j).dofadr[0] for j in names.arm_joints])
        self.arm_lower = m.jnt_range[[m.joint(j).id for j in names.arm_joints], 0].copy()
        self.arm_upper = m.jnt_range[[m.joint(j).id for j in names.arm_joints], 1].copy()
        self.tcp_id = m.site(names.tcp_site).id
        # Distance [m] from the TCP down to the fingertips along the hand's approach axis.
        self.fingertip_offset = float(m.site(names.fingertips_site).pos[2] - m.site(names.tcp_site).pos[2])
        self.mocap_id = m.body("ee_target").mocapid[0]
        self.fingers = Fingers(m, names.finger_joints, names.gripper_actuators, cfg.robot)
        self.finger_qpos, self.finger_dof = self.fingers.qpos, self.fingers.dof
        self.gripper_ids, self.gripper_act = self.fingers.actuators, self.fingers.act  # act: the finger setpoints
        self.q_home = np.asarray(cfg.robot.home_qpos, dtype=float)
        self._jac = np.zeros((6, m.nv))
        self._minv_jt = np.zeros((6, m.nv))

    # --- robot state ------------------------------------------------------------------------
    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Tool-centre position [m] and orientation quaternion (w, x, y, z), world frame."""
        return self.data.site_xpos[self.tcp_id].copy(), mat_to_quat(self.data.site_xmat[self.tcp_id])

    def gripper_width(self) -> float:
        """Distance between the two pad surfaces [m]."""
        return self.fingers.width(self.data)

    def tcp_positions(self) -> list[np.ndarray]:
        """The TCP position [m] of each arm (one here)."""
        return [self.data.site_xpos[self.tcp_id].copy()]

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
        self.fingers.place(d, FINGER_TRAVEL if gripper_open else 0.0)
        self.command_gripper(close=not gripper_open)
        self.forward()
        self.hold_current_pose()

    def solve_ik(self, pos, quat, iters: int = 100, tol: float = 1e-5) -> bool:
        """Set the arm joints so the TCP reaches (pos [m], quat w,x,y,z), by damped least squares
        from the current joints, within joint limits (:func:`solve_ik`). For placing the robot at
        reset (it teleports the arm; velocities are zeroed). Returns whether the pose was
        reached within ``tol``."""
        ok = solve_ik(self.model, self.data, self.tcp_id, self.arm_qpos, self.arm_dof, self.arm_lower,
                      self.arm_upper, pos, quat, iters, tol)
        self.forward()
        return ok

    def hold_current_pose(self) -> None:
        """Point the controller target at the current TCP pose (after teleporting the arm)."""
        pos, quat = self.ee_pose()
        self.data.mocap_pos[self.mocap_id] = pos
        self.data.mocap_quat[self.mocap_id] = quat

    # --- control ----------------------------------------------------------------------------
    def command_gripper(self, close: bool) -> None:
        """Drive both fingers closed (or open) at the configured finger speed
        (:meth:`tacbench.sim.gripper.Fingers.command`, with its anti-windup)."""
        self.fingers.command(self.data, close)

    def gripper_settled(self) -> bool:
        """The last open or close motion has ended (:meth:`tacbench.sim.gripper.Fingers.settled`)."""
        return self.fingers.settled(self.data)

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


register_platform(Platform("panda", PandaConfig, _build_panda, World))
