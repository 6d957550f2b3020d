"""GPU readiness checks, called by benchmarks/gpu_check.sh (one CUDA device).

1. the torch tactile renderer on CUDA against the numpy (CPU) path, every optical sensor;
2. the batched renderer's images/s on CUDA at batch 1, 16 and 64 (240x320, markers);
prints one JSON line per check.
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch

from tacbench.sensors import get_sensor, render_optical
from tacbench.sensors.optical_torch import render_optical_torch

OPTICAL = ("gelsight_r15", "gelsight_mini")


def sphere_depths(spec, n: int, rng) -> np.ndarray:
    h, w = spec.depth_shape
    ys, xs = np.mgrid[0:h, 0:w]
    out = np.zeros((n, h, w))
    for i in range(n):
        cy, cx, r = rng.uniform(0.3 * h, 0.7 * h), rng.uniform(0.3 * w, 0.7 * w), rng.uniform(0.1, 0.25) * w
        d = rng.uniform(0.2e-3, 1.5e-3)
        rr = ((ys - cy) ** 2 + (xs - cx) ** 2) / r**2
        out[i] = np.where(rr < 1, d * (1 - rr), 0.0)
    return out


def main() -> None:
    assert torch.cuda.is_available(), "no CUDA device"
    dev = torch.device("cuda")
    rng = np.random.default_rng(0)
    for name in OPTICAL:
        spec = get_sensor(name)
        depth = sphere_depths(spec, 8, rng)
        shear = rng.normal(0, 1e-4, depth.shape + (2,)) * (depth[..., None] > 0)
        a = render_optical(spec, depth, shear, None)
        b = render_optical_torch(spec, depth, shear, None, device=dev).cpu().numpy()
        diff = np.abs(a.astype(int) - b.astype(int))
        print(json.dumps({"check": "torch_cuda_vs_numpy", "sensor": name, "mean_abs_diff": float(diff.mean()),
                          "frac_pixels_differ": float((diff > 0).mean()), "max_abs_diff": int(diff.max()),
                          "pass": bool(diff.mean() < 0.05 and (diff > 0).mean() < 0.005 and diff.max() <= 8)}),
              flush=True)
        for batch in (1, 16, 64):
            d = torch.as_tensor(sphere_depths(spec, batch, rng), dtype=torch.float32, device=dev)
            for _ in range(3):
                render_optical_torch(spec, d, None, None)
            torch.cuda.synchronize()
            t0, n = time.perf_counter(), 0
            while time.perf_counter() - t0 < 2.0:
                render_optical_torch(spec, d, None, None)
                n += 1
            torch.cuda.synchronize()
            dt = time.perf_counter() - t0
            print(json.dumps({"check": "render_images_per_s", "sensor": name, "batch": batch,
                              "images_per_s": round(n * batch / dt, 1), "device": torch.cuda.get_device_name()}),
                  flush=True)


if __name__ == "__main__":
    main()
