"""The trainer: learning, checkpoints that round-trip and resume exactly."""

import csv
import dataclasses
import itertools
import json

import pytest
import torch
from conftest import tiny_config

from tacbench.policies.checkpoint import load_policy
from tacbench.policies.recipe import TrainConfig, config_from_dict, config_to_dict, paper, smoke
from tacbench.policies.train import run
from tacbench.training.checkpoint import latest_checkpoint
from tacbench.training.loop import batch_indices, lr_factor


def _cfg(store, out, policy="early_fusion", **kw):
    base = TrainConfig(policy=policy, policy_cfg=tiny_config(policy), data=str(store), out=str(out), steps=8,
                       batch_size=8, lr=1e-3, warmup_steps=2, ema_decay=0.9, action_horizon=8,
                       checkpoint_every=4, log_every=1, progress=False)
    return dataclasses.replace(base, **kw)


def test_presets_are_frozen_and_serialise():
    from tacbench.policies.recipe import PRESETS

    assert set(PRESETS) == {"smoke", "cpu", "paper"}
    for preset in PRESETS.values():
        cfg = preset("cma", data="d", out="o", steps=7)
        assert cfg.steps == 7 and cfg.policy_cfg.gates
        with pytest.raises(dataclasses.FrozenInstanceError):
            cfg.steps = 3
        assert config_from_dict(json.loads(json.dumps(config_to_dict(cfg)))) == cfg
    assert smoke().camera_size == (32, 32) and paper().camera_size is None


def test_lr_schedule_warms_up_then_decays_to_zero():
    f = [lr_factor(s, 10, 100) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0) and f[10] == pytest.approx(1.0)
    assert all(a >= b for a, b in itertools.pairwise(f[10:])) and lr_factor(100, 10, 100) == pytest.approx(0.0)


def test_batch_order_is_a_function_of_seed_and_step():
    epoch = [i for s in range(4) for i in batch_indices(40, 10, 0, s)]
    assert sorted(epoch) == list(range(40))
    assert batch_indices(40, 10, 0, 5) == batch_indices(40, 10, 0, 5) != batch_indices(40, 10, 1, 5)
    assert len(batch_indices(5, 8, 0, 0)) == 8  # smaller than a batch: repeated


@pytest.mark.parametrize("policy", ["early_fusion", "cma"])
def test_training_reduces_the_loss(tiny_store, tmp_path, policy):
    summary = run(_cfg(tiny_store, tmp_path / "run", policy, steps=60, lr=3e-3, batch_size=16, warmup_steps=5,
                       log_every=10, checkpoint_every=60))
    rows = list(csv.DictReader((tmp_path / "run" / "loss.csv").open()))
    assert len(rows) == 6 and summary["step"] == 60
    first, last = float(rows[0]["loss"]), float(rows[-1]["loss"])
    assert last < 0.85 * first, (first, last)


def test_checkpoint_round_trip_gives_identical_actions(tiny_store, tmp_path):
    from tacbench.data.dataset import default_collate

    summary = run(_cfg(tiny_store, tmp_path / "run", "cp", steps=4))
    policy, info = load_policy(summary["run"])
    again, _ = load_policy(summary["run"])
    assert info["step"] == 4 and info["train_cfg"].policy == "cp"
    from tacbench.policies.train import _dataset

    ds = _dataset(info["train_cfg"])
    assert info["spec"] == ds.feature_spec and info["normalizer"].to_dict() == ds.normalizer.to_dict()
    obs = default_collate([ds[i] for i in (0, 5, 11)])["obs"]
    a = policy.sample(obs, generator=torch.Generator().manual_seed(0))
    b = again.sample(obs, generator=torch.Generator().manual_seed(0))
    assert torch.equal(a, b)
    raw, _ = load_policy(summary["run"], ema=False)
    assert not torch.equal(a, raw.sample(obs, generator=torch.Generator().manual_seed(0)))  # EMA differs


def test_resume_equals_an_uninterrupted_run(tiny_store, tmp_path):
    from safetensors.torch import load_file

    straight = run(_cfg(tiny_store, tmp_path / "a", "transformer"))
    run(_cfg(tiny_store, tmp_path / "b", "transformer", stop_at=4))
    assert latest_checkpoint(tmp_path / "b").name == "step_0000004"
    resumed = run(_cfg(tiny_store, tmp_path / "b", "transformer"))
    assert resumed["start_step"] == 4 and resumed["step"] == straight["step"] == 8
    for name in ("model.safetensors", "ema.safetensors"):
        a = load_file(latest_checkpoint(tmp_path / "a") / name)
        b = load_file(latest_checkpoint(tmp_path / "b") / name)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    rows_a = [r["loss"] for r in csv.DictReader((tmp_path / "a" / "loss.csv").open())]
    rows_b = [r["loss"] for r in csv.DictReader((tmp_path / "b" / "loss.csv").open())]
    assert rows_a == rows_b


def test_resume_refuses_a_different_configuration(tiny_store, tmp_path):
    run(_cfg(tiny_store, tmp_path / "r", steps=2))
    with pytest.raises(ValueError, match="different configuration"):
        run(_cfg(tiny_store, tmp_path / "r", steps=4, lr=5e-3))


def test_cp_router_only_retraining_keeps_experts(tiny_store, tmp_path):
    from safetensors.torch import load_file

    first = run(_cfg(tiny_store, tmp_path / "experts", "cp", steps=2))
    cfg = _cfg(tiny_store, tmp_path / "router", "cp", steps=3, init_from=first["run"],
               policy_cfg=tiny_config("cp", freeze_experts=True))
    run(cfg)
    before = load_file(latest_checkpoint(tmp_path / "experts") / "ema.safetensors")
    after = load_file(latest_checkpoint(tmp_path / "router") / "model.safetensors")
    assert all(torch.equal(before[k], after[k]) for k in before if not k.startswith("router."))
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("router."))


@pytest.mark.parametrize("policy", ["cp"])
def test_torchrun_two_processes_train_the_same_weights_as_one(tiny_store, tmp_path, policy):
    """Data parallelism (DDP over Gloo on loopback): 2 ranks x 4 samples give the weights of one
    process with the global batch of 8, and only rank 0 writes the run."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    from safetensors.torch import load_file

    script = Path(__file__).with_name("ddp_train.py")
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "MASTER_ADDR": "127.0.0.1", "OMP_NUM_THREADS": "1"}
    one = subprocess.run([sys.executable, str(script), str(tiny_store), str(tmp_path / "one"), policy],
                         env=env, capture_output=True, text=True, timeout=300)
    assert one.returncode == 0, one.stderr[-3000:]
    two = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                          str(script), str(tiny_store), str(tmp_path / "two"), policy],
                         env=env, capture_output=True, text=True, timeout=300)
    assert two.returncode == 0, two.stderr[-3000:]
    assert "world_size 2 rank 0" in two.stdout and "world_size 2 rank 1" in two.stdout
    a = load_file(str(latest_checkpoint(tmp_path / "one") / "model.safetensors"))
    b = load_file(str(latest_checkpoint(tmp_path / "two") / "model.safetensors"))
    assert a.keys() == b.keys()
    moved = max(float((a[k] - load_file(str(tmp_path / "one" / "checkpoints" / "step_0000002"
                                            / "model.safetensors"))[k]).abs().max()) for k in a)
    assert moved > 1e-4  # the weights changed between steps 2 and 4 ...
    for k in a:  # ... identically in both runs
        torch.testing.assert_close(a[k], b[k], atol=2e-5, rtol=1e-4)
    rows = list(csv.DictReader((tmp_path / "two" / "loss.csv").open()))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4]


def test_a_run_without_steps_is_refused_before_writing_anything(tiny_store, tmp_path):
    with pytest.raises(ValueError, match="steps must be >= 1, got 0"):
        run(_cfg(tiny_store, tmp_path / "run", steps=0))
    assert not (tmp_path / "run").exists()


def test_resume_accepts_the_same_data_by_another_path(tmp_path, monkeypatch):
    """A run trained on ``runs/x/data`` resumes when the same store is named by its absolute
    path (and the other way round); another store is still refused."""
    import json

    from tacbench.training.loop import CONFIG_FILE, check_resume

    monkeypatch.chdir(tmp_path)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / CONFIG_FILE).write_text(json.dumps({"train": {"data": "runs/x/data", "lr": 1e-3}}))
    check_resume(tmp_path / "run", {"data": str(tmp_path / "runs" / "x" / "data"), "lr": 1e-3}, ())
    with pytest.raises(ValueError, match=r"different configuration \(data\)"):
        check_resume(tmp_path / "run", {"data": str(tmp_path / "runs" / "y" / "data"), "lr": 1e-3}, ())
