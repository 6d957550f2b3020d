"""Action decoding: constant dimensions decode to their constant, the gripper is binary with
hysteresis, and constant dimensions are no diffusion target (issue: learned policies that
succeed, defects 1 and 2)."""

import numpy as np
import pytest
import torch
from conftest import tiny_config, tiny_spec
from test_policies_runner import _env_frames

from tacbench.data.stats import Normalizer
from tacbench.policies import make_policy
from tacbench.policies.runner import PolicyRunner, RunnerConfig, binary_with_hysteresis

# roll and pitch (dims 3, 4) constant, as in every stack_cube demonstration; dim 6 the gripper
STATS = {"action": {"min": [-1, -1, -1, 0, 1e-15, -0.3, -1], "max": [1, 1, 1, 0, 1e-15, 0.3, 1],
                    "mean": [0, 0, 0, 0, 1e-15, 0, 0], "std": [0.5, 0.5, 0.5, 0, 0, 0.1, 1], "count": 10}}


@pytest.mark.parametrize("mode", ["minmax", "meanstd"])
def test_a_constant_dimension_decodes_to_its_constant_for_any_output(mode):
    norm = Normalizer(STATS, mode=mode)
    mask, value = norm.constant("action")
    assert mask.tolist() == [False, False, False, True, True, False, False]
    rng = np.random.default_rng(0)
    y = rng.normal(0, 5, (100, 7)).astype(np.float32)  # far outside anything trained
    for out in (norm.unnormalize("action", y), norm.unnormalize("action", torch.from_numpy(y)).numpy()):
        assert np.all(out[:, 3] == 0.0) and np.allclose(out[:, 4], 1e-15)
        assert np.std(out[:, 0]) > 1  # varying dimensions still follow the network
    x = rng.normal(0, 1, (5, 7)).astype(np.float32)
    x[:, 3], x[:, 4] = 0.0, 1e-15
    np.testing.assert_allclose(norm.unnormalize("action", norm.normalize("action", x)), x, rtol=1e-5, atol=1e-5)
    assert np.allclose(norm.normalize("action", x)[:, 3:5], 0.0)


def test_constant_dimensions_are_not_diffusion_targets():
    spec = tiny_spec()
    pol = make_policy("early_fusion", spec, tiny_config("early_fusion"), Normalizer(STATS))
    assert pol.action_weight.tolist() == [1, 1, 1, 0, 0, 1, 1]
    batch = {"obs": {k: torch.rand((2, spec.obs_horizon, *f.shape)) for k, f in spec.obs.items()},
             "action": torch.rand((2, spec.action_horizon, 7))}
    pol.zero_grad()
    pol.loss(batch, generator=torch.Generator().manual_seed(0)).backward()
    # the final 1x1 conv's output channels 3 and 4 produce only the constant dimensions
    w = pol.head.final[-1].weight.grad
    assert float(w[3:5].abs().max()) == 0.0 and float(w[[0, 1, 2, 5, 6]].abs().max()) > 0
    with pytest.raises(ValueError, match="every action dimension is constant"):
        make_policy("early_fusion", spec, tiny_config("early_fusion"),
                    Normalizer({"action": {**STATS["action"], "min": [0] * 7, "max": [0] * 7}}))


def test_gripper_decode_is_binary_with_hysteresis():
    v = np.array([0.9, 0.2, -0.4, 0.3, -0.6, -0.1, 0.45, 0.55, -0.2])
    out, state = binary_with_hysteresis(v, None, -1.0, 1.0, 0.5)
    assert out.tolist() == [1, 1, 1, 1, -1, -1, -1, 1, 1] and state is True
    out, _ = binary_with_hysteresis(v, None, -1.0, 1.0, 0.0)  # a plain threshold at the midpoint
    assert out.tolist() == [1, 1, -1, 1, -1, -1, 1, 1, -1]
    out, _ = binary_with_hysteresis(np.array([0.4, 0.6]), None, 0.0, 1.0, 0.5)  # data in {0, 1}
    assert out.tolist() == [0, 0]
    with pytest.raises(ValueError, match="gripper_margin"):
        binary_with_hysteresis(v, None, -1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="gripper_margin"):
        RunnerConfig(gripper_margin=1.0)


def test_runner_actions_hold_constants_and_a_binary_gripper(tiny_store, tmp_path):
    """The tiny store's actions: dims 3-5 are 0 throughout, the gripper is 0 then 1."""
    from tacbench.policies.train import TrainConfig, run

    cfg = TrainConfig(policy="transformer", policy_cfg=tiny_config("transformer"), data=str(tiny_store),
                      out=str(tmp_path / "r"), steps=2, batch_size=8, action_horizon=8, progress=False)
    runner = PolicyRunner.from_run(run(cfg)["run"], RunnerConfig(n_action_steps=2, seed=0))
    acts = np.array([runner.act(f) for f in _env_frames(tiny_store)[:12]])
    assert np.all(acts[:, 3:6] == 0.0)
    assert set(np.unique(acts[:, 6]).tolist()) <= {0.0, 1.0}
    with pytest.raises(ValueError, match="gripper_dim"):
        PolicyRunner.from_run(cfg.out, RunnerConfig(n_action_steps=2, gripper_dim=7))
