"""Collection: determinism across worker counts, resume after a kill, success filtering,
crashed / hung workers, bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import NO_RGB

from tacbench.data import CollectConfig, EpisodeStore, StoreError, collect

pytest.importorskip("zarr")  # the episode store needs zarr v3 (the `data` extra)

HERE = Path(__file__).parent


def assert_same_dataset(a, b):
    """Same episodes (attempts, seeds, outcomes) and the same frames, bit for bit."""
    sa, sb = EpisodeStore.open(a), EpisodeStore.open(b)
    ra, rb = sa.attempts(), sb.attempts()
    assert [(r.attempt, r.seed, r.length, r.success, r.stored) for r in ra] == \
           [(r.attempt, r.seed, r.length, r.success, r.stored) for r in rb]
    assert sa.fingerprint() == sb.fingerprint()
    for x, y in zip(sa.episodes(), sb.episodes()):
        ex, ey = sa.read_episode(x), sb.read_episode(y)
        for key in ex:
            np.testing.assert_array_equal(ex[key], ey[key], err_msg=key)


def test_same_seeds_same_data_for_any_worker_count(tmp_path, lowdim_reference):
    summary = collect(CollectConfig(episodes=5, workers=2, out=str(tmp_path / "w2"), progress=False,
                                    env_options=NO_RGB))
    assert summary["target_met"] and summary["episodes"] == 5 and summary["success_rate"] == 1.0
    assert_same_dataset(lowdim_reference, tmp_path / "w2")
    assert EpisodeStore.open(tmp_path / "w2").complete


def test_rerun_of_a_finished_collection_changes_nothing(tmp_path, lowdim_reference):
    out = tmp_path / "copy"
    import shutil

    shutil.copytree(lowdim_reference, out)
    summary = collect(CollectConfig(episodes=5, workers=1, out=str(out), progress=False, env_options=NO_RGB))
    assert summary["attempts_this_run"] == 0 and summary["resumed_attempts"] == 5
    assert_same_dataset(lowdim_reference, out)


_KILL_SCRIPT = """
import sys
sys.path.insert(0, {here!r})
from tacbench.data import CollectConfig, collect
collect(CollectConfig(episodes=5, workers=2, out={out!r}, progress=False, env_options=(("observe_rgb", False),),
                      episode_fn="tb_faults:slow_expert"))
"""


def test_resume_after_kill_gives_the_uninterrupted_dataset(tmp_path, lowdim_reference):
    out = tmp_path / "killed"
    env = {**os.environ, "TB_SLOW_S": "0.8"}
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT.format(here=str(HERE), out=str(out))],
                            env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            eps = out / "episodes"
            if eps.exists() and len([p for p in eps.iterdir() if p.is_dir() and not p.name.startswith(".")]) >= 2:
                break
            assert proc.poll() is None, "collection ended before it could be killed"
            time.sleep(0.05)
        else:
            pytest.fail("collection did not write 2 episodes in time")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, mid-episode
        proc.wait()
    partial = EpisodeStore.open(out)  # opens: only complete episodes are visible
    n_partial = len(partial.attempts())
    assert 2 <= n_partial < 5 and not partial.complete
    partial.verify()
    summary = collect(CollectConfig(episodes=5, workers=2, out=str(out), progress=False, env_options=NO_RGB,
                                    episode_fn="tb_faults:slow_expert"))
    assert summary["resumed_attempts"] == n_partial and summary["target_met"]
    assert_same_dataset(lowdim_reference, out)
    assert EpisodeStore.open(out).complete and not (out / ".tmp").exists()


def test_failures_are_counted_filtered_or_kept(tmp_path):
    # 20 steps are far too few for the expert: every attempt fails.
    opts = (*NO_RGB, ("max_episode_steps", 20))
    s = collect(CollectConfig(episodes=2, max_attempts=3, workers=1, out=str(tmp_path / "drop"), progress=False,
                              env_options=opts))
    assert (s["attempts"], s["successes"], s["failures"], s["episodes"], s["target_met"]) == (3, 0, 3, 0, False)
    store = EpisodeStore.open(tmp_path / "drop")
    assert [r.stored for r in store.attempts()] == [False] * 3 and store.complete
    s = collect(CollectConfig(episodes=2, max_attempts=3, workers=1, out=str(tmp_path / "keep"), progress=False,
                              env_options=opts, keep_failures=True))
    store = EpisodeStore.open(tmp_path / "keep")
    assert s["episodes"] == 3 and [r.length for r in store.episodes()] == [20] * 3
    assert store.episodes(success_only=True) == []
    with pytest.raises(ValueError, match="keep_failures"):
        collect(CollectConfig(episodes=2, max_attempts=3, workers=1, out=str(tmp_path / "keep"), progress=False,
                              env_options=opts, keep_failures=False))


@pytest.mark.parametrize("mode", ["crash", "hang", "raise"])
def test_crashed_or_hung_worker_is_retried_with_the_same_seed(tmp_path, monkeypatch, lowdim_reference, mode):
    from tacbench.data import derive_seed

    monkeypatch.setenv("TB_FAULT_SEED", str(derive_seed(0, 1)))
    monkeypatch.setenv("TB_FAULT_MODE", mode)
    monkeypatch.setenv("TB_FAULT_DIR", str(tmp_path))
    # Only the hang needs a short episode timeout (the hang sleeps 600 s); 15 s leaves room for a
    # healthy episode on a loaded machine (4 s did not, at load 4 on 2 cores: every attempt timed out).
    timeout = 15.0 if mode == "hang" else 300.0
    s = collect(CollectConfig(episodes=5, workers=2, out=str(tmp_path / "ds"), progress=False, env_options=NO_RGB,
                              episode_fn="tb_faults:flaky_expert", episode_timeout_s=timeout))
    assert [e["attempt"] for e in s["errors"]] == [1] and s["errors"][0]["retried"]
    expected = {"crash": "worker process died", "hang": "timed out", "raise": "injected one-off failure"}[mode]
    assert expected in s["errors"][0]["error"]
    assert_same_dataset(lowdim_reference, tmp_path / "ds")


def test_persistent_failure_is_reported_and_leaves_a_valid_store(tmp_path, monkeypatch):
    from tacbench.data import derive_seed

    monkeypatch.setenv("TB_FAULT_SEED", str(derive_seed(0, 1)))
    monkeypatch.setenv("TB_FAULT_MODE", "always")
    monkeypatch.setenv("TB_FAULT_DIR", str(tmp_path))
    with pytest.raises(RuntimeError, match=r"attempts \[1\] failed 2 times .*injected persistent failure.*rerun"):
        collect(CollectConfig(episodes=3, workers=2, retries=1, out=str(tmp_path / "ds"), progress=False,
                              env_options=NO_RGB, episode_fn="tb_faults:flaky_expert"))
    store = EpisodeStore.open(tmp_path / "ds")
    assert 1 not in [r.attempt for r in store.attempts()] and not store.complete
    store.verify()


def test_collection_refuses_to_mix_datasets(tmp_path, lowdim_reference):
    with pytest.raises(StoreError, match="refusing to mix"):
        collect(CollectConfig(episodes=5, out=str(lowdim_reference), progress=False,
                              env_options=(*NO_RGB, ("control_hz", 10.0))))
    with pytest.raises(StoreError, match="base_seed"):
        collect(CollectConfig(episodes=5, out=str(lowdim_reference), progress=False, env_options=NO_RGB, base_seed=1))


def test_concurrent_collection_is_refused(tmp_path, lowdim_reference):
    store = EpisodeStore.open(lowdim_reference)
    with store.lock():
        with pytest.raises(RuntimeError, match="another collection"):
            collect(CollectConfig(episodes=6, out=str(lowdim_reference), progress=False, env_options=NO_RGB))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"episodes": 0}, "episodes must be at least 1"),
        ({"workers": 0}, "workers must be at least 1"),
        ({"task": "nope"}, "unknown task 'nope'"),
        ({"backend": "slurm"}, "backend must be"),
        ({"episode_timeout_s": 0}, "episode_timeout_s must be positive"),
        ({"env_options": (("bogus", 1),)}, "unknown env option"),
        ({"sensor": "nope"}, "unknown sensor"),
    ],
)
def test_bad_config_raises_clear_errors(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        collect(CollectConfig(**{"out": str(tmp_path / "ds"), "progress": False, **kwargs}))
    assert not (tmp_path / "ds" / "episodes").exists()


def test_noise_injection_executes_noisy_actions_and_stores_the_clean_expert_label(tmp_path):
    """DART: the env runs expert + N(0, sigma) on the arm dims; the store keeps the expert's
    clean action. Replaying the stored labels plus the regenerated noise reproduces every
    stored observation, and the expert recomputed at each replayed state equals the label."""
    import tacbench
    from tacbench.data.collect import NOISE_STREAM

    arm = 6  # the Panda's arm dimensions (not the gripper)

    sigma = 0.2
    collect(CollectConfig(episodes=2, out=str(tmp_path / "n"), progress=False, env_options=NO_RGB,
                          action_noise=sigma))
    store = EpisodeStore.open(tmp_path / "n")
    assert store.meta["action_noise"]["sigma"] == sigma and store.meta["action_noise"]["dims"] == [0, 1, 2, 3, 4, 5]
    env = tacbench.make("stack_cube", observe_rgb=False)
    for rec in store.episodes():
        data = store.read_episode(rec)
        obs, _ = env.reset(seed=rec.seed)
        rng = np.random.default_rng([NOISE_STREAM, rec.seed])
        for t in range(rec.length):
            np.testing.assert_array_equal(obs["proprio"], data["proprio"][t])
            label = data["action"][t]
            np.testing.assert_array_equal(env.unwrapped.expert_action(), label)
            executed = label.copy()
            executed[:arm] = np.clip(executed[:arm] + rng.normal(0.0, sigma, arm), -1, 1)
            obs, *_ = env.step(executed.astype(np.float32))
        assert np.all(np.isin(data["action"][:, 6], (-1.0, 1.0)))  # the gripper is never perturbed
    # a clean collection from the same seeds takes other paths
    collect(CollectConfig(episodes=1, out=str(tmp_path / "c"), progress=False, env_options=NO_RGB))
    clean = EpisodeStore.open(tmp_path / "c")
    a, b = (s.read_episode(s.episodes()[0])["proprio"] for s in (store, clean))
    assert a.shape != b.shape or not np.array_equal(a, b)
    assert "action_noise" not in clean.meta


def test_noise_setting_is_part_of_the_store_identity(tmp_path):
    collect(CollectConfig(episodes=1, out=str(tmp_path / "n"), progress=False, env_options=NO_RGB, action_noise=0.1))
    for other in (0.0, 0.2):
        with pytest.raises(StoreError, match="action_noise"):
            collect(CollectConfig(episodes=1, out=str(tmp_path / "n"), progress=False, env_options=NO_RGB,
                                  action_noise=other))
    for bad in (-0.1, float("nan"), 2.0):
        with pytest.raises(ValueError, match="action_noise"):
            collect(CollectConfig(episodes=1, out=str(tmp_path / "x"), progress=False, action_noise=bad))
