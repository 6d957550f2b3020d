"""Expert success rate of every task with every sensor, over the same seeds.

    python benchmarks/expert_success.py --episodes 50 [--tasks a,b] [--sensors x,y]

Prints a Markdown table (success-at-end, success-ever, mean episode length in control steps).
"""

from __future__ import annotations

import argparse

import numpy as np

import tacbench


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--tasks", default=",".join(tacbench.list_tasks()))
    parser.add_argument("--sensors", default=",".join(tacbench.list_sensors()))
    args = parser.parse_args()
    print("| task | sensor | success (end) | success (ever) | mean steps |")
    print("|---|---|---|---|---|")
    for task in args.tasks.split(","):
        for sensor in args.sensors.split(","):
            env = tacbench.make(task, sensor=sensor, observe_rgb=False)
            end = ever = 0
            steps = []
            for seed in range(args.episodes):
                env.reset(seed=seed)
                for t in range(env.max_episode_steps):
                    _, _, term, trunc, info = env.step(env.expert_action())
                    if term or trunc or info["sim_unstable"]:
                        break
                end += info["success"]
                ever += info["success_ever"]
                steps.append(t + 1)
            n = args.episodes
            print(f"| `{task}` | `{sensor}` | {end}/{n} | {ever}/{n} | {np.mean(steps):.0f} |", flush=True)
            env.close()


if __name__ == "__main__":
    main()
