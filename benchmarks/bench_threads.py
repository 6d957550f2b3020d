"""Training steps/s against torch threads and jobs side by side (the thread default of
``tacbench train`` / ``tacbench eval``; issue: threads that fit the machine).

Runs ``tacbench train`` on a real store, ``--jobs`` copies side by side, for each thread
setting (``torch``: torch's own default, one per core, what the trainer did before it set a
count; ``1``: the default now), and prints steps/s per job and the jobs' total, from the
trainer's own rate (the training loop only, not the start-up):

    python benchmarks/bench_threads.py --data runs/table2/gears_assembly/data_image --steps 300

Each setting's runs start together, so jobs of one setting share the cores with each other
only; settings run one after another (run on an otherwise idle machine).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run_setting(data: str, policy: str, steps: int, threads: str, jobs: int, root: Path) -> list[float]:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    procs = []
    for j in range(jobs):
        out = root / f"{threads}_{jobs}_{j}"
        cmd = [sys.executable, "-m", "tacbench", "train", "--policy", policy, "--preset", "cpu", "--data", data,
               "--out", str(out), "--steps", str(steps), "--device", "cpu", "--threads", threads, "--no-progress"]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env))
    rates = []
    for p in procs:
        stdout, _ = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f"training failed ({p.returncode})")
        summary = json.loads(stdout)
        rates.append(float(summary["steps_per_s"]))
    return rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="an episode store (the cpu recipe's: state + touch, no camera)")
    ap.add_argument("--policy", default="transformer")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--threads", default="torch,1", help="settings to compare (torch = torch's default)")
    ap.add_argument("--jobs", default="1,2", help="jobs side by side")
    args = ap.parse_args()
    print(f"cpu: {os.cpu_count()} cores; {args.policy}, {args.steps} steps, store {args.data}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in map(int, args.jobs.split(",")):
            for threads in args.threads.split(","):
                t0 = time.perf_counter()
                rates = run_setting(args.data, args.policy, args.steps, threads, jobs, Path(tmp))
                print(json.dumps({"jobs": jobs, "threads": threads, "steps_per_s_per_job": [round(r, 2) for r in rates],
                                  "total_steps_per_s": round(sum(rates), 2),
                                  "wall_s": round(time.perf_counter() - t0, 1)}), flush=True)


if __name__ == "__main__":
    main()
