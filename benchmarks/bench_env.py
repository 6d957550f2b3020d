"""Env overhead vs bare MuJoCo, measured side by side in one process.

1. env.step (no rendering, zero action) vs a bare ``mj_step`` loop with the same substeps on the
   same model, from the same state.
2. Workspace-camera frames/s: our ``CameraRenderer`` (inside ``env.render``) vs a bare
   ``mujoco.Renderer`` of the same size on the same model and data.
3. The platforms (``--platforms``): env.step with FlexiTac and the zero action, no camera, and
   the camera's frames/s, of the Panda (``stack_cube``) against ALOHA (``bimanual_handover``:
   two arms, four pads).

Each measurement alternates the two sides in rounds and reports the median per-round ratio, so
load changes on a shared machine hit both sides alike.

    MUJOCO_GL=egl python benchmarks/bench_env.py [--rounds 7] [--platforms]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import tacbench  # noqa: E402


def _time(fn, n):
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--platforms", action="store_true", help="also compare the Panda and ALOHA")
    args = parser.parse_args()

    env = tacbench.make("stack_cube", observe_rgb=False)
    env.reset(seed=0)
    m, d = env.world.model, env.world.data
    substeps = env.world.cfg.substeps
    start = env.get_state()
    zero = np.zeros(env.action_space.shape)
    bare_data = mujoco.MjData(m)

    def bare_step():
        mujoco.mj_step(m, bare_data, nstep=substeps)

    def env_step():
        env.step(zero)

    ratios, t_env, t_bare = [], [], []
    for _ in range(args.rounds):
        env.set_state(start)
        mujoco.mj_setState(m, bare_data, env.world.get_state(), mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(m, bare_data)
        tb = _time(bare_step, args.steps)
        env.set_state(start)
        te = _time(env_step, args.steps)
        t_env.append(te)
        t_bare.append(tb)
        ratios.append(te / tb)
    print(f"env.step (no render, {substeps} substeps): {np.median(t_env) * 1e3:.3f} ms; "
          f"bare mj_step x{substeps}: {np.median(t_bare) * 1e3:.3f} ms; "
          f"ratio env/bare = {np.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f})")

    # Camera: ours vs bare mujoco.Renderer.
    h, w = env.world.cfg.camera_size
    env.render()  # create our renderer
    bare = mujoco.Renderer(m, h, w)
    cam = env.world.camera_id

    def bare_render():
        bare.update_scene(d, camera=cam)
        bare.render()

    for fn in (bare_render, env.render):
        fn()
    ratios, f_ours, f_bare = [], [], []
    for _ in range(args.rounds):
        tb = _time(bare_render, args.frames)
        to = _time(env.render, args.frames)
        f_ours.append(1 / to)
        f_bare.append(1 / tb)
        ratios.append(tb / to)
    print(f"camera {h}x{w} ({os.environ['MUJOCO_GL']}): ours {np.median(f_ours):.0f} fps; "
          f"bare mujoco.Renderer {np.median(f_bare):.0f} fps; ratio ours/bare = {np.median(ratios):.3f}")
    bare.close()
    env.close()
    if args.platforms:
        platforms(args)


def platforms(args) -> None:
    envs = {t: tacbench.make(t, sensor="flexitac", observe_rgb=False) for t in ("stack_cube", "bimanual_handover")}
    starts = {}
    for t, e in envs.items():
        e.reset(seed=0)
        starts[t] = e.get_state()
        e.render()
    steps = {t: [] for t in envs}
    fps = {t: [] for t in envs}
    for _ in range(args.rounds):
        for t, e in envs.items():
            e.set_state(starts[t])
            zero = np.zeros(e.action_space.shape)
            steps[t].append(_time(lambda e=e, z=zero: e.step(z), args.steps))
            fps[t].append(1 / _time(e.render, args.frames))
    (p, a) = envs
    ratio = np.median(np.array(steps[a]) / np.array(steps[p]))
    print(f"env.step, FlexiTac, no camera: Panda ({p}) {np.median(steps[p]) * 1e3:.3f} ms, ALOHA ({a}) "
          f"{np.median(steps[a]) * 1e3:.3f} ms, ALOHA/Panda = {ratio:.2f}")
    ratio = np.median(np.array(fps[p]) / np.array(fps[a]))
    print(f"camera frames/s: Panda {np.median(fps[p]):.0f}, ALOHA {np.median(fps[a]):.0f}, "
          f"ALOHA frame time / Panda's = {ratio:.2f}")
    for e in envs.values():
        e.close()


if __name__ == "__main__":
    main()
