"""Where a planning step of the reachability gain spends its time: the policy proposing M
sequences (``PolicyRunner.sample_candidates``), and the world model predicting each one's final
camera frame, by the full rollout (every step and modality decoded) and by
``final_camera`` (one decode). Timed side by side in one process, interleaved, on one real
observation of the world model's task.

    python benchmarks/bench_planner.py --model WM_RUN --policy POLICY_RUN [--candidates 16] [--repeats 20]

Prints one JSON line: median ms per call of each part and the ratio rollout / final_camera.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True, help="world-model run")
    parser.add_argument("--policy", required=True, help="policy run (the proposal)")
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()

    import numpy as np
    import torch

    import tacbench
    from tacbench.policies.runner import PolicyRunner, RunnerConfig
    from tacbench.worldmodels.protocol import data_env
    from tacbench.worldmodels.rollout import frames_from_obs
    from tacbench.worldmodels.train import load_model

    wm, info = load_model(args.model)
    task, sensor, opts = data_env(info, None, None)
    env = tacbench.make(task, sensor=sensor, **opts)
    obs, _ = env.reset(seed=0)
    runner = PolicyRunner.from_run(args.policy, RunnerConfig(n_action_steps=1, seed=0))
    runner.reset()
    runner.observe(obs)
    horizon, m = info["cfg"].horizon, args.candidates
    seqs = runner.sample_candidates(m)[:, :horizon]
    frames = {k: v.expand(m, *v.shape[1:]) for k, v in frames_from_obs(obs, info["spec"], info["normalizer"]).items()}
    acts = torch.from_numpy(np.ascontiguousarray(info["normalizer"].normalize("action", seqs.astype(np.float32)),
                                                 dtype=np.float32))
    parts = {"propose": lambda: runner.sample_candidates(m),
             "rollout": lambda: wm.rollout(frames, acts)["rgb"][:, -1],
             "final_camera": lambda: wm.final_camera(frames, acts)}
    times: dict[str, list[float]] = {k: [] for k in parts}
    for _ in range(args.repeats):
        for name, fn in parts.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(1000 * (time.perf_counter() - t0))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(json.dumps({"task": task, "model": info["name"], "candidates": m, "horizon": horizon,
                      "threads": torch.get_num_threads(), **{f"{k}_ms": round(v, 2) for k, v in med.items()},
                      "rollout_over_final_camera": round(med["rollout"] / med["final_camera"], 2)}))
    env.close()


if __name__ == "__main__":
    main()
