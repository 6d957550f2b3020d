"""Checkpoint pointers: nothing outside the run is followed, and a broken pointer is an error
naming the file and the checkpoints that exist, never a silent restart from step 0."""

import dataclasses

import pytest
from conftest import tiny_config

from tacbench.cli.main import main
from tacbench.policies.checkpoint import load_policy
from tacbench.policies.train import TrainConfig, run
from tacbench.training.checkpoint import CheckpointError, latest_checkpoint


@pytest.fixture(scope="module")
def trained(tiny_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("ck") / "run"
    cfg = TrainConfig(policy="transformer", policy_cfg=tiny_config("transformer"), data=str(tiny_store), out=str(out),
                      steps=4, batch_size=4, lr=1e-3, warmup_steps=1, action_horizon=8, checkpoint_every=2,
                      log_every=1, progress=False)
    run(cfg)
    return cfg, out


def _copy(trained, tmp_path):
    import shutil

    cfg, out = trained
    dst = tmp_path / "run"
    shutil.copytree(out, dst)
    return dataclasses.replace(cfg, out=str(dst)), dst


def test_the_pointer_names_a_complete_checkpoint(trained):
    assert latest_checkpoint(trained[1]).name == "step_0000004"


@pytest.mark.parametrize("text", ["../../etc", "/tmp", "step_0000004/../../x", "garbage", "step_0000009"])
def test_a_pointer_outside_the_run_or_dangling_is_refused(trained, tmp_path, text):
    cfg, dst = _copy(trained, tmp_path)
    (dst / "checkpoints" / "latest").write_text(text)
    with pytest.raises(CheckpointError, match=r"latest names .*step_0000002.*step_0000004"):
        latest_checkpoint(dst)
    loss_before = (dst / "loss.csv").read_text()
    with pytest.raises(CheckpointError):
        run(cfg)  # no silent restart from step 0
    assert (dst / "loss.csv").read_text() == loss_before
    with pytest.raises(CheckpointError):
        load_policy(dst)


def test_a_named_checkpoint_must_be_a_plain_name(trained):
    _, out = trained
    assert load_policy(out, checkpoint="step_0000002")[1]["step"] == 2
    for bad in ("../run/checkpoints/step_0000002", "step_0000002/", "latest"):
        with pytest.raises(CheckpointError, match="not a checkpoint name"):
            load_policy(out, checkpoint=bad)


def test_a_missing_pointer_with_checkpoints_is_refused_and_the_fix_works(trained, tmp_path):
    cfg, dst = _copy(trained, tmp_path)
    (dst / "checkpoints" / "latest").unlink()
    with pytest.raises(CheckpointError, match=r"echo step_0000004 >"):
        run(cfg)
    (dst / "checkpoints" / "latest").write_text("step_0000002")  # the documented way to resume
    assert run(cfg)["start_step"] == 2


def test_an_incomplete_checkpoint_is_not_followed(trained, tmp_path):
    _, dst = _copy(trained, tmp_path)
    (dst / "checkpoints" / "step_0000004" / "ema.safetensors").unlink()
    with pytest.raises(CheckpointError, match=r"missing \['ema.safetensors'\]"):
        latest_checkpoint(dst)


def test_the_cli_exits_2_naming_the_pointer(trained, tmp_path, capsys):
    _, dst = _copy(trained, tmp_path)
    (dst / "checkpoints" / "latest").write_text("../..")
    assert main(["eval", "--run", str(dst), "--episodes", "1", "--seeds", "1", "--out", str(tmp_path / "e.json"),
                 "--no-progress"]) == 2
    assert "checkpoints/latest" in capsys.readouterr().err


@pytest.mark.parametrize("name, content", [
    ("checkpoints/step_0000004/ema.safetensors", b"garbage"),
    ("checkpoints/step_0000004/ema.safetensors", None),  # truncated
    ("config.json", b"{not json"),
    ("config.json", b"[1, 2]"),
])
def test_damaged_run_files_are_named_in_the_error(trained, tmp_path, name, content):
    _, dst = _copy(trained, tmp_path)
    path = dst / name
    path.write_bytes(path.read_bytes()[:100] if content is None else content)
    with pytest.raises(CheckpointError, match=name.split("/")[-1]):
        load_policy(dst)
    assert main(["eval", "--run", str(dst), "--episodes", "1", "--seeds", "1", "--out", str(tmp_path / "e.json"),
                 "--no-progress"]) == 2


@pytest.mark.parametrize("content", [b"garbage", b""])
def test_a_damaged_training_state_is_named_on_resume(trained, tmp_path, content):
    cfg, dst = _copy(trained, tmp_path)
    (dst / "checkpoints" / "step_0000004" / "state.pt").write_bytes(content)
    with pytest.raises(CheckpointError, match=r"step_0000004/state\.pt"):
        run(dataclasses.replace(cfg, steps=6))
