"""Training steps/s and inference latency (ms per action chunk) of every policy architecture.

Synthetic inputs with the shapes of a preset (no dataset needed):

    python benchmarks/bench_policies.py --preset smoke --sensor gelsight --steps 10
    python benchmarks/bench_policies.py --preset paper --device cuda --steps 20
    python benchmarks/bench_policies.py --preset smoke --compare-layouts   # CPU: NCHW vs NHWC vs no oneDNN

Optical tactile (``gelsight``) gives two (3, h, w) tactile images, ``flexitac`` two (1, 16, 16)
maps. Prints one JSON line per architecture.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from tacbench.data.features import Feature, FeatureSpec
from tacbench.policies import list_policies, make_policy
from tacbench.policies.recipe import PRESETS


def spec_for(cfg, sensor: str) -> FeatureSpec:
    cam = cfg.camera_size or (224, 224)
    tac = cfg.tactile_size or (240, 320)
    obs = {"rgb": Feature("rgb", (3, *cam), "float32", "image", "camera")}
    for side in ("left", "right"):
        key = f"tactile_{side}"
        obs[key] = (Feature(key, (3, *tac), "float32", "image", "tactile") if sensor == "gelsight"
                    else Feature(key, (1, 16, 16), "float32", "map", "tactile"))
    obs["proprio"] = Feature("proprio", (22,), "float32", "low_dim", "state")
    return FeatureSpec(obs=obs, action=Feature("action", (7,), "float32", "low_dim", "action"),
                       obs_horizon=cfg.obs_horizon, action_horizon=cfg.action_horizon,
                       action_offset=1 - cfg.obs_horizon, fps=20.0)


def batch(spec: FeatureSpec, b: int, device) -> dict:
    obs = {k: torch.rand((b, spec.obs_horizon, *f.shape), device=device) for k, f in spec.obs.items()}
    return {"obs": obs, "action": torch.rand((b, spec.action_horizon, 7), device=device) * 2 - 1}


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def bench(name: str, preset: str, sensor: str, steps: int, device: torch.device) -> dict:
    cfg = PRESETS[preset](name)
    spec = spec_for(cfg, sensor)
    torch.manual_seed(0)
    policy = make_policy(name, spec, cfg.policy_cfg).to(device)
    opt = torch.optim.AdamW(policy.trainable_parameters(), lr=cfg.lr)
    data = batch(spec, cfg.batch_size, device)
    times = []
    for i in range(steps + 1):  # the first step (allocation, autotuning) is not timed
        sync(device)
        t0 = time.perf_counter()
        loss = policy.loss(data)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sync(device)
        if i:
            times.append(time.perf_counter() - t0)
    policy.eval()
    obs = batch(spec, 1, device)["obs"]
    lat = []
    for i in range(6):
        sync(device)
        t0 = time.perf_counter()
        policy.sample(obs)
        sync(device)
        if i:
            lat.append(time.perf_counter() - t0)
    return {"policy": name, "preset": preset, "sensor": sensor, "device": str(device),
            "threads": torch.get_num_threads(), "batch": cfg.batch_size,
            "params_M": round(sum(p.numel() for p in policy.parameters()) / 1e6, 2),
            "train_steps_per_s": round(len(times) / sum(times), 3),
            "infer_ms_per_chunk": round(1000 * sorted(lat)[len(lat) // 2], 1),
            "ddim_steps": cfg.policy_cfg.infer_steps, "action_chunk": spec.action_horizon}


def compare_layouts(name: str, preset: str, sensor: str, rounds: int) -> dict:
    """Training steps/s on CPU with image inputs in contiguous NCHW (what the library feeds),
    channels-last NHWC (what a permuted (H, W, C) frame is), and with oneDNN disabled; the
    variants alternate step by step in one process (median per variant)."""
    cfg = PRESETS[preset](name)
    spec = spec_for(cfg, sensor)
    torch.manual_seed(0)
    policy = make_policy(name, spec, cfg.policy_cfg)
    opt = torch.optim.AdamW(policy.trainable_parameters(), lr=cfg.lr)
    nchw = batch(spec, cfg.batch_size, torch.device("cpu"))
    nhwc = {"obs": {k: v.movedim(2, -1).contiguous().movedim(-1, 2) if spec.obs[k].kind == "image" else v
                    for k, v in nchw["obs"].items()}, "action": nchw["action"]}
    variants = {"nchw": (nchw, True), "nhwc": (nhwc, True), "nchw_onednn_off": (nchw, False)}
    times: dict[str, list[float]] = {v: [] for v in variants}
    import tacbench.policies.encoders as enc_mod
    import tacbench.policies.heads as head_mod

    dense = enc_mod.dense
    for r in range(rounds + 1):
        for v, (data, onednn) in variants.items():
            # "nhwc" measures raw channels-last convolutions: the library's conversion to NCHW
            # (tacbench._torch.dense) is bypassed for it (safe here: the smoke sizes have >= 8
            # channels wherever a strided 1x1 convolution sits)
            enc_mod.dense = head_mod.dense = (lambda x: x) if v == "nhwc" else dense
            with torch.backends.mkldnn.flags(enabled=onednn):
                t0 = time.perf_counter()
                loss = policy.loss(data)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                if r:
                    times[v].append(time.perf_counter() - t0)
    enc_mod.dense = head_mod.dense = dense
    rate = {v: 1.0 / sorted(t)[len(t) // 2] for v, t in times.items()}
    return {"policy": name, "preset": preset, "sensor": sensor, "threads": torch.get_num_threads(),
            **{f"{v}_steps_per_s": round(x, 2) for v, x in rate.items()},
            "nchw_over_nhwc": round(rate["nchw"] / rate["nhwc"], 2),
            "nchw_over_onednn_off": round(rate["nchw"] / rate["nchw_onednn_off"], 2)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=sorted(PRESETS), default="smoke")
    p.add_argument("--sensor", choices=("gelsight", "flexitac"), default="gelsight")
    p.add_argument("--steps", type=int, default=10, help="timed training steps")
    p.add_argument("--policies", default=",".join(list_policies()))
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--compare-layouts", action="store_true",
                   help="CPU: NCHW vs channels-last input vs oneDNN disabled, side by side")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.compare_layouts:
        for name in args.policies.split(","):
            for sensor in ("gelsight", "flexitac"):
                print(json.dumps(compare_layouts(name, args.preset, sensor, args.steps)), flush=True)
        return
    for name in args.policies.split(","):
        print(json.dumps(bench(name, args.preset, args.sensor, args.steps, torch.device(args.device))), flush=True)


if __name__ == "__main__":
    main()
