"""Expert success rate of every task with every sensor, over the same seeds.

    python benchmarks/expert_success.py --episodes 50 [--tasks a,b] [--sensors x,y] [--action-noise 0.1]

Episodes end once success has held for the task's hold time (``terminate_on_success``), as in
demonstration collection. Prints a Markdown table: held successes, episodes that became unstable,
mean steps to success (successful episodes). ``--action-noise SIGMA`` runs the experts as
noise-injected collection does (``tacbench collect --action-noise``: Gaussian noise on the
executed arm action, same seeds).
"""

from __future__ import annotations

import argparse

import numpy as np

import tacbench
from tacbench.data.collect import run_expert_episode


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--tasks", default=",".join(tacbench.list_tasks()))
    parser.add_argument("--sensors", default=",".join(tacbench.list_sensors()))
    parser.add_argument("--action-noise", type=float, default=0.0)
    args = parser.parse_args()
    print(f"action noise sigma = {args.action_noise}")
    print("| task | sensor | success (held 0.5 s) | sim unstable | mean steps to success |")
    print("|---|---|---|---|---|")
    for task in args.tasks.split(","):
        for sensor in args.sensors.split(","):
            env = tacbench.make(task, sensor=sensor, observe_rgb=False, terminate_on_success=True)
            wins = unstable = 0
            steps = []
            for seed in range(args.episodes):
                _, info = run_expert_episode(env, seed, stop_on_success=True, action_noise=args.action_noise)
                wins += info["success"]
                unstable += info["sim_unstable"]
                if info["success"]:
                    steps.append(info["steps"])
            n = args.episodes
            mean = f"{np.mean(steps):.0f}" if steps else "-"
            print(f"| `{task}` | `{sensor}` | {wins}/{n} | {unstable}/{n} | {mean} |", flush=True)
            env.close()


if __name__ == "__main__":
    main()
