"""Nothing corrupt passes as complete: readers verify by default, a resumed collection checks
what it builds on, `dataset info` says whether it verified, and one command repairs a store."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("zarr")

from tacbench.cli.main import main  # noqa: E402
from tacbench.data import CollectConfig, EpisodeStore, StoreError, collect  # noqa: E402


@pytest.fixture(scope="module")
def clean_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("integrity") / "ds"
    collect(CollectConfig(task="stack_cube", sensor="flexitac", episodes=3, workers=1, out=str(out), progress=False,
                          env_options=(("observe_rgb", False),)))
    return out


def _chunks(store_dir, attempt, key):
    d = store_dir / "episodes" / f"{attempt:06d}" / "data" / key
    return sorted(p for p in d.rglob("*") if p.is_file() and p.name != "zarr.json")


def _damage(store_dir, how):
    (chunk,) = _chunks(store_dir, 1, "proprio")[:1]
    data = chunk.read_bytes()
    if how == "truncate":
        chunk.write_bytes(data[: len(data) // 2])
    elif how == "empty":
        chunk.write_bytes(b"")
    else:  # flip one byte
        chunk.write_bytes(data[:-5] + bytes([data[-5] ^ 0xFF]) + data[-4:])


@pytest.fixture(params=["truncate", "empty", "flip"])
def damaged(clean_store, tmp_path, request):
    dst = tmp_path / "ds"
    shutil.copytree(clean_store, dst)
    _damage(dst, request.param)
    return dst


def test_read_episode_verifies_by_default(damaged):
    store = EpisodeStore.open(damaged)
    rec = [r for r in store.episodes() if r.attempt == 1][0]
    with pytest.raises(StoreError, match="corrupt"):
        store.read_episode(rec)
    assert set(store.damaged()) == {1}


def test_a_resumed_collection_refuses_a_damaged_store(damaged, capsys):
    with pytest.raises(StoreError, match=r"(?s)damaged episode.*\[1\].*tacbench dataset repair"):
        collect(CollectConfig(task="stack_cube", sensor="flexitac", episodes=3, workers=1, out=str(damaged),
                              progress=False, env_options=(("observe_rgb", False),)))
    assert main(["collect", "--task", "stack_cube", "--sensor", "flexitac", "--episodes", "3", "--out", str(damaged),
                 "--env-option", "observe_rgb=False", "--no-progress"]) == 2


def test_info_says_whether_it_verified_and_repair_then_recollect_restores(damaged, clean_store, capsys):
    assert main(["dataset", "info", str(damaged)]) == 0
    assert "checksums not verified" in capsys.readouterr().out
    assert main(["dataset", "info", str(damaged), "--verify"]) == 1
    assert "DAMAGED: 1 of 3" in capsys.readouterr().out
    assert main(["dataset", "repair", str(damaged)]) == 0
    assert json.loads(capsys.readouterr().out)["dropped_attempts"] == [1]
    collect(CollectConfig(task="stack_cube", sensor="flexitac", episodes=3, workers=1, out=str(damaged),
                          progress=False, env_options=(("observe_rgb", False),)))
    assert main(["dataset", "info", str(damaged), "--verify", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["verified"] and info["damaged_episodes"] == {} and info["complete"]
    a, b = EpisodeStore.open(damaged), EpisodeStore.open(clean_store)
    for ra, rb in zip(a.episodes(), b.episodes()):
        assert ra.seed == rb.seed
        np.testing.assert_array_equal(a.read_episode(ra)["action"], b.read_episode(rb)["action"])


def test_the_store_is_valid_zarr_all_the_way_down(clean_store):
    import warnings

    import zarr

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        root = zarr.open_group(str(clean_store), mode="r")
        assert {"episodes", "meta"} <= set(root.keys())
        ep = root["episodes"]["000000"]["data"]
        assert ep["action"].shape[1] == 7
