"""Every task's privileged expert over 50 seeds, with every sensor (slow: hours in all).

``TACBENCH_EXPERT_SEEDS=N`` (N < 50) runs seeds 0..N-1 instead, with each bar's win count
scaled to N (rounded up) less one failure for the smaller sample (at 10 seeds: 8 of 10 for the
45-of-50 bars; blind_insertion/flexitac, 47/50 over 50 seeds, fails 2 of seeds 0-9 on an AMD
EPYC): ``.ci/run`` checks 10 seeds per task for ``none`` and ``flexitac`` on every landing."""

import math
import os
from dataclasses import dataclass

import pytest
from taskutil import nut_turns, nut_yaw, run_expert

import tacbench


@dataclass(frozen=True)
class Bar:
    """What the expert must achieve over seeds 0-49.

    wins: the least number of successful seeds (of 50). rigid, pads: the deepest interpenetration [m]
    allowed over all seeds, of rigid-rigid contacts and of contacts with the compliant pads
    (None: not checked). stable: no seed may go unstable. turns: the least number of turns of
    the nut in every successful seed (screw_nut_bolt). to_end: run every episode to its end and
    count the last step's success (otherwise an episode ends once success has held)."""

    wins: int = 45
    rigid: float | None = None
    pads: float | None = None
    stable: bool = False
    turns: float | None = None
    to_end: bool = False


BARS = {
    "ball_classification": Bar(),
    "bimanual_handover": Bar(),
    "blind_insertion": Bar(),
    "bulb_assembly": Bar(rigid=5e-4, pads=3e-3),
    "gears_assembly": Bar(rigid=5e-4, pads=3e-3),
    "hinge_door_open": Bar(),
    "object_search": Bar(),
    "peg_insertion": Bar(),
    "plug_insertion": Bar(),
    "pulling_door_open": Bar(),
    "screw_nut_bolt": Bar(wins=40, rigid=5e-4, stable=True, turns=1.0),
    "sliding_door_open": Bar(),
    "stack_cube": Bar(to_end=True),
    "test_tube_arrangement": Bar(rigid=5e-4, pads=3e-3, stable=True),
    "usb_insertion": Bar(),
}
SEEDS = int(os.environ.get("TACBENCH_EXPERT_SEEDS", "50"))


def test_every_task_has_a_bar():
    assert sorted(BARS) == tacbench.list_tasks()


@pytest.mark.slow
@pytest.mark.parametrize("sensor", tacbench.list_sensors())
@pytest.mark.parametrize("task", tacbench.list_tasks())
def test_expert_success_rate_50_seeds(task, sensor):
    bar = BARS[task]
    need = bar.wins if SEEDS >= 50 else max(1, math.ceil(bar.wins * SEEDS / 50) - 1)
    env = tacbench.make(task, sensor=sensor, observe_rgb=False, terminate_on_success=not bar.to_end)
    wins, deepest = 0, [0.0, 0.0]
    for seed in range(SEEDS):
        run = run_expert(env, seed, record=nut_yaw if bar.turns is not None else None)
        assert not (bar.stable and run.info["sim_unstable"]), seed
        if run.info["success"]:
            wins += 1
            if bar.turns is not None:
                assert nut_turns(run) >= bar.turns, (seed, nut_turns(run))
        deepest = [max(a, b) for a, b in zip(deepest, run.deepest)]
    assert wins >= need, f"{task}/{sensor}: expert succeeded on {wins}/{SEEDS} seeds (bar {need})"
    assert bar.rigid is None or deepest[0] < bar.rigid, deepest
    assert bar.pads is None or deepest[1] < bar.pads, deepest
    env.close()
