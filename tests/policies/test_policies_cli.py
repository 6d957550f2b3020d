"""`tacbench train` argument parsing and one tiny run through the command."""

import argparse
import json

import pytest

from tacbench.policies.cli import _cmd_train, add_parsers, config_from_args


def _parse(*argv):
    parser = argparse.ArgumentParser()
    add_parsers(parser.add_subparsers(dest="command"))
    return parser.parse_args(["train", *argv])


def test_preset_and_overrides():
    cfg = config_from_args(_parse("--policy", "cma", "--data", "d", "--out", "o", "--preset", "paper",
                                  "--steps", "12", "--no-gates", "--modalities", "vision,proprio"))
    assert cfg.preset == "paper" and cfg.steps == 12 and cfg.policy_cfg.gates is False
    assert cfg.policy_cfg.modalities == ("vision", "proprio") and cfg.policy_cfg.encoder.base_channels == 64
    with pytest.raises(ValueError, match="--no-gates applies to cma"):
        config_from_args(_parse("--policy", "cp", "--data", "d", "--out", "o", "--no-gates"))


def test_prediction_default_per_preset_and_override():
    base = ("--policy", "transformer", "--data", "d", "--out", "o")
    assert config_from_args(_parse(*base, "--preset", "cpu")).policy_cfg.prediction == "sample"
    assert config_from_args(_parse(*base, "--preset", "paper")).policy_cfg.prediction == "epsilon"
    cfg = config_from_args(_parse(*base, "--preset", "cpu", "--prediction", "epsilon"))
    assert cfg.policy_cfg.prediction == "epsilon"


def test_cpu_preset_steps_per_architecture():
    """The cpu preset's budget: 6000 steps for the transformer, 3000 for the slower UNet and
    mixture-of-transformer architectures; --steps still overrides."""
    steps = {p: config_from_args(_parse("--policy", p, "--data", "d", "--out", "o", "--preset", "cpu")).steps
             for p in ("transformer", "early_fusion", "cp", "cma")}
    assert steps == {"transformer": 6000, "early_fusion": 3000, "cp": 3000, "cma": 3000}
    cfg = config_from_args(_parse("--policy", "cma", "--data", "d", "--out", "o", "--preset", "cpu", "--steps", "50"))
    assert cfg.steps == 50


def test_train_command_runs(tiny_store, tmp_path, capsys):
    args = _parse("--policy", "early_fusion", "--data", str(tiny_store), "--out", str(tmp_path / "run"),
                  "--steps", "2", "--batch-size", "4", "--camera-size", "8x8", "--tactile-size", "8x8",
                  "--no-progress")
    assert _cmd_train(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["step"] == 2 and out["preset"] == "smoke"
    spec = json.loads((tmp_path / "run" / "config.json").read_text())["feature_spec"]
    assert spec["obs"]["rgb"]["shape"] == [3, 8, 8] and spec["obs"]["tactile_left"]["shape"] == [3, 8, 8]


def test_threads_option():
    base = ("--policy", "transformer", "--data", "d", "--out", "o", "--preset", "cpu")
    assert config_from_args(_parse(*base)).threads == 1  # the documented default: one job per core
    assert config_from_args(_parse(*base, "--threads", "3")).threads == 3
    assert config_from_args(_parse(*base, "--threads", "torch")).threads is None  # torch's own default
    for bad in ("0", "-1", "many"):
        with pytest.raises(SystemExit):
            _parse(*base, "--threads", bad)


def test_set_threads_sets_and_reports_torch_threads():
    import torch

    from tacbench.training.loop import set_threads

    before = torch.get_num_threads()
    try:
        assert set_threads(1) == 1 == torch.get_num_threads()
        assert set_threads(None) == 1  # None leaves the count alone
        with pytest.raises(ValueError, match="threads"):
            set_threads(0)
    finally:
        torch.set_num_threads(before)
