"""The package's top level: lazy imports and Gymnasium ids, and the optional-dependency hints."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from tacbench import _deps


def test_importing_a_low_layer_imports_no_task():
    code = ("import sys, tacbench.sim, tacbench.sensors\n"
            "loaded = sorted(m for m in sys.modules if m.startswith('tacbench.tasks')"
            " or m.startswith('tacbench.envs'))\n"
            "assert not loaded, loaded")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_lazy_names_see_every_task_and_gymnasium_ids_match_the_registry():
    code = ("import gymnasium as gym, tacbench\n"
            "ids = sorted(k for k in gym.registry if k.startswith('TacBench/'))\n"
            "from tacbench.envs import gym_id\n"
            "tasks = tacbench.list_tasks()\n"
            "assert len(tasks) == 15 and len(tacbench.list_tasks(platform='panda')) == 14, tasks\n"
            "assert ids == sorted(gym_id(t) for t in tasks), (ids, tasks)\n"
            "assert type(tacbench.make('stack_cube', observe_rgb=False)).__name__ == 'TacBenchEnv'\n"
            "env = gym.make('TacBench/PegInsertion-v0', observe_rgb=False)\n"
            "assert env.unwrapped.task.name == 'peg_insertion'\n"
            "assert tacbench.EnvConfig and tacbench.make_vec and 'gelsight_mini' in tacbench.list_sensors()")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def test_unknown_attribute_is_an_attribute_error():
    import tacbench

    with pytest.raises(AttributeError, match="no_such_name"):
        tacbench.no_such_name  # noqa: B018
    assert {"make", "list_tasks", "__version__"} <= set(dir(tacbench))


@pytest.fixture
def nothing_imports(monkeypatch):
    def missing(name, *args):
        raise ModuleNotFoundError(f"No module named {name!r}")

    monkeypatch.setattr(importlib, "import_module", missing)


@pytest.mark.parametrize("module, extra, package", [("imageio.v2", "viz", "imageio"), ("imageio", "viz", "imageio"),
                                                    ("pyarrow.parquet", "lerobot", "pyarrow"),
                                                    ("safetensors.torch", "train", "safetensors"),
                                                    ("zarr", "data", "zarr")])
def test_missing_module_hint_names_the_pip_package_and_the_extra(nothing_imports, module, extra, package):
    with pytest.raises(ImportError) as err:
        _deps.require(module, "a test")
    msg = str(err.value)
    assert f"'{module}' is needed for a test" in msg and f"pip install 'tacbench[{extra}]'" in msg
    alternative = msg.split("(or: pip install ")[1]
    assert alternative.lstrip("'").startswith(package) and (module == package or module not in alternative)


def test_unknown_module_hint_names_its_top_level_package(nothing_imports):
    with pytest.raises(ImportError, match=r"Install it with: pip install somepkg$"):
        _deps.require("somepkg.sub")
