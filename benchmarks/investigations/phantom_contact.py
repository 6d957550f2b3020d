"""The phantom-contact metric of a trained world model alone (no I3D, no simulation of the
closed loops): real against imagined tactile frames on held-out windows, as ``tacbench wm eval``
reports it in ``phantom_contact`` (:mod:`tacbench.worldmodels.contact`).

    python benchmarks/investigations/phantom_contact.py RUN [--clips 128] [--clip-len 16] [--threshold 0.03]
"""

from __future__ import annotations

import argparse
import json

from tacbench.envs import make
from tacbench.worldmodels.contact import CONTACT_THRESHOLD, phantom_contact
from tacbench.worldmodels.prediction import prediction_windows, tactile_references
from tacbench.worldmodels.protocol import data_env
from tacbench.worldmodels.train import load_model


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("run")
    parser.add_argument("--clips", type=int, default=128)
    parser.add_argument("--clip-len", type=int, default=16)
    parser.add_argument("--threshold", type=float, default=CONTACT_THRESHOLD)
    args = parser.parse_args()
    wm, info = load_model(args.run)
    task, sensor, options = data_env(info)
    env = make(task, sensor=sensor, **options)
    refs = tactile_references(info, env.unwrapped.tactile_reference())
    env.close()
    win = prediction_windows(wm, info, args.clip_len, args.clips)
    keys = [k for k in refs if f"fake/{k}" in win]
    if not keys:
        raise SystemExit(f"{args.run} imagines no tactile frames ({info['name']})")
    res = phantom_contact(win, {k: refs[k] for k in keys}, threshold=args.threshold)
    print(json.dumps({"run": args.run, "model": info["name"], "clips": len(win["real/rgb"]), **res}, indent=2))


if __name__ == "__main__":
    main()
