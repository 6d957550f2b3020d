"""Where the balls end: for a ball_classification policy run (and the expert on the same seeds),
each ball's place at the end of the episode: in the bin of its class, in the other class's bin,
or in neither (on the table, in the air, in the hand), and whether it was ever grasped.

This separates the two ways to fail the task: the decision (a ball in the wrong bin) and the
motor skill (a ball that never reaches a bin).

    OMP_NUM_THREADS=1 python benchmarks/investigations/ball_outcomes.py \\
        runs/table2/ball_classification/transformer_image --seeds 3 --episodes 10 --out F.json

The env is built with the options the run's data was collected with; the seeds are the frozen
evaluation seeds ``eval_env_seed(seed_index, episode)`` and the policy is reseeded per episode
as in protocol v2 (``policy_eval.eval_policy_seed``), so an episode here is the same as in the
run's ``eval.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections import Counter

import numpy as np

PLACES = ("own_bin", "other_bin", "no_bin")


def ball_places(env) -> list[str]:
    """Each ball's place now: ``own_bin``, ``other_bin`` or ``no_bin`` (footprint test only,
    as the success predicate's; height, speed and contact are not checked here)."""
    task, world = env.unwrapped.task, env.unwrapped.world
    out = []
    for i, body in enumerate(task._ball_bodies):
        pos = world.data.xpos[body]
        cls = task._props["classes"][i]
        other = "hard" if cls == "soft" else "soft"
        if task._in_bin(pos, task._bin_pos(world, cls)):
            out.append("own_bin")
        elif task._in_bin(pos, task._bin_pos(world, other)):
            out.append("other_bin")
        else:
            out.append("no_bin")
    return out


def run_episode(env, seed: int, act, reset) -> dict:
    obs, info = env.reset(seed=seed)
    reset()
    grasped = [False, False]
    first_drop_y = [None, None]  # the ball's y when it first stops being grasped after a grasp
    steps = 0
    while steps < env.unwrapped.max_episode_steps:
        obs, _, term, trunc, info = env.step(np.clip(act(obs), -1, 1))
        steps += 1
        for i, g in enumerate(info["ball_grasped"]):
            if g:
                grasped[i] = True
            elif grasped[i] and first_drop_y[i] is None:
                first_drop_y[i] = float(env.unwrapped.world.data.xpos[env.unwrapped.task._ball_bodies[i]][1])
        if term or trunc:
            break
    task, world = env.unwrapped.task, env.unwrapped.world
    own_y = [float(task._bin_pos(world, c)[1]) for c in task._props["classes"]]
    return {"env_seed": int(seed), "steps": steps, "success": bool(info["success"]),
            "classes": list(task._props["classes"]), "places": ball_places(env), "grasped": grasped,
            "release_y": first_drop_y, "own_bin_y": own_y}


def summarise(episodes: list[dict]) -> dict:
    balls = [(p, g) for e in episodes for p, g in zip(e["places"], e["grasped"])]
    places = Counter(p for p, _ in balls)
    return {"episodes": len(episodes), "success": sum(e["success"] for e in episodes), "balls": len(balls),
            "grasped": sum(g for _, g in balls), **{p: places.get(p, 0) for p in PLACES}}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--episodes", type=int, default=10, help="episodes per evaluation seed")
    p.add_argument("--no-expert", action="store_true", help="skip the expert's reference episodes")
    p.add_argument("--out", help="write the per-episode records and the summary here (JSON)")
    args = p.parse_args()

    import torch

    import tacbench
    from tacbench.data.store import EpisodeStore
    from tacbench.evaluation.policy_eval import eval_env_seed, eval_policy_seed
    from tacbench.policies.checkpoint import load_policy
    from tacbench.policies.runner import PolicyRunner

    torch.set_num_threads(1)
    runner = PolicyRunner.from_run(args.run)
    train_cfg = load_policy(args.run)[1]["train_cfg"]
    meta = EpisodeStore.open(train_cfg.data).meta
    if meta["task"] != "ball_classification":
        raise SystemExit(f"{args.run} is a {meta['task']} run; this script reads ball_classification runs")
    env = tacbench.make(meta["task"], sensor=meta["sensor"], terminate_on_success=True,
                        **{k: tuple(v) if isinstance(v, list) else v for k, v in meta["env_options"]})
    result: dict = {"run": args.run, "seeds": args.seeds, "episodes_per_seed": args.episodes}
    who_list = ("policy",) if args.no_expert else ("expert", "policy")
    for who in who_list:
        eps = []
        for s in range(args.seeds):
            for e in range(args.episodes):
                if who == "expert":
                    rec = run_episode(env, eval_env_seed(s, e), lambda o: env.unwrapped.expert_action(), lambda: None)
                else:
                    runner.cfg = dataclasses.replace(runner.cfg, seed=eval_policy_seed(s, e))
                    rec = run_episode(env, eval_env_seed(s, e), runner.act, runner.reset)
                eps.append({"seed_index": s, "episode": e, **rec})
                print(who, s, e, rec["classes"], rec["places"], "grasped", rec["grasped"], flush=True)
        result[who] = {"summary": summarise(eps), "episodes": eps}
        print(who, json.dumps(result[who]["summary"]), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
