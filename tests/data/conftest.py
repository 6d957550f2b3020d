"""Shared fixtures of the data-layer tests: small stores, collected once per session."""

from __future__ import annotations

import numpy as np
import pytest

from tacbench.data import CollectConfig, collect
from tacbench.data.store import EpisodeStore

# The store needs zarr v3 (the `data` extra): without it each test module skips itself
# (pytest.importorskip at its top), so the skips show in the summary.

# Physics only (no camera): an expert episode takes about 0.1 s.
NO_RGB = (("observe_rgb", False),)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


@pytest.fixture(scope="session")
def rgb_store(tmp_path_factory):
    """Two expert episodes with a 64x64 camera, collected by two workers."""
    out = tmp_path_factory.mktemp("rgb") / "ds"
    summary = collect(CollectConfig(episodes=2, workers=2, out=str(out), progress=False,
                                    env_options=(("camera_size", (64, 64)),)))
    assert summary["target_met"]
    return out


@pytest.fixture(scope="session")
def lowdim_reference(tmp_path_factory):
    """Five expert episodes without camera, one worker: the reference for determinism/resume."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    collect(CollectConfig(episodes=5, workers=1, out=str(out), progress=False, env_options=NO_RGB))
    return out


def synthetic_store(root, lengths, sensor="gelsight_mini", success=None, seed=0):
    """A store written through the store API with tactile-shaped arrays: rgb (8, 8, 3) uint8,
    proprio (4,), tactile_left optical (6, 8, 3) uint8, tactile_right pressure (4, 4) float32.
    Frame t of episode e has proprio = [e, t, 0, 0] and action[0] = 100 e + t."""
    rng = np.random.default_rng(seed)
    feats = {
        "rgb": {"shape": [8, 8, 3], "dtype": "uint8", "source": "observation"},
        "proprio": {"shape": [4], "dtype": "float32", "source": "observation"},
        "tactile_left": {"shape": [6, 8, 3], "dtype": "uint8", "source": "observation"},
        "tactile_right": {"shape": [4, 4], "dtype": "float32", "source": "observation"},
        "action": {"shape": [7], "dtype": "float32", "source": "action"},
        "reward": {"shape": [], "dtype": "float32", "source": "reward"},
        "success": {"shape": [], "dtype": "bool", "source": "success"},
    }
    meta = {"task": "synthetic", "sensor": sensor, "features": feats, "fps": 20.0, "base_seed": 0,
            "env_config": {}, "stop_on_success": True, "expert": "none", "tacbench_version": "test"}
    store = EpisodeStore.create_or_open(root, meta)
    for e, n in enumerate(lengths):
        proprio = np.zeros((n, 4), np.float32)
        proprio[:, 0], proprio[:, 1] = e, np.arange(n)
        action = rng.standard_normal((n, 7)).astype(np.float32)
        action[:, 0] = 100 * e + np.arange(n)
        arrays = {
            "rgb": rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8),
            "proprio": proprio,
            "tactile_left": rng.integers(0, 256, (n, 6, 8, 3), dtype=np.uint8),
            "tactile_right": rng.random((n, 4, 4), dtype=np.float32),
            "action": action,
            "reward": rng.random(n, dtype=np.float32),
            "success": np.arange(n) == n - 1,
        }
        ok = True if success is None else bool(success[e])
        store.commit(e, arrays, {"attempt": e, "seed": e, "success": ok, "success_ever": ok})
    store.write_index({"target_episodes": len(lengths)})
    return store
