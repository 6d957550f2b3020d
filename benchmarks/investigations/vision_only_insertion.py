"""Vision-only failure case of the insertion tasks.

Runs each insertion task's scripted expert twice over the same seeds, without touch
(``sensor="none"``): once with the true in-hand pose (which only touch reveals: the fingers hide
the grasp from the camera) and once assuming the nominal grasp, as a policy that only sees the
camera must. For blind insertion the camera-only variant also cannot see the hole (the scene is
dark), so its prior is the centre of the hole's reset range.

    python benchmarks/investigations/vision_only_insertion.py --episodes 50
"""

from __future__ import annotations

import argparse

import tacbench

TASKS = ("peg_insertion", "usb_insertion", "plug_insertion", "blind_insertion")


def success_rate(task: str, episodes: int, privileged: bool) -> float:
    env = tacbench.make(task, observe_rgb=False)
    env.task.privileged_inhand = privileged
    if task == "blind_insertion":
        env.task.prior_from_range = not privileged
    wins = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        for _ in range(env.max_episode_steps):
            _, _, _, trunc, info = env.step(env.expert_action())
            if trunc:
                break
        wins += info["success"]
    return wins / episodes


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=50)
    args = parser.parse_args()
    print("| task | expert (in-hand pose known) | camera-only scripted policy | episodes |")
    print("|---|---|---|---|")
    for task in TASKS:
        full = success_rate(task, args.episodes, True)
        blind = success_rate(task, args.episodes, False)
        print(f"| `{task}` | {full:.0%} | {blind:.0%} | {args.episodes} |")


if __name__ == "__main__":
    main()
