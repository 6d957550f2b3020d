"""Camera cost of the mesh visuals against the primitive (capsule) robot, side by side.

Builds stack_cube (sensor none; ``--task bimanual_handover`` for ALOHA's ViperX meshes) once per
robot visual: ``primitive``, ``mesh`` with the shipped
simplification (:data:`tacbench.sim.visual.CLUSTER_CELL`), and ``mesh`` with each extra
vertex-clustering cell in ``--cells`` (0 = the full meshes). All renderers live in one process
and draw the same posture (the same reset seed); each round times ``--frames`` workspace-camera
frames (``env.render()``, 224x224 by default) of every variant in turn, and the report gives the
median over rounds of the per-frame time and of its ratio to the primitive robot in the same
round, so load on a shared machine hits all variants alike. Also the model build time.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl python benchmarks/bench_visual.py [--rounds 7] [--cells 0 0.006] [--task T]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

import tacbench  # noqa: E402
from tacbench.sim import visual  # noqa: E402


def _build(robot_visual: str, cell: float | None, size: tuple[int, int], task: str = "stack_cube"):
    saved = visual.CLUSTER_CELL
    visual.CLUSTER_CELL = cell if robot_visual == "mesh" else saved
    try:
        t = time.perf_counter()
        env = tacbench.make(task, sensor="none", robot_visual=robot_visual, camera_size=size)
        build = time.perf_counter() - t
    finally:
        visual.CLUSTER_CELL = saved
    env.reset(seed=0)
    env.render()  # make the GL context, upload the meshes
    return env, build


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--size", type=int, default=224, help="square camera image side [px]")
    parser.add_argument("--cells", type=float, nargs="*", default=[],
                        help="extra vertex-clustering cells [m] to time (0: the full meshes)")
    parser.add_argument("--task", default="stack_cube", help="the scene (its platform's robot)")
    args = parser.parse_args()

    variants = [("primitive", None), ("mesh", visual.CLUSTER_CELL)]
    variants += [("mesh", c or None) for c in args.cells if (c or None) != visual.CLUSTER_CELL]
    size = (args.size, args.size)
    envs, builds, tris = [], [], []
    for vis, cell in variants:
        env, build = _build(vis, cell, size, args.task)
        envs.append(env)
        builds.append(build)
        m = env.unwrapped.world.model
        tris.append(int(m.mesh_facenum.sum()) if m.nmesh else 0)
    times = np.zeros((args.rounds, len(envs)))
    for r in range(args.rounds):
        for k, env in enumerate(envs):
            t = time.perf_counter()
            for _ in range(args.frames):
                env.render()
            times[r, k] = (time.perf_counter() - t) / args.frames
    ratio = times / times[:, :1]
    print(f"camera {size[0]}x{size[1]} ({os.environ['MUJOCO_GL']}), {args.rounds} rounds x {args.frames} frames, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    print(f"{'robot_visual':<26}{'triangles':>10}{'ms/frame':>10}{'x primitive':>13}{'(min-max)':>15}{'build s':>9}")
    for k, (vis, cell) in enumerate(variants):
        label = vis if vis == "primitive" else f"mesh, cell {cell * 1e3:g} mm" if cell else "mesh, full"
        print(f"{label:<26}{tris[k]:>10}{np.median(times[:, k]) * 1e3:>10.2f}{np.median(ratio[:, k]):>13.2f}"
              f"{f'({ratio[:, k].min():.2f}-{ratio[:, k].max():.2f})':>15}{builds[k]:>9.2f}")
    for env in envs:
        env.close()


if __name__ == "__main__":
    main()
