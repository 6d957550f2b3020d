"""What the workspace camera resolves where the work happens: millimetres per pixel at the tool
centre point after reset, along the table's x (towards the camera, foreshortened) and y, per
camera side, for the world-model tasks (issue 31: why the camera-only IDM fails its oracle check
on the insertion tasks). Pinhole geometry of the compiled camera (position, orientation, fovy),
so the figure is exact for a square image; no rendering.

    python benchmarks/investigations/camera_resolution.py --out benchmarks/results/investigations/camera_resolution.json
"""

from __future__ import annotations

import argparse
import json

import numpy as np

TASKS = ("peg_insertion", "usb_insertion", "plug_insertion", "gears_assembly", "bulb_assembly",
         "ball_classification", "sliding_door_open", "pulling_door_open", "hinge_door_open")
SIDES = (32, 64, 128, 224)


def mm_per_pixel(world, point: np.ndarray, side: int) -> tuple[float, float]:
    """(along x, along y) [mm/px] of the workspace camera at ``point`` for a ``side`` x ``side`` image."""
    import mujoco

    from tacbench.sim.world import WORKSPACE_CAMERA

    m, d = world.model, world.data
    cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, WORKSPACE_CAMERA)
    pos, rot = d.cam_xpos[cid], d.cam_xmat[cid].reshape(3, 3)
    f = (side / 2) / np.tan(np.radians(m.cam_fovy[cid]) / 2)

    def project(p):
        rel = rot.T @ (np.asarray(p) - pos)  # camera frame: x right, y up, looking along -z
        return f * rel[:2] / -rel[2]

    step = 0.001  # 1 mm
    px = [np.linalg.norm(project(point + step * e) - project(point)) for e in np.eye(3)[:2]]
    return tuple(round(1.0 / v, 2) for v in px)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default=",".join(TASKS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="")
    args = p.parse_args()

    import tacbench

    rows = []
    for task in args.tasks.split(","):
        env = tacbench.make(task, sensor="none", observe_rgb=False)
        try:
            env.reset(seed=args.seed)
            world = env.unwrapped.world
            tcp = world.tcp_positions()[0]
            row = {"task": task, "tcp_m": [round(float(x), 4) for x in tcp],
                   "mm_per_px": {str(s): dict(zip(("x", "y"), mm_per_pixel(world, tcp, s))) for s in SIDES}}
        finally:
            env.close()
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"seed": args.seed, "rows": rows}, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    main()
