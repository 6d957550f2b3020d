"""Expert success rate of every task with every sensor, over the same seeds.

    python benchmarks/expert_success.py --episodes 50 [--tasks a,b] [--sensors x,y]

Episodes end once success has held for the task's hold time (``terminate_on_success``), as in
demonstration collection. Prints a Markdown table: held successes, episodes that became unstable,
mean steps to success (successful episodes).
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
    print("| task | sensor | success (held 0.5 s) | sim unstable | mean steps to success |")
    print("|---|---|---|---|---|")
    for task in args.tasks.split(","):
        for sensor in args.sensors.split(","):
            env = tacbench.make(task, sensor=sensor, observe_rgb=False, terminate_on_success=True)
            wins = unstable = 0
            steps = []
            for seed in range(args.episodes):
                env.reset(seed=seed)
                for t in range(env.max_episode_steps):
                    _, _, term, trunc, info = env.step(env.expert_action())
                    if term or trunc or info["sim_unstable"]:
                        break
                wins += info["success"]
                unstable += info["sim_unstable"]
                if info["success"]:
                    steps.append(t + 1)
            n = args.episodes
            mean = f"{np.mean(steps):.0f}" if steps else "-"
            print(f"| `{task}` | `{sensor}` | {wins}/{n} | {unstable}/{n} | {mean} |", flush=True)
            env.close()


if __name__ == "__main__":
    main()
