"""Multi-channel maps (``tactile_mode="force_field"``: normal, shear x, shear y per taxel, stored
(H, W, 3) float32) are served channel-first, normalised per channel and encoded like pressure
maps, in training and when acting."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("zarr")

from tacbench.data.dataset import DatasetConfig, WindowDataset
from tacbench.data.features import kind_of
from tacbench.data.store import EpisodeStore
from tacbench.policies.config import EncoderConfig
from tacbench.policies.encoders import MapEncoder, ObsEncoder
from tacbench.policies.runner import frame_to_tensor

CFG = EncoderConfig(d=16, base_channels=4, blocks=(1, 1), groups=4, token_grid=2, map_channels=4)


def test_kinds():
    assert kind_of((16, 16, 3), "float32") == "map"
    assert kind_of((16, 16, 3), "uint8") == "image"
    assert kind_of((16, 16), "float32") == "map"
    with pytest.raises(ValueError, match="cannot serve"):
        kind_of((2, 3, 4, 5), "float32")


@pytest.fixture
def field_store(tmp_path):
    rng = np.random.default_rng(0)
    feats = {"proprio": {"shape": [4], "dtype": "float32", "source": "observation"},
             "tactile_left": {"shape": [4, 5, 3], "dtype": "float32", "source": "observation"},
             "action": {"shape": [7], "dtype": "float32", "source": "action"},
             "reward": {"shape": [], "dtype": "float32", "source": "reward"},
             "success": {"shape": [], "dtype": "bool", "source": "success"}}
    meta = {"task": "synthetic", "sensor": "flexitac", "features": feats, "fps": 20.0, "base_seed": 0,
            "env_config": {}, "stop_on_success": True, "expert": "none", "tacbench_version": "test"}
    store = EpisodeStore.create_or_open(tmp_path / "ds", meta)
    fields = []
    for e in range(2):
        n = 6
        field = rng.standard_normal((n, 4, 5, 3)).astype(np.float32)
        field[..., 0] = np.abs(field[..., 0]) * 10  # normal force >= 0, a larger scale than shear
        fields.append(field)
        store.commit(e, {"proprio": rng.random((n, 4), dtype=np.float32), "tactile_left": field,
                         "action": rng.standard_normal((n, 7)).astype(np.float32),
                         "reward": np.zeros(n, np.float32), "success": np.arange(n) == n - 1},
                     {"attempt": e, "seed": e, "success": True, "success_ever": True})
    store.write_index({"target_episodes": 2})
    return tmp_path / "ds", fields


def test_dataset_serves_channels_first_and_normalises_per_channel(field_store):
    path, fields = field_store
    ds = WindowDataset(DatasetConfig(path=str(path), obs_horizon=2, action_horizon=4))
    feat = ds.feature_spec.obs["tactile_left"]
    assert feat.kind == "map" and feat.shape == (3, 4, 5) and feat.modality == "tactile"
    x = ds[0]["obs"]["tactile_left"]
    assert x.shape == (2, 3, 4, 5)
    np.testing.assert_array_equal(x[-1].numpy(), fields[0][0].transpose(2, 0, 1))  # channel c = field[..., c]
    scale, offset = ds.normalizer.scale_offset("tactile_left")
    assert np.asarray(scale).size == 3 and not np.allclose(np.asarray(scale)[0], np.asarray(scale)[1])
    enc = ObsEncoder(ds.feature_spec, CFG, ("touch", "proprio"), normalizer=ds.normalizer)
    assert tuple(enc.nets["tactile_left"].scale.shape) == (3, 1, 1)
    emb, _ = enc({k: v[None] for k, v in ds[0]["obs"].items()})
    assert emb["touch"].shape == (1, 16) and torch.isfinite(emb["touch"]).all()


def test_map_encoder_per_channel_affine():
    scale, offset = np.array([1.0, 2.0, 0.5], np.float32), np.array([0.0, -1.0, 0.25], np.float32)
    a = MapEncoder(3, CFG)
    b = MapEncoder(3, CFG, scale=scale, offset=offset)
    b.load_state_dict({**a.state_dict(), "scale": torch.from_numpy(scale).view(3, 1, 1),
                       "offset": torch.from_numpy(offset).view(3, 1, 1)})
    x = torch.rand(2, 3, 8, 8)
    ref = x * torch.from_numpy(scale).view(1, 3, 1, 1) + torch.from_numpy(offset).view(1, 3, 1, 1)
    assert torch.allclose(a(ref)[0], b(x)[0], atol=1e-5)
    assert MapEncoder(1, CFG, scale=0.5).scale.shape == ()  # pressure-map checkpoints keep a scalar


def test_runner_frames_match_the_dataset(field_store):
    path, fields = field_store
    ds = WindowDataset(DatasetConfig(path=str(path), obs_horizon=2, action_horizon=4))
    frame = frame_to_tensor(ds.feature_spec, ds.normalizer, "tactile_left", fields[0][0])
    np.testing.assert_array_equal(frame, ds[0]["obs"]["tactile_left"][-1].numpy())


def test_force_field_store_trains_and_acts(tmp_path):
    """Collected from the env (stack_cube, FlexiTac force fields, no camera), trained, run."""
    from tacbench.data import CollectConfig, collect
    from tacbench.envs import make
    from tacbench.policies.recipe import cpu
    from tacbench.policies.runner import PolicyRunner, RunnerConfig
    from tacbench.policies.train import run as train

    torch.set_num_threads(1)
    opts = (("obs_state", True), ("observe_rgb", False), ("tactile_mode", "force_field"))
    collect(CollectConfig(task="stack_cube", sensor="flexitac", episodes=1, workers=1, out=str(tmp_path / "ds"),
                          progress=False, env_options=opts))
    res = train(cpu("transformer", data=str(tmp_path / "ds"), out=str(tmp_path / "run"), steps=2, progress=False))
    assert res["step"] == 2
    runner = PolicyRunner.from_run(res["run"], RunnerConfig(seed=1))
    assert runner.spec.obs["tactile_left"].shape == (3, 16, 16)
    env = make("stack_cube", sensor="flexitac", **dict(opts))
    try:
        obs, _ = env.reset(seed=0)
        action = runner.act(obs)
    finally:
        env.close()
    assert action.shape == (7,) and np.isfinite(action).all()
