"""Run a trained policy in an environment: observation history in, receding-horizon actions out.

The dataset convention fixes the alignment: with obs horizon To and action offset o, the chunk
sampled at step t starts at t + o, so the action for the current step is chunk index -o. The
runner executes ``n_action_steps`` actions from there, then samples a new chunk. At reset the
history is filled with the first observation (the dataset's edge padding).

Decoding: action dimensions that are constant in the data decode to their constant (the
normaliser's rule), and the gripper, binary in the env, is decoded as binary with hysteresis
(:func:`binary_with_hysteresis`), so one sampled value of the wrong sign cannot open the hand.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

from tacbench.data.dataset import resize_frames
from tacbench.data.features import FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.policies.encoders import modality_keys


@dataclass(frozen=True)
class RunnerConfig:
    """Attributes:
        n_action_steps: actions executed per sampled chunk (receding horizon); at most
            Ta + action_offset (the chunk's future part). None: the run's
            ``TrainConfig.n_action_steps`` with :meth:`PolicyRunner.from_run`, else 8 (both
            capped at the chunk's future part).
        seed: seeds the DDIM initial noise (the same seed gives the same actions).
        corrupt: test-time stream corruption: modality (vision, touch, proprio) -> ``zero`` or
            ``noise`` (uniform noise in the input's value range, images [0, 1]).
        device: torch device of the policy.
        gripper_dim: action dimension holding the binary gripper command (the env's last, 6);
            decoded as binary with hysteresis between the two values it takes in the data.
            ``None`` decodes it as a continuous value like the others.
        gripper_margin: hysteresis as a fraction of half the distance between the two gripper
            values: the state changes only when the decoded value passes the midpoint by more
            than this (0 = a plain threshold at the midpoint; must be in [0, 1)).
    """

    n_action_steps: int | None = None
    seed: int = 0
    corrupt: tuple[tuple[str, str], ...] = ()
    device: str = "cpu"
    gripper_dim: int | None = 6
    gripper_margin: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.gripper_margin < 1.0:
            raise ValueError(f"gripper_margin must be in [0, 1), got {self.gripper_margin}")


def default_n_action_steps(spec: FeatureSpec, preferred: int = 8) -> int:
    """The receding horizon used when none is given: ``preferred`` (a run's
    ``TrainConfig.n_action_steps``), capped at the chunk's future part."""
    return min(preferred, spec.action_horizon + spec.action_offset)


def binary_with_hysteresis(values: np.ndarray, state: bool | None, low: float, high: float,
                           margin: float) -> tuple[np.ndarray, bool | None]:
    """Decode a sequence of continuous gripper values as ``low``/``high`` with hysteresis.

    ``state`` is the current decoded state (True = ``high``; None: not yet known, then the first
    value decides by the midpoint). The state turns ``high`` only when a value exceeds
    ``mid + margin * half`` and ``low`` only below ``mid - margin * half``. Returns the decoded
    values and the final state."""
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"gripper_margin must be in [0, 1), got {margin}")
    mid, half = 0.5 * (low + high), 0.5 * (high - low)
    out = np.empty(len(values), np.float32)
    for i, v in enumerate(np.asarray(values, np.float64)):
        if state is None:
            state = bool(v > mid)
        elif state and v < mid - margin * half:
            state = False
        elif not state and v > mid + margin * half:
            state = True
        out[i] = high if state else low
    return out, state


def frame_to_tensor(spec: FeatureSpec, normalizer: Normalizer, key: str, x: np.ndarray) -> np.ndarray:
    """One env observation of ``key`` as the dataset serves it: images (C, H, W) float32 in
    [0, 1] at the spec's resolution, maps (1, H, W) (C-channel maps (C, H, W)), vectors (D,)
    normalised."""
    feat = spec.obs[key]
    x = np.asarray(x)
    if feat.kind == "image":
        if x.shape[:2] != tuple(feat.shape[1:]):
            x = resize_frames(x[None], tuple(feat.shape[1:]))[0]
        return np.ascontiguousarray(x.transpose(2, 0, 1), dtype=np.float32) / 255.0
    if feat.kind == "map":
        x = x.astype(np.float32)
        if x.shape[:2] != tuple(feat.shape[1:]):
            x = resize_frames(x[None], tuple(feat.shape[1:]))[0]
        return np.ascontiguousarray(x.transpose(2, 0, 1)) if x.ndim == 3 else x[None]
    return normalizer.normalize(key, x.reshape(-1).astype(np.float32)).astype(np.float32)


def corrupt_obs(obs: Mapping[str, torch.Tensor], spec: FeatureSpec, corrupt: Mapping[str, str],
                generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """Zero or replace with noise the inputs of the named modalities (test-time ablation)."""
    groups = modality_keys(spec)
    out = dict(obs)
    for m, mode in corrupt.items():
        if m not in groups:
            raise ValueError(f"unknown modality {m!r}; expected one of {sorted(groups)}")
        for k in groups[m]:
            if mode == "zero":
                out[k] = torch.zeros_like(obs[k])
            elif mode == "noise":
                r = torch.rand(obs[k].shape, generator=generator, device=obs[k].device)
                out[k] = r if spec.obs[k].kind == "image" else r * 2 - 1
            else:
                raise ValueError(f"corruption must be 'zero' or 'noise', got {mode!r}")
    return out


def _repeat(x, m: int):
    """Repeat a conditioning structure (tensors in tuples, lists, dicts) ``m`` times along the batch."""
    if isinstance(x, torch.Tensor):
        return x.expand(m, *x.shape[1:]) if x.shape[0] == 1 else x.repeat_interleave(m, 0)
    if isinstance(x, Mapping):
        return {k: _repeat(v, m) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return type(x)(_repeat(v, m) for v in x)
    return x


class PolicyRunner:
    """``reset()``, then ``act(obs) -> (A,)`` unnormalised action per env step."""

    def __init__(self, policy: torch.nn.Module, spec: FeatureSpec, normalizer: Normalizer,
                 cfg: RunnerConfig = RunnerConfig()):
        self.policy, self.spec, self.normalizer, self.cfg = policy.eval(), spec, normalizer, cfg
        self.first = -spec.action_offset
        future = spec.action_horizon - self.first
        if cfg.n_action_steps is None:
            cfg = dataclasses.replace(cfg, n_action_steps=default_n_action_steps(spec))
        self.cfg = cfg
        if not 1 <= cfg.n_action_steps <= future:
            raise ValueError(f"n_action_steps must be in [1, {future}] (action horizon {spec.action_horizon}, "
                             f"offset {spec.action_offset}), got {cfg.n_action_steps}")
        self.device = torch.device(cfg.device)
        self._gripper = None  # (dim, low, high) of a binary gripper that varies in the data
        if cfg.gripper_dim is not None:
            a = spec.action.shape[0]
            if not -a <= cfg.gripper_dim < a:
                raise ValueError(f"gripper_dim {cfg.gripper_dim} is outside the {a}-D action")
            dim = cfg.gripper_dim % a
            st = normalizer.stats["action"]
            low, high = float(st["min"][dim]), float(st["max"][dim])
            if not normalizer.constant("action")[0][dim]:
                self._gripper = (dim, low, high)
        self.reset()

    @classmethod
    def from_run(cls, run: str, cfg: RunnerConfig = RunnerConfig(), ema: bool = True) -> PolicyRunner:
        from tacbench.policies.checkpoint import load_policy

        policy, info = load_policy(run, ema=ema, device=cfg.device)
        if cfg.n_action_steps is None:
            cfg = dataclasses.replace(cfg, n_action_steps=default_n_action_steps(
                info["spec"], info["train_cfg"].n_action_steps))
        return cls(policy, info["spec"], info["normalizer"], cfg)

    def reset(self) -> None:
        self.history: deque[dict[str, np.ndarray]] = deque(maxlen=self.spec.obs_horizon)
        self.queue: deque[np.ndarray] = deque()
        self.generator = torch.Generator(self.device).manual_seed(self.cfg.seed)
        self.chunks = 0
        self.gripper_state: bool | None = None

    def executed(self, action: np.ndarray) -> None:
        """Record an action chosen from :meth:`sample_candidates` and executed, so the gripper
        hysteresis continues from its gripper state."""
        if self._gripper is not None:
            dim, low, high = self._gripper
            self.gripper_state = bool(action[dim] > 0.5 * (low + high))

    def decode(self, chunk: np.ndarray, commit: bool = True) -> np.ndarray:
        """Normalised (T, A) actions -> env actions: unnormalised, the gripper binary with
        hysteresis from the current gripper state (updated when ``commit``)."""
        out = np.asarray(self.normalizer.unnormalize("action", chunk), np.float32).copy()
        if self._gripper is not None:
            dim, low, high = self._gripper
            out[:, dim], state = binary_with_hysteresis(out[:, dim], self.gripper_state, low, high,
                                                        self.cfg.gripper_margin)
            if commit:
                self.gripper_state = state
        return out

    def _obs_batch(self) -> dict[str, torch.Tensor]:
        frames = list(self.history)
        frames = [frames[0]] * (self.spec.obs_horizon - len(frames)) + frames
        obs = {k: torch.from_numpy(np.stack([f[k] for f in frames]))[None].to(self.device) for k in self.spec.obs}
        if self.cfg.corrupt:
            obs = corrupt_obs(obs, self.spec, dict(self.cfg.corrupt), self.generator)
        return obs

    def observe(self, obs: Mapping[str, np.ndarray]) -> None:
        """Append an env observation to the history (``act`` does this itself)."""
        missing = [k for k in self.spec.obs if k not in obs]
        if missing:
            raise KeyError(f"observation lacks {missing} that the policy was trained on")
        self.history.append({k: frame_to_tensor(self.spec, self.normalizer, k, obs[k]) for k in self.spec.obs})

    @torch.no_grad()
    def sample_candidates(self, m: int) -> np.ndarray:
        """``m`` action sequences sampled from the policy for the current history (call
        ``observe`` first): the chunks' future parts, unnormalised, (m, Ta + o, A). The
        observation is encoded once; only the DDIM noise differs between candidates."""
        cond = self.policy.condition(self._obs_batch())
        cond = _repeat(cond, m)
        noise = torch.randn((m, self.policy.horizon, self.policy.action_dim), generator=self.generator,
                            device=self.generator.device).to(self.device)
        chunks = self.policy.sample_from(cond, noise, self.generator).cpu().numpy()
        return np.stack([self.decode(c[self.first :], commit=False) for c in chunks])

    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        missing = [k for k in self.spec.obs if k not in obs]
        if missing:
            raise KeyError(f"observation lacks {missing} that the policy was trained on")
        self.history.append({k: frame_to_tensor(self.spec, self.normalizer, k, obs[k]) for k in self.spec.obs})
        if not self.queue:
            chunk = self.policy.sample(self._obs_batch(), generator=self.generator)[0].cpu().numpy()
            self.queue.extend(self.decode(chunk[self.first : self.first + self.cfg.n_action_steps]))
            self.chunks += 1
        return np.asarray(self.queue.popleft(), dtype=np.float32)
