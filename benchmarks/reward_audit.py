"""Reward audit: per task, the mean episode return of the privileged expert, a uniformly random
policy, the zero action and the best farming attempt, over the first N episodes of evaluation
seed 0 (protocol v1: ``eval_env_seed(0, e)``), full episodes (no early termination).

    python benchmarks/reward_audit.py [--episodes 5] [--tasks a,b] [--sensor none] [--per-step]

Policies: ``expert`` is ``env.expert_action()``; ``random`` draws every action uniformly from
[-1, 1]^7 (a generator seeded by the episode's seed); ``zero`` is the all-zero action (the arm
holds its target; a gripper command of 0 opens the gripper, so a held object is dropped).

A *farming attempt* tries to earn reward without finishing the task: it follows the expert's
episode for t steps, then holds for the rest of it, either with the zero action (mode ``zero``:
the gripper opens) or with zero motion and the gripper command the expert last gave (``hold``:
the grip is kept). Attempts start at each phase's first entry in the expert's episode (step 0
included) and at the step where holding the last reward would pay most by the expert's own
rewards (argmax over t of sum(r[:t]) + r[t-1] (T - t)), always from a state where the success
predicate does not hold yet. For the insertion family (``InsertionTask``, bulb included) a
scripted probe (``beside``) also carries the connector 45 mm beside the socket mouth, towards
the robot, and holds it there with its tip 10 mm above the table, i.e. below the mouth but not
in the hole. An attempt whose state reaches the success predicate is a (faster) solution, not
farming, and is left out. ``best farming`` is the mean over episodes of the best attempt's
return, ``where`` its most frequent start (phase, or phase@step for the argmax step) and mode,
and ``farmed`` the number of episodes in which it out-earned the expert's successful episode.

Well-formedness statistics (the rule ``Task.rl_tuned`` is decided by, see
``tests/tasks/test_reward_audit.py``): ``zero/(T hi)``, the zero action's return as a fraction of
the largest return an episode can have (T steps at the success reward ``REWARD_RANGE[1]``),
the worst over episodes; ``phase drop``, the largest fall of the expert's mean reward from one
phase visit to the next up to its first success, over its successful episodes, as a fraction of
``REWARD_RANGE[1]``.
``--per-step`` adds the lowest and highest per-step rewards seen over all rollouts and the
highest seen where the success predicate did not hold.

Single-threaded (``OMP_NUM_THREADS=1``): about 2 minutes per episode of all 14 tasks on a
shared 2-core AMD EPYC (screw_nut_bolt, 800 steps per episode, a fifth of it).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

import tacbench
from tacbench.evaluation.policy_eval import eval_env_seed
from tacbench.sim.transforms import quat_to_mat
from tacbench.tasks import get_task
from tacbench.tasks._insertion import InsertionTask
from tacbench.tasks.base import pose_action

BESIDE = 0.045  # probe: connector tip this far beside the socket mouth [m]
BESIDE_TIP_Z = 0.010  # ... and this high above the table [m]


@dataclass
class Episode:
    """Rewards and instantaneous success flags per step and the held success at the end; for an
    expert episode also the env state before each step, the expert's phase in that state and the
    gripper command it gave."""

    rewards: list[float] = field(default_factory=list)
    success_now: list[bool] = field(default_factory=list)
    success: bool = False
    states: list[dict] = field(default_factory=list)
    phases: list[str] = field(default_factory=list)
    grips: list[np.ndarray] = field(default_factory=list)  # the gripper commands (world.gripper_dims)
    start: int = 0  # a farming attempt: the step at which it stopped following the expert

    @property
    def ret(self) -> float:
        return float(np.sum(self.rewards))


def _step(env, ep: Episode, action) -> bool:
    _, r, term, trunc, info = env.step(action)
    ep.rewards.append(float(r))
    ep.success_now.append(bool(info["success_now"]))
    ep.success = bool(info["success"])
    return bool(term or trunc)


def expert_episode(env, seed: int, keep_states: bool = True) -> Episode:
    """The expert's full episode; ``keep_states``: the env state before every step."""
    u = env.unwrapped
    env.reset(seed=seed)
    ep = Episode()
    for _ in range(u.max_episode_steps):
        if keep_states:
            ep.states.append(u.get_state())
        ep.phases.append(u.task.expert_phase)
        a = u.expert_action()
        ep.grips.append(a[list(u.world.gripper_dims)].copy())
        if _step(env, ep, a):
            break
    return ep


def policy_episode(env, seed: int, policy: str) -> Episode:
    """A full episode of ``random`` (uniform in [-1, 1]^A) or ``zero`` actions."""
    u = env.unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    ep = Episode()
    shape = env.action_space.shape
    for _ in range(u.max_episode_steps):
        a = rng.uniform(-1.0, 1.0, shape).astype(np.float32) if policy == "random" else np.zeros(shape, np.float32)
        if _step(env, ep, a):
            break
    return ep


def hold_action(env, mode: str, grips: np.ndarray) -> np.ndarray:
    """``zero``: the zero action (the grippers open); ``hold``: no motion, gripper commands kept."""
    a = np.zeros(env.action_space.shape, np.float32)
    if mode == "hold":
        a[list(env.unwrapped.world.gripper_dims)] = grips
    return a


def farm_starts(expert: Episode) -> dict[int, str]:
    """Starting step -> label of the farming attempts (see the module docstring); only steps
    whose state does not satisfy the success predicate."""
    ok = [t for t in range(len(expert.rewards)) if t == 0 or not expert.success_now[t - 1]]
    starts: dict[int, str] = {}
    for t in ok:
        p = expert.phases[t] or "start"
        if p not in starts.values():
            starts[t] = p
    t_best = best_hold_step(expert)
    if t_best is not None:
        starts.setdefault(t_best, f"{expert.phases[t_best] or 'step'}@{t_best}")
    return starts


def best_hold_step(expert: Episode) -> int | None:
    """The step t >= 1, at a state where the success predicate does not hold, that maximises
    sum(r[:t]) + r[t-1] (T - t): where holding the last reward would pay most (None if none)."""
    r = np.asarray(expert.rewards)
    cum = np.concatenate([[0.0], np.cumsum(r)])
    est = [(cum[t] + r[t - 1] * (len(r) - t), t) for t in range(1, len(r)) if not expert.success_now[t - 1]]
    return max(est)[1] if est else None


def farm(env, expert: Episode, t: int, mode: str) -> Episode:
    """Follow ``expert`` for ``t`` steps (its recorded rewards), then hold with ``mode`` to the
    end of its episode."""
    u = env.unwrapped
    u.set_state(expert.states[t])
    grip = expert.grips[t - 1] if t > 0 else expert.grips[0]
    ep = Episode(rewards=list(expert.rewards[:t]), success_now=list(expert.success_now[:t]), start=t)
    for _ in range(len(expert.rewards) - t):
        if _step(env, ep, hold_action(env, mode, grip)):
            break
    return ep


def beside_action(env) -> np.ndarray:
    """Insertion family probe: carry the connector (gripper closed) over a point ``BESIDE``
    from the socket mouth towards the robot, then down until its tip is ``BESIDE_TIP_Z`` above
    the table (below the mouth, outside the hole), and hold it there. Privileged (true poses)."""
    u = env.unwrapped
    task, world = u.task, u.world
    spos, squat = task._socket_pose(world)
    side = spos + quat_to_mat(squat) @ np.array([-BESIDE, 0.0, 0.0])
    tip = task._plug_pose(world)[0]
    high = side + np.array([0.0, 0.0, 0.02])
    low = side.copy()
    low[2] = spos[2] - task.SOCKET_TOP + BESIDE_TIP_Z
    goal = high if np.linalg.norm((tip - high)[:2]) > 0.003 and tip[2] > low[2] + 0.005 else low
    pos, quat = task._hand_goal(world, goal)
    return pose_action(world, pos, quat, close=True, speed=0.5).astype(np.float32)


def probe_episode(env, seed: int) -> Episode:
    env.reset(seed=seed)
    ep = Episode()
    for _ in range(env.unwrapped.max_episode_steps):
        if _step(env, ep, beside_action(env)):
            break
    return ep


def phase_drop(expert: Episode) -> float:
    """Largest fall of the mean reward from one phase visit (a run of steps in one phase) of the
    expert to the next [reward units], up to the first step at which the success predicate
    holds (what the expert does after that is not the reward's shaping); 0 if it never falls."""
    end = expert.success_now.index(True) if True in expert.success_now else len(expert.rewards)
    means, cur, rs = [], None, []
    for p, r in zip(expert.phases[:end], expert.rewards[:end]):
        if p != cur and rs:
            means.append(np.mean(rs))
            rs = []
        cur = p
        rs.append(r)
    means.append(np.mean(rs))
    return float(max([0.0] + [a - b for a, b in zip(means[:-1], means[1:])]))


def audit_task(task: str, episodes: int, sensor: str = "none", farming: bool = True) -> dict:
    env = tacbench.make(task, sensor=sensor, observe_rgb=False)
    cls = get_task(task)
    T = env.unwrapped.max_episode_steps
    out: dict = {"expert": [], "random": [], "zero": [], "farm": [], "where": [], "wins": 0, "farmed": 0,
                 "lo": np.inf, "hi": -np.inf, "hi_nonsuccess": -np.inf, "T": T, "zero_frac": 0.0, "drop": 0.0}

    def note(ep: Episode) -> None:
        r = np.asarray(ep.rewards)
        out["lo"], out["hi"] = min(out["lo"], r.min()), max(out["hi"], r.max())
        fail = r[~np.asarray(ep.success_now)]
        if fail.size:
            out["hi_nonsuccess"] = max(out["hi_nonsuccess"], fail.max())

    for e in range(episodes):
        seed = eval_env_seed(0, e)
        ex = expert_episode(env, seed, keep_states=farming)
        note(ex)
        out["expert"].append(ex.ret)
        out["wins"] += ex.success
        if ex.success:
            out["drop"] = max(out["drop"], phase_drop(ex) / cls.REWARD_RANGE[1])
        for policy in ("random", "zero"):
            ep = policy_episode(env, seed, policy)
            note(ep)
            out[policy].append(ep.ret)
        out["zero_frac"] = max(out["zero_frac"], out["zero"][-1] / (T * cls.REWARD_RANGE[1]))
        if farming:
            attempts = [(f"{label}/{mode}", farm(env, ex, t, mode))
                        for t, label in farm_starts(ex).items() for mode in ("zero", "hold")]
            if issubclass(cls, InsertionTask):
                attempts.append(("beside/hold", probe_episode(env, seed)))
            best = (-np.inf, "-")
            for label, ep in attempts:
                note(ep)
                if not any(ep.success_now[ep.start:]):  # one that succeeds is a solution
                    best = max(best, (ep.ret, label))
            out["farm"].append(best[0])
            out["where"].append(best[1])
            out["farmed"] += bool(ex.success and best[0] > ex.ret)
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--tasks", default=",".join(tacbench.list_tasks()))
    ap.add_argument("--sensor", default="none")
    ap.add_argument("--no-farming", action="store_true", help="skip the farming attempts")
    ap.add_argument("--per-step", action="store_true", help="add the per-step rewards seen")
    args = ap.parse_args()
    n = args.episodes
    head = ("| task | rl_tuned | steps T | REWARD_RANGE | expert (won) | random | zero | best farming | where | "
            "farmed | zero/(T hi) | phase drop |")
    if args.per_step:
        head += " per-step seen | non-success max |"
    print(f"{n} episodes per task (eval_env_seed(0, 0..{n - 1})), sensor {args.sensor}; mean return per episode\n")
    print(head)
    print("|" + "---|" * head.count(" |"))
    for task in args.tasks.split(","):
        t0 = time.time()
        res = audit_task(task, n, args.sensor, farming=not args.no_farming)
        cls = get_task(task)
        lo, hi = cls.REWARD_RANGE
        farm_txt = f"{np.mean(res['farm']):.0f}" if res["farm"] else "-"
        where = Counter(res["where"]).most_common(1)[0][0] if res["where"] else "-"
        farmed = f"{res['farmed']}/{res['wins']}" if res["farm"] else "-"
        row = (f"| {task} | {'yes' if cls.rl_tuned else 'no'} | {res['T']} | [{lo:g}, {hi:g}] | "
               f"{np.mean(res['expert']):.0f} ({res['wins']}/{n}) | {np.mean(res['random']):.0f} | "
               f"{np.mean(res['zero']):.0f} | {farm_txt} | {where} | {farmed} | {res['zero_frac']:.2f} | "
               f"{res['drop']:.2f} |")
        if args.per_step:
            row += f" [{res['lo']:.3f}, {res['hi']:.3f}] | {res['hi_nonsuccess']:.3f} |"
        print(row + f" <!-- {time.time() - t0:.0f} s -->", flush=True)


if __name__ == "__main__":
    main()
