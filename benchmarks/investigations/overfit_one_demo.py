"""Prove the pipeline on the smallest case that must work: one demonstration, replayed.

Collect one expert episode, train a policy on it alone, reset the env to that episode's initial
state (its seed) and run the PolicyRunner closed loop. Prints one JSON line for the open-loop
replay of the demonstration's own actions (which must succeed: the env is deterministic) and one
per decode variant and receding horizon: success, steps, the task's final metrics, the hand's
largest tilt from vertical and gripper flips; ``--trace N`` also prints the task's metrics every
N steps of the demonstration and of each policy rollout, side by side in time.

    python benchmarks/investigations/overfit_one_demo.py --task stack_cube --policy transformer --steps 1500 \\
        --n-action-steps 8,15 --out runs/overfit
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np


def env_options(camera: int, state: bool) -> tuple:
    if state:  # the visible low-dimensional state instead of the camera
        return (("obs_state", True), ("observe_rgb", False))
    return (("camera_size", (camera, camera)),)


def collect_one(task: str, sensor: str, out: Path, options: tuple) -> Path:
    from tacbench.data import CollectConfig, collect

    if not (out / "meta").exists():
        collect(CollectConfig(task=task, sensor=sensor, episodes=1, workers=1, out=str(out), progress=False,
                              env_options=options))
    return out


def _tilt_deg(quat_wxyz: np.ndarray) -> float:
    """Angle [deg] between the hand's z axis and straight down."""
    w, x, y, z = quat_wxyz
    zz = 1 - 2 * (x * x + y * y)  # world z component of the body z axis
    return float(np.degrees(np.arccos(np.clip(-zz, -1, 1))))


_ENV_KEYS = {"success", "is_success", "success_now", "success_ever", "sim_unstable", "elapsed_steps", "gel_overpress"}


def closed_loop(run: str | None, task: str, sensor: str, options: tuple, seed: int, n_action_steps: int,
                gripper: bool, max_steps: int, actions: np.ndarray | None = None, trace: int = 0,
                label: str = "") -> dict:
    """The policy of ``run`` closed loop from ``seed``, or (``actions`` given) those actions open loop."""
    import tacbench
    from tacbench.policies.runner import PolicyRunner, RunnerConfig

    env = tacbench.make(task, sensor=sensor, terminate_on_success=True, **dict(options))
    runner = None if actions is not None else PolicyRunner.from_run(
        run, RunnerConfig(n_action_steps=n_action_steps, seed=0, gripper_dim=6 if gripper else None))
    obs, info = env.reset(seed=seed)
    tilt, flips, last, steps = 0.0, 0, None, 0
    for t in range(max_steps if actions is None else len(actions)):
        steps += 1
        a = runner.act(obs) if actions is None else actions[t]
        closed = a[6] > 0
        flips += int(last is not None and closed != last)
        last = closed
        obs, r, term, trunc, info = env.step(np.clip(a, -1, 1))
        tilt = max(tilt, _tilt_deg(obs["proprio"][17:21]))
        if trace and t % trace == 0:
            metrics = {k: round(float(v), 4) for k, v in info.items()
                       if k not in _ENV_KEYS and isinstance(v, (bool, int, float, np.bool_, np.number))}
            print(json.dumps({"trace": label, "t": t, **metrics, "action": np.round(a, 2).tolist()}), flush=True)
        if term or trunc:
            break
    env.close()
    final = {k: float(v) for k, v in info.items() if isinstance(v, (bool, int, float, np.bool_, np.number))}
    return {"success": bool(info["success"]), "steps": steps, "final_info": final, "max_tilt_deg": round(tilt, 1),
            "gripper_flips": flips, "n_action_steps": n_action_steps, "binary_gripper": gripper}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="stack_cube")
    p.add_argument("--sensor", default="none")
    p.add_argument("--policy", default="transformer")
    p.add_argument("--modalities", default="vision,proprio")
    p.add_argument("--camera", type=int, default=32, help="camera side at collection and training")
    p.add_argument("--state", action="store_true", help="observe the visible state instead of the camera")
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--preset", default="smoke")
    p.add_argument("--action-horizon", type=int, default=16)
    p.add_argument("--n-action-steps", default="8,15")
    p.add_argument("--no-binary-ablation", action="store_true", help="skip the continuous-gripper variant")
    p.add_argument("--out", default="runs/overfit")
    p.add_argument("--trace", type=int, default=0, help="print the task's metrics every N steps (0: off)")
    args = p.parse_args()

    import torch

    from tacbench.data.store import EpisodeStore
    from tacbench.policies.recipe import PRESETS
    from tacbench.policies.train import run as train

    torch.set_num_threads(1)
    out = Path(args.out)
    options = env_options(args.camera, args.state)
    tag = f"{args.task}_{args.sensor}" + ("_state" if args.state else "")
    data = collect_one(args.task, args.sensor, out / f"data_{tag}", options)
    store = EpisodeStore.open(data)
    rec = store.episodes()[0]
    demo = store.read_episode(rec, keys=["action"])["action"]
    res = closed_loop(None, args.task, args.sensor, options, rec.seed, 0, True, len(demo), actions=demo,
                      trace=args.trace, label="demo")
    print(json.dumps({"replay": True, **res}), flush=True)
    over = {"lr": args.lr} if args.lr else {}
    run = out / f"run_{tag}_{args.policy}_{args.preset}_{args.steps}"
    cfg = PRESETS[args.preset](args.policy, data=str(data), out=str(run),
                               steps=args.steps, progress=False, checkpoint_every=args.steps,
                               action_horizon=args.action_horizon, camera_size=(args.camera, args.camera), **over)
    cfg = dataclasses.replace(cfg, policy_cfg=dataclasses.replace(cfg.policy_cfg,
                                                                  modalities=tuple(args.modalities.split(","))))
    t0 = time.perf_counter()
    summary = train(cfg)
    print(json.dumps({"train_s": round(time.perf_counter() - t0, 1), "loss_last": summary["loss_last"],
                      "demo_steps": rec.length}), flush=True)
    for n in map(int, args.n_action_steps.split(",")):
        for gripper in ([True] if args.no_binary_ablation else [True, False]):
            t0 = time.perf_counter()
            res = closed_loop(cfg.out, args.task, args.sensor, options, rec.seed, n, gripper, 2 * rec.length,
                              trace=args.trace, label=f"policy n={n}")
            print(json.dumps({**res, "eval_s": round(time.perf_counter() - t0, 1)}), flush=True)


if __name__ == "__main__":
    main()
