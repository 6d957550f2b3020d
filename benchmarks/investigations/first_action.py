"""Does a policy's first action follow the expert's? And do the stored labels follow the scene?

Policy: on the first N frozen evaluation resets, the first action of the trained policy and of
the privileged expert, and their correlation per axis (x, y). Store (``--store``): over the
first N stored demonstrations, the correlation of the first action's x and y with the first two
visible objects' offsets from the TCP (``state`` fields 0-2 and 3-5, ``proprio`` 14-16).

    python benchmarks/investigations/first_action.py runs/table2_v3/ball_classification/transformer --episodes 12
    python benchmarks/investigations/first_action.py --store runs/table2_v3/ball_classification/data --episodes 60
"""

from __future__ import annotations

import argparse

import numpy as np


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return round(float(np.corrcoef(a, b)[0, 1]), 2)


def policy_vs_expert(run: str, n: int) -> None:
    import torch

    import tacbench
    from tacbench.data.store import EpisodeStore
    from tacbench.evaluation.policy_eval import eval_env_seed
    from tacbench.policies.checkpoint import load_policy
    from tacbench.policies.runner import PolicyRunner, RunnerConfig

    torch.set_num_threads(1)
    policy, info = load_policy(run)
    meta = EpisodeStore.open(info["train_cfg"].data).meta
    env = tacbench.make(meta["task"], sensor=meta["sensor"], **{k: v for k, v in meta["env_options"]})
    pol, exp = [], []
    for e in range(n):
        obs, _ = env.reset(seed=eval_env_seed(0, e))
        runner = PolicyRunner(policy, info["spec"], info["normalizer"], RunnerConfig(n_action_steps=8, seed=0))
        pol.append(runner.act(obs)[:3])
        exp.append(env.unwrapped.expert_action()[:3])
        print("policy", np.round(pol[-1], 2), "expert", np.round(exp[-1], 2))
    pol, exp = np.array(pol), np.array(exp)
    print("correlation x, y:", [_corr(pol[:, i], exp[:, i]) for i in range(2)])
    env.close()


def store_labels(path: str, n: int) -> None:
    from tacbench.data.store import EpisodeStore

    store = EpisodeStore.open(path)
    act, off = [], []
    for rec in store.episodes()[:n]:
        ep = store.read_episode(rec, keys=["state", "proprio", "action"])
        s, p = ep["state"][0], ep["proprio"][0]
        act.append(ep["action"][0][:2])
        off.append(np.r_[s[0:2] - p[14:16], s[3:5] - p[14:16]])
    act, off = np.array(act), np.array(off)
    for i, name in enumerate(["object 1 x", "object 1 y", "object 2 x", "object 2 y"]):
        print(f"{name} offset vs action x, y:", [_corr(act[:, k], off[:, i]) for k in range(2)])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", nargs="?", help="a training run directory")
    p.add_argument("--store", help="an episode store (collected with obs_state=True)")
    p.add_argument("--episodes", type=int, default=12)
    args = p.parse_args()
    if args.store:
        store_labels(args.store, args.episodes)
    elif args.run:
        policy_vs_expert(args.run, args.episodes)
    else:
        p.error("give a run directory or --store")


if __name__ == "__main__":
    main()
