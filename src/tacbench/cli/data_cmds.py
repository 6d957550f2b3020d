"""`tacbench collect` and `tacbench dataset {info,video,export-lerobot}`.

Thin wrappers over ``run(cfg)`` functions in ``tacbench.data``; ``add_parsers`` adds them to
the `tacbench` command's subparsers.
"""

from __future__ import annotations

import argparse
import ast
import json


def _env_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` with VALUE a Python literal (numbers, tuples, True...) or a plain string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        parsed = ast.literal_eval(value)
    except (ValueError, SyntaxError):
        parsed = value
    return key, parsed


def _cmd_collect(args: argparse.Namespace) -> int:
    from tacbench.data.collect import CollectConfig, run

    result = run(
        CollectConfig(
            task=args.task, sensor=args.sensor, episodes=args.episodes, out=args.out, workers=args.workers,
            base_seed=args.seed, keep_failures=args.keep_failures, max_attempts=args.max_attempts,
            episode_timeout_s=args.timeout, retries=args.retries, backend=args.backend,
            ray_address=args.ray_address, env_options=tuple(args.env_option), progress=not args.no_progress,
            action_noise=args.action_noise,
        )
    )
    errors = result.pop("errors")
    print(json.dumps({**result, "errors": len(errors)}, indent=2))
    return 0 if result["target_met"] else 1


def _cmd_info(args: argparse.Namespace) -> int:
    from tacbench.data.info import InfoConfig, format_info, run

    info = run(InfoConfig(path=args.dir, verify=args.verify))
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 1 if info.get("damaged_episodes") else 0


def _cmd_repair(args: argparse.Namespace) -> int:
    from tacbench.data.store import EpisodeStore

    store = EpisodeStore.open(args.dir)
    with store.lock():
        bad = store.damaged()
        if bad:
            store.remove_attempts(sorted(bad))
    print(json.dumps({"path": str(store.root), "checked_episodes": len(store.episodes()) + len(bad),
                      "dropped_attempts": sorted(bad), "reasons": {str(a): m for a, m in bad.items()},
                      "next": ("rerun the same `tacbench collect` command to re-collect them (same seeds)"
                               if bad else "nothing to repair")}, indent=2))
    return 0


def _cmd_video(args: argparse.Namespace) -> int:
    from tacbench.data.video import VideoConfig, run

    result = run(VideoConfig(path=args.dir, episode=args.episode, out=args.out, fps=args.fps))
    print(json.dumps(result, indent=2))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from tacbench.data.lerobot import ExportConfig, run

    result = run(ExportConfig(path=args.dir, out=args.out, repo_id=args.repo_id,
                              success_only=not args.include_failures, overwrite=args.overwrite))
    print(json.dumps(result, indent=2))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add `collect` and `dataset` to the `tacbench` subcommands."""
    p = sub.add_parser("collect", help="collect expert demonstrations into an episode store (zarr)")
    p.add_argument("--task", default="stack_cube", help="task name (see `tacbench list`)")
    p.add_argument("--sensor", default="none", help="tactile sensor (see `tacbench list`)")
    p.add_argument("--episodes", type=int, default=200, help="successful episodes wanted")
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes / Ray tasks")
    p.add_argument("--out", required=True, help="dataset directory (created, or resumed)")
    p.add_argument("--seed", type=int, default=0, help="base seed; attempt j uses a seed derived from (seed, j)")
    p.add_argument("--keep-failures", action="store_true", help="also store failed episodes (flagged)")
    p.add_argument("--action-noise", type=float, default=0.0, metavar="SIGMA",
                   help="DART noise injection: execute the expert's arm action plus N(0, SIGMA) noise "
                        "(normalised units), store the clean action (default 0: none)")
    p.add_argument("--max-attempts", type=int, default=None, help="attempt limit (default 2*episodes+10)")
    p.add_argument("--timeout", type=float, default=300.0, help="seconds per episode before a worker is killed")
    p.add_argument("--retries", type=int, default=2, help="retries of a crashed / timed-out attempt")
    p.add_argument("--backend", choices=("process", "ray"), default="process", help="where workers run")
    p.add_argument("--ray-address", default="auto",
                   help="Ray cluster address ('auto': the running cluster; 'local': a private one on 127.0.0.1)")
    p.add_argument("--env-option", type=_env_option, action="append", default=[], metavar="KEY=VALUE",
                   help="tacbench.make option, e.g. camera_size=(128,128); repeatable")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_collect)

    p = sub.add_parser("dataset", help="inspect, replay and export episode stores")
    dsub = p.add_subparsers(dest="dataset_command", required=True)
    q = dsub.add_parser("info", help="episodes, frames, keys, shapes, sizes, success rate")
    q.add_argument("dir", help="dataset directory")
    q.add_argument("--json", action="store_true", help="print JSON")
    q.add_argument("--verify", action="store_true", help="read everything and check checksums")
    q.set_defaults(func=_cmd_info)
    q = dsub.add_parser("repair", help="verify every episode and drop the damaged ones (then rerun collect)")
    q.add_argument("dir", help="dataset directory")
    q.set_defaults(func=_cmd_repair)
    q = dsub.add_parser("video", help="video of one episode (camera + tactile panels)")
    q.add_argument("dir", help="dataset directory")
    q.add_argument("--episode", type=int, default=0, help="episode position (0-based, attempt order)")
    q.add_argument("--out", default=None, help="video file (.mp4 or .gif)")
    q.add_argument("--fps", type=float, default=None, help="frames per second (default: control rate)")
    q.set_defaults(func=_cmd_video)
    q = dsub.add_parser("export-lerobot", help="write a LeRobotDataset v3.0 copy (offline)")
    q.add_argument("dir", help="dataset directory")
    q.add_argument("--out", required=True, help="LeRobot dataset directory to create")
    q.add_argument("--repo-id", default=None, help="dataset id (default tacbench/<task>_<sensor>)")
    q.add_argument("--include-failures", action="store_true", help="export failed episodes too")
    q.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    q.set_defaults(func=_cmd_export)
