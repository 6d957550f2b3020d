"""A fingerprint of the simulator's behaviour: sha256 over every observation, reward, info
scalar and expert action of expert episodes, per task and sensor. A refactor that must leave
behaviour bit-identical (so that no trained result is invalidated) prints the same hashes
before and after it, on the same machine:

    python benchmarks/behaviour_hash.py --out /tmp/before.json            # on the old commit
    python benchmarks/behaviour_hash.py --compare /tmp/before.json        # on the new one: exit 1 if any differs

Covers every registered task (Panda and ALOHA) with sensors ``none``, ``flexitac`` and
``gelsight_mini`` (optical images, markers), a 32x32 camera (so scene changes show), seeds 0
and 1, and ``--steps`` expert steps each. Determinism is per machine (README): compare hashes
made on one CPU.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys

import numpy as np

import tacbench

SENSORS = ("none", "flexitac", "gelsight_mini")


def _feed(h, x) -> None:
    a = np.ascontiguousarray(np.asarray(x))
    h.update(str(a.dtype).encode() + str(a.shape).encode())
    h.update(a.tobytes())


def episode_hash(task: str, sensor: str, seed: int, steps: int) -> str:
    env = tacbench.make(task, sensor=sensor, camera_size=(32, 32))
    h = hashlib.sha256()
    try:
        obs, info = env.reset(seed=seed)
        for t in range(steps + 1):
            for k in sorted(obs):
                h.update(k.encode())
                _feed(h, obs[k])
            for k in sorted(info):
                v = info[k]
                if isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating)):
                    h.update(f"{k}={v!r}".encode())
            if t == steps:
                break
            action = env.unwrapped.expert_action()
            _feed(h, action)
            obs, reward, terminated, truncated, info = env.step(action)
            h.update(repr(float(reward)).encode())
            if terminated or truncated:
                break
    finally:
        env.close()
    return h.hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default=None, help="comma-separated (default: every registered task)")
    ap.add_argument("--sensors", default=",".join(SENSORS))
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=120, help="expert steps per episode")
    ap.add_argument("--out", default=None, help="write the hashes here (JSON)")
    ap.add_argument("--compare", default=None, help="a previous --out file: exit 1 when any hash differs")
    args = ap.parse_args()
    tasks = args.tasks.split(",") if args.tasks else tacbench.list_tasks()
    hashes = {}
    for task in tasks:
        for sensor in args.sensors.split(","):
            for seed in range(args.seeds):
                key = f"{task}/{sensor}/{seed}"
                hashes[key] = episode_hash(task, sensor, seed, args.steps)
                print(key, hashes[key][:16], flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(hashes, f, indent=1)
    if args.compare:
        with open(args.compare) as f:
            before = json.load(f)
        diff = sorted(k for k in hashes if before.get(k) != hashes[k])
        missing = sorted(set(before) - set(hashes))
        print(f"{len(hashes) - len(diff)}/{len(hashes)} identical" + (f"; differ: {diff}" if diff else "")
              + (f"; not run: {missing}" if missing else ""))
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
