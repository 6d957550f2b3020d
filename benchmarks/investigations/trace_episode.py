"""What the robot does: the expert and a trained policy from the same evaluation seed, with the
task's scalar metrics every N steps (the traces quoted in RESULTS.md, "CPU recipe").

    python benchmarks/investigations/trace_episode.py runs/table2/stack_cube/transformer_image --episode 1 --every 20

The env is built with the options the run's training data was collected with; the seed is the
frozen evaluation seed ``eval_env_seed(seed_index, episode)``.
"""

from __future__ import annotations

import argparse

import numpy as np


def _short(v):
    if isinstance(v, (float, np.floating)):
        return round(float(v), 4)
    if isinstance(v, (list, tuple)):
        return [_short(x) for x in v]
    return v


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run")
    p.add_argument("--seed-index", type=int, default=0)
    p.add_argument("--episode", type=int, default=0)
    p.add_argument("--every", type=int, default=10, help="print every N steps")
    args = p.parse_args()

    import torch

    import tacbench
    from tacbench.data.store import EpisodeStore
    from tacbench.evaluation.policy_eval import eval_env_seed
    from tacbench.policies.checkpoint import load_policy
    from tacbench.policies.runner import PolicyRunner

    torch.set_num_threads(1)
    runner = PolicyRunner.from_run(args.run)
    train_cfg = load_policy(args.run)[1]["train_cfg"]
    meta = EpisodeStore.open(train_cfg.data).meta
    env = tacbench.make(meta["task"], sensor=meta["sensor"], terminate_on_success=True,
                        **{k: tuple(v) if isinstance(v, list) else v for k, v in meta["env_options"]})
    seed = eval_env_seed(args.seed_index, args.episode)
    for who in ("expert", "policy"):
        obs, info = env.reset(seed=seed)
        runner.reset()
        env_keys = {"success", "is_success", "success_now", "success_ever", "sim_unstable", "elapsed_steps",
                    "pad_penetration_mm", "gel_overpress"}
        keys = [k for k in info if k not in env_keys]  # the task's metrics
        for t in range(env.unwrapped.max_episode_steps):
            a = env.unwrapped.expert_action() if who == "expert" else np.clip(runner.act(obs), -1, 1)
            obs, _, term, trunc, info = env.step(a)
            if t % args.every == 0 or term or trunc:
                print(who, t, {k: _short(info[k]) for k in keys}, "action", np.round(a, 2), flush=True)
            if term or trunc:
                break
        print(who, "success", bool(info["success"]), "steps", t + 1, flush=True)


if __name__ == "__main__":
    main()
