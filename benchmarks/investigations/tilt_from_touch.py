"""Can the first corrective rotation of an insertion be read from the first frame? (issue 29,
item 6: why the Table 2 policies stay low on peg and USB.)

The insertion experts start by rotating the part onto the socket's axis; how far depends on the
in-hand tilt, which the fingers hide from the camera and the visible state leaves out, so a policy
must read it from touch. This fits a ridge regression, with 5-fold cross-validation over the
episodes of a Table 2 store, from the first frame's inputs (both pads' tactile arrays; the
visible state and proprioception; both) to the mean of the first three actions' rotation,
expressed in the hand frame (noise-injected actions, so part of the target is noise), and prints
the cross-validated R^2 per hand axis (the best of a few ridge strengths per axis) with the
target's standard deviation. A linear probe: a
low R^2 says the relation is not linear in these features, not that a network cannot learn it.

    python benchmarks/investigations/tilt_from_touch.py runs/table2/usb_insertion/data_image \\
        runs/table2/peg_insertion/data_image runs/table2/plug_insertion/data_image \\
        --out benchmarks/results/investigations/tilt_from_touch.json
"""

from __future__ import annotations

import argparse
import json

import numpy as np

HAND_QUAT = slice(17, 21)  # proprio: the TCP quaternion w, x, y, z (TacBenchEnv docstring)
LAMBDAS = (1e-3, 1e-2, 1e-1, 1.0)


def cv_r2(x: np.ndarray, y: np.ndarray, lam: float, folds: int = 5) -> np.ndarray:
    """Cross-validated R^2 per target column of a ridge regression on standardised features."""
    fold = np.arange(len(x)) % folds
    pred = np.zeros_like(y)
    for f in range(folds):
        tr, te = fold != f, fold == f
        mu, sd = x[tr].mean(0), x[tr].std(0) + 1e-6
        a, b, ym = (x[tr] - mu) / sd, (x[te] - mu) / sd, y[tr].mean(0)
        w = np.linalg.solve(a.T @ a + lam * len(a) * np.eye(a.shape[1]), a.T @ (y[tr] - ym))
        pred[te] = b @ w + ym
    return 1 - ((y - pred) ** 2).sum(0) / ((y - y.mean(0)) ** 2).sum(0)


def probe(store_dir: str) -> dict:
    from tacbench.data.store import EpisodeStore
    from tacbench.sim.transforms import quat_to_mat

    store = EpisodeStore.open(store_dir)
    touch, seen, target = [], [], []
    for rec in store.episodes():
        d = store.read_episode(rec, keys=["tactile_left", "tactile_right", "state", "proprio", "action"],
                               verify=False)
        touch.append(np.concatenate([d["tactile_left"][0].ravel(), d["tactile_right"][0].ravel()]))
        seen.append(np.concatenate([d["state"][0], d["proprio"][0]]))
        target.append(quat_to_mat(d["proprio"][0][HAND_QUAT]).T @ d["action"][:3, 3:6].mean(0))
    touch, seen, target = (np.asarray(v, np.float64) for v in (touch, seen, target))
    out = {"store": store_dir, "task": store.meta["task"], "episodes": len(target),
           "target_std": np.round(target.std(0), 3).tolist(), "r2": {}}
    for name, x in (("touch", touch), ("state+proprio", seen), ("both", np.hstack([touch, seen]))):
        r2 = np.stack([cv_r2(x, target, lam) for lam in LAMBDAS])  # (lambdas, axes)
        out["r2"][name] = {"per_hand_axis": np.round(r2.max(0), 2).tolist(),
                           "lambda": [LAMBDAS[i] for i in r2.argmax(0)]}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("stores", nargs="+", help="Table 2 stores (tacbench table2 run: runs/table2/TASK/data_image)")
    p.add_argument("--out", default="")
    args = p.parse_args()
    rows = [probe(s) for s in args.stores]
    for r in rows:
        print(json.dumps(r), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    main()
