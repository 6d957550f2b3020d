"""How often random actions drive an object through a pad's gel (``info["gel_overpress"]``).

    python benchmarks/investigations/gel_limits.py [--episodes 5] [--tasks a,b] [--sensors x,y]

Uniform random actions in [-1, 1] (seeded), episodes of the task's length. Prints, per task and
sensor, the gel thickness, the deepest pad indentation at any observation and the number of
steps whose observation has an indentation beyond the thickness. The pad is mounted on its
finger, a rigid box behind the gel; MuJoCo's contacts are soft, so a large enough force (a
held part wedged between the fingers and a fixture by the arm's controller) can still push
an object past the gel's back face, and the env flags it rather than hiding it.
"""

from __future__ import annotations

import argparse

import numpy as np

import tacbench


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--tasks", default=",".join(tacbench.list_tasks()))
    parser.add_argument("--sensors", default="gelsight_r15,gelsight_mini,flexitac")
    args = parser.parse_args()
    print("| task | sensor | gel [mm] | deepest [mm] | overpress steps |")
    print("|---|---|---|---|---|")
    for task in args.tasks.split(","):
        for sensor in args.sensors.split(","):
            env = tacbench.make(task, sensor=sensor, observe_rgb=False)
            rng = np.random.default_rng(0)
            worst, over, steps = 0.0, 0, 0
            for ep in range(args.episodes):
                env.reset(seed=ep)
                for _ in range(env.unwrapped.max_episode_steps):
                    _, _, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                    worst = max(worst, max(info["pad_penetration_mm"]))
                    over += info["gel_overpress"]
                    steps += 1
                    if term or trunc:
                        break
            thick = env.unwrapped.touch.sensor.gel_thickness_mm
            print(f"| `{task}` | `{sensor}` | {thick:.1f} | {worst:.2f} | {over}/{steps} |", flush=True)
            env.close()


if __name__ == "__main__":
    main()
