"""The torch training dataset: windows, edge padding, resizing cache, normalisation, spec."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_store

pytest.importorskip("zarr")  # the episode store needs zarr v3 (the `data` extra)
torch = pytest.importorskip("torch")

from tacbench.data import StoreError  # noqa: E402
from tacbench.data.dataset import (  # noqa: E402
    DatasetConfig,
    WindowDataset,
    default_collate,
    episode_split,
    resize_frames,
)
from tacbench.data.features import FeatureSpec  # noqa: E402
from tacbench.data.stats import Normalizer  # noqa: E402


@pytest.fixture()
def synth(tmp_path):
    synthetic_store(tmp_path / "ds", [5, 3, 6])
    return str(tmp_path / "ds")


def test_windows_and_edge_padding(synth):
    ds = WindowDataset(DatasetConfig(path=synth, obs_horizon=3, action_horizon=4, action_offset=0))
    assert len(ds) == 14
    # Episode 0, first step: observations padded with frame 0 on the left.
    item = ds[0]
    np.testing.assert_array_equal(item["obs"]["proprio"][:, 1], [0, 0, 0])
    np.testing.assert_array_equal(item["obs_is_pad"], [True, True, False])
    np.testing.assert_array_equal(item["action"][:, 0], [0, 1, 2, 3])
    assert not item["action_is_pad"].any()
    # Episode 0, last step (t = 4): actions padded with the last action on the right.
    item = ds[4]
    assert (item["episode"], item["t"]) == (0, 4)
    np.testing.assert_array_equal(item["obs"]["proprio"][:, 1], [2, 3, 4])
    np.testing.assert_array_equal(item["action"][:, 0], [4, 4, 4, 4])
    np.testing.assert_array_equal(item["action_is_pad"], [False, True, True, True])
    # Episode 1 (3 frames), middle: both sides padded, never crossing into episodes 0 or 2.
    item = ds[6]
    assert (item["episode"], item["t"]) == (1, 1)
    np.testing.assert_array_equal(item["obs"]["proprio"][:, 0], [1, 1, 1])
    np.testing.assert_array_equal(item["obs"]["proprio"][:, 1], [0, 0, 1])
    np.testing.assert_array_equal(item["action"][:, 0], [101, 102, 102, 102])
    np.testing.assert_array_equal(item["obs_is_pad"], [True, False, False])
    np.testing.assert_array_equal(item["action_is_pad"], [False, False, True, True])
    with pytest.raises(IndexError):
        ds[14]


def test_default_action_window_starts_with_the_first_observation(synth):
    ds = WindowDataset(DatasetConfig(path=synth, obs_horizon=2, action_horizon=3))
    assert ds.action_offset == -1 and ds.feature_spec.action_offset == -1
    item = ds[10]  # episode 2, t = 2
    np.testing.assert_array_equal(item["obs"]["proprio"][:, 1], [1, 2])
    np.testing.assert_array_equal(item["action"][:, 0], [201, 202, 203])


def test_served_values_match_the_store(synth):
    ds = WindowDataset(DatasetConfig(path=synth, obs_horizon=1, action_horizon=1, action_offset=0))
    ep = ds.store.read_episode(ds.records[2])
    item = ds[8 + 3]  # episode 2, t = 3
    np.testing.assert_allclose(item["obs"]["rgb"][0].numpy(), ep["rgb"][3].transpose(2, 0, 1) / 255.0, rtol=1e-6)
    np.testing.assert_array_equal(item["obs"]["tactile_right"][0, 0].numpy(), ep["tactile_right"][3])
    np.testing.assert_array_equal(item["action"][0].numpy(), ep["action"][3])


def test_feature_spec(synth):
    ds = WindowDataset(DatasetConfig(path=synth, resize={"rgb": (4, 4)}, obs_horizon=2, action_horizon=8))
    spec = ds.feature_spec
    assert spec.obs["rgb"].shape == (3, 4, 4) and spec.obs["rgb"].kind == "image"
    assert spec.obs["rgb"].modality == "camera" and spec.obs["rgb"].stored_shape == (8, 8, 3)
    assert spec.obs["tactile_left"].shape == (3, 6, 8) and spec.obs["tactile_left"].modality == "tactile"
    assert spec.obs["tactile_right"].shape == (1, 4, 4) and spec.obs["tactile_right"].kind == "map"
    assert spec.obs["proprio"].shape == (4,) and spec.obs["proprio"].modality == "state"
    assert spec.action.shape == (7,) and (spec.obs_horizon, spec.action_horizon, spec.fps) == (2, 8, 20.0)
    assert spec.keys(modality="tactile") == ["tactile_left", "tactile_right"]
    assert FeatureSpec.from_dict(spec.to_dict()) == spec
    item = ds[0]
    for key, feat in spec.obs.items():
        assert tuple(item["obs"][key].shape) == (2, *feat.shape) and item["obs"][key].dtype == torch.float32


def test_resize_is_cached_and_reused(synth, tmp_path):
    cfg = DatasetConfig(path=synth, resize={"rgb": (4, 4), "tactile_left": (3, 4)})
    ds = WindowDataset(cfg)
    cached = sorted((tmp_path / "ds" / "cache").glob("*.npy"))
    assert [p.name.split("_")[0] for p in cached] == ["rgb", "tactile"]
    mtimes = [p.stat().st_mtime_ns for p in cached]
    expected = np.concatenate([resize_frames(ds.store.read_episode(r)["rgb"], (4, 4)) for r in ds.records])
    np.testing.assert_array_equal(ds._data["rgb"], expected)
    ds2 = WindowDataset(cfg)
    assert [p.stat().st_mtime_ns for p in cached] == mtimes  # read, not rebuilt
    np.testing.assert_array_equal(ds2._data["rgb"], expected)
    # A different episode selection gets its own cache entry.
    WindowDataset(DatasetConfig(path=synth, resize={"rgb": (4, 4)}, episodes=(0, 2)))
    assert len(list((tmp_path / "ds" / "cache").glob("rgb_*.npy"))) == 2


def test_resize_frames_area_average():
    x = np.arange(2 * 4 * 4 * 3, dtype=np.uint8).reshape(2, 4, 4, 3)
    y = resize_frames(x, (2, 2))
    np.testing.assert_array_equal(y[0, 0, 0], np.round(x[0, :2, :2].reshape(-1, 3).mean(0)))
    m = np.random.default_rng(0).random((3, 4, 6), dtype=np.float32)
    np.testing.assert_allclose(resize_frames(m, (2, 3))[1, 1, 2], m[1, 2:, 4:].mean(), rtol=1e-6)


def test_normalisation_stats_and_round_trip(synth):
    ds = WindowDataset(DatasetConfig(path=synth, normalize=True, obs_horizon=1, action_horizon=1, action_offset=0))
    raw = WindowDataset(DatasetConfig(path=synth, obs_horizon=1, action_horizon=1, action_offset=0))
    actions = np.stack([raw[i]["action"][0].numpy() for i in range(len(raw))])
    normed = np.stack([ds[i]["action"][0].numpy() for i in range(len(ds))])
    np.testing.assert_allclose(normed.min(0), -1, atol=1e-6)
    np.testing.assert_allclose(normed.max(0), 1, atol=1e-6)
    back = ds.normalizer.unnormalize("action", torch.from_numpy(normed))
    np.testing.assert_allclose(back.numpy(), actions, rtol=1e-5, atol=1e-4)
    # Constant dimensions (proprio[2:]) are shifted, not blown up.
    assert np.isfinite(ds[0]["obs"]["proprio"].numpy()).all()
    ms = Normalizer(ds.stats, mode="meanstd")
    z = ms.normalize("action", actions)
    np.testing.assert_allclose(z.mean(0), 0, atol=1e-5)
    np.testing.assert_allclose(z.std(0), 1, atol=1e-4)
    assert Normalizer.from_dict(ds.normalizer.to_dict()).to_dict() == ds.normalizer.to_dict()
    # Statistics are saved with the dataset (meta/ attributes) and agree with the loader's.
    assert ds.store.index()["stats"]["action"] == ds.stats["action"]


def test_success_only_and_episode_selection(tmp_path):
    synthetic_store(tmp_path / "ds", [4, 5, 6], success=[True, False, True])
    ds = WindowDataset(DatasetConfig(path=str(tmp_path / "ds")))
    assert [r.attempt for r in ds.records] == [0, 2] and len(ds) == 10
    ds = WindowDataset(DatasetConfig(path=str(tmp_path / "ds"), success_only=False, episodes=(1,)))
    assert [r.attempt for r in ds.records] == [1] and len(ds) == 5
    with pytest.raises(ValueError, match="out of range"):
        WindowDataset(DatasetConfig(path=str(tmp_path / "ds"), episodes=(5,)))
    train, val = episode_split(10, 0.2, seed=0)
    assert len(val) == 2 and sorted(train + val) == list(range(10))


def test_lazy_images_match_in_memory(synth):
    a = WindowDataset(DatasetConfig(path=synth, in_memory=True))
    b = WindowDataset(DatasetConfig(path=synth, in_memory=False))
    for i in (0, 5, 13):
        for key in a.obs_keys:
            np.testing.assert_array_equal(a[i]["obs"][key].numpy(), b[i]["obs"][key].numpy())


def test_dataloader_batches(synth):
    ds = WindowDataset(DatasetConfig(path=synth, resize={"rgb": (4, 4)}, obs_horizon=2, action_horizon=4))
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, collate_fn=default_collate)
    batch = next(iter(loader))
    assert batch["obs"]["rgb"].shape == (4, 2, 3, 4, 4) and batch["action"].shape == (4, 4, 7)
    batch2 = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))  # torch's own collate works too
    assert batch2["obs"]["proprio"].shape == (4, 2, 4)


def test_bad_dataset_requests(synth, tmp_path):
    with pytest.raises(ValueError, match="unknown observation keys"):
        WindowDataset(DatasetConfig(path=synth, obs_keys=("depth",)))
    with pytest.raises(ValueError, match="not image/map keys"):
        WindowDataset(DatasetConfig(path=synth, resize={"proprio": (2, 2)}))
    with pytest.raises(ValueError, match="horizon"):
        WindowDataset(DatasetConfig(path=synth, obs_horizon=0))
    with pytest.raises(StoreError, match="does not exist"):
        WindowDataset(DatasetConfig(path=str(tmp_path / "none")))


def test_partial_store_is_refused_unless_allowed(synth):
    from tacbench.data import EpisodeStore

    store = EpisodeStore.open(synth)
    store.commit(7, store.read_episode(store.episodes()[0]), {"attempt": 7, "seed": 7, "success": True,
                                                              "success_ever": True})
    with pytest.raises(StoreError, match="partial collection.*rerun the same `tacbench collect`"):
        WindowDataset(DatasetConfig(path=synth))
    assert len(WindowDataset(DatasetConfig(path=synth, allow_partial=True)).records) == 4


def test_collected_store_serves_windows(rgb_store):
    ds = WindowDataset(DatasetConfig(path=str(rgb_store), resize={"rgb": (32, 32)}))
    item = ds[len(ds) - 1]
    assert item["obs"]["rgb"].shape == (2, 3, 32, 32) and item["action"].shape == (16, 7)
    assert ds.feature_spec.obs["proprio"].shape == (22,)


@pytest.mark.parametrize("damage", ["zeros", "truncate", "no_sidecar"])
def test_a_damaged_cache_is_rebuilt_not_used(synth, tmp_path, damage):
    cfg = DatasetConfig(path=synth, resize={"rgb": (4, 4)})
    expected = WindowDataset(cfg)._data["rgb"].copy()
    (path,) = (tmp_path / "ds" / "cache").glob("rgb_*.npy")
    if damage == "zeros":
        np.save(path, np.zeros_like(expected))
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:200])
    else:
        path.with_name(path.name + ".blake2b").unlink()
    np.testing.assert_array_equal(WindowDataset(cfg)._data["rgb"], expected)
    np.testing.assert_array_equal(np.load(path), expected)  # and repaired on disk
