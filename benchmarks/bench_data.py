"""Data-layer benchmarks, measured side by side in one run.

1. Collection throughput (successful expert episodes per minute, end to end: worker start-up,
   rendering, writing the store) with W=1 and W=2 worker processes, alternated in rounds on
   the same seeds; reports the median per-round ratio W=2 / W=1 (goal >= 1.8 on 2 cores), in
   three modes: ``rgb`` (224x224 camera, Mesa's default render threads), ``rgb_lp1`` (the same
   with ``LP_NUM_THREADS=1``: one render thread per worker) and ``physics`` (no camera, 10x
   the episodes).
2. Loader samples/s of the training dataset on the smoke preset (RGB 32x32, two 24x32 tactile
   images, proprio, To=2, Ta=16, batch 64, DataLoader in the main process) vs what a training
   step consumes (0.17 s per batch-64 step on this CPU, i.e. about 376 samples/s: the smoke
   `transformer` in benchmarks/RESULTS.md, Policies).
   The store for this is synthetic but real-sized (224x224 camera, two 240x320 optical tactile
   images per frame) because the tactile sensors are not registered yet.
3. Bytes per frame on disk for every registered sensor (from the stores of part 1 / a short
   collection per sensor).

    MUJOCO_GL=egl python benchmarks/bench_data.py [--episodes 6] [--rounds 3] [--modes rgb,rgb_lp1,physics]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

import tacbench  # noqa: E402
from tacbench.data import CollectConfig, EpisodeStore, collect  # noqa: E402
from tacbench.data.info import InfoConfig  # noqa: E402
from tacbench.data.info import run as info  # noqa: E402

TRAIN_STEP_S = 0.17  # smoke preset, batch 64, 2-core CPU (benchmarks/RESULTS.md, Policies: 5.74 steps/s)
BATCH = 64


COLLECT_MODES = {
    # name: (env options, extra environment for the workers, episodes multiplier)
    "rgb": ((), {}, 1),
    "rgb_lp1": ((), {"LP_NUM_THREADS": "1"}, 1),  # Mesa llvmpipe: one render thread per worker
    "physics": ((("observe_rgb", False),), {}, 10),
}


def bench_collection(tmp: Path, episodes: int, rounds: int, mode: str) -> dict:
    """W=1 vs W=2 in alternating rounds; also the CPU time used per wall second (the workers'
    user + system time over the run), which shows whether W=1 already keeps both cores busy."""
    env_options, extra_env, mult = COLLECT_MODES[mode]
    n = episodes * mult
    rates = {1: [], 2: []}
    cpu = {1: [], 2: []}
    ratios = []
    saved = {k: os.environ.get(k) for k in extra_env}
    os.environ.update(extra_env)
    try:
        for r in range(rounds):
            per = {}
            for w in (1, 2):
                out = tmp / f"collect_{mode}_w{w}_r{r}"
                t, c = time.perf_counter(), os.times()
                s = collect(CollectConfig(episodes=n, workers=w, out=str(out), base_seed=100, progress=False,
                                          env_options=env_options))
                wall = time.perf_counter() - t
                c2 = os.times()
                assert s["target_met"], s
                per[w] = n / (wall / 60)
                rates[w].append(per[w])
                cpu[w].append((c2.children_user + c2.children_system - c.children_user - c.children_system) / wall)
                if not (r == 0 and w == 1 and mode == "rgb"):  # kept for the bytes-per-frame figure
                    shutil.rmtree(out)
            ratios.append(per[2] / per[1])
            print(f"  [{mode}] round {r}: W=1 {per[1]:.1f} ep/min ({cpu[1][-1]:.2f} cores busy), "
                  f"W=2 {per[2]:.1f} ep/min ({cpu[2][-1]:.2f} cores), ratio {ratios[-1]:.2f}", flush=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return {"mode": mode, "episodes_per_run": n, "w1_ep_per_min": rates[1], "w2_ep_per_min": rates[2],
            "w1_cores_busy": cpu[1], "w2_cores_busy": cpu[2], "ratios": ratios,
            "median_ratio": statistics.median(ratios)}


def _smooth_images(rng, n, h, w, t0):
    """Camera-like frames: gradients and a moving blob plus mild noise (compresses like renders)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    frames = np.empty((n, h, w, 3), np.uint8)
    for i in range(n):
        cx, cy = w * (0.3 + 0.4 * np.sin((t0 + i) / 20)), h * 0.5
        blob = 120 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (0.02 * h * w))
        base = np.stack([xx / w * 100 + blob, yy / h * 100 + 60, 80 + blob / 2], -1)
        frames[i] = np.clip(base + rng.normal(0, 2, base.shape), 0, 255).astype(np.uint8)
    return frames


def synthetic_tactile_store(root: Path, n_episodes: int = 6, length: int = 100) -> EpisodeStore:
    rng = np.random.default_rng(0)
    feats = {
        "rgb": {"shape": [224, 224, 3], "dtype": "uint8", "source": "observation"},
        "proprio": {"shape": [22], "dtype": "float32", "source": "observation"},
        "tactile_left": {"shape": [240, 320, 3], "dtype": "uint8", "source": "observation"},
        "tactile_right": {"shape": [240, 320, 3], "dtype": "uint8", "source": "observation"},
        "action": {"shape": [7], "dtype": "float32", "source": "action"},
        "reward": {"shape": [], "dtype": "float32", "source": "reward"},
        "success": {"shape": [], "dtype": "bool", "source": "success"},
    }
    meta = {"task": "synthetic", "sensor": "synthetic_optical", "features": feats, "fps": 20.0, "base_seed": 0}
    store = EpisodeStore.create_or_open(root, meta)
    for e in range(n_episodes):
        arrays = {
            "rgb": _smooth_images(rng, length, 224, 224, 0),
            "proprio": rng.standard_normal((length, 22)).astype(np.float32),
            "tactile_left": _smooth_images(rng, length, 240, 320, 5),
            "tactile_right": _smooth_images(rng, length, 240, 320, 9),
            "action": rng.uniform(-1, 1, (length, 7)).astype(np.float32),
            "reward": rng.random(length, dtype=np.float32),
            "success": np.arange(length) == length - 1,
        }
        store.commit(e, arrays, {"attempt": e, "seed": e, "success": True, "success_ever": True})
    store.write_index({})
    return store


def bench_loader(tmp: Path, batches: int) -> dict:
    import torch

    from tacbench.data.dataset import DatasetConfig, WindowDataset, default_collate

    torch.set_num_threads(1)
    root = tmp / "synthetic_tactile"
    t = time.perf_counter()
    synthetic_tactile_store(root)
    t_write = time.perf_counter() - t
    cfg = DatasetConfig(path=str(root), obs_horizon=2, action_horizon=16,
                        resize={"rgb": (32, 32), "tactile_left": (24, 32), "tactile_right": (24, 32)}, normalize=True)
    t = time.perf_counter()
    ds = WindowDataset(cfg)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    ds = WindowDataset(cfg)
    t_cached = time.perf_counter() - t
    loader = torch.utils.data.DataLoader(ds, batch_size=BATCH, shuffle=True, collate_fn=default_collate,
                                         num_workers=0)
    rates = []
    for _ in range(3):
        it = iter(loader)
        n = 0
        t = time.perf_counter()
        for _ in range(batches):
            try:
                batch = next(it)
            except StopIteration:
                it = iter(loader)
                batch = next(it)
            n += len(batch["action"])
        rates.append(n / (time.perf_counter() - t))
    consume = BATCH / TRAIN_STEP_S
    rate = statistics.median(rates)
    return {"frames": len(ds), "write_store_s": t_write, "first_open_with_resize_s": t_first,
            "cached_open_s": t_cached, "samples_per_s": rates, "median_samples_per_s": rate,
            "training_consumes_samples_per_s": consume, "headroom": rate / consume,
            "store_bytes_per_frame": info(InfoConfig(path=str(root)))["bytes_per_frame"]}


def bench_bytes(tmp: Path, first_store: Path | None) -> dict:
    out = {}
    for sensor in tacbench.list_sensors():
        path = first_store if (sensor == "none" and first_store is not None and first_store.exists()) else None
        if path is None:
            path = tmp / f"bytes_{sensor}"
            collect(CollectConfig(episodes=2, workers=2, sensor=sensor, out=str(path), progress=False))
        i = info(InfoConfig(path=str(path)))
        out[sensor] = {"frames": i["frames"], "bytes_per_frame": i["bytes_per_frame"],
                       "keys": {k: v["bytes_per_frame"] for k, v in i["keys"].items()}}
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=6, help="episodes per collection run")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--batches", type=int, default=30, help="loader batches per timing")
    parser.add_argument("--modes", default="rgb,rgb_lp1,physics", help=f"collection modes, of {list(COLLECT_MODES)}")
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_data_"))
    try:
        print(f"collection (stack_cube, sensor none, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}):",
              flush=True)
        coll = {}
        for mode in args.modes.split(","):
            coll[mode] = bench_collection(tmp, args.episodes, args.rounds, mode)
            print(f"  [{mode}] median W=2/W=1 ratio {coll[mode]['median_ratio']:.2f} (goal >= 1.8)", flush=True)
        print("bytes per frame on disk:", flush=True)
        size = bench_bytes(tmp, tmp / "collect_rgb_w1_r0")
        for sensor, v in size.items():
            keys = ", ".join(f"{k} {b / 1e3:.1f} kB" for k, b in v["keys"].items())
            print(f"  {sensor}: {v['bytes_per_frame'] / 1e3:.1f} kB/frame ({keys})")
        print("loader (smoke preset, synthetic real-sized store):", flush=True)
        load = bench_loader(tmp, args.batches)
        print(f"  {load['median_samples_per_s']:.0f} samples/s"
              f" vs {load['training_consumes_samples_per_s']:.0f} consumed"
              f" -> headroom {load['headroom']:.1f}x; first open (resize + cache)"
              f" {load['first_open_with_resize_s']:.1f} s, cached open {load['cached_open_s']:.2f} s,"
              f" store {load['store_bytes_per_frame'] / 1e3:.1f} kB/frame")
        result = {"collection": coll, "bytes": size, "loader": load}
        if args.json:
            Path(args.json).write_text(json.dumps(result, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
