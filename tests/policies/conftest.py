"""Shared fixtures of the policy tests: a tiny feature spec, batches and a synthetic store."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

HAVE_TORCH = importlib.util.find_spec("torch") is not None


class _NeedsTorch(pytest.Module):
    def collect(self):
        pytest.skip(f"{self.path.name} needs torch: pip install 'tacbench[train]'")


def pytest_pycollect_makemodule(module_path, parent):
    """Without torch every test module here is reported as skipped (not silently left out)."""
    if not HAVE_TORCH:
        return _NeedsTorch.from_parent(parent, path=module_path)
    return None


@pytest.fixture(autouse=True)
def _one_torch_thread():
    import torch

    torch.set_num_threads(1)


def tiny_spec(to: int = 2, ta: int = 8):
    """rgb (3, 16, 16), optical tactile (3, 12, 16), pressure map (1, 16, 16), proprio (5,)."""
    from tacbench.data.features import Feature, FeatureSpec

    obs = {
        "rgb": Feature("rgb", (3, 16, 16), "float32", "image", "camera"),
        "tactile_left": Feature("tactile_left", (3, 12, 16), "float32", "image", "tactile"),
        "tactile_right": Feature("tactile_right", (1, 16, 16), "float32", "map", "tactile"),
        "proprio": Feature("proprio", (5,), "float32", "low_dim", "state"),
    }
    return FeatureSpec(obs=obs, action=Feature("action", (7,), "float32", "low_dim", "action"),
                       obs_horizon=to, action_horizon=ta, action_offset=1 - to, fps=20.0)


def tiny_batch(spec, b: int = 3, seed: int = 0):
    import torch

    g = torch.Generator().manual_seed(seed)
    obs = {k: torch.rand((b, spec.obs_horizon, *f.shape), generator=g) for k, f in spec.obs.items()}
    action = torch.rand((b, spec.action_horizon, spec.action.shape[0]), generator=g) * 2 - 1
    return {"obs": obs, "action": action}


def tiny_config(name: str, **overrides):
    """The architecture's config at a test size (d=16, 1/16-width ResNet, 2 layers)."""
    import dataclasses

    from tacbench.policies import get_policy
    from tacbench.policies.config import EncoderConfig

    enc = EncoderConfig(d=16, base_channels=4, blocks=(1, 1), groups=4, token_grid=2, map_channels=4)
    cfg = get_policy(name).config_cls(encoder=enc, down_dims=(16, 32), n_layers=2, n_heads=2, step_embed=16,
                                      train_steps=20, infer_steps=4)
    return dataclasses.replace(cfg, **overrides)


def write_store(root, n_episodes: int = 3, length: int = 24, seed: int = 0):
    """A small episode store through the store API: rgb (16, 16, 3) uint8, tactile_left
    (12, 16, 3) uint8, tactile_right (16, 16) float32 pressure, proprio (5,), action (7,).
    The action is a smooth function of proprio (learnable)."""
    from tacbench.data.store import EpisodeStore

    rng = np.random.default_rng(seed)
    feats = {
        "rgb": {"shape": [16, 16, 3], "dtype": "uint8", "source": "observation"},
        "proprio": {"shape": [5], "dtype": "float32", "source": "observation"},
        "tactile_left": {"shape": [12, 16, 3], "dtype": "uint8", "source": "observation"},
        "tactile_right": {"shape": [16, 16], "dtype": "float32", "source": "observation"},
        "action": {"shape": [7], "dtype": "float32", "source": "action"},
        "reward": {"shape": [], "dtype": "float32", "source": "reward"},
        "success": {"shape": [], "dtype": "bool", "source": "success"},
    }
    meta = {"task": "synthetic", "sensor": "mixed", "features": feats, "fps": 20.0, "base_seed": 0,
            "env_config": {}, "stop_on_success": True, "expert": "none", "tacbench_version": "test"}
    store = EpisodeStore.create_or_open(root, meta)
    for e in range(n_episodes):
        t = np.arange(length, dtype=np.float32)
        phase = rng.uniform(0, 2 * np.pi)
        proprio = np.stack([np.sin(0.2 * t + phase), np.cos(0.2 * t + phase), t / length,
                            np.full(length, e, np.float32), np.zeros(length, np.float32)], 1).astype(np.float32)
        action = np.zeros((length, 7), np.float32)
        action[:, :3] = 0.5 * proprio[:, :3]
        action[:, 6] = (t > length / 2).astype(np.float32)
        arrays = {
            "rgb": rng.integers(0, 256, (length, 16, 16, 3), dtype=np.uint8),
            "proprio": proprio,
            "tactile_left": rng.integers(0, 256, (length, 12, 16, 3), dtype=np.uint8),
            "tactile_right": (rng.random((length, 16, 16)) * 5).astype(np.float32),
            "action": action,
            "reward": np.zeros(length, np.float32),
            "success": t == length - 1,
        }
        store.commit(e, arrays, {"attempt": e, "seed": e, "success": True, "success_ever": True})
    store.write_index({"target_episodes": n_episodes})
    return root


@pytest.fixture(scope="session")
def tiny_store(tmp_path_factory):
    pytest.importorskip("zarr")  # the episode store (the `data` extra)
    return write_store(tmp_path_factory.mktemp("policy_store") / "ds")
