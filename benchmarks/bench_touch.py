"""What touch costs per env step, side by side in one process.

For each sensor: ``env.step`` of peg_insertion (the peg is held, so both pads are in contact)
with the camera on, vs the same with ``sensor="none"`` (camera only) and with neither (physics
only). The camera's cost is step(none, rgb) - step(none, no rgb); touch's cost is
step(sensor, rgb) - step(none, rgb). Rounds alternate the variants; medians are reported.

    MUJOCO_GL=egl python benchmarks/bench_touch.py [--rounds 5 --steps 30]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

import tacbench  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()

    variants = {"physics only": ("none", False), "camera only": ("none", True)}
    for s in tacbench.list_sensors():
        if s != "none":
            variants[f"camera + {s}"] = (s, True)
    envs, starts = {}, {}
    for name, (sensor, rgb) in variants.items():
        env = tacbench.make("peg_insertion", sensor=sensor, observe_rgb=rgb)
        env.reset(seed=0)
        env.step(env.expert_action())
        envs[name], starts[name] = env, env.get_state()
    hold = np.array([0, 0, 0, 0, 0, 0, 1.0])
    times = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, env in envs.items():
            env.set_state(starts[name])
            t = time.perf_counter()
            for _ in range(args.steps):
                env.step(hold)
            times[name].append((time.perf_counter() - t) / args.steps)
    med = {k: float(np.median(v)) * 1e3 for k, v in times.items()}
    camera = med["camera only"] - med["physics only"]
    print("| variant | ms / step | added over camera-only | added / camera cost |")
    print("|---|---|---|---|")
    for name, ms in med.items():
        added = ms - med["camera only"]
        extra = f"{added:.2f} ms | {added / camera:.2f}" if name.startswith("camera +") else "- | -"
        print(f"| {name} | {ms:.2f} | {extra} |")
    print(f"\ncamera render cost: {camera:.2f} ms per step")


if __name__ == "__main__":
    main()
