"""Finger speed, in-step pad penetration and the grip-force ramp under the experts.

    python benchmarks/investigations/finger_speed.py [--episodes 5] [--tasks a,b] [--sensor gelsight_mini]

Each control step is run one physics substep at a time (the same physics as one ``mj_step``
of ``substeps`` steps), so what happens between two observations is visible:

- ``finger speed``: the largest finger joint speed over all substeps [mm/s] (a held object
  knocked in the grasp can push a finger faster than it drives itself);
- ``in-step pen.``: the deepest pad contact (MuJoCo contact distance, negative = overlap) over
  all substeps [mm], against ``observed pen.``, the deepest at the control-step ends, which is
  all an observation ever samples;
- ``ramp steps``: at the first grasp onset (the first control step whose pads carry normal
  force), the number of control steps until the pad normal force first reaches 90% of its
  largest value over the next 20 steps (0 = the force is complete at the first observation
  that shows contact).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

import tacbench
from tacbench.data.collect import run_expert_episode

DEFAULT_TASKS = "stack_cube,gears_assembly,ball_classification,sliding_door_open,object_search"


class _Probe:
    """Wraps ``World.step`` to step substep by substep and record the pads' contacts, during the
    env's steps only (not the settling a reset may run, e.g. ``place_in_grasp``)."""

    def __init__(self, env) -> None:
        world = env.unwrapped.world
        self.world, self.active = world, False
        env_step = env.unwrapped.step

        def step(action):
            self.active = True
            try:
                return env_step(action)
            finally:
                self.active = False

        env.unwrapped.step = step
        m = world.model
        self.pads = {m.geom(g).id for g in world.names.pad_geoms}
        self.finger_dof = np.array([m.jnt_dofadr[m.joint(j).id] for j in world.names.finger_joints])
        self.step_orig = world.step
        self.reset()
        world.step = self.step

    def reset(self) -> None:
        self.max_speed = 0.0
        self.max_pen_substep = 0.0
        self.max_pen_observed = 0.0
        self.force = []  # pad normal force per control step [N]

    def _pad_contacts(self):
        model, data = self.world.model, self.world.data
        pen, force = 0.0, 0.0
        f6 = np.zeros(6)
        for i in range(data.ncon):
            c = data.contact[i]
            if c.geom1 in self.pads or c.geom2 in self.pads:
                pen = max(pen, -c.dist)
                mujoco.mj_contactForce(model, data, i, f6)
                force += abs(f6[0])
        return pen, force

    def step(self, nstep=None):
        if not self.active:
            return self.step_orig(nstep)
        n = self.world.cfg.substeps if nstep is None else nstep
        ok = True
        for _ in range(n):
            ok = self.step_orig(1) and ok
            self.max_speed = max(self.max_speed, float(np.abs(self.world.data.qvel[self.finger_dof]).max()))
            self.max_pen_substep = max(self.max_pen_substep, self._pad_contacts()[0])
        pen, force = self._pad_contacts()
        self.max_pen_observed = max(self.max_pen_observed, pen)
        self.force.append(force)
        return ok

    def ramp_steps(self) -> int | None:
        f = np.asarray(self.force)
        on = np.flatnonzero(f > 0.05)
        if on.size == 0:
            return None
        t0 = int(on[0])
        window = f[t0 : t0 + 20]
        return int(np.flatnonzero(window >= 0.9 * window.max())[0])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--tasks", default=DEFAULT_TASKS)
    parser.add_argument("--sensor", default="gelsight_mini")
    args = parser.parse_args()
    print(f"sensor {args.sensor}, seeds 0-{args.episodes - 1}, max over episodes (ramp: median)")
    print("| task | finger speed [mm/s] | in-step pen. [mm] | observed pen. [mm] | ramp steps | expert success |")
    print("|---|---|---|---|---|---|")
    for task in args.tasks.split(","):
        env = tacbench.make(task, sensor=args.sensor, observe_rgb=False, terminate_on_success=True)
        env.reset(seed=0)
        probe = _Probe(env)
        speed = pen_sub = pen_obs = 0.0
        ramps, wins = [], 0
        for seed in range(args.episodes):
            probe.reset()
            _, info = run_expert_episode(env, seed, stop_on_success=True)
            wins += info["success"]
            speed = max(speed, probe.max_speed)
            pen_sub = max(pen_sub, probe.max_pen_substep)
            pen_obs = max(pen_obs, probe.max_pen_observed)
            r = probe.ramp_steps()
            if r is not None:
                ramps.append(r)
        ramp = f"{np.median(ramps):.0f}" if ramps else "-"
        print(f"| `{task}` | {1e3 * speed:.0f} | {1e3 * pen_sub:.2f} | {1e3 * pen_obs:.2f} | {ramp} | "
              f"{wins}/{args.episodes} |", flush=True)
        env.close()


if __name__ == "__main__":
    main()
