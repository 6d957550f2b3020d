"""The shared unimodal encoders f_v, f_tau, f_p, built from a FeatureSpec.

Every architecture uses :class:`ObsEncoder`; only what is done with its outputs differs. Keys are
grouped into modalities by the spec (``camera`` -> vision, ``tactile`` -> touch, ``state`` ->
proprio), never by task or key name.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from tacbench._torch import dense
from tacbench.data.features import Feature, FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.policies.config import EncoderConfig

SPEC_MODALITY = {"camera": "vision", "tactile": "touch", "state": "proprio"}


def group_norm(channels: int, groups: int) -> nn.GroupNorm:
    return nn.GroupNorm(math.gcd(groups, channels), channels)


class BasicBlock(nn.Module):
    """ResNet basic block (two 3x3 convs) with GroupNorm instead of BatchNorm: batch statistics
    are unreliable at small batch sizes and with EMA weights (the Diffusion Policy finding)."""

    def __init__(self, cin: int, cout: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = group_norm(cout, groups)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = group_norm(cout, groups)
        self.skip = (nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), group_norm(cout, groups))
                     if stride != 1 or cin != cout else nn.Identity())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.norm1(self.conv1(x)))
        return torch.relu(self.norm2(self.conv2(y)) + self.skip(x))


class ResNetEncoder(nn.Module):
    """ResNet-style image encoder: (N, C, H, W) in [0, 1] -> embedding (N, d) and, with
    ``token_grid`` g > 0, a token grid (N, g*g, d).

    Stage widths are ``base_channels * (1, 2, 4, 8)`` (64 = ResNet-18). Images of at least 96
    pixels a side get the ImageNet stem (7x7 stride 2 + max-pool); smaller ones (the CPU
    training resolutions) a 3x3 stride-2 stem, so 32x32 inputs end in a 2x2 feature map. (A
    stride-1 stem kept full-resolution maps in the first stage and made a smoke training step
    3.5x slower: 0.19 vs 0.05 s for the camera encoder at batch 128 on one CPU thread.)
    """

    def __init__(self, in_channels: int, image_hw: tuple[int, int], cfg: EncoderConfig, tokens: bool = True):
        super().__init__()
        c = cfg.base_channels
        if min(image_hw) >= 96:
            self.stem = nn.Sequential(nn.Conv2d(in_channels, c, 7, 2, 3, bias=False), group_norm(c, cfg.groups),
                                      nn.ReLU(), nn.MaxPool2d(3, 2, 1))
        else:
            self.stem = nn.Sequential(nn.Conv2d(in_channels, c, 3, 2, 1, bias=False), group_norm(c, cfg.groups),
                                      nn.ReLU())
        layers, cin = [], c
        for i, n in enumerate(cfg.blocks):
            cout = c * 2**i
            for j in range(n):
                layers.append(BasicBlock(cin, cout, 2 if (j == 0 and i > 0) else 1, cfg.groups))
                cin = cout
        self.stages = nn.Sequential(*layers)
        self.token_grid = cfg.token_grid if tokens else 0
        self.token_proj = nn.Conv2d(cin, cfg.d, 1) if self.token_grid else None
        self.proj = nn.Linear(cin, cfg.d) if embed_needed(tokens, cfg) else None

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        f = self.stages(self.stem(dense(x) * 2.0 - 1.0))
        emb = self.proj(f.mean(dim=(2, 3))) if self.proj is not None else None
        tokens = None
        if self.token_proj is not None:
            g = nn.functional.adaptive_avg_pool2d(f, self.token_grid)
            tokens = self.token_proj(g).flatten(2).transpose(1, 2)
        return emb, tokens


class MapEncoder(nn.Module):
    """Small conv encoder for pressure maps (N, 1, H, W) (e.g. FlexiTac 16x16 taxels) or
    C-channel maps (N, C, H, W) (e.g. force fields), normalised by the dataset statistics of the
    key (one scale and offset, or one per channel, stored as buffers)."""

    def __init__(self, in_channels: int, cfg: EncoderConfig, scale: Any = 1.0, offset: Any = 0.0,
                 tokens: bool = True):
        super().__init__()
        c = cfg.map_channels
        self.net = nn.Sequential(
            nn.Conv2d(in_channels, c, 3, 1, 1), group_norm(c, cfg.groups), nn.ReLU(),
            nn.Conv2d(c, 2 * c, 3, 2, 1), group_norm(2 * c, cfg.groups), nn.ReLU(),
            nn.Conv2d(2 * c, 2 * c, 3, 1, 1), group_norm(2 * c, cfg.groups), nn.ReLU(),
        )
        self.token_grid = cfg.token_grid if tokens else 0
        self.token_proj = nn.Conv2d(2 * c, cfg.d, 1) if self.token_grid else None
        self.proj = nn.Linear(2 * c, cfg.d) if embed_needed(tokens, cfg) else None
        # A scalar for one channel (the layout of every pressure-map checkpoint), (C, 1, 1) per channel.
        per_channel = np.ndim(scale) > 0
        shape = (-1, 1, 1) if per_channel else ()
        self.register_buffer("scale", torch.as_tensor(np.asarray(scale, np.float32)).reshape(shape))
        self.register_buffer("offset", torch.as_tensor(np.asarray(offset, np.float32)).reshape(shape))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        f = self.net(dense(x) * self.scale + self.offset)
        emb = self.proj(f.mean(dim=(2, 3))) if self.proj is not None else None
        tokens = None
        if self.token_proj is not None:
            tokens = self.token_proj(nn.functional.adaptive_avg_pool2d(f, self.token_grid)).flatten(2).transpose(1, 2)
        return emb, tokens


class VectorEncoder(nn.Module):
    """Two-layer MLP for a low-dimensional tactile vector (N, D) (e.g. ``tactile_mode="summary"``,
    normalised by the dataset like every vector): one embedding per frame, which is also the
    frame's single token."""

    def __init__(self, dim: int, cfg: EncoderConfig):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, cfg.d), nn.ReLU(), nn.Linear(cfg.d, cfg.d))
        self.proj = None  # the MLP's output is the embedding

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, None]:
        return self.net(x), None


def frame_tokens(feat: Feature, cfg: EncoderConfig) -> int:
    """Tokens one frame of ``feat`` gives: the token grid of an image or map, one for a vector."""
    return cfg.token_grid**2 if cfg.token_grid and feat.kind != "low_dim" else 1


def embed_needed(tokens: bool, cfg: EncoderConfig, embed: bool = True) -> bool:
    """Whether a frame encoder needs its pooled embedding: for the modality embedding, or as the
    one token per frame when there is no token grid."""
    return embed or (tokens and not cfg.token_grid)


def _map_affine(normalizer: Normalizer | None, key: str) -> tuple[Any, Any]:
    """The map's normalisation: one (scale, offset) for a one-channel map, per-channel arrays
    for a C-channel map (its statistics are per channel)."""
    if normalizer is None or key not in normalizer.stats:
        return 1.0, 0.0
    scale, offset = (np.asarray(v, np.float32).reshape(-1) for v in normalizer.scale_offset(key))
    if scale.size == 1:
        return float(scale[0]), float(offset[0])
    return scale, offset


def modality_keys(spec: FeatureSpec) -> dict[str, list[str]]:
    """{vision, touch, proprio: observation keys} from the spec's modality field."""
    out: dict[str, list[str]] = {m: [] for m in SPEC_MODALITY.values()}
    for key, feat in spec.obs.items():
        if feat.modality in SPEC_MODALITY:
            out[SPEC_MODALITY[feat.modality]].append(key)
    return out


class ObsEncoder(nn.Module):
    """All observation encoders of a policy.

    ``forward(obs)`` with ``obs = {key: (B, To, ...)}`` returns ``(emb, tokens)``:
    ``emb[m]`` (B, d) for each modality m in ``embed`` (vision, touch: per-frame encoder outputs
    of all keys and frames, concatenated and mixed by one linear layer; proprio: f_p, one linear
    layer on the concatenated state vectors of all frames), and ``tokens[m]`` (B, n_m, d) for
    each m in ``tokens``, with learned position embeddings (vision/touch: keys x frames x grid
    cells, or keys x frames when ``token_grid`` is 0; proprio: one token per frame). Only the
    outputs an architecture uses are built, so every parameter receives a gradient.
    """

    def __init__(self, spec: FeatureSpec, cfg: EncoderConfig, modalities: tuple[str, ...],
                 normalizer: Normalizer | None = None, embed: tuple[str, ...] | None = None,
                 tokens: tuple[str, ...] = ()):
        super().__init__()
        self.spec, self.cfg = spec, cfg
        to = spec.obs_horizon
        groups = modality_keys(spec)
        self.keys = {m: groups[m] for m in modalities if groups[m]}
        if not self.keys:
            raise ValueError(f"the feature spec has no observation keys for modalities {modalities}")
        self.embed = tuple(m for m in self.keys if embed is None or m in embed)
        self.token_mods = tuple(m for m in self.keys if m in tokens)
        self.nets = nn.ModuleDict()
        self.mix = nn.ModuleDict()
        self.pos = nn.ParameterDict()
        for m, keys in self.keys.items():
            if m == "proprio":
                dim = sum(spec.obs[k].shape[0] for k in keys)
                if m in self.embed:
                    self.mix[m] = nn.Linear(to * dim, cfg.d)
                if m in self.token_mods:
                    self.nets["proprio_tokens"] = nn.Linear(dim, cfg.d)
                    self.pos[m] = nn.Parameter(torch.randn(1, to, cfg.d) * 0.02)
                continue
            for k in keys:
                self.nets[k] = self._frame_encoder(spec.obs[k], cfg, normalizer, m in self.token_mods, m in self.embed)
            if m in self.embed:
                self.mix[m] = nn.Linear(len(keys) * to * cfg.d, cfg.d)
            if m in self.token_mods:
                n = sum(to * frame_tokens(spec.obs[k], cfg) for k in keys)
                self.pos[m] = nn.Parameter(torch.randn(1, n, cfg.d) * 0.02)

    @staticmethod
    def _frame_encoder(feat: Feature, cfg: EncoderConfig, normalizer: Normalizer | None, tokens: bool,
                       embed: bool) -> nn.Module:
        c = dataclasses.replace(cfg, token_grid=cfg.token_grid if tokens else 0)
        if feat.kind == "image":
            net = ResNetEncoder(feat.shape[0], tuple(feat.shape[1:]), c, tokens)
        elif feat.kind == "map":
            net = MapEncoder(feat.shape[0], c, *_map_affine(normalizer, feat.key), tokens=tokens)
        elif feat.kind == "low_dim":
            return VectorEncoder(feat.shape[0], cfg)
        else:
            raise ValueError(f"no encoder for {feat.key!r} of kind {feat.kind!r} in modality {feat.modality!r}")
        if not embed_needed(tokens, cfg, embed):
            net.proj = None
        return net

    @property
    def modalities(self) -> tuple[str, ...]:
        return tuple(self.keys)

    def forward(self, obs: Mapping[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        emb: dict[str, torch.Tensor] = {}
        tokens: dict[str, torch.Tensor] = {}
        for m, keys in self.keys.items():
            if m == "proprio":
                x = torch.cat([obs[k] for k in keys], dim=-1)  # (B, To, D)
                if m in self.embed:
                    emb[m] = self.mix[m](x.flatten(1))
                if m in self.token_mods:
                    tokens[m] = self.nets["proprio_tokens"](x) + self.pos[m]
                continue
            frame_emb, frame_tok = [], []
            for k in keys:
                x = obs[k]
                b, to = x.shape[:2]
                e, t = self.nets[k](x.flatten(0, 1))
                if m in self.embed:
                    frame_emb.append(e.view(b, to, -1))
                if m in self.token_mods:
                    t = e[:, None] if t is None else t
                    frame_tok.append(t.reshape(b, -1, t.shape[-1]))
            if m in self.embed:
                emb[m] = self.mix[m](torch.cat(frame_emb, dim=1).flatten(1))
            if m in self.token_mods:
                tokens[m] = torch.cat(frame_tok, dim=1) + self.pos[m]
        return emb, tokens
