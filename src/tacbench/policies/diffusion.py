"""DDPM noise schedule for training and DDIM sampling (Ho et al. 2020; Song et al. 2021).

The squared-cosine schedule (Nichol & Dhariwal 2021) with ``T`` training steps. Shapes: ``x``
is (B, ...) and ``t`` (B,) integer steps in [0, T).

The denoiser predicts either the noise (``epsilon``, Ho et al.) or the clean sample
(``sample``, x0): :data:`PREDICTIONS`. The two are the same model reparameterised, but not the
same under a small training budget: with identical features, network and 4000 steps on a
100-demonstration stack_cube store, an MLP denoiser succeeded 16/20 closed loop predicting x0
and 0/20 predicting the noise (benchmarks/RESULTS.md, "Why the policies failed"). Errors in a
predicted noise are amplified in the implied x0 at the high-noise steps
DDIM starts from (an error e in the noise is an error e * sqrt((1 - abar_t) / abar_t) in x0),
which the clip to [-1, 1] then saturates.
"""

from __future__ import annotations

import math

import torch

PREDICTIONS = ("epsilon", "sample")


def cosine_alphas_cumprod(steps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """abar_t for t = 0..T-1 (float64), from betas_t = 1 - f(t+1)/f(t) clipped at ``max_beta``."""
    f = torch.cos((torch.arange(steps + 1, dtype=torch.float64) / steps + s) / (1 + s) * math.pi / 2) ** 2
    betas = (1 - f[1:] / f[:-1]).clamp(max=max_beta)
    return torch.cumprod(1 - betas, dim=0)


def add_noise(abar: torch.Tensor, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """q(x_t | x_0) sample: sqrt(abar_t) x0 + sqrt(1 - abar_t) noise."""
    a = abar.to(x0.device)[t].to(x0.dtype).view(-1, *([1] * (x0.dim() - 1)))
    return a.sqrt() * x0 + (1 - a).sqrt() * noise


def ddim_timesteps(train_steps: int, infer_steps: int) -> list[int]:
    """Descending training steps visited by DDIM, evenly spaced, ending at 0."""
    stride = train_steps // infer_steps
    return [i * stride for i in reversed(range(infer_steps))]


def target(prediction: str, x0: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """The training target of a denoiser predicting ``prediction``."""
    if prediction not in PREDICTIONS:
        raise ValueError(f"prediction must be one of {PREDICTIONS}, got {prediction!r}")
    return noise if prediction == "epsilon" else x0


def ddim_step(abar: torch.Tensor, x: torch.Tensor, out: torch.Tensor, t: int, t_prev: int, eta: float = 0.0,
              clip: bool = False, generator: torch.Generator | None = None,
              prediction: str = "epsilon") -> torch.Tensor:
    """One DDIM update x_t -> x_{t_prev} given the denoiser output ``out`` (the noise or the
    clean sample, per ``prediction``); ``t_prev < 0`` means the clean sample (abar = 1)."""
    a_t = float(abar[t])
    a_p = float(abar[t_prev]) if t_prev >= 0 else 1.0
    if prediction == "epsilon":
        eps = out
        x0 = (x - math.sqrt(1 - a_t) * eps) / math.sqrt(a_t)
    elif prediction == "sample":
        x0 = out
        eps = (x - math.sqrt(a_t) * x0) / math.sqrt(1 - a_t)
    else:
        raise ValueError(f"prediction must be one of {PREDICTIONS}, got {prediction!r}")
    if clip:
        x0 = x0.clamp(-1, 1)
        eps = (x - math.sqrt(a_t) * x0) / math.sqrt(1 - a_t)
    sigma = eta * math.sqrt((1 - a_p) / (1 - a_t) * (1 - a_t / a_p))
    out = math.sqrt(a_p) * x0 + math.sqrt(max(1 - a_p - sigma**2, 0.0)) * eps
    if sigma > 0:
        out = out + sigma * torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
    return out


def ddim_sample(abar: torch.Tensor, denoise, x: torch.Tensor, infer_steps: int, eta: float = 0.0,
                clip: bool = False, generator: torch.Generator | None = None,
                prediction: str = "epsilon") -> torch.Tensor:
    """Run DDIM from the noise ``x`` (B, ...); ``denoise(x, t)`` with t (B,) long returns the
    noise or the clean sample, per ``prediction``."""
    ts = ddim_timesteps(len(abar), infer_steps)
    for i, t in enumerate(ts):
        t_prev = ts[i + 1] if i + 1 < len(ts) else -1
        out = denoise(x, torch.full((x.shape[0],), t, dtype=torch.long, device=x.device))
        x = ddim_step(abar, x, out, t, t_prev, eta, clip, generator, prediction)
    return x
