"""Reward audit of every task (the rollouts are those of ``benchmarks/reward_audit.py``).

For each task, on evaluation seed 0's first episode (``eval_env_seed(0, 0)``, sensor ``none``,
full episodes), with the expert, a uniformly random policy and the zero action:

* bounded: every per-step reward is finite and within the task's ``REWARD_RANGE`` (lo, hi);
  it is exactly hi while the success predicate holds and below hi everywhere else, so no state
  short of success pays as much as success;
* the expert's return exceeds the better of the random policy's and the zero action's by at
  least ``MARGIN`` = 20 % of T (hi - lo), the widest span of returns the reward allows;
* no farming: stopped where holding its last reward would pay most (``best_hold_step``), the
  expert's episode continued by holding still (the zero action, or zero motion with its grip
  kept), and, for the insertion family, the scripted ``beside`` probe (the connector held beside
  the socket, below its mouth), each earn less than the expert's successful episode unless
  they reach the success predicate themselves (then they are a solution, not farming);
* ``rl_tuned`` is exactly the audit's rule (see :class:`~tacbench.tasks.base.Task`): the
  expert's mean reward never falls by more than ``PHASE_DROP`` = 5 % of hi from one phase visit
  to the next before success, and the zero action earns less than ``ZERO_PAYS`` = 10 % of T hi.

The slow test repeats all of it over three episodes with the farming attempts from every
expert phase's first entry as well (``python benchmarks/reward_audit.py`` prints the table).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import tacbench
from tacbench.evaluation.policy_eval import eval_env_seed
from tacbench.tasks import Task, get_task, list_tasks
from tacbench.tasks._insertion import InsertionTask

_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "reward_audit.py"
_spec = importlib.util.spec_from_file_location("reward_audit", _PATH)
ra = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = ra  # dataclasses look their module up
_spec.loader.exec_module(ra)

MARGIN = 0.2
PHASE_DROP = 0.05
ZERO_PAYS = 0.1
TASKS = list_tasks()
# The tasks the audit finds well-formed (Task.rl_tuned): all of them, since the insertion
# family's approach terms are paid only while a pad touches the connector.
RL_TUNED = set(TASKS)


# --- declarations (no simulation) -----------------------------------------------------------
def test_reward_range_is_declared_by_every_task():
    assert Task.REWARD_RANGE == (-np.inf, np.inf) and Task.rl_tuned is False
    for task in TASKS:
        cls = get_task(task)
        lo, hi = cls.REWARD_RANGE
        assert np.isfinite([lo, hi]).all() and lo < hi, task
        assert isinstance(cls.rl_tuned, bool), task


def test_list_tasks_filters_by_rl_tuned():
    every = list_tasks()
    assert every == sorted(every) and len(every) == 15
    tuned, rest = list_tasks(rl_tuned=True), list_tasks(rl_tuned=False)
    assert set(tuned) == RL_TUNED and tuned == sorted(tuned)
    assert sorted(tuned + rest) == every and not set(tuned) & set(rest)
    assert tacbench.list_tasks(rl_tuned=True) == tuned
    with pytest.raises(ValueError, match="rl_tuned"):
        list_tasks(rl_tuned="yes")


def test_insertion_depth_counts_only_in_the_hole():
    """The flaw the audit found, fixed: the tip 45 mm beside the axis and 20 mm below the mouth
    plane (a connector held beside the socket, or dropped) used to earn 2.57 per step, more than
    the tip on the axis 12 mm above the mouth (1.76, where the expert aligns); the depth term now
    counts only within LATERAL_TOL of the axis, for every insertion task."""
    for name in ("peg_insertion", "usb_insertion", "plug_insertion", "blind_insertion", "bulb_assembly"):
        task = get_task(name)()
        beside = {"success": False, "seated": False, "lateral_error": 0.045, "insertion_depth": 0.02,
                  "axis_error": 0.0, "plug_in_hand": True}
        above = {**beside, "lateral_error": 0.0, "insertion_depth": -0.012}
        inside = {**beside, "lateral_error": 0.5 * task.LATERAL_TOL, "insertion_depth": 0.5 * task.SUCCESS_DEPTH}
        assert task.dense_reward(None, beside) == pytest.approx(0.57, abs=0.01), name
        assert task.dense_reward(None, above) == pytest.approx(1.76, abs=0.01), name
        assert task.dense_reward(None, inside) > 2.5, name  # inside the hole, half way: 1 + 2 * 0.5 + ...
        # A dropped connector earns the floor wherever it lies, even aligned on the socket's top.
        dropped = {**above, "lateral_error": 0.002, "insertion_depth": -0.001, "plug_in_hand": False}
        assert task.dense_reward(None, dropped) == -0.5, name


# --- rollouts -------------------------------------------------------------------------------
def _check_bounds(ep, lo: float, hi: float, what: str) -> None:
    r, now = np.asarray(ep.rewards), np.asarray(ep.success_now)
    assert np.isfinite(r).all(), what
    assert r.min() >= lo and r.max() <= hi, (what, r.min(), r.max())
    assert (r[now] == hi).all(), what
    assert (r[~now] < hi).all(), (what, r[~now].max())


def _attempts(env, expert, seed: int, every_phase: bool) -> list[tuple[str, object]]:
    starts = ra.farm_starts(expert) if every_phase else {ra.best_hold_step(expert): "best"}
    out = [(f"{label}@{t}/{mode}", ra.farm(env, expert, t, mode))
           for t, label in starts.items() if t is not None for mode in ("zero", "hold")]
    if issubclass(type(env.unwrapped.task), InsertionTask):
        out.append(("beside", ra.probe_episode(env, seed)))
    return out


def _audit(task: str, episodes: int = 1, every_phase: bool = False) -> list[dict]:
    env = tacbench.make(task, sensor="none", observe_rgb=False)
    runs = []
    for e in range(episodes):
        seed = eval_env_seed(0, e)
        expert = ra.expert_episode(env, seed)
        runs.append({
            "expert": expert,
            "random": ra.policy_episode(env, seed, "random"),
            "zero": ra.policy_episode(env, seed, "zero"),
            "attempts": _attempts(env, expert, seed, every_phase),
        })
        expert.states.clear()  # the snapshots are only needed for the attempts
    env.close()
    return runs


def _check_audit(task: str, runs: list[dict], exact: bool = True) -> None:
    """``exact``: ``rl_tuned`` must equal the rule on these episodes (the 3-episode audit);
    otherwise a tuned task must pass it, and an untuned one may pass it on a single episode."""
    cls = get_task(task)
    lo, hi = cls.REWARD_RANGE
    T = cls.max_episode_steps
    for k, run in enumerate(runs):
        expert = run["expert"]
        for name in ("expert", "random", "zero"):
            _check_bounds(run[name], lo, hi, f"{task} episode {k}: {name}")
        for label, ep in run["attempts"]:
            _check_bounds(ep, lo, hi, f"{task} episode {k}: {label}")
        if not expert.success:
            continue
        for label, ep in run["attempts"]:
            if not any(ep.success_now[ep.start:]):
                assert ep.ret < expert.ret, f"{task} episode {k}: {label} earns {ep.ret:.0f}, expert {expert.ret:.0f}"
    assert sum(run["expert"].success for run in runs) > len(runs) / 2, task
    mean = {name: np.mean([run[name].ret for run in runs]) for name in ("expert", "random", "zero")}
    assert mean["expert"] - max(mean["random"], mean["zero"]) >= MARGIN * T * (hi - lo), (task, mean)
    drop = max(ra.phase_drop(run["expert"]) for run in runs if run["expert"].success)
    zero = max(run["zero"].ret for run in runs)
    well_formed = drop <= PHASE_DROP * hi and zero < ZERO_PAYS * T * hi
    if exact or cls.rl_tuned:
        assert cls.rl_tuned == well_formed, (task, drop / hi, zero / (T * hi))


@pytest.mark.parametrize("task", TASKS)
def test_reward_audit(task):
    runs = _audit(task)
    assert runs[0]["expert"].success, task
    _check_audit(task, runs, exact=False)


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_reward_audit_three_episodes_every_phase(task):
    _check_audit(task, _audit(task, episodes=3, every_phase=True))
