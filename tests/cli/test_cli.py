import json

import pytest

from tacbench.cli.main import main


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "stack_cube" in out and "TacBench/StackCube-v0" in out


def test_demo_writes_video(tmp_path, capsys):
    out = tmp_path / "demo.mp4"
    assert main(["demo", "--task", "stack_cube", "--out", str(out), "--no-progress"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["success"] is True
    assert out.stat().st_size > 10_000
    import imageio

    frames = imageio.mimread(out, memtest=False)
    assert len(frames) == result["steps"] + 1


def test_demo_with_the_mesh_robot(tmp_path, capsys):
    from tacbench.sim import visual

    if not visual.mesh_available():
        pytest.skip("pip install 'tacbench[visual]'")
    out = tmp_path / "mesh.mp4"
    code = main(["demo", "--task", "stack_cube", "--robot-visual", "mesh", "--steps", "3", "--out", str(out),
                 "--no-progress"])
    result = json.loads(capsys.readouterr().out)
    assert code == 1 and result["robot_visual"] == "mesh" and result["steps"] == 3  # 3 steps cannot succeed
    assert out.stat().st_size > 1000


def test_demo_unknown_task(capsys):
    assert main(["demo", "--task", "nope"]) == 2
    assert "valid tasks" in capsys.readouterr().err


def test_demo_rejects_bad_steps(capsys):
    assert main(["demo", "--steps", "0", "--no-progress"]) == 2
    assert "max_steps" in capsys.readouterr().err


def test_the_command_line_needs_no_optional_dependency_to_start():
    """`pip install tacbench[viz]` must run `tacbench demo`: building the parser imports none of
    the heavy extras (torch, zarr, ray)."""
    import subprocess
    import sys

    code = ("import sys; from tacbench.cli.main import build_parser; build_parser(); "
            "print(sorted(m for m in ('torch', 'zarr', 'ray') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_bad_paths_and_values_exit_2_with_a_message(tmp_path, capsys):
    pytest.importorskip("zarr")
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["dataset", "info", str(afile)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert main(["collect", "--task", "stack_cube", "--episodes", "1", "--out", str(afile / "x"), "--no-progress"]) == 2
    assert "afile" in capsys.readouterr().err
    for depths in ("100", "nan", "-1", "a,b"):
        assert main(["tactile", "--sensor", "flexitac", f"--depths={depths}", "--out", str(tmp_path / "t.png")]) == 2
        assert "depths" in capsys.readouterr().err
    assert not (tmp_path / "t.png").exists()
