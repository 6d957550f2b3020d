"""`tacbench collect` and `tacbench dataset {info,video,export-lerobot}` (parsers from
tacbench.cli.data_cmds, run the way tacbench.cli.main runs commands)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from tacbench.cli.data_cmds import add_parsers
from tacbench.data import EpisodeStore

pytest.importorskip("zarr")  # the episode store needs zarr v3 (the `data` extra)


def cli(argv):
    parser = argparse.ArgumentParser(prog="tacbench")
    add_parsers(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, ImportError, RuntimeError) as err:  # as tacbench.cli.main does
        print(f"tacbench {args.command}: error: {err}")
        return 2


def test_collect_command(tmp_path, capsys):
    out = tmp_path / "ds"
    code = cli(["collect", "--task", "stack_cube", "--sensor", "none", "--episodes", "2", "--workers", "2",
                "--out", str(out), "--env-option", "observe_rgb=False", "--no-progress"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["episodes"] == 2 and summary["errors"] == 0
    assert EpisodeStore.open(out).complete
    # Unfinished target (too-short episodes): exit code 1, failures reported.
    code = cli(["collect", "--episodes", "1", "--max-attempts", "2", "--out", str(tmp_path / "short"),
                "--env-option", "observe_rgb=False", "--env-option", "max_episode_steps=5", "--no-progress"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 1 and summary["failures"] == 2 and not summary["target_met"]


def test_collect_progress_bar(tmp_path, capsys):
    cli(["collect", "--episodes", "2", "--out", str(tmp_path / "ds"), "--env-option", "observe_rgb=False"])
    err = capsys.readouterr().err
    assert "collect stack_cube/none" in err and "ep_min=" in err and "success=100%" in err


def test_info_command(rgb_store, capsys):
    assert cli(["dataset", "info", str(rgb_store), "--verify"]) == 0
    text = capsys.readouterr().out
    assert "task stack_cube, sensor none" in text and "episodes 2 (2 successful)" in text
    assert "rgb" in text and "(64, 64, 3)" in text and "verified 2 episodes" in text
    assert cli(["dataset", "info", str(rgb_store), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    store = EpisodeStore.open(rgb_store)
    assert info["frames"] == sum(r.length for r in store.episodes()) and info["success_rate"] == 1.0
    assert info["keys"]["rgb"]["shape"] == [64, 64, 3] and info["keys"]["rgb"]["bytes"] > 0
    assert info["complete"] and info["bytes_per_frame"] > 0


def test_video_command(rgb_store, tmp_path, capsys):
    imageio = pytest.importorskip("imageio")
    out = tmp_path / "ep1.gif"
    assert cli(["dataset", "video", str(rgb_store), "--episode", "1", "--out", str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    store = EpisodeStore.open(rgb_store)
    frames = imageio.mimread(out)
    assert len(frames) == store.episodes()[1].length == result["frames"]
    assert np.asarray(frames[0]).shape[:2] == (64, 64)
    assert cli(["dataset", "video", str(rgb_store), "--episode", "7"]) == 2
    assert "episode 7 out of range" in capsys.readouterr().out


def test_export_command(rgb_store, tmp_path, capsys):
    pytest.importorskip("pyarrow")
    pytest.importorskip("pandas")
    out = tmp_path / "lerobot"
    assert cli(["dataset", "export-lerobot", str(rgb_store), "--out", str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and (out / "meta" / "info.json").exists()
    assert cli(["dataset", "export-lerobot", str(rgb_store), "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().out


def test_bad_input_exits_2_with_a_message(tmp_path, capsys):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "a.txt").write_text("x")
    assert cli(["dataset", "info", str(tmp_path / "junk")]) == 2
    assert "not a Tac-Bench episode store" in capsys.readouterr().out
    assert cli(["collect", "--episodes", "1", "--out", str(tmp_path / "junk"), "--no-progress",
                "--env-option", "observe_rgb=False"]) == 2
    assert "refusing to write into it" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        cli(["collect", "--out", str(tmp_path / "x"), "--env-option", "novalue"])
