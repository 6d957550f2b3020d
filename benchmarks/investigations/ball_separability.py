"""How separable are soft and hard balls from the tactile observations alone?

For each sensor with touch, runs the ``ball_classification`` expert over seeds 0..N-1 and keeps
the env's own tactile observations (``obs["tactile_left"]``, ``obs["tactile_right"]``, with the
sensor's noise) at the end of every squeeze (the step at which the expert decides), minus the
observation at reset (nothing touching), the episode's no-contact reference. The true class is
used only as the label to score against. From the observations it computes:

* *contact area*: the fraction of both pads' pixels changed by more than 12 intensity levels
  in any channel (optical; noise std 2) or taxels raised by more than 0.05 of full scale
  (FlexiTac; noise std 0.01);
* *peak change*: the largest change from the reference (levels, or fraction of full scale);
* for each scalar: class means, Fisher ratio (m_soft - m_hard)^2 / (var_soft + var_hard), and
  the overlap of the two classes' ranges as a fraction of the joint range (0: a threshold
  separates them);
* a linear classifier on the whole observation (optical: 30x40 grey per pad; FlexiTac: the
  16x16 map per pad), standardised, ridge-regularised least squares on -1/+1 targets (numpy
  only), 5-fold cross-validated held-out accuracy.

For comparison it also reports two quantities that are not tactile observations: the expert's
reading (pad indentation from the contacts, what the depth map peaks at) and the gripper
opening in ``proprio``, plus the expert's decision accuracy and success.

    python benchmarks/investigations/ball_separability.py --episodes 50 [--sensors gelsight_r15,flexitac]

Prints Markdown tables. Each episode squeezes two balls, so N episodes give 2N samples; about
10 minutes for the three sensors at 50 episodes on a 2-core machine.
"""

from __future__ import annotations

import argparse

import numpy as np

import tacbench

OPTICAL_LEVELS = 12.0
PRESSURE_LEVEL = 0.05


def collect(sensor: str, episodes: int):
    """Per squeeze: the tactile observation minus the episode's no-contact one ((2, ...)
    float32), the label (True = soft), the expert's decision (True = soft), its indentation
    reading [mm] and the gripper opening from ``proprio`` [mm]."""
    env = tacbench.make("ball_classification", sensor=sensor, observe_rgb=False)
    task = env.task
    xs, ys, decided, readings, widths = [], [], [], [], []
    wins = 0
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        ref = np.stack([obs["tactile_left"], obs["tactile_right"]]).astype(np.float32)
        classes = list(task._props["classes"])  # labels, for scoring only
        prev = task.expert_phase
        for _ in range(env.max_episode_steps):
            ball = task._ball
            obs, _, _, trunc, info = env.step(env.expert_action())
            if prev == "squeeze" and task.expert_phase == "lift":  # the step the expert decided on
                img = np.stack([obs["tactile_left"], obs["tactile_right"]]).astype(np.float32)
                xs.append(img - ref)
                ys.append(classes[ball] == "soft")
                decided.append(task.expert_decisions[ball] == "soft")
                readings.append(1e3 * task.expert_readings[ball])
                widths.append(1e3 * float(obs["proprio"][-1]))
            prev = task.expert_phase
            if trunc or info["success"]:
                break
        wins += info["success"]
    env.close()
    return xs, np.array(ys), np.array(decided), np.array(readings), np.array(widths), wins


def peak(x: np.ndarray) -> float:
    """Largest change from the no-contact reading (optical: any channel, levels; FlexiTac:
    fraction of full scale)."""
    return float(np.abs(x).max())


def contact_area(x: np.ndarray) -> float:
    if x.ndim == 4:  # optical (2, H, W, 3): any channel changed by more than OPTICAL_LEVELS
        return float((np.abs(x).max(axis=-1) > OPTICAL_LEVELS).mean())
    return float((x > PRESSURE_LEVEL).mean())


def downsample(x: np.ndarray) -> np.ndarray:
    if x.ndim == 4:
        g = x.mean(axis=-1)  # grey
        p, h, w = g.shape
        return g.reshape(p, 30, h // 30, 40, w // 40).mean(axis=(2, 4)).ravel()
    return x.ravel()


def cv_linear_accuracy(feats: np.ndarray, labels: np.ndarray, folds: int = 5, ridge: float = 1.0) -> float:
    """Held-out accuracy of a ridge least-squares linear discriminant (targets -1/+1)."""
    n = len(labels)
    idx = np.arange(n)
    correct = 0
    for k in range(folds):
        test = idx % folds == k
        train = ~test
        mu = feats[train].mean(axis=0)
        sd = feats[train].std(axis=0) + 1e-6
        a = (feats[train] - mu) / sd
        b = (feats[test] - mu) / sd
        t = np.where(labels[train], 1.0, -1.0)
        a1 = np.hstack([a, np.ones((len(a), 1))])
        # dual form (n_train x n_train), cheap when features outnumber samples
        alpha = np.linalg.solve(a1 @ a1.T + ridge * np.eye(len(a1)), t)
        wgt = a1.T @ alpha
        pred = np.hstack([b, np.ones((len(b), 1))]) @ wgt > 0
        correct += int((pred == labels[test]).sum())
    return correct / n


def fisher(v: np.ndarray, labels: np.ndarray) -> tuple[float, float, float, float]:
    s, h = v[labels], v[~labels]
    ratio = (s.mean() - h.mean()) ** 2 / (s.var() + h.var() + 1e-12)
    lo, hi = max(s.min(), h.min()), min(s.max(), h.max())
    overlap = max(0.0, hi - lo) / (max(s.max(), h.max()) - min(s.min(), h.min()) + 1e-12)
    return float(s.mean()), float(h.mean()), float(ratio), float(overlap)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--sensors", default="gelsight_r15,gelsight_mini,flexitac")
    args = parser.parse_args()
    obs_rows, other_rows = [], []
    for sensor in args.sensors.split(","):
        xs, ys, decided, readings, widths, wins = collect(sensor, args.episodes)
        area = np.array([contact_area(x) for x in xs])
        pk = np.array([peak(x) for x in xs])
        acc = cv_linear_accuracy(np.stack([downsample(x) for x in xs]), ys)
        a_s, a_h, a_f, a_o = fisher(area, ys)
        p_s, p_h, p_f, p_o = fisher(pk, ys)
        r_s, r_h, r_f, r_o = fisher(readings, ys)
        w_s, w_h, w_f, w_o = fisher(widths, ys)
        unit = "levels" if xs[0].ndim == 4 else "of full scale"
        fmt = (lambda v: f"{v:.0f}") if xs[0].ndim == 4 else (lambda v: f"{v:.3f}")
        obs_rows.append(
            f"| `{sensor}` | {len(ys)} ({int(ys.sum())}) | {100 * a_h:.1f} / {100 * a_s:.1f} | {a_f:.1f} | {a_o:.2f} "
            f"| {fmt(p_h)} / {fmt(p_s)} {unit} | {p_f:.1f} | {p_o:.2f} | {100 * acc:.0f}% |"
        )
        other_rows.append(
            f"| `{sensor}` | {r_h:.2f} / {r_s:.2f} | {r_f:.0f} | {r_o:.2f} | {100 * (decided == ys).mean():.0f}% "
            f"| {w_h:.2f} / {w_s:.2f} | {w_f:.0f} | {w_o:.2f} | {wins}/{args.episodes} |"
        )
        print(f"done {sensor}", flush=True)
    print(f"\nFrom the tactile observations alone ({args.episodes} episodes, 2 squeezes each):\n")
    print("| sensor | squeezes (soft) | contact area hard / soft [% of both pads] | Fisher | overlap "
          "| peak change hard / soft | Fisher | overlap | linear classifier, 5-fold CV |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(obs_rows))
    print("\nNot observations (for comparison): the expert's contact reading and the gripper opening "
          "in `proprio` at the same instant:\n")
    print("| sensor | pad indentation hard / soft [mm] | Fisher | overlap | expert decisions correct "
          "| gripper opening hard / soft [mm] | Fisher | overlap | expert success (held 0.5 s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    print("\n".join(other_rows))


if __name__ == "__main__":
    main()
