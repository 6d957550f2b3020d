"""How well an inverse-dynamics run fits the expert in distribution: on the expert's own rollouts
from the frozen evaluation seeds, up to the step at which success has held (where the
demonstrations end), decode a_t = I(o_t, o_{t+k}) from the true frames and compare it with the
action the expert took. A low fit here means CLRS with oracle goals cannot work on the task,
whatever the world model; a good fit with a failing oracle CLRS points at the closed loop
(drift off the demonstrations).

    python benchmarks/investigations/idm_fit.py RUN_IDM [RUN_IDM ...] [--episodes 5] [--bins 4]

Prints, per run and per quarter of the episode (``--bins``): the mean absolute error of the
translation command (action dims 0-2, in action units), the cosine between the decoded and the
expert's translation where the expert moves, the same two for the rotation command (dims 3-5:
the insertion tasks' in-hand tilt correction), and how often the gripper command has the
expert's sign.
"""

from __future__ import annotations

import argparse

import numpy as np


def _err_cos(p: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """Mean |p - x| and the cosine between them (nan where either is still)."""
    nx, np_ = np.linalg.norm(x), np.linalg.norm(p)
    return float(np.abs(p - x).mean()), (float(p @ x / (nx * np_)) if nx > 1e-6 and np_ > 1e-6 else np.nan)


def fit_rows(env, idm, info, env_seed: int) -> np.ndarray:
    """(T, 5) per expert step: translation |error| mean and cosine (nan where the expert holds
    still), gripper sign agreement, rotation |error| mean and cosine."""
    from tacbench.worldmodels.clrs import idm_action
    from tacbench.worldmodels.rollout import expert_rollout_held

    frames, success, held = expert_rollout_held(env, env_seed)
    if not success or held is None:
        return np.zeros((0, 5))
    # The expert's actions along the same rollout: replay it (expert_rollout_held keeps frames only).
    env.reset(seed=env_seed)
    actions = []
    for _ in range(held):
        a = env.unwrapped.expert_action()
        actions.append(a)
        env.step(a)
    k = info["cfg"].k
    rows = []
    for t, x in enumerate(actions):
        p = idm_action(idm, info, frames[t], frames[min(t + k, held)])
        rows.append((*_err_cos(p[:3], x[:3]), float(np.sign(p[6]) == np.sign(x[6])), *_err_cos(p[3:6], x[3:6])))
    return np.asarray(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="inverse-dynamics runs (tacbench wm train --model idm)")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--bins", type=int, default=4)
    args = parser.parse_args()

    import tacbench
    from tacbench._protocol import eval_env_seed
    from tacbench.worldmodels.protocol import data_env
    from tacbench.worldmodels.train import load_model

    for run in args.runs:
        idm, info = load_model(run)
        if info["name"] != "idm":
            raise SystemExit(f"{run} is not an inverse-dynamics run (it is {info['name']})")
        task, sensor, opts = data_env(info, None, None)
        env = tacbench.make(task, sensor=sensor, **opts)
        per_ep = [fit_rows(env, idm, info, eval_env_seed(0, e)) for e in range(args.episodes)]
        env.close()
        ok = [r for r in per_ep if len(r)]
        print(f"{task} ({run}): k = {info['cfg'].k}, {len(ok)}/{args.episodes} expert episodes succeeded, "
              f"{np.mean([len(r) for r in ok]):.0f} steps to held success")
        for b in range(args.bins):
            part = np.concatenate([r[len(r) * b // args.bins: len(r) * (b + 1) // args.bins] for r in ok])
            print(f"  part {b + 1}/{args.bins}: translation |error| {part[:, 0].mean():.2f}, "
                  f"cosine {np.nanmean(part[:, 1]):+.2f} (over {int(np.sum(~np.isnan(part[:, 1])))} moving steps); "
                  f"rotation |error| {part[:, 3].mean():.2f}, cosine {np.nanmean(part[:, 4]):+.2f} "
                  f"(over {int(np.sum(~np.isnan(part[:, 4])))} rotating steps); "
                  f"gripper sign agrees {100 * part[:, 2].mean():.0f}%")


if __name__ == "__main__":
    main()
