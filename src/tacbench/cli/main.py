"""`tacbench` command line."""

from __future__ import annotations

import argparse
import json
import sys


def _cmd_list(args: argparse.Namespace) -> int:
    import tacbench
    from tacbench.envs import gym_id
    from tacbench.tasks import get_task

    print("tasks:")
    for name in tacbench.list_tasks():
        print(f"  {name:24s} {gym_id(name):36s} {get_task(name).platform}")
    print("sensors:")
    for name in tacbench.list_sensors():
        print(f"  {name}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from tacbench.evaluation.demo import DemoConfig, run

    out = args.out or f"demo_{args.task}_{args.sensor}.mp4"
    result = run(
        DemoConfig(task=args.task, sensor=args.sensor, seed=args.seed, out=out, max_steps=args.steps,
                   robot_visual=args.robot_visual, progress=not args.no_progress)
    )
    print(json.dumps(result, indent=2))
    return 0 if result["success"] else 1


def _cmd_tactile(args: argparse.Namespace) -> int:
    from tacbench.sensors.probe import render_probe_strip

    out = args.out or f"tactile_{args.sensor}_{args.probe}.png"
    try:
        depths = tuple(float(d) for d in args.depths.split(","))
    except ValueError as exc:
        raise ValueError(f"--depths must be comma-separated numbers [mm], got {args.depths!r}") from exc
    strip = render_probe_strip(args.sensor, args.probe, depths, out, shear_mm=args.shear)
    print(f"wrote {out} ({strip.shape[1]}x{strip.shape[0]} px): {args.probe} at {depths} mm, "
          f"then dragged {args.shear} mm along +x")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tacbench", description="Tac-Bench: visuotactile robot learning on MuJoCo.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="list registered tasks and sensors")
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("demo", help="run the expert for one episode and write a video")
    p.add_argument("--task", default="stack_cube", help="task name (see `tacbench list`)")
    p.add_argument("--sensor", default="none", help="tactile sensor (see `tacbench list`)")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--out", default=None, help="video file, .mp4 or .gif (default: demo_<task>_<sensor>.mp4)")
    p.add_argument("--steps", type=int, default=None, help="maximum control steps")
    p.add_argument("--robot-visual", default="primitive", choices=("primitive", "mesh"),
                   help="draw the robot as its collision primitives (default) or the Franka meshes "
                        "(pip install 'tacbench[visual]')")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_demo)

    from tacbench.sensors.probe import PROBES

    p = sub.add_parser("tactile", help="press a probe into a sensor pad and write a PNG strip of its images")
    p.add_argument("--sensor", default="gelsight_r15", help="tactile sensor (see `tacbench list`)")
    p.add_argument("--probe", default="sphere", choices=PROBES, help="probe shape")
    p.add_argument("--depths", default="0.25,0.5,1.0,1.5", help="comma-separated press depths [mm]")
    p.add_argument("--shear", type=float, default=0.4, help="final lateral drag along pad +x [mm]")
    p.add_argument("--out", default=None, help="PNG file (default: tactile_<sensor>_<probe>.png)")
    p.set_defaults(func=_cmd_tactile)

    from tacbench.cli.data_cmds import add_parsers
    from tacbench.evaluation.cli import add_parsers as add_eval_parsers
    from tacbench.policies.cli import add_parsers as add_policy_parsers

    add_parsers(sub)
    add_policy_parsers(sub)
    add_eval_parsers(sub)
    from tacbench.worldmodels.cli import add_parsers as add_wm_parsers

    add_wm_parsers(sub)
    from tacbench.cli.rl_cmds import add_parsers as add_rl_parsers

    add_rl_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, ImportError, RuntimeError, OSError) as err:
        print(f"tacbench {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
