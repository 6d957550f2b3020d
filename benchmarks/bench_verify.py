"""Cost of verifying checksums when reading an episode store (``read_episode`` verifies by
default): every episode read with and without ``verify``, alternating, in one process.

    python benchmarks/bench_verify.py runs/table2/stack_cube/data_image --rounds 3
"""

from __future__ import annotations

import argparse
import json
import time

from tacbench.data.store import EpisodeStore


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("store")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    store = EpisodeStore.open(args.store)
    recs = store.episodes()
    times: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(args.rounds):
        for verify in (False, True):
            t = time.perf_counter()
            for r in recs:
                store.read_episode(r, verify=verify)
            times[verify].append(time.perf_counter() - t)
    print(json.dumps({"episodes": len(recs), "read_s": min(times[False]), "read_verify_s": min(times[True]),
                      "ratio": min(times[True]) / min(times[False])}))


if __name__ == "__main__":
    main()
