"""Success against training steps: evaluate every checkpoint of one or more runs.

    python benchmarks/learning_curve.py runs/table2/stack_cube/transformer_image [RUN ...] \\
        --episodes 10 --seeds 2 [--steps 2000,4000,6000] --out benchmarks/learning_curve_cpu.png

Needs matplotlib (`pip install matplotlib`). Each checkpoint is evaluated with the frozen
protocol (``tacbench eval --checkpoint``; results go to ``RUN/curve/step_N.json`` and are
reused when present). Prints one JSON line per point and writes the PNG (matplotlib) and a CSV
beside it.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--steps", default=None, help="comma-separated checkpoint steps to evaluate (default: all)")
    p.add_argument("--out", default="benchmarks/learning_curve_cpu.png")
    args = p.parse_args()

    from tacbench.evaluation.policy_eval import EvalConfig, run
    from tacbench.training.checkpoint import complete_checkpoints

    wanted = None if args.steps is None else {int(s) for s in args.steps.split(",")}
    rows = []
    for r in map(Path, args.runs):
        for ck in complete_checkpoints(r):
            if wanted is not None and int(ck.split("_")[1]) not in wanted:
                continue
            out = r / "curve" / f"{ck}.json"
            if out.exists():
                res = json.loads(out.read_text())
            else:
                res = run(EvalConfig(run=str(r), episodes=args.episodes, seeds=args.seeds, workers=args.workers,
                                     video_episodes=0, out=str(out), progress=False, checkpoint=ck))
            row = {"run": str(r), "task": res["task"], "label": res["label"], "step": res["checkpoint_step"],
                   "success": res["success_at_end"]["mean"], "episodes": args.episodes * args.seeds}
            rows.append(row)
            print(json.dumps(row), flush=True)
    out = Path(args.out)
    with out.with_suffix(".csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for r in dict.fromkeys(row["run"] for row in rows):
        pts = [row for row in rows if row["run"] == r]
        ax.plot([q["step"] for q in pts], [100 * q["success"] for q in pts], marker="o",
                label=f"{pts[0]['task']} / {pts[0]['label']}")
    ax.set_xlabel("training step")
    ax.set_ylabel(f"success, % ({rows[0]['episodes']} episodes)")
    ax.set_ylim(-2, 102)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(f"wrote {out} and {out.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
