"""`tacbench rl train` and `tacbench rl eval`: the PPO baseline (:mod:`tacbench.rl.ppo`),
evaluated by the same frozen protocol and results files as `tacbench eval`."""

from __future__ import annotations

import argparse
import json


def _obs(text: str) -> tuple[str, ...]:
    return tuple(p.strip() for p in text.split(",") if p.strip())


def _cmd_train(args: argparse.Namespace) -> int:
    from tacbench.rl.ppo import RLConfig, train

    over = {k: v for k, v in {"n_envs": args.envs, "seed": args.seed, "n_steps": args.n_steps,
                              "batch_size": args.batch_size, "learning_rate": args.lr,
                              "checkpoint_every": args.checkpoint_every,
                              "vectorization": args.vectorization}.items() if v is not None}
    cfg = RLConfig(task=args.task, sensor=args.sensor, obs=args.obs, timesteps=args.timesteps, out=args.out,
                   progress=not args.no_progress, **over)
    print(json.dumps(train(cfg), indent=2))
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from tacbench.evaluation.cli import cmd_eval as eval_cmd
    from tacbench.rl.ppo import is_rl_run

    if not is_rl_run(args.run):
        raise ValueError(f"{args.run} is not an RL run (tacbench rl train --out); use `tacbench eval` for policies")
    return eval_cmd(args)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add `rl train` and `rl eval` to the `tacbench` subcommands."""
    rl = sub.add_parser("rl", help="reinforcement-learning baseline (PPO on the visible state [+ touch])")
    rsub = rl.add_subparsers(dest="rl_command", required=True)

    p = rsub.add_parser("train", help="train PPO (Stable-Baselines3) on vector envs; resumes from RUN")
    p.add_argument("--task", required=True, help="task name (see `tacbench list`)")
    p.add_argument("--sensor", default="flexitac", help="tactile sensor, the same with and without touch")
    p.add_argument("--obs", type=_obs, default=("state",), help="state (default) or state,touch")
    p.add_argument("--timesteps", type=int, required=True, help="total env steps (all envs)")
    p.add_argument("--out", required=True, help="run directory (resumed if it holds a checkpoint)")
    p.add_argument("--envs", type=int, default=None, help="parallel envs (default 2)")
    p.add_argument("--vectorization", choices=("subproc", "dummy"), default=None,
                   help="envs in processes (default) or in this process")
    p.add_argument("--seed", type=int, default=None, help="seed (default 0)")
    p.add_argument("--n-steps", type=int, default=None, help="PPO rollout steps per env per update (default 512)")
    p.add_argument("--batch-size", type=int, default=None, help="PPO minibatch size (default 256)")
    p.add_argument("--lr", type=float, default=None, help="learning rate (default 3e-4)")
    p.add_argument("--checkpoint-every", type=int, default=None, help="env steps between checkpoints")
    p.add_argument("--no-progress", action="store_true", help="no line per checkpoint")
    p.set_defaults(func=_cmd_train)

    from tacbench.evaluation.cli import add_eval_options

    p = rsub.add_parser("eval", help="evaluate an RL run with the frozen seed protocol of `tacbench eval`")
    add_eval_options(p, policy_options=False)
    p.set_defaults(func=_cmd_eval)
