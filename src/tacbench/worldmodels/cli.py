"""`tacbench wm train` and `tacbench wm eval`: thin wrappers over
:func:`tacbench.worldmodels.train.run` and :func:`tacbench.worldmodels.protocol.run`."""

from __future__ import annotations

import argparse
import dataclasses
import json

from tacbench._cliargs import NOT_GIVEN, THREADS_HELP, size, threads


def train_config_from_args(args: argparse.Namespace):
    from tacbench.worldmodels.train import PRESETS

    cfg = PRESETS[args.preset](args.model, data=args.data, out=args.out)
    over = {k: v for k, v in {"steps": args.steps, "batch_size": args.batch_size, "seed": args.seed,
                              "device": args.device, "camera_size": args.camera_size,
                              "tactile_size": args.tactile_size}.items() if v is not None}
    if args.threads is not NOT_GIVEN:
        over["threads"] = args.threads
    if args.idm_inputs is not None:
        if args.model != "idm":
            raise SystemExit("--idm-inputs applies to --model idm only")
        over["model_cfg"] = dataclasses.replace(cfg.model_cfg, **idm_inputs(args.idm_inputs))
    return dataclasses.replace(cfg, progress=not args.no_progress, **over)


IDM_INPUTS = ("camera", "touch", "proprio")


def idm_inputs(text: str) -> dict[str, bool]:
    """``camera[,touch][,proprio]`` -> the IDM's ``use_touch`` and ``use_proprio``; the camera
    frames are always read (the goal is a camera frame)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = sorted(set(names) - set(IDM_INPUTS))
    if bad:
        raise SystemExit(f"--idm-inputs: unknown input(s) {', '.join(bad)}; choose from {', '.join(IDM_INPUTS)}")
    if "camera" not in names:
        raise SystemExit("--idm-inputs must include camera: the IDM's goal is a camera frame")
    return {"use_touch": "touch" in names, "use_proprio": "proprio" in names}


def eval_config_from_args(args: argparse.Namespace):
    from tacbench.worldmodels.protocol import METRICS, WMEvalConfig

    metrics = tuple(filter(None, args.metrics.split(","))) if args.metrics else METRICS
    if args.metrics is None:  # measure what the given runs allow
        metrics = tuple(m for m in METRICS if (m != "clrs" or args.idm) and (m != "reachability" or args.policy))
    over = {k: v for k, v in {"task": args.task, "sensor": args.sensor, "episodes": args.episodes,
                              "seeds": args.seeds, "candidates": args.candidates, "plan_horizon": args.horizon,
                              "fvd_clips": args.fvd_clips, "max_steps": args.max_steps, "out": args.out,
                              "goal_frame": args.goal_frame, "predictor": args.predictor,
                              "clrs_goals": tuple(args.clrs_goals.split(",")) if args.clrs_goals else None,
                              "device": args.device}.items() if v is not None}
    return WMEvalConfig(model=args.model, idm=args.idm, policy=args.policy, metrics=metrics,
                        progress=not args.no_progress, **over)


def _cmd_train(args: argparse.Namespace) -> int:
    from tacbench.worldmodels.train import run

    print(json.dumps(run(train_config_from_args(args)), indent=2))
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from tacbench.worldmodels.protocol import run

    res = run(eval_config_from_args(args))
    brief = {k: res.get(k) for k in ("model", "task", "sensor", "fvd", "tactile_fd", "reachability_gain", "out")}
    if res.get("clrs"):
        brief["clrs"] = {k: res["clrs"][k] for k in ("mean", "std", "ci95")}
    if res.get("reachability"):
        brief["s_base"] = res["reachability"]["s_base"]["mean"]
        brief["s_opt"] = res["reachability"]["s_opt"]["mean"]
    print(json.dumps(brief, indent=2))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add `wm train` and `wm eval` to the `tacbench` subcommands."""
    from tacbench.worldmodels import MODELS

    wm = sub.add_parser("wm", help="world models: train, and evaluate (FVD, CLRS, reachability gain)")
    wsub = wm.add_subparsers(dest="wm_command", required=True)
    p = wsub.add_parser("train", help="train a world model or the inverse-dynamics model on an episode store")
    p.add_argument("--model", required=True, choices=MODELS, help="world model, or idm")
    p.add_argument("--data", required=True, help="episode store directory (tacbench collect --out)")
    p.add_argument("--preset", choices=("smoke", "cpu", "paper"), default="smoke",
                   help="smoke: small, CPU in minutes; cpu: the CPU tables (64x64 camera, <= 30 min on 2 cores); "
                        "paper: larger images and models (GPU)")
    p.add_argument("--out", required=True, help="run directory (resumed if it holds a checkpoint)")
    p.add_argument("--steps", type=int, default=None, help="override the preset's number of steps")
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--seed", type=int, default=None, help="seed (weights, batch order, split); default 0")
    p.add_argument("--device", default=None, help="auto (default), cpu or cuda[:i]")
    p.add_argument("--camera-size", type=size, default=None, metavar="HxW")
    p.add_argument("--tactile-size", type=size, default=None, metavar="HxW")
    p.add_argument("--threads", type=threads, default=NOT_GIVEN, help=THREADS_HELP)
    p.add_argument("--idm-inputs", default=None, metavar="camera[,touch][,proprio]",
                   help="what the IDM reads besides the goal frame (default: the preset's; the cpu preset: camera)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_train, command="wm train")

    p = wsub.add_parser("eval", help="FVD, closed-loop rollout success and reachability gain -> results JSON")
    p.add_argument("--model", default="", help="world-model run directory (may be left out to measure the IDM "
                   "alone: --metrics clrs --clrs-goals oracle,random)")
    p.add_argument("--idm", default=None, help="inverse-dynamics run (for CLRS)")
    p.add_argument("--policy", default=None, help="policy run (for the reachability gain)")
    p.add_argument("--task", default=None, help="default: the world model's training task")
    p.add_argument("--sensor", default=None)
    p.add_argument("--metrics", default=None,
                   help="comma-separated subset of fvd,clrs,reachability (default: all the given runs allow)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per seed (default 50)")
    p.add_argument("--seeds", type=int, default=None, help="evaluation seeds (default 1)")
    p.add_argument("--candidates", type=int, default=None, help="M, sampled sequences per step (default 16)")
    p.add_argument("--horizon", type=int, default=None, help="planning horizon H (default: the model's)")
    p.add_argument("--fvd-clips", type=int, default=None,
                   help="held-out windows for FVD (default 256, or all the held-out episodes give)")
    p.add_argument("--clrs-goals", default=None,
                   help="comma-separated goal providers for CLRS: model (the world model), oracle (the "
                        "expert's true frames k steps ahead), random (default: model)")
    p.add_argument("--goal-frame", default=None, choices=("held_success", "final", "progress"),
                   help="reachability goal image: the expert's frame at held success (default), its last frame, "
                        "or progress (the expert's frame H steps past the nearest one on its path)")
    p.add_argument("--predictor", default=None, choices=("model", "simulator"),
                   help="what ranks the reachability candidates: the world model (default) or the simulator "
                        "itself (R's ceiling for this policy; with --metrics reachability, --idm for the env "
                        "and --horizon when no --model is given)")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--out", default=None, help="results JSON (default: MODEL/wm_eval_<task>_<sensor>.json)")
    p.add_argument("--device", default=None)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_eval, command="wm eval")
