"""The Gymnasium environment: sim + tactile sensors + task."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from tacbench import sensors
from tacbench._checks import flag, integer
from tacbench.envs.touch import Touch, robot_config_for
from tacbench.sensors import outputs
from tacbench.sim import SimConfig, get_platform, make_world, new_scene
from tacbench.tasks import get_task


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an environment instance besides the task.

    Attributes:
        sensor: tactile sensor on every finger pad (``tacbench.list_sensors()``; two on the
            Panda, four on ALOHA).
        sim: physics, control rate, camera size, robot and controller settings.
        observe_rgb: render the workspace camera into ``obs["rgb"]`` each step.
        max_episode_steps: episode length in control steps (default: the task's).
        terminate_on_success: end the episode once success has held.
        obs_state: add ``obs["state"]``, the task's visible low-dimensional state (object,
            goal and fixture poses a perfect camera could see; see ``Task.STATE_FIELDS``) and
            each visible position relative to the TCP (:func:`state_layout`).
        tactile_mode: what the ``tactile_*`` observations hold
            (:mod:`tacbench.sensors.outputs`): ``image`` (default: the sensor's own output,
            optical RGB or FlexiTac map), ``depth`` (the indentation map [m] at the native
            grid), ``marker_flow`` (optical sensors: per-marker displacement [px] and
            visibility), ``force_field`` (per-taxel normal and shear force [N]) or ``summary``
            (per pad: contact area, centroid, normal force, net shear).
        marker_dropout: ``marker_flow`` only: probability that a marker is lost per observation.
        marker_noise_px: ``marker_flow`` only: std of the markers' position noise [px].
        tactile_randomize: optical sensors: domain randomisation of the tactile images, one
            draw per pad and episode from the env's generator (lighting gain, marker-grid
            offset and rotation, noise level: ``tacbench.sensors.VariationRanges``' defaults).
            Off by default; on, the episode's observations differ from the same seed's without.
    """

    sensor: str = "none"
    sim: SimConfig = field(default_factory=SimConfig)
    observe_rgb: bool = True
    max_episode_steps: int | None = None
    terminate_on_success: bool = False
    obs_state: bool = False
    tactile_mode: str = "image"
    marker_dropout: float = 0.0
    marker_noise_px: float = 0.0
    tactile_randomize: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.sensor, str):
            raise ValueError(f"EnvConfig.sensor must be a sensor name, got {self.sensor!r}")
        if not isinstance(self.sim, SimConfig):
            raise ValueError(f"EnvConfig.sim must be a SimConfig, got {type(self.sim).__name__}")
        for name in ("observe_rgb", "terminate_on_success", "obs_state", "tactile_randomize"):
            flag(f"EnvConfig.{name}", getattr(self, name))
        if self.max_episode_steps is not None:
            integer("EnvConfig.max_episode_steps", self.max_episode_steps, 1)
        if self.tactile_mode not in outputs.MODES:
            raise ValueError(f"EnvConfig.tactile_mode must be one of {list(outputs.MODES)}, got {self.tactile_mode!r}")
        for name, top in (("marker_dropout", 1.0), ("marker_noise_px", np.inf)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < top:
                raise ValueError(f"EnvConfig.{name} must be a number in [0, {top}), got {v!r}")


def state_layout(task) -> tuple[tuple[str, int], ...]:
    """Fields of the ``state`` observation: the task's ``STATE_FIELDS``, then, for every 3-D
    position field (a name ending in ``_pos``), the same position relative to the TCP,
    ``<name>_from_tcp`` [m, world frame] (on a two-armed platform relative to each arm's TCP,
    ``<name>_from_left_tcp`` and ``<name>_from_right_tcp``). The relative positions are derived from the visible
    state and the proprioception only (they reveal nothing hidden); they make reaching a
    target a translation-invariant function, which a small policy learns from far fewer
    demonstrations (the ManiSkill convention of ``tcp_to_obj_pos``)."""
    fields = tuple(task.STATE_FIELDS)
    tcps = get_platform(task.platform).tcp_labels
    return fields + tuple((f"{n}_from_{t}tcp", 3) for n, _ in _positions(fields) for t in tcps)


def _positions(fields) -> list[tuple[str, int]]:
    """(name, offset) of the 3-D position fields (names ending in ``_pos``)."""
    offsets = np.cumsum([0] + [size for _, size in fields])
    return [(n, int(o)) for (n, size), o in zip(fields, offsets) if size == 3 and n.endswith("_pos")]


def _state_obs(task, world) -> np.ndarray:
    visible = np.asarray(task.visible_state(world), np.float64)
    tcps = world.tcp_positions()
    rel = [visible[o : o + 3] - tcp for _, o in _positions(task.STATE_FIELDS) for tcp in tcps]
    return np.concatenate([visible, *rel]).astype(np.float32)


def make_config(sensor: str = "none", **kwargs: Any) -> EnvConfig:
    """Build an :class:`EnvConfig` from flat keyword arguments.

    Keys may be :class:`EnvConfig` fields or :class:`~tacbench.sim.SimConfig` fields
    (e.g. ``control_hz=10``, ``camera_size=(128, 128)``); anything else raises ValueError.
    """
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    sim_fields = {f.name for f in dataclasses.fields(SimConfig)}
    env_kw = {k: v for k, v in kwargs.items() if k in env_fields}
    sim_kw = {k: v for k, v in kwargs.items() if k in sim_fields}
    unknown = set(kwargs) - env_fields - sim_fields
    if unknown:
        raise ValueError(
            f"unknown env option(s) {sorted(unknown)}; valid: {sorted((env_fields | sim_fields) - {'sensor'})}"
        )
    if sim_kw:
        env_kw["sim"] = dataclasses.replace(env_kw.get("sim", SimConfig()), **sim_kw)
    if "camera_size" in sim_kw and isinstance(sim_kw["camera_size"], list):
        env_kw["sim"] = dataclasses.replace(env_kw["sim"], camera_size=tuple(sim_kw["camera_size"]))
    return EnvConfig(sensor=sensor, **env_kw)


class TacBenchEnv(gym.Env):
    """A Tac-Bench task as a Gymnasium environment.

    Observations (dict): ``rgb`` (H, W, 3) uint8 workspace camera (if ``observe_rgb``);
    ``proprio`` (22,) float32 = arm joint positions [rad] (7), joint velocities [rad/s] (7),
    TCP position [m] (3) and quaternion w, x, y, z (4), gripper opening [m] (1);
    ``tactile_left`` / ``tactile_right`` from the chosen sensor in ``tactile_mode`` (absent for
    ``sensor="none"``; :meth:`tactile_reference` gives their no-contact frames);
    ``state`` (opt-in, ``obs_state=True``): the task's visible low-dimensional state and the
    TCP-relative positions derived from it (:func:`state_layout`).

    Actions: (7,) float32 in [-1, 1]: TCP translation delta (scaled to ``pos_limit`` metres),
    rotation-vector delta in the world frame (scaled to ``rot_limit`` radians), gripper command
    (> 0 closes with a force limit, <= 0 opens). Out-of-range values are clipped; wrong shapes
    and non-finite values raise ValueError without stepping.

    That is the Panda platform. A task on the ALOHA platform (``Task.platform == "aloha"``,
    :mod:`tacbench.sim.aloha`) has a (14,) action (per arm, left first: six joint-target deltas
    and the gripper command), a (40,) ``proprio`` (per arm: joint positions (6), velocities (6),
    TCP position (3) and quaternion (4), opening (1)) and four pads, ``tactile_left_left``,
    ``tactile_left_right``, ``tactile_right_left``, ``tactile_right_right`` (arm, then finger).

    ``info``: ``success`` (the predicate has held for the task's hold time; also as
    ``is_success``, the key Gymnasium and Stable-Baselines3 tools read), ``success_now``,
    ``success_ever``, ``sim_unstable``, ``pad_penetration_mm`` and ``gel_overpress`` (a pad
    indented deeper than its gel is thick: :meth:`Touch.gel_events`), and the task's metrics.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, task: str, cfg: EnvConfig | None = None, render_mode: str | None = "rgb_array"):
        cfg = cfg or EnvConfig()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.task = get_task(task)()
        platform = self.task.platform
        # ``cfg`` with the robot resolved for the task's platform (SimConfig.robot None: its
        # defaults), so that ``env.cfg`` and the configs stored from it name the robot exactly.
        self.cfg = dataclasses.replace(cfg, sim=cfg.sim.for_platform(platform))
        self.sensor = sensors.get_sensor(self.cfg.sensor)
        self.touch = Touch(self.sensor, self.cfg.tactile_mode, self.cfg.marker_dropout, self.cfg.marker_noise_px,
                           self.cfg.tactile_randomize)
        sim_cfg = dataclasses.replace(self.cfg.sim, robot=robot_config_for(self.sensor, self.cfg.sim.robot))
        spec, names = new_scene(sim_cfg, platform)
        names = self.touch.mount(spec, names, sim_cfg.robot)
        self.task.build(spec)
        self.world = make_world(spec, names, sim_cfg, platform)
        self.touch.bind(self.world.model)
        self.task.bind(self.world)
        self.metadata = {**self.metadata, "render_fps": sim_cfg.control_hz}
        self.max_episode_steps = (self.task.max_episode_steps if self.cfg.max_episode_steps is None
                                  else self.cfg.max_episode_steps)
        # Samples spanning the hold time: 0.5 s at 20 Hz is 11 consecutive samples (t0 ... t0 + 0.5 s).
        self._hold_steps = int(np.floor(self.task.success_hold_s * sim_cfg.control_hz + 1e-9)) + 1

        spaces: dict[str, gym.Space] = {}
        if self.cfg.observe_rgb:
            h, w = sim_cfg.camera_size
            spaces["rgb"] = gym.spaces.Box(0, 255, (h, w, 3), np.uint8)
        spaces["proprio"] = gym.spaces.Box(-np.inf, np.inf, (self.world.proprio_dim,), np.float32)
        if self.cfg.obs_state:
            if not self.task.STATE_FIELDS:
                raise ValueError(f"task {task!r} declares no visible state (Task.STATE_FIELDS); obs_state is "
                                 "not available for it")
            dim = sum(n for _, n in state_layout(self.task))
            spaces["state"] = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        spaces.update(self.touch.spaces())
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.world.action_dim,), np.float32)
        self._elapsed = 0
        self._held = 0
        self._success_ever = False
        self._unstable = False
        self._expert_cache: tuple[int, np.ndarray] | None = None
        self._last_obs: dict[str, np.ndarray] | None = None
        self._needs_reset = True  # step(), expert_action() and get_state() need an episode
        self._closed = False  # close() releases the renderer; nothing may run after it

    # --- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode (the seed fixes it, bit for bit). The tasks take no reset options: a
        non-empty ``options`` raises ValueError rather than being ignored, so a misspelt option
        is not silently dropped (env settings are ``make`` keyword arguments)."""
        self._require_open("reset")
        if options:
            raise ValueError(f"reset() takes no options (tasks have none), got {sorted(map(str, options))}; "
                             "env settings are keyword arguments of tacbench.make")
        super().reset(seed=seed)
        self.world.reset_robot()
        self.task.initialize_episode(self.world, self.np_random)
        self.touch.reset(self.np_random)
        self._elapsed = 0
        self._held = 0
        self._success_ever = False
        self._unstable = False
        self._expert_cache = None
        self._needs_reset = False
        obs = self._observe()
        metrics = self.task.evaluate(self.world)
        return obs, self._info(metrics, success_now=bool(metrics["success"]), unstable=False)

    def _require_open(self, what: str) -> None:
        if self._closed:
            raise gym.error.ClosedEnvironmentError(f"Cannot call env.{what}() on a closed environment")

    def _require_episode(self, what: str) -> None:
        self._require_open(what)
        if self._needs_reset:
            raise gym.error.ResetNeeded(f"Cannot call env.{what}() before calling env.reset() (or set_state())")

    def step(self, action):
        self._require_episode("step")
        raw = np.asarray(action)
        if raw.dtype.kind not in "iuf":
            raise ValueError(f"action must be a real numeric array, got dtype {raw.dtype}")
        action = raw.astype(np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite, got {action}")
        if not self._unstable:
            self.world.apply_action(np.clip(action, -1.0, 1.0))
            self._unstable = not self.world.step()
        self._elapsed += 1
        if self._unstable:
            # Stays unstable until reset(): MuJoCo has reset the state, the episode is over.
            self._held = 0
            obs = self._last_obs if self._last_obs is not None else self._observe()
            return obs, 0.0, False, True, self._info({"success": False}, success_now=False, unstable=True)
        obs = self._observe()
        metrics = self.task.evaluate(self.world)
        success_now = bool(metrics["success"])
        self._held = self._held + 1 if success_now else 0
        reward = float(self.task.dense_reward(self.world, metrics))
        info = self._info(metrics, success_now, unstable=False)
        terminated = bool(self.cfg.terminate_on_success and info["success"])
        truncated = self._elapsed >= self.max_episode_steps
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            return None
        self._require_open("render")
        return self.world.render()

    def close(self):
        """Release the renderer; later reset(), step() and state calls raise
        ``gymnasium.error.ClosedEnvironmentError`` (closing again is a no-op)."""
        if not self._closed:
            self.world.close()
        self._closed = True

    # --- extras -----------------------------------------------------------------------------
    def expert_action(self) -> np.ndarray:
        """The task's privileged expert action for the current state, float32 of the action's shape.

        Experts keep phase state; the action is computed once per step, so calling this several
        times between two steps (e.g. to label and to act) returns the same action."""
        self._require_episode("expert_action")
        if self._expert_cache is None or self._expert_cache[0] != self._elapsed:
            action = np.clip(self.task.expert_action(self.world), -1.0, 1.0).astype(np.float32)
            self._expert_cache = (self._elapsed, action)
        return self._expert_cache[1].copy()

    def tactile_raw(self) -> dict[str, np.ndarray]:
        """Raw touch behind the last tactile observation, one row per pad (P = 2 on the Panda,
        4 on ALOHA, in the order of the ``tactile_*`` keys): ``depth`` (P, H, W) [m] and
        ``shear`` (P, H, W, 2) [m] at the sensor's native depth resolution in each pad's frame
        (see :mod:`tacbench.sensors.contact`), ``normal_force`` (P,) [N], ``tangential_force``
        (P, 2) [N] (pad frame); for FlexiTac ``counts``. Empty for
        ``sensor="none"``."""
        return self.touch.raw()

    def tactile_reference(self) -> dict[str, np.ndarray]:
        """The no-contact ``tactile_left`` / ``tactile_right`` of this sensor and
        ``tactile_mode``, noise off (:meth:`Touch.reference`): subtract it from an optical
        observation for the difference image. Empty for ``sensor="none"``."""
        return self.touch.reference()

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue this episode exactly: physics, task, episode counters."""
        self._require_episode("get_state")
        return self._snapshot()

    def _snapshot(self) -> dict[str, Any]:
        return {
            "physics": self.world.get_state(),
            "task": copy.deepcopy(self.task.get_state()),
            "touch": copy.deepcopy(self.touch.get_state()),
            "elapsed": self._elapsed,
            "held": self._held,
            "success_ever": self._success_ever,
            "unstable": self._unstable,
            "rng": copy.deepcopy(self.np_random.bit_generator.state),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot. All or nothing: if any entry is rejected, the
        env is put back exactly as it was before the call and the error is raised."""
        self._require_open("set_state")
        if not isinstance(state, dict):
            raise TypeError(f"state must be a dict from get_state(), got {type(state).__name__}")
        missing = sorted({"physics", "task", "touch", "elapsed", "held", "success_ever", "unstable", "rng"}
                         - set(state))
        if missing:
            raise ValueError(f"state lacks entries {missing}")
        if self._needs_reset:  # no episode yet (a fresh env): nothing to put back on failure
            try:
                self._apply_state(state)
            except Exception:
                self._needs_reset = True
                raise
            return
        before = self._snapshot()
        before_meta = (self._last_obs, self._expert_cache, self._needs_reset)
        try:
            self._apply_state(state)
        except Exception:
            self._apply_state(before)
            self._last_obs, self._expert_cache, self._needs_reset = before_meta
            raise

    def _apply_state(self, state: dict[str, Any]) -> None:
        self.world.set_state(state["physics"])
        self.task.set_state(self.world, copy.deepcopy(state["task"]))
        self.touch.set_state(copy.deepcopy(state["touch"]))
        self._elapsed = int(state["elapsed"])
        self._held = int(state["held"])
        self._success_ever = bool(state["success_ever"])
        self._unstable = bool(state["unstable"])
        self.np_random.bit_generator.state = copy.deepcopy(state["rng"])
        self._last_obs = None
        self._expert_cache = None
        self._needs_reset = False

    # --- internals --------------------------------------------------------------------------
    def _observe(self) -> dict[str, np.ndarray]:
        obs: dict[str, np.ndarray] = {}
        if self.cfg.observe_rgb:
            obs["rgb"] = self.world.render()
        obs["proprio"] = self.world.proprio()
        if self.cfg.obs_state:
            obs["state"] = _state_obs(self.task, self.world)
        obs.update(self.touch.observe(self.world.model, self.world.data, self.np_random))
        self._last_obs = obs
        return obs

    def _info(self, metrics: dict[str, Any], success_now: bool, unstable: bool) -> dict[str, Any]:
        success = self._held >= self._hold_steps
        self._success_ever = self._success_ever or success
        return {
            **metrics,
            "success": bool(success),
            "is_success": bool(success),  # the key Gymnasium / Stable-Baselines3 tools read
            "success_now": bool(success_now),
            "success_ever": bool(self._success_ever),
            "sim_unstable": bool(unstable),
            "elapsed_steps": self._elapsed,
            **self.touch.gel_events(),
        }
