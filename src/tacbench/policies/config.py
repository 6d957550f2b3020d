"""Frozen configuration shared by every policy architecture, and JSON round trips."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any

MODALITIES = ("vision", "touch", "proprio")


@dataclass(frozen=True)
class EncoderConfig:
    """The unimodal encoders f_v, f_tau, f_p (identical across architectures).

    Attributes:
        d: embedding width of every modality (e_v, e_tau, e_p in R^d) and of tokens.
        base_channels: channels of the first ResNet stage (64 = ResNet-18, 8 = 1/8 width).
        blocks: residual blocks per stage (ResNet-18: (2, 2, 2, 2)).
        groups: GroupNorm groups (reduced to a divisor of the channel count).
        token_grid: spatial tokens per side for the attention models (the last feature map is
            average-pooled to token_grid x token_grid); 0 = one token per frame and key.
        map_channels: channels of the small conv encoder for pressure maps.
    """

    d: int = 64
    base_channels: int = 8
    blocks: tuple[int, ...] = (2, 2, 2, 2)
    groups: int = 8
    token_grid: int = 2
    map_channels: int = 16


@dataclass(frozen=True)
class PolicyConfig:
    """Fields every architecture shares; architectures subclass it with their own fields.

    Attributes:
        encoder: the shared unimodal encoders.
        modalities: modality streams used (a train-time drop ablation removes one).
        train_steps: diffusion steps of the DDPM training schedule.
        infer_steps: DDIM steps at inference.
        eta: DDIM noise (0 = deterministic given the initial noise).
        prediction: what the denoiser predicts: ``epsilon`` (the noise, the Diffusion Policy
            default) or ``sample`` (the clean action chunk; the ``cpu`` preset's choice, see
            :mod:`tacbench.policies.diffusion`).
        clip_sample: clip the predicted clean action to [-1, 1] (normalised actions).
        down_dims: channels of the 1-D temporal UNet levels (policy head of the UNet models).
        kernel_size: temporal convolution kernel of the UNet.
        n_layers: transformer layers (``transformer`` denoiser, ``cma`` streams).
        n_heads: attention heads.
        step_embed: width of the sinusoidal diffusion-step embedding.
    """

    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    modalities: tuple[str, ...] = MODALITIES
    train_steps: int = 100
    infer_steps: int = 10
    eta: float = 0.0
    prediction: str = "epsilon"
    clip_sample: bool = True
    down_dims: tuple[int, ...] = (32, 64, 128)
    kernel_size: int = 5
    n_layers: int = 4
    n_heads: int = 4
    step_embed: int = 64

    def check(self) -> None:
        bad = [m for m in self.modalities if m not in MODALITIES]
        if bad or not self.modalities:
            raise ValueError(f"modalities must be a non-empty subset of {MODALITIES}, got {self.modalities}")
        if self.prediction not in ("epsilon", "sample"):
            raise ValueError(f"prediction must be 'epsilon' or 'sample', got {self.prediction!r}")
        if not 1 <= self.infer_steps <= self.train_steps:
            raise ValueError(f"need 1 <= infer_steps <= train_steps, got {self.infer_steps}, {self.train_steps}")
        if self.encoder.d % self.n_heads:
            raise ValueError(f"encoder.d={self.encoder.d} must be divisible by n_heads={self.n_heads}")


def to_dict(cfg: Any) -> dict[str, Any]:
    """A frozen config (nested dataclasses, tuples) as JSON-ready dicts and lists."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type, d: dict[str, Any]) -> Any:
    """Inverse of :func:`to_dict`: nested dataclasses rebuilt, lists turned back into tuples;
    unknown keys are an error (a config written by a different version is not guessed at)."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {unknown}")
    kwargs = {}
    for name, value in d.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = from_dict(hint, value)
        elif isinstance(value, list):
            value = _tuples(value)
        elif isinstance(value, dict):
            value = {k: _tuples(v) if isinstance(v, list) else v for k, v in value.items()}
        kwargs[name] = value
    return cls(**kwargs)


def _tuples(x: Any) -> Any:
    return tuple(_tuples(v) for v in x) if isinstance(x, list) else x
