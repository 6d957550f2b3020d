"""The four fusion architectures of section 3.2 (the registry's built-in entries).

All are diffusion policies over a normalised action chunk (B, Ta, A): the same encoders
(:class:`ObsEncoder`), loss (denoising MSE on the noise or the clean chunk), DDPM training schedule and DDIM sampling
(:class:`DiffusionPolicy`); they differ only in how modalities are fused and in the denoiser.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from tacbench.data.features import FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.policies.config import PolicyConfig
from tacbench.policies.diffusion import add_noise, cosine_alphas_cumprod, ddim_sample, target
from tacbench.policies.encoders import ObsEncoder
from tacbench.policies.heads import TransformerDenoiser, UNet1D
from tacbench.policies.registry import register_policy


class DiffusionPolicy(nn.Module):
    """Base class: subclasses define ``condition(obs)`` and ``denoise(x, t, cond)``.

    ``obs`` is ``{key: (B, To, ...)}`` as served by WindowDataset (images in [0, 1], vectors
    normalised); actions are normalised (B, Ta, A).
    """

    policy_name = ""
    embed: tuple[str, ...] | None = None  # modalities whose pooled embedding is used (None: all)
    tokens: tuple[str, ...] = ()  # modalities whose token sequences are used

    def __init__(self, spec: FeatureSpec, cfg: PolicyConfig, normalizer: Normalizer | None = None):
        super().__init__()
        cfg.check()
        if spec.action is None:
            raise ValueError("the feature spec has no action feature")
        self.spec, self.cfg = spec, cfg
        self.action_dim, self.horizon = spec.action.shape[0], spec.action_horizon
        self.encoder = ObsEncoder(spec, cfg.encoder, cfg.modalities, normalizer, self.embed, self.tokens)
        self.register_buffer("abar", cosine_alphas_cumprod(cfg.train_steps), persistent=False)
        # Action dimensions that are constant in the data (e.g. roll and pitch of a top-down
        # task) are not diffusion targets: the normaliser decodes them to their constant, so
        # they get no weight in the loss and no capacity is spent on them.
        weight = torch.ones(self.action_dim)
        if normalizer is not None and "action" in normalizer.stats:
            weight = torch.as_tensor(~normalizer.constant("action")[0], dtype=torch.float32)
            if not weight.any():
                raise ValueError("every action dimension is constant in the data: nothing to learn")
        self.register_buffer("action_weight", weight, persistent=False)

    @property
    def modalities(self) -> tuple[str, ...]:
        return self.encoder.modalities

    def condition(self, obs: Mapping[str, torch.Tensor]) -> Any:
        raise NotImplementedError

    def denoise(self, x: torch.Tensor, t: torch.Tensor, cond: Any) -> torch.Tensor:
        raise NotImplementedError

    def loss(self, batch: Mapping[str, Any], generator: torch.Generator | None = None,
             shard: tuple[int, int] = (0, 1)) -> torch.Tensor:
        """Denoising MSE (against the noise or the clean chunk, ``cfg.prediction``) at uniformly
        drawn diffusion steps, over the action dimensions that vary in the data
        (``action_weight``).

        ``shard = (rank, world)``: ``batch`` is slice ``rank`` of a global batch split in
        ``world`` equal parts (data-parallel training); the noise and diffusion steps are drawn
        for the global batch and sliced, so every rank draws the same numbers and the averaged
        gradient equals the one-process gradient of the global batch."""
        a = batch["action"]
        rank, world = shard
        b = a.shape[0]
        noise = torch.randn((b * world, *a.shape[1:]), generator=generator, device=a.device, dtype=a.dtype)
        t = torch.randint(0, self.cfg.train_steps, (b * world,), generator=generator, device=a.device)
        noise, t = noise[rank * b : (rank + 1) * b], t[rank * b : (rank + 1) * b]
        pred = self.denoise(add_noise(self.abar, a, noise, t), t, self.condition(batch["obs"]))
        w = self.action_weight
        return ((pred - target(self.cfg.prediction, a, noise)).square() * w).mean() * (w.numel() / w.sum())

    @torch.no_grad()
    def sample(self, obs: Mapping[str, torch.Tensor], generator: torch.Generator | None = None,
               noise: torch.Tensor | None = None) -> torch.Tensor:
        """DDIM sample of a normalised action chunk (B, Ta, A) (``cfg.infer_steps`` steps)."""
        cond = self.condition(obs)
        b = next(iter(obs.values())).shape[0]
        if noise is None:
            dev = generator.device if generator is not None else self.abar.device
            noise = torch.randn((b, self.horizon, self.action_dim), generator=generator, device=dev)
        return self.sample_from(cond, noise, generator)

    @torch.no_grad()
    def sample_from(self, cond: Any, noise: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """DDIM sample from the noise (B, Ta, A) given an already computed ``condition``."""
        return ddim_sample(self.abar, lambda x_, t_: self.denoise(x_, t_, cond), noise.to(self.abar.device),
                           self.cfg.infer_steps, self.cfg.eta, self.cfg.clip_sample, generator, self.cfg.prediction)

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]


@dataclass(frozen=True)
class EarlyFusionConfig(PolicyConfig):
    """Early fusion: no fields beyond the shared ones."""


@register_policy("early_fusion", EarlyFusionConfig)
class EarlyFusionPolicy(DiffusionPolicy):
    """Early fusion: z = [e_v || e_tau || e_p] conditions a 1-D temporal UNet through FiLM."""

    def __init__(self, spec: FeatureSpec, cfg: EarlyFusionConfig, normalizer: Normalizer | None = None):
        super().__init__(spec, cfg, normalizer)
        self.head = UNet1D(self.action_dim, self.horizon, len(self.modalities) * cfg.encoder.d, cfg.down_dims,
                           cfg.kernel_size, cfg.step_embed)

    def condition(self, obs):
        emb, _ = self.encoder(obs)
        return torch.cat([emb[m] for m in self.modalities], dim=-1)

    def denoise(self, x, t, cond):
        return self.head(x, t, cond)


@dataclass(frozen=True)
class TransformerConfig(PolicyConfig):
    """Diffusion transformer: no fields beyond the shared ones (``n_layers``, ``n_heads``)."""


@register_policy("transformer", TransformerConfig)
class TransformerPolicy(DiffusionPolicy):
    """Diffusion transformer over the action chunk, cross-attending to all observation tokens."""

    embed = ()
    tokens = ("vision", "touch", "proprio")

    def __init__(self, spec: FeatureSpec, cfg: TransformerConfig, normalizer: Normalizer | None = None):
        super().__init__(spec, cfg, normalizer)
        self.head = TransformerDenoiser(self.action_dim, self.horizon, cfg.encoder.d, cfg.n_layers, cfg.n_heads)

    def condition(self, obs):
        _, tok = self.encoder(obs)
        return torch.cat([tok[m] for m in self.modalities], dim=1)

    def denoise(self, x, t, cond):
        return self.head(x, t, cond)


@dataclass(frozen=True)
class CPConfig(PolicyConfig):
    """Attributes:
        router_hidden: hidden width of the router MLP.
        freeze_experts: train only the router (experts and encoders frozen), e.g. after adding
            a modality to experts trained before.
    """

    router_hidden: int = 128
    freeze_experts: bool = False


@register_policy("cp", CPConfig)
class CompositionalPolicy(DiffusionPolicy):
    """Compositional policy: one UNet diffusion expert per modality, denoiser outputs (noise or clean chunk) mixed by
    a learned router's softmax weights."""

    def __init__(self, spec: FeatureSpec, cfg: CPConfig, normalizer: Normalizer | None = None):
        super().__init__(spec, cfg, normalizer)
        d = cfg.encoder.d
        # Each expert sees its own modality plus proprioception; proprio alone is an expert only
        # when it is the only modality.
        self.expert_mods = tuple(m for m in self.modalities if m != "proprio") or ("proprio",)
        self.with_proprio = "proprio" in self.modalities and self.expert_mods != ("proprio",)
        cond_dim = d * (2 if self.with_proprio else 1)
        self.experts = nn.ModuleDict({m: UNet1D(self.action_dim, self.horizon, cond_dim, cfg.down_dims,
                                                cfg.kernel_size, cfg.step_embed) for m in self.expert_mods})
        self.router = nn.Sequential(nn.Linear(len(self.modalities) * d, cfg.router_hidden), nn.Mish(),
                                    nn.Linear(cfg.router_hidden, len(self.expert_mods)))
        if cfg.freeze_experts:
            self.encoder.requires_grad_(False)
            self.experts.requires_grad_(False)

    def condition(self, obs):
        emb, _ = self.encoder(obs)
        weights = torch.softmax(self.router(torch.cat([emb[m] for m in self.modalities], dim=-1)), dim=-1)
        conds = {m: torch.cat([emb[m], emb["proprio"]], dim=-1) if self.with_proprio else emb[m]
                 for m in self.expert_mods}
        return conds, weights

    def router_weights(self, obs) -> torch.Tensor:
        """(B, n_experts) softmax weights, experts in ``expert_mods`` order."""
        return self.condition(obs)[1]

    def denoise(self, x, t, cond):
        conds, w = cond
        return sum(w[:, i, None, None] * self.experts[m](x, t, conds[m]) for i, m in enumerate(self.expert_mods))


@dataclass(frozen=True)
class CMAConfig(PolicyConfig):
    """Attributes:
        gate_every: S, cross-modal attention gates after every S-th stream layer.
        gates: False removes the gates (the streams never exchange information).
    """

    gate_every: int = 2
    gates: bool = True


class CrossAttention(nn.Module):
    """Pre-norm residual cross-attention: queries from one stream, keys/values from another."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.nq, self.nkv = nn.LayerNorm(d), nn.LayerNorm(d)
        self.attn = nn.MultiheadAttention(d, heads, batch_first=True)

    def forward(self, q: torch.Tensor, kv: torch.Tensor) -> torch.Tensor:
        k = self.nkv(kv)
        return q + self.attn(self.nq(q), k, k, need_weights=False)[0]


@register_policy("cma", CMAConfig)
class CrossModalAttentionPolicy(DiffusionPolicy):
    """Cross-modal attention mixture of transformers: a transformer stream per modality, gates
    every S-th layer in both directions, pooled streams + e_p into a UNet policy head."""

    embed = ("proprio",)
    tokens = ("vision", "touch")

    def __init__(self, spec: FeatureSpec, cfg: CMAConfig, normalizer: Normalizer | None = None):
        super().__init__(spec, cfg, normalizer)
        if cfg.gate_every < 1:
            raise ValueError(f"gate_every must be >= 1, got {cfg.gate_every}")
        d = cfg.encoder.d
        self.streams = tuple(m for m in self.modalities if m != "proprio")
        if not self.streams:
            raise ValueError("cma needs vision and/or touch: proprio alone has no token stream")

        def layer():
            return nn.TransformerEncoderLayer(d, cfg.n_heads, 4 * d, dropout=0.0, batch_first=True, norm_first=True)

        self.layers = nn.ModuleList([nn.ModuleDict({m: layer() for m in self.streams}) for _ in range(cfg.n_layers)])
        gated = cfg.gates and len(self.streams) == 2
        self.gate_layers = tuple(i for i in range(cfg.n_layers) if gated and (i + 1) % cfg.gate_every == 0)
        self.gates = nn.ModuleDict({str(i): nn.ModuleDict({m: CrossAttention(d, cfg.n_heads) for m in self.streams})
                                    for i in self.gate_layers})
        self.pool_norm = nn.ModuleDict({m: nn.LayerNorm(d) for m in self.streams})
        n = len(self.streams) + ("proprio" in self.modalities)
        self.head = UNet1D(self.action_dim, self.horizon, n * d, cfg.down_dims, cfg.kernel_size, cfg.step_embed)

    def stream_features(self, obs) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """(pooled {stream: (B, d)}, encoder embeddings)."""
        emb, x = self.encoder(obs)
        x = dict(x)
        for i, blocks in enumerate(self.layers):
            x = {m: blocks[m](x[m]) for m in self.streams}
            if str(i) in self.gates:
                a, b = self.streams
                g = self.gates[str(i)]
                x = {a: g[a](x[a], x[b]), b: g[b](x[b], x[a])}
        return {m: self.pool_norm[m](x[m]).mean(dim=1) for m in self.streams}, emb

    def condition(self, obs):
        pooled, emb = self.stream_features(obs)
        parts = [pooled[m] for m in self.streams] + ([emb["proprio"]] if "proprio" in emb else [])
        return torch.cat(parts, dim=-1)

    def denoise(self, x, t, cond):
        return self.head(x, t, cond)
