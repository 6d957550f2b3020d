"""`tacbench train`: a thin wrapper over :func:`tacbench.policies.train.run`.

``add_parsers(subparsers)`` adds the command; the main CLI wires it in.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from tacbench._cliargs import NOT_GIVEN, THREADS_HELP, size, threads


def config_from_args(args: argparse.Namespace):
    """The TrainConfig a `tacbench train` command line means (preset, then overrides)."""
    from tacbench.policies.recipe import PRESETS

    cfg = PRESETS[args.preset](args.policy, data=args.data, out=args.out)
    over = {k: v for k, v in {"steps": args.steps, "batch_size": args.batch_size, "seed": args.seed,
                              "device": args.device, "num_workers": args.workers, "init_from": args.init_from,
                              "camera_size": args.camera_size, "tactile_size": args.tactile_size}.items()
            if v is not None}
    over["progress"] = not args.no_progress
    if args.threads is not NOT_GIVEN:
        over["threads"] = args.threads
    pc = cfg.policy_cfg
    pol = {}
    if args.modalities:
        pol["modalities"] = tuple(args.modalities.split(","))
    if args.prediction:
        pol["prediction"] = args.prediction
    if args.no_gates:
        if not hasattr(pc, "gates"):
            raise ValueError(f"--no-gates applies to cma, not {args.policy}")
        pol["gates"] = False
    if args.freeze_experts:
        if not hasattr(pc, "freeze_experts"):
            raise ValueError(f"--freeze-experts applies to cp, not {args.policy}")
        pol["freeze_experts"] = True
    if pol:
        over["policy_cfg"] = dataclasses.replace(pc, **pol)
    return dataclasses.replace(cfg, **over)


def _cmd_train(args: argparse.Namespace) -> int:
    from tacbench.policies.train import run

    print(json.dumps(run(config_from_args(args)), indent=2))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add `train` to the `tacbench` subcommands."""
    p = sub.add_parser("train", help="train a visuotactile diffusion policy on an episode store")
    p.add_argument("--policy", required=True, help="architecture: transformer, early_fusion, cp, cma")
    p.add_argument("--data", required=True, help="episode store directory (tacbench collect --out)")
    p.add_argument("--preset", choices=("smoke", "cpu", "paper"), default="smoke",
                   help="smoke: small, CPU in minutes; cpu: the CPU recipe (state + touch stores, tens of "
                        "minutes); paper: full resolution, standard sizes (GPU)")
    p.add_argument("--out", required=True, help="run directory (resumed if it holds a checkpoint)")
    p.add_argument("--steps", type=int, default=None, help="override the preset's number of steps")
    p.add_argument("--batch-size", type=int, default=None, help="override the preset's batch size")
    p.add_argument("--seed", type=int, default=None, help="seed (weights, batch order, noise); default 0")
    p.add_argument("--device", default=None, help="auto (default), cpu or cuda[:i]")
    p.add_argument("--workers", type=int, default=None, help="DataLoader worker processes")
    p.add_argument("--threads", type=threads, default=NOT_GIVEN, help=THREADS_HELP)
    p.add_argument("--camera-size", type=size, default=None, metavar="HxW", help="camera training resolution")
    p.add_argument("--tactile-size", type=size, default=None, metavar="HxW",
                   help="optical tactile training resolution")
    p.add_argument("--modalities", default=None,
                   help="comma-separated streams to use (ablation), e.g. vision,proprio; default all")
    p.add_argument("--prediction", choices=("epsilon", "sample"), default=None,
                   help="what the denoiser predicts: the noise or the clean action chunk (default: the "
                        "preset's; cpu: sample)")
    p.add_argument("--no-gates", action="store_true", help="cma: remove the cross-modal attention gates")
    p.add_argument("--freeze-experts", action="store_true", help="cp: train only the router (use with --init-from)")
    p.add_argument("--init-from", default=None, help="run directory whose weights initialise the model")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_train)
