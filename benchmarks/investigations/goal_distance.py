"""Does the reachability planner's score point along the expert's own path? On the expert's
successful rollouts from the frozen evaluation seeds, up to the step at which success has held,
compare two H-step futures the planner could pick at every step t: following the expert (its
frame t + H) and standing still (frame t), by their camera-frame MSE to the goal it ranks by:

* ``held_success`` (the paper's v*): the frame at held success;
* ``progress``: the sub-goal :class:`~tacbench.worldmodels.reachability.ProgressGoal` gives at t
  (the expert's frame H steps past the one nearest frame t).

With a perfect world model, a greedy planner follows the expert only where following scores the
smaller distance. Printed per task and goal: the share of steps where it does, and per tenth of
the path the mean distance of the current frame to the goal (x 1e3).

    python benchmarks/investigations/goal_distance.py --tasks sliding_door_open pulling_door_open --episodes 5
"""

from __future__ import annotations

import argparse

import numpy as np


def margins(task: str, episodes: int, size: tuple[int, int], horizon: int) -> dict[str, list[np.ndarray]]:
    """Per goal and episode, (T, 2) per step t: (distance of frame t, distance of frame t + H)."""
    import tacbench
    from tacbench._protocol import eval_env_seed
    from tacbench.worldmodels.reachability import ProgressGoal
    from tacbench.worldmodels.rollout import expert_rollout_held

    env = tacbench.make(task, sensor="none", camera_size=size)
    out: dict[str, list[np.ndarray]] = {"held_success": [], "progress": []}
    mse = lambda a, b: float(((a - b) ** 2).mean())
    for e in range(episodes):
        frames, success, held = expert_rollout_held(env, eval_env_seed(0, e))
        if not success or held is None:
            continue
        path = np.stack([f["rgb"] for f in frames[:held + 1]]).astype(np.float32) / 255.0
        ahead = lambda t: path[min(t + horizon, len(path) - 1)]
        out["held_success"].append(np.array([(mse(path[t], path[-1]), mse(ahead(t), path[-1]))
                                             for t in range(len(path) - 1)]))
        goal, rows = ProgressGoal(path, horizon), []
        for t in range(len(path) - 1):
            g = goal(path[t])
            rows.append((mse(path[t], g), mse(ahead(t), g)))
        out["progress"].append(np.array(rows))
    env.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", nargs="+", default=["sliding_door_open", "pulling_door_open"])
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--size", type=int, default=64, help="camera size (the `cpu` world models': 64)")
    p.add_argument("--horizon", type=int, default=8, help="H of the planner (the `cpu` world models': 8)")
    p.add_argument("--bins", type=int, default=10)
    args = p.parse_args()
    print("| task | goal | episodes | steps where following the expert scores nearer than standing still | "
          "distance of the current frame to the goal x 1e3, per tenth of the path |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        for goal, runs in margins(task, args.episodes, (args.size, args.size), args.horizon).items():
            if not runs:
                print(f"| {task} | {goal} | 0 | - | - |")
                continue
            follow = np.mean([np.mean(r[:, 1] < r[:, 0]) for r in runs])
            bins = np.mean([[b.mean() for b in np.array_split(r[:, 0], args.bins)] for r in runs], axis=0)
            profile = " ".join(f"{1e3 * b:.1f}" for b in bins)
            print(f"| {task} | {goal} | {len(runs)} | {100 * follow:.0f}% | {profile} |")


if __name__ == "__main__":
    main()
