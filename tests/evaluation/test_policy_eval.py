"""Closed-loop policy evaluation: results file, seed protocol, determinism, worker independence."""

import dataclasses
import json
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("zarr")
pytest.importorskip("safetensors")

from tacbench._protocol import fisher_exact, pooled_stats, wilson_interval
from tacbench.evaluation.policy_eval import (
    CI_METHOD,
    PROTOCOL,
    EvalConfig,
    eval_env_seed,
    eval_policy_seed,
    run,
    seed_stats,
    t_quantile_975,
)


@pytest.fixture(autouse=True)
def _one_torch_thread():
    torch.set_num_threads(1)


def _tiny_policy_cfg(name: str):
    from tacbench.policies import get_policy
    from tacbench.policies.config import EncoderConfig

    enc = EncoderConfig(d=16, base_channels=4, blocks=(1, 1), groups=4, token_grid=2, map_channels=4)
    return get_policy(name).config_cls(encoder=enc, down_dims=(16, 32), n_layers=2, n_heads=2, step_embed=16,
                                       train_steps=20, infer_steps=4)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """stack_cube / flexitac, 2 collected episodes (32x32 camera), early_fusion trained 2 steps."""
    from tacbench.data import CollectConfig, collect
    from tacbench.policies.train import TrainConfig
    from tacbench.policies.train import run as train

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("eval")
    collect(CollectConfig(task="stack_cube", sensor="flexitac", episodes=2, workers=1, out=str(root / "ds"),
                          progress=False, env_options=(("camera_size", (32, 32)),)))
    cfg = TrainConfig(policy="early_fusion", policy_cfg=_tiny_policy_cfg("early_fusion"), data=str(root / "ds"),
                      out=str(root / "run"), steps=2, batch_size=4, action_horizon=8, progress=False)
    return train(cfg)["run"], root


def _cfg(run_dir, out, **kw):
    base = {"run": run_dir, "episodes": 2, "seeds": 2, "max_steps": 6, "video_episodes": 0, "out": str(out),
            "progress": False}
    return EvalConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def evaluated(tiny_run):
    run_dir, root = tiny_run
    return run(_cfg(run_dir, root / "a.json", video_episodes=1))


def _outcomes(res):
    return [{k: v for k, v in ep.items() if k not in ("video", "worker")} for ep in res["episodes"]]


def test_results_json_keys_and_ranges(evaluated, tiny_run):
    run_dir, root = tiny_run
    on_disk = json.loads((root / "a.json").read_text())
    assert on_disk["protocol"] == PROTOCOL and on_disk["ci_method"] == CI_METHOD
    assert (on_disk["task"], on_disk["sensor"], on_disk["policy"], on_disk["label"]) == \
        ("stack_cube", "flexitac", "early_fusion", "early_fusion")  # defaults read from the run's data
    assert on_disk["run"] == run_dir and on_disk["episodes_per_seed"] == 2 and on_disk["seeds"] == 2
    assert on_disk["env_options"] == [["camera_size", [32, 32]]]
    for key in ("success_at_end", "success_ever"):
        block = on_disk[key]
        assert len(block["per_seed"]) == 2 and all(0.0 <= r <= 1.0 for r in block["per_seed"])
        assert block["mean"] == pytest.approx(np.mean(block["per_seed"]))
        assert 0.0 <= block["ci95"][0] <= block["mean"] <= block["ci95"][1] <= 1.0
    assert all(e <= a for e, a in zip(on_disk["success_at_end"]["per_seed"], on_disk["success_ever"]["per_seed"]))
    assert 1 <= on_disk["mean_episode_length"] <= 6
    eps = on_disk["episodes"]
    assert [(e["seed_index"], e["episode"]) for e in eps] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert [e["env_seed"] for e in eps] == [eval_env_seed(s, i) for s in range(2) for i in range(2)]
    assert on_disk["train_seed_overlap"] == 0
    # protocol v2: every episode has its own sampler seed, recorded; pooled counts with Wilson intervals
    assert PROTOCOL == "tacbench-eval-v2"
    assert [e["policy_seed"] for e in eps] == [eval_policy_seed(s, i) for s in range(2) for i in range(2)]
    for key, ep_key in (("success_at_end", "success"), ("success_ever", "success_ever")):
        pooled = on_disk[key]["pooled"]
        assert pooled["episodes"] == 4 and pooled["successes"] == sum(e[ep_key] for e in eps)
        assert pooled["wilson95"] == pytest.approx(wilson_interval(pooled["successes"], 4))
    assert on_disk["threads"] == 1 and on_disk["machine"]["cores"] >= 1 and on_disk["machine"]["cpu"]
    assert all("success" in e["final_info"] for e in eps)  # the task's metrics at the last step
    # one video per seed (the first episode), written as a non-empty mp4
    assert len(on_disk["videos"]) == 2 and [e["video"] is not None for e in eps] == [True, False, True, False]
    for v in on_disk["videos"]:
        assert v.endswith(".mp4") and (root / "a_videos").exists() and __import__("os").path.getsize(v) > 0
    assert evaluated["out"] == str(root / "a.json")


def test_same_config_twice_gives_the_same_results(evaluated, tiny_run):
    run_dir, root = tiny_run
    again = run(_cfg(run_dir, root / "b.json"))
    assert _outcomes(again) == _outcomes(evaluated)
    assert again["success_at_end"] == evaluated["success_at_end"]
    # the rollouts are real and seed-dependent: the two seeds' first episodes differ
    returns = [ep["return"] for ep in evaluated["episodes"]]
    assert len(set(returns)) > 1


def test_worker_count_does_not_change_results(evaluated, tiny_run):
    run_dir, root = tiny_run
    two = run(_cfg(run_dir, root / "c.json", workers=2))
    assert two["workers"] == 2  # (which worker ran which episode depends on timing: not asserted)
    assert _outcomes(two) == _outcomes(evaluated)


def test_ray_backend_gives_the_same_results(evaluated, tiny_run, monkeypatch):
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        ray.shutdown()
    monkeypatch.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # a private Ray on 127.0.0.1 only
    run_dir, root = tiny_run
    res = run(_cfg(run_dir, root / "ray.json", workers=2, backend="ray", ray_address="local"))
    assert res["backend"] == "ray" and not ray.is_initialized()  # the private Ray was shut down
    assert _outcomes(res) == _outcomes(evaluated)


def test_an_episode_past_the_timeout_stops_the_evaluation(tiny_run):
    run_dir, root = tiny_run
    # 100 steps (at least 1 ms each) run past 0.01 s; the clock starts once the worker has
    # loaded the policy and built the env
    with pytest.raises(RuntimeError, match="episode 0 of seed 0 .* ran longer than 0.01 s"):
        run(_cfg(run_dir, root / "t.json", episode_timeout_s=0.01, max_steps=100))
    assert not (root / "t.json").exists()
    with pytest.raises(ValueError, match="backend"):
        EvalConfig(run=run_dir, backend="slurm")
    with pytest.raises(ValueError, match="episode_timeout_s"):
        EvalConfig(run=run_dir, episode_timeout_s=0)


def test_seed_protocol_is_frozen_and_disjoint_from_collection():
    from tacbench.data import derive_seed

    assert eval_env_seed(0, 0) == int(np.random.SeedSequence([0x7ACE7A1, 0, 0]).generate_state(1, np.uint32)[0])
    evals = {eval_env_seed(s, e) for s in range(3) for e in range(50)}
    assert len(evals) == 150
    train = {derive_seed(b, j) for b in range(3) for j in range(500)}
    assert not evals & train


def test_policy_seeds_differ_per_episode_and_from_the_env_seeds():
    seeds = [eval_policy_seed(s, e) for s in range(3) for e in range(50)]
    assert len(set(seeds)) == 150  # v1 reused the seed index for every episode of a seed
    assert not set(seeds) & {eval_env_seed(s, e) for s in range(3) for e in range(50)}
    assert eval_policy_seed(0, 0) == int(np.random.SeedSequence([0x5A3B1E, 0, 0]).generate_state(1, np.uint32)[0])
    with pytest.raises(ValueError):
        eval_policy_seed(-1, 0)


def test_episodes_of_one_seed_draw_different_sampler_noise(tiny_run, tmp_path):
    """Two episodes of a seed start from the same scene only by chance, so check the runner itself:
    the evaluation builds it with the episode's policy seed, and different seeds give different
    actions for the same observation."""
    from tacbench.evaluation.policy_eval import _Worker

    run_dir, _ = tiny_run
    res = run(_cfg(run_dir, tmp_path / "v2.json", episodes=1, seeds=1))
    spec = {"run": run_dir, "task": "stack_cube", "sensor": "flexitac", "env_options": res["env_options"],
            "device": "cpu", "max_steps": 6, "fps": 20.0, "n_action_steps": 4, "corrupt": [], "video_dir": "",
            "kind": "policy", "checkpoint": None, "threads": 1}
    worker = _Worker(spec)
    try:
        obs, _ = worker.env.reset(seed=eval_env_seed(0, 0))
        acts = []
        for e in range(2):
            runner = worker.runner(eval_policy_seed(0, e))
            runner.reset()
            acts.append(runner.act(obs))
    finally:
        worker.close()
    assert not np.allclose(acts[0], acts[1])


def test_wilson_and_fisher_known_values():
    # Wilson score interval, 35 of 60 (textbook formula), and the edges
    assert wilson_interval(35, 60) == pytest.approx([0.45728, 0.69936], abs=1e-4)
    assert wilson_interval(0, 150)[0] == 0.0 and wilson_interval(150, 150)[1] == 1.0
    assert wilson_interval(0, 150)[1] == pytest.approx(0.02497, abs=1e-4)
    # Fisher's tea-tasting table (3 of 4 against 1 of 4): two-sided p = 34/70
    assert fisher_exact(3, 4, 1, 4) == pytest.approx(34 / 70)
    assert fisher_exact(19, 60, 7, 60) == pytest.approx(0.01378, abs=1e-4)  # the old-drive gears gap
    assert fisher_exact(5, 10, 5, 10) == pytest.approx(1.0)
    assert fisher_exact(10, 10, 0, 10) == pytest.approx(2 / 184756)
    assert pooled_stats([True, False, False, True]) == {"successes": 2, "episodes": 4, "rate": 0.5,
                                                         "wilson95": wilson_interval(2, 4)}
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


def test_seed_stats_t_interval():
    st = seed_stats([0.5, 0.7, 0.6])
    assert st["mean"] == pytest.approx(0.6) and st["std"] == pytest.approx(0.1)
    half = 4.303 * 0.1 / math.sqrt(3)
    assert st["ci95"] == pytest.approx([0.6 - half, 0.6 + half])
    assert seed_stats([1.0, 1.0])["ci95"] == [1.0, 1.0] and seed_stats([0.4])["ci95"] is None
    lo, hi = seed_stats([-0.1, 0.0, 0.2], bounds=(-1.0, 1.0))["ci95"]  # a difference of rates
    assert lo < -0.1 and hi > 0.2 and seed_stats([-0.1, 0.0, 0.2])["ci95"][0] == 0.0
    assert t_quantile_975(1000) == pytest.approx(1.962, abs=1e-3) and t_quantile_975(31) < t_quantile_975(30)


def test_bad_input_raises_clear_value_errors(tmp_path, tiny_run):
    run_dir, _ = tiny_run
    with pytest.raises(ValueError, match="does not exist"):
        run(EvalConfig(run=str(tmp_path / "nope"), progress=False))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="not a training run"):
        run(EvalConfig(run=str(tmp_path / "empty"), progress=False))
    with pytest.raises(ValueError, match="episodes must be at least 1"):
        EvalConfig(run=run_dir, episodes=0)
    with pytest.raises(ValueError, match="seeds must be at least 1"):
        EvalConfig(run=run_dir, seeds=0)
    with pytest.raises(ValueError, match="corrupt"):
        EvalConfig(run=run_dir, corrupt=(("touch", "blur"),))
    moved = tmp_path / "moved"  # a run whose training store is gone: task and sensor must be given
    __import__("shutil").copytree(run_dir, moved)
    info = json.loads((moved / "config.json").read_text())
    info["train"]["data"] = str(tmp_path / "gone")
    (moved / "config.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match="pass task and sensor"):
        run(EvalConfig(run=str(moved), progress=False))
    with pytest.raises(ValueError, match="unknown task"):
        run(dataclasses.replace(_cfg(run_dir, tmp_path / "x.json"), task="no_such_task"))
    with pytest.raises(ValueError, match="cannot corrupt"):
        run(_cfg(run_dir, tmp_path / "x.json", corrupt=(("smell", "zero"),)))


def test_eval_cli_builds_the_config():
    import argparse

    from tacbench.evaluation.cli import add_parsers, config_from_args

    parser = argparse.ArgumentParser()
    add_parsers(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["eval", "--run", "r", "--episodes", "4", "--seeds", "2", "--workers", "3",
                              "--corrupt", "touch=zero", "--no-progress", "--backend", "ray", "--timeout", "60"])
    cfg = config_from_args(args)
    assert (cfg.run, cfg.episodes, cfg.seeds, cfg.workers, cfg.corrupt, cfg.progress, cfg.task) == \
        ("r", 4, 2, 3, (("touch", "zero"),), False, None)
    assert (cfg.backend, cfg.episode_timeout_s, cfg.ray_address) == ("ray", 60.0, "auto")
    assert config_from_args(parser.parse_args(["eval", "--run", "r"])).episodes == 50


def test_a_named_checkpoint_is_evaluated_and_a_missing_one_refused(tiny_run):
    run_dir, root = tiny_run
    res = run(_cfg(run_dir, root / "ck.json", seeds=1, episodes=1, max_steps=2, video_episodes=0,
                   checkpoint="step_0000002"))
    assert res["checkpoint_step"] == 2
    for bad in ("step_0000009", "../eval", "latest"):
        with pytest.raises(ValueError, match="checkpoint"):
            run(_cfg(run_dir, root / "x.json", checkpoint=bad))


def test_max_steps_beyond_the_task_limit_sets_the_env_time_limit(tiny_run):
    """--max-steps longer than the task's episode was silently cut at the task's limit (the env
    truncated first); the worker's env now truncates at max_steps."""
    from tacbench.evaluation.policy_eval import _resolve, _Worker

    run_dir, root = tiny_run
    res = _resolve(_cfg(run_dir, root / "long.json", max_steps=250))
    worker = _Worker({**res, "checkpoint": None})
    try:
        assert res["max_steps"] == 250 and worker.env.unwrapped.max_episode_steps == 250
    finally:
        worker.close()
