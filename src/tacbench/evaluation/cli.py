"""`tacbench eval` and `tacbench report`: thin wrappers over :mod:`tacbench.evaluation.policy_eval`
and :mod:`tacbench.evaluation.report`.

``add_parsers(subparsers)`` adds both commands; the main CLI wires them in.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _corrupt(text: str) -> tuple[tuple[str, str], ...]:
    pairs = []
    for item in filter(None, text.split(",")):
        m, sep, mode = item.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"expected MODALITY=zero|noise, e.g. touch=zero, got {item!r}")
        pairs.append((m.strip(), mode.strip()))
    return tuple(pairs)


def config_from_args(args: argparse.Namespace):
    """The EvalConfig a `tacbench eval` command line means."""
    from tacbench.evaluation.policy_eval import EvalConfig

    over = {k: v for k, v in {"task": args.task, "sensor": args.sensor, "episodes": args.episodes,
                              "seeds": args.seeds, "workers": args.workers, "threads": args.threads,
                              "max_steps": args.max_steps,
                              "video_episodes": args.video_episodes, "out": args.out,
                              "device": getattr(args, "device", None), "corrupt": getattr(args, "corrupt", None),
                              "n_action_steps": getattr(args, "n_action_steps", None),
                              "backend": args.backend, "ray_address": args.ray_address,
                              "episode_timeout_s": args.timeout, "checkpoint": args.checkpoint}.items()
            if v is not None}
    return EvalConfig(run=args.run, progress=not args.no_progress, **over)


def cmd_eval(args: argparse.Namespace) -> int:
    """`tacbench eval ARGS`: evaluate, print the summary JSON (also `tacbench rl eval`'s body)."""
    from tacbench.evaluation.policy_eval import run

    res = run(config_from_args(args))
    keys = ("task", "sensor", "policy", "label", "run", "episodes_per_seed", "seeds", "success_at_end",
            "success_ever", "mean_episode_length", "videos", "out")
    print(json.dumps({k: res[k] for k in keys}, indent=2))
    return 0


def _blocks_outcome(lines: list[str], check: bool) -> int:
    """Print what ``docblocks.fill_blocks`` returned: with ``check`` the problems (exit 1 if
    any), else the blocks written."""
    if check:
        for msg in lines:
            print(msg, file=sys.stderr)
        if not lines:
            print("the generated blocks are current")
        return 1 if lines else 0
    print("\n".join(f"wrote {x}" for x in lines))
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from tacbench.evaluation.report import (
        PROTOCOLS,
        WM_PROTOCOL,
        load_results,
        report,
        wm_report,
    )

    policy = load_results(args.results, PROTOCOLS, strict=False)
    worldmodels = load_results(args.results, (WM_PROTOCOL,), strict=False)
    if not policy and not worldmodels:
        load_results(args.results, (*PROTOCOLS, WM_PROTOCOL))  # raises the clear error
    # name of its generated block -> (Markdown, CSV): <!-- policies:begin --> (Table 2 of `tacbench
    # eval` results) and <!-- worldmodels:begin --> (Tables 3-5), each only where such results exist.
    named = {name: fn(args.results, res) for name, fn, res in
             (("policies", report, policy), ("worldmodels", wm_report, worldmodels)) if res}
    parts = list(named.values())
    if args.write or args.check:
        from tacbench.evaluation.docblocks import fill_blocks

        made = {name: md for name, (md, _) in named.items()}
        command = "tacbench report " + " ".join(args.results)
        return _blocks_outcome(fill_blocks(args.check or args.write, made, command, check=bool(args.check)),
                               bool(args.check))
    md = "\n".join(p[0] for p in parts)
    csv_text = "\n".join(p[1] for p in parts)
    for path, text in ((args.out_md, md), (args.out_csv, csv_text)):
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(text)
    print(md, end="")
    return 0


def add_eval_options(p: argparse.ArgumentParser, policy_options: bool = True) -> None:
    """The options of `tacbench eval` (and, without the diffusion policies' ``--device``,
    ``--corrupt`` and ``--n-action-steps``, of `tacbench rl eval`)."""
    p.add_argument("--run", required=True, help="training run directory (tacbench train --out)")
    p.add_argument("--task", default=None, help="task (default: the run's training task)")
    p.add_argument("--sensor", default=None, help="tactile sensor (default: the run's)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per seed (default 50)")
    p.add_argument("--seeds", type=int, default=None, help="evaluation seeds (default 3)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default 1)")
    p.add_argument("--threads", type=int, default=None, help="torch threads per worker process (default 1)")
    p.add_argument("--max-steps", type=int, default=None, help="steps per episode (default: the task's)")
    p.add_argument("--video-episodes", type=int, default=None, help="videos per seed (default 1; 0 for none)")
    p.add_argument("--out", default=None, help="results JSON (default: RUN/eval_<task>_<sensor>.json)")
    if policy_options:
        p.add_argument("--device", default=None, help="torch device of the policy (default cpu)")
        p.add_argument("--corrupt", type=_corrupt, default=None, metavar="M=MODE[,...]",
                       help="test-time ablation, e.g. touch=zero or vision=noise")
        p.add_argument("--n-action-steps", type=int, default=None,
                       help="actions executed per chunk (default: the run's preset, capped at the chunk's future)")
    p.add_argument("--backend", choices=("process", "ray"), default=None,
                   help="where episodes run: local worker processes (default) or Ray tasks")
    p.add_argument("--ray-address", default=None,
                   help="Ray cluster ('auto': the running cluster, default; 'local': a private one on 127.0.0.1)")
    p.add_argument("--timeout", type=float, default=None,
                   help="seconds an episode may take before the evaluation stops with an error")
    p.add_argument("--checkpoint", default=None, metavar="step_NNNNNNN",
                   help="evaluate this checkpoint of the run (default: the latest), e.g. for a learning curve")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _table2_config(args: argparse.Namespace):
    from tacbench.evaluation.table2 import Table2Config

    split = lambda v: tuple(x for x in v.split(",") if x) if v else None
    over = {k: v for k, v in {"runs": args.runs, "results": args.results, "tasks": split(args.tasks),
                              "policies": split(args.policies), "inputs": split(args.inputs),
                              "cells": split(getattr(args, "cells", None)),
                              "train_seeds": tuple(int(x) for x in split(args.train_seeds)) if args.train_seeds
                              else None,
                              "demos": getattr(args, "demos", None), "episodes": getattr(args, "episodes", None),
                              "seeds": getattr(args, "seeds", None), "steps": getattr(args, "steps", None),
                              "max_steps": getattr(args, "max_steps", None), "workers": getattr(args, "workers", None),
                              "threads": getattr(args, "threads", None), "backend": getattr(args, "backend", None),
                              "ray_address": getattr(args, "ray_address", None)}.items() if v is not None}
    return Table2Config(dry_run=getattr(args, "dry_run", False), progress=not getattr(args, "no_progress", False),
                        **over)


def _cmd_table2(args: argparse.Namespace) -> int:
    from tacbench.evaluation import table2, table2_report

    if args.action == "report":
        results = args.results or table2.Table2Config.results
        if args.check or args.write:
            return _blocks_outcome(table2_report.update_docs(results, args.check or args.write,
                                                             check=bool(args.check)), bool(args.check))
        md = table2_report.report(results)
        if args.out_md:
            Path(args.out_md).write_text(md)
        print(md, end="")
        return 0
    cfg = _table2_config(args)
    if args.action == "status":
        rows = table2.status(cfg)
        for r in rows:
            print(f"{r['state']:9s} {r['task']}/{r['cell']}")
        print(f"{sum(r['state'] == 'done' for r in rows)}/{len(rows)} cells done")
        return 0
    res = table2.run(cfg)
    print(json.dumps(res, indent=2))
    return 1 if res["failed"] else 0


def _add_table2(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("table2", help="the paper's Table 2: run the resumable queue of collections, trainings and "
                                      "evaluations, show its state, or make the table from the committed files")
    p.add_argument("action", choices=("run", "status", "report"))
    p.add_argument("--runs", default=None, help="stores, checkpoints, logs (default runs/table2)")
    p.add_argument("--results", default=None, help="the committed cell files (default benchmarks/results/table2)")
    p.add_argument("--tasks", default=None, help="comma-separated tasks (default: the paper's 7 + stack_cube, "
                                                 "object_search)")
    p.add_argument("--policies", default=None, help="comma-separated architectures (default: all four)")
    p.add_argument("--inputs", default=None,
                   help="comma-separated cell inputs: tactile modes (image, summary, force_field) and/or notouch "
                        "(default: the recipe's touch input and notouch)")
    p.add_argument("--cells", default=None, help="only these cells, e.g. transformer_image,cma_notouch")
    p.add_argument("--train-seeds", default=None,
                   help="comma-separated training seeds (default 0; others give cells named ..._seed<k>, "
                        "reported as the training-seed spread)")
    p.add_argument("--demos", type=int, default=None, help="demonstrations per store (default 200)")
    p.add_argument("--episodes", type=int, default=None, help="evaluation episodes per seed (default 50)")
    p.add_argument("--seeds", type=int, default=None, help="evaluation seeds (default 3)")
    p.add_argument("--steps", type=int, default=None, help="training steps (default: the cpu preset's)")
    p.add_argument("--max-steps", type=int, default=None, help="steps per evaluation episode (default: the task's)")
    p.add_argument("--workers", type=int, default=None, help="jobs side by side (default 2)")
    p.add_argument("--threads", type=int, default=None, help="torch threads per job (default 1)")
    p.add_argument("--backend", choices=("process", "ray"), default=None, help="local processes (default) or Ray")
    p.add_argument("--ray-address", default=None, help="Ray cluster ('auto': the running one; 'local')")
    p.add_argument("--dry-run", action="store_true", help="list the jobs that would run")
    p.add_argument("--check", nargs="+", default=None, metavar="FILE",
                   help="report: exit 1 unless the generated blocks of FILE (README.md, benchmarks/RESULTS.md) "
                        "are exactly the report's")
    p.add_argument("--write", nargs="+", default=None, metavar="FILE",
                   help="report: fill the generated blocks (<!-- table2:begin --> ... <!-- table2:end -->, "
                        "<!-- table2-summary:begin --> ...) of FILE")
    p.add_argument("--out-md", default=None, help="report: also write the Markdown here")
    p.add_argument("--no-progress", action="store_true", help="run: no line per finished job")
    p.set_defaults(func=_cmd_table2)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add `eval`, `report` and `table2` to the `tacbench` subcommands."""
    _add_table2(sub)
    p = sub.add_parser("eval", help="evaluate a trained policy in closed loop (fixed seed protocol)")
    add_eval_options(p)
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("report", help="results -> Table 2 (policies: tasks x architectures) and Tables 3-5 "
                                      "(world models), Markdown and CSV")
    p.add_argument("results", nargs="+", help="results JSON files or directories holding them")
    p.add_argument("--out-md", default=None, help="write the Markdown table here")
    p.add_argument("--out-csv", default=None, help="write the CSV table here")
    p.add_argument("--write", nargs="+", default=None, metavar="FILE",
                   help="fill the generated blocks of FILE (<!-- worldmodels:begin --> ... <!-- worldmodels:end "
                        "-->: Tables 3-5; <!-- policies:begin --> ...: the policy table) with the report")
    p.add_argument("--check", nargs="+", default=None, metavar="FILE",
                   help="exit 1 unless the generated blocks of FILE are exactly the report")
    p.set_defaults(func=_cmd_report)
