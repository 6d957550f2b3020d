"""Reference returns for Table 2: the zero action (gripper held closed for insertion, open
otherwise) and the expert, over the first episodes of evaluation seed 0 (protocol v1), with the
Table 2 env options. Usage: python benchmarks/investigations/reference_returns.py [--episodes 10]"""

import argparse

import numpy as np

import tacbench
from tacbench.evaluation.policy_eval import eval_env_seed


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--tasks", default="peg_insertion,stack_cube")
    ap.add_argument("--sensor", default="flexitac")
    args = ap.parse_args()
    print("| task | zero action | expert |\n|---|---|---|")
    for task in args.tasks.split(","):
        env = tacbench.make(task, sensor=args.sensor, camera_size=(64, 64), observe_rgb=False)
        out = {}
        for name in ("zero", "expert"):
            rets = []
            for e in range(args.episodes):
                env.reset(seed=eval_env_seed(0, e))
                total = 0.0
                for _ in range(env.unwrapped.max_episode_steps):
                    if name == "expert":
                        a = env.unwrapped.expert_action()
                    else:
                        a = np.zeros(7, np.float32)
                        a[6] = 1.0 if "insertion" in task else -1.0
                    _, r, term, trunc, _ = env.step(a)
                    total += r
                    if term or trunc:
                        break
                rets.append(total)
            out[name] = float(np.mean(rets))
        print(f"| {task} | {out['zero']:.0f} | {out['expert']:.0f} |")


if __name__ == "__main__":
    main()
