"""Denoising networks over an action chunk: a 1-D temporal UNet with FiLM conditioning (the
Diffusion Policy head) and a transformer denoiser. Both map noisy actions (B, Ta, A), diffusion
steps (B,) and conditioning to the predicted noise or clean chunk (B, Ta, A)."""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn

from tacbench._torch import dense
from tacbench.policies.encoders import group_norm


class StepEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion step followed by an MLP: (B,) -> (B, dim)."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.Mish(), nn.Linear(4 * dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
        arg = t.float()[:, None] * freqs[None]
        return self.mlp(torch.cat([arg.sin(), arg.cos()], dim=-1))


class FiLMBlock(nn.Module):
    """Two temporal convs with a per-channel FiLM (scale, bias) from the conditioning vector."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int = 8):
        super().__init__()
        self.conv1 = nn.Sequential(nn.Conv1d(cin, cout, kernel, padding=kernel // 2), group_norm(cout, groups),
                                   nn.Mish())
        self.conv2 = nn.Sequential(nn.Conv1d(cout, cout, kernel, padding=kernel // 2), group_norm(cout, groups),
                                   nn.Mish())
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * cout))
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond)[..., None].chunk(2, dim=1)
        y = self.conv1(x) * (1 + scale) + bias
        return self.conv2(y) + self.skip(x)


class UNet1D(nn.Module):
    """Temporal UNet over the action chunk; ``forward(x (B, Ta, A), t (B,), cond (B, C))``.
    Ta must be divisible by 2**(len(down_dims) - 1)."""

    def __init__(self, action_dim: int, horizon: int, cond_dim: int, down_dims: tuple[int, ...],
                 kernel: int = 5, step_embed: int = 64):
        super().__init__()
        if horizon % 2 ** (len(down_dims) - 1):
            raise ValueError(f"action horizon {horizon} must be divisible by 2**{len(down_dims) - 1} "
                             f"for a UNet with down_dims={down_dims}")
        self.step = StepEmbedding(step_embed)
        c = step_embed + cond_dim
        dims = [action_dim, *down_dims]
        self.down = nn.ModuleList()
        for i, (a, b) in enumerate(itertools.pairwise(dims)):
            last = i == len(down_dims) - 1
            self.down.append(nn.ModuleList([FiLMBlock(a, b, c, kernel), FiLMBlock(b, b, c, kernel),
                                            nn.Identity() if last else nn.Conv1d(b, b, 3, 2, 1)]))
        self.mid = nn.ModuleList([FiLMBlock(down_dims[-1], down_dims[-1], c, kernel) for _ in range(2)])
        self.up = nn.ModuleList()
        rev = list(reversed(down_dims))
        for a, b in itertools.pairwise(rev):
            self.up.append(nn.ModuleList([nn.ConvTranspose1d(a, a, 4, 2, 1), FiLMBlock(a + b, b, c, kernel),
                                          FiLMBlock(b, b, c, kernel)]))
        self.final = nn.Sequential(nn.Conv1d(down_dims[0], down_dims[0], kernel, padding=kernel // 2),
                                   group_norm(down_dims[0], 8), nn.Mish(), nn.Conv1d(down_dims[0], action_dim, 1))

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        c = torch.cat([self.step(t), cond], dim=-1)
        h = dense(x.transpose(1, 2))
        skips = []
        for b1, b2, down in self.down:
            h = b2(b1(h, c), c)
            skips.append(h)
            h = down(h)
        for blk in self.mid:
            h = blk(h, c)
        skips.pop()  # the deepest level feeds the middle blocks directly
        for up, b1, b2 in self.up:
            h = up(h)
            h = b2(b1(torch.cat([h, skips.pop()], dim=1), c), c)
        return self.final(h).transpose(1, 2)


class TransformerDenoiser(nn.Module):
    """Diffusion transformer over the action chunk: action tokens (plus the step embedding)
    self-attend and cross-attend to conditioning tokens (B, N, d) (observation tokens and a
    step token)."""

    def __init__(self, action_dim: int, horizon: int, d: int, n_layers: int, n_heads: int):
        super().__init__()
        self.inp = nn.Linear(action_dim, d)
        self.pos = nn.Parameter(torch.randn(1, horizon, d) * 0.02)
        self.step = StepEmbedding(d)
        layer = nn.TransformerDecoderLayer(d, n_heads, 4 * d, dropout=0.0, batch_first=True, norm_first=True)
        self.blocks = nn.TransformerDecoder(layer, n_layers)
        self.norm = nn.LayerNorm(d)
        self.out = nn.Linear(d, action_dim)

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond_tokens: torch.Tensor) -> torch.Tensor:
        s = self.step(t)[:, None]
        h = self.inp(x) + self.pos + s
        memory = torch.cat([s, cond_tokens], dim=1)
        return self.out(self.norm(self.blocks(h, memory)))
