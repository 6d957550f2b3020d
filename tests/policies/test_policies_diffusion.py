"""The DDPM/DDIM schedule against closed-form facts."""

import math

import pytest
import torch

from tacbench.policies.diffusion import (
    add_noise,
    cosine_alphas_cumprod,
    ddim_sample,
    ddim_step,
    ddim_timesteps,
    target,
)


def test_alphas_cumprod_is_decreasing_in_unit_interval():
    abar = cosine_alphas_cumprod(100)
    assert abar.shape == (100,)
    assert torch.all(abar[1:] < abar[:-1])
    assert 0 < float(abar[-1]) < 1e-3 and 0.99 < float(abar[0]) < 1


def test_add_noise_matches_closed_form():
    abar = cosine_alphas_cumprod(50)
    x0, eps = torch.ones(2, 3), torch.full((2, 3), 2.0)
    t = torch.tensor([0, 49])
    x = add_noise(abar, x0, eps, t)
    for i in range(2):
        a = float(abar[t[i]])
        assert torch.allclose(x[i], torch.full((3,), math.sqrt(a) + 2 * math.sqrt(1 - a)), atol=1e-6)


def test_ddim_timesteps_descend_to_zero():
    assert ddim_timesteps(100, 10) == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
    assert ddim_timesteps(100, 100)[-1] == 0


def _oracle(abar, x0):
    """The noise predictor that knows x0: eps = (x_t - sqrt(abar_t) x0) / sqrt(1 - abar_t)."""

    def predict(x, t):
        a = abar[t].to(x.dtype).view(-1, *([1] * (x.dim() - 1)))
        return (x - a.sqrt() * x0) / (1 - a).sqrt()

    return predict


def test_one_step_recovers_x0_when_noise_is_known():
    abar = cosine_alphas_cumprod(100)
    x0, eps = torch.rand(4, 8, 7) * 2 - 1, torch.randn(4, 8, 7)
    x = add_noise(abar, x0, eps, torch.full((4,), 60))
    out = ddim_step(abar, x, eps, 60, -1)
    assert torch.allclose(out, x0, atol=1e-5)


def test_ddim_with_oracle_recovers_x0_from_any_noise():
    abar = cosine_alphas_cumprod(100)
    x0 = torch.rand(3, 8, 7) * 2 - 1
    out = ddim_sample(abar, _oracle(abar, x0), torch.randn(3, 8, 7), 10)
    assert torch.allclose(out, x0, atol=1e-4)


def test_ddim_eta0_is_deterministic_and_eta1_is_not():
    abar = cosine_alphas_cumprod(100)
    model = lambda x, t: 0.3 * x
    noise = torch.randn(2, 8, 7)
    a = ddim_sample(abar, model, noise.clone(), 10, eta=0.0, generator=torch.Generator().manual_seed(1))
    b = ddim_sample(abar, model, noise.clone(), 10, eta=0.0, generator=torch.Generator().manual_seed(2))
    assert torch.equal(a, b)
    c = ddim_sample(abar, model, noise.clone(), 10, eta=1.0, generator=torch.Generator().manual_seed(1))
    d = ddim_sample(abar, model, noise.clone(), 10, eta=1.0, generator=torch.Generator().manual_seed(2))
    assert not torch.allclose(c, d)


def test_sample_prediction_oracle_recovers_x0_and_matches_epsilon_path():
    abar = cosine_alphas_cumprod(100)
    x0 = torch.rand(3, 8, 7) * 2 - 1
    noise = torch.randn(3, 8, 7)
    by_sample = ddim_sample(abar, lambda x, t: x0, noise.clone(), 10, prediction="sample")
    by_eps = ddim_sample(abar, _oracle(abar, x0), noise.clone(), 10)
    assert torch.allclose(by_sample, x0, atol=1e-5)
    assert torch.allclose(by_sample, by_eps, atol=1e-4)


def test_sample_prediction_clip_bounds_the_clean_estimate():
    abar = cosine_alphas_cumprod(100)
    out = ddim_sample(abar, lambda x, t: torch.full_like(x, 5.0), torch.randn(2, 8, 7), 10, clip=True,
                      prediction="sample")
    assert torch.allclose(out, torch.ones(2, 8, 7), atol=1e-5)


def test_target_and_unknown_prediction():
    x0, eps = torch.zeros(2), torch.ones(2)
    assert torch.equal(target("epsilon", x0, eps), eps) and torch.equal(target("sample", x0, eps), x0)
    with pytest.raises(ValueError, match="prediction"):
        target("v", x0, eps)
    with pytest.raises(ValueError, match="prediction"):
        ddim_step(cosine_alphas_cumprod(10), x0, eps, 5, 0, prediction="v")
