"""The world-model protocol (paper section 3.3): ``run(WMEvalConfig)`` / ``tacbench wm eval``.

Three measurements, each written to one results JSON (``protocol: tacbench-wm-v2``):

Protocol v2 (``tacbench-wm-v2``) differs from v1 in the goal image (v1: the final frame) and adds
the FVD interval and floor and the phantom-contact metric.

* **FVD** (and a tactile Frechet distance): on ``fvd_clips`` windows of ``clip_len`` frames from
  the world model's *held-out* episodes, the real camera frames (at the model's training
  resolution) against the model's action-conditioned rollout from the window's first frame
  under the recorded actions. Both sets go through the same I3D preprocessing (upsampled to
  224x224). Reported with a 95% bootstrap interval over the clips (``fvd_ci``) and the floor
  ``fvd_real_floor``: the FVD between the held-out real windows and as many real windows from the
  training episodes. Prediction videos (real | imagined, camera and tactile) are written for a few.
* **Phantom contacts** (:mod:`.contact`, on the same windows): per pad, how often the imagined
  touch shows contact where the real one has none, misses contact where it has, and the error
  in contact onset time.
* **CLRS** (closed-loop rollout success): at every control step the world model imagines a goal
  ``W(v_t, tau_t) -> (v_g, tau_g)``, the inverse-dynamics model decodes ``I(v_t, tau_t, v_g,
  tau_g) -> a_t`` and ``a_t`` is executed in the simulator; success as in ``tacbench eval``.
* **Reachability gain** R = S_opt - S_base with the pretrained policy as proposal: at every step
  ``candidates`` (M = 16) action sequences are sampled from the policy; each is rolled through
  the action-conditioned world model over ``plan_horizon`` steps; the one whose predicted final
  camera frame is closest (MSE) to the goal image v* (the expert's camera frame at held success
  on its successful rollout from the same initial state; ``goal_frame="final"``: its last frame,
  after release) is chosen and its first action executed.
  S_base runs the same loop with one sample and no world model (the policy alone, re-sampled
  at every step), so the gain measures the selection only.

Episodes use the frozen evaluation seeds of ``tacbench eval`` (``eval_env_seed``); the goal
image's expert rollout uses the same env seed. Episodes whose expert fails to give a goal image
are skipped for R and counted (``skipped_no_goal``).

The closed loops take pluggable parts so that oracles can be tested: a goal provider for CLRS
(``ExpertGoals``: the true observation k steps ahead on the expert's rollout) and a final-frame
predictor for reachability (``SimulatorPredictor``: the simulator itself from a saved state).

Modules: :mod:`.rollout` (the closed loops), :mod:`.clrs`, :mod:`.reachability`,
:mod:`.prediction` (FVD windows and videos) with :mod:`.frechet` (the distances); this one holds
the driver (the configuration is :mod:`.config`'s), and imports no torch (the report reads :data:`PROTOCOL`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from tacbench._deps import require
from tacbench._io import atomic_write_text
from tacbench.worldmodels.config import (  # noqa: F401  (re-exported: the protocol's configuration)
    CLRS_GOALS,
    GOAL_FRAMES,
    METRICS,
    PREDICTORS,
    RANDOM_GOAL_SEEDS,
    WMEvalConfig,
)

PROTOCOL = "tacbench-wm-v2"


def _store_meta(train_cfg) -> dict[str, Any]:
    from tacbench.data.store import EpisodeStore

    try:
        return dict(EpisodeStore.open(train_cfg.data).meta)
    except (OSError, ValueError, KeyError):
        return {}


def action_noise_sigma(meta: dict[str, Any]) -> float:
    """The DART noise sigma a store was collected with (its meta's ``action_noise`` record,
    absent for a clean collection: 0)."""
    noise = meta.get("action_noise")
    return float(noise["sigma"]) if noise else 0.0


def data_env(info: dict[str, Any], task: str | None = None, sensor: str | None = None
             ) -> tuple[str, str, dict[str, Any]]:
    """(task, sensor, ``make`` options) of the env a model's training data came from (``task``
    and ``sensor`` override the store's); ``info`` as :func:`~tacbench.worldmodels.train.load_model`
    returns it."""
    meta = _store_meta(info["train_cfg"])
    task, sensor = task or meta.get("task"), sensor or meta.get("sensor")
    if not task or not sensor:
        raise ValueError(f"cannot read the task/sensor of {info['train_cfg'].data}; pass task and sensor")
    return task, sensor, {k: tuple(v) if isinstance(v, list) else v for k, v in meta.get("env_options", [])}


def run(cfg: WMEvalConfig) -> dict[str, Any]:
    """Measure the configured metrics; writes and returns the results JSON."""
    from tacbench.envs import make
    from tacbench.worldmodels.train import load_model

    t0 = time.perf_counter()
    wm = info = idm = None
    if cfg.model:
        wm, info = load_model(cfg.model, device=cfg.device)
        if info["name"] == "idm":
            raise ValueError(f"{cfg.model} is an inverse-dynamics run; pass a world model as model and it as idm")
    if "clrs" in cfg.metrics or not cfg.model:
        idm, idm_info = load_model(cfg.idm, device=cfg.device)
        if idm_info["name"] != "idm":
            raise ValueError(f"{cfg.idm} is not an inverse-dynamics run (it is {idm_info['name']})")
    source = info or idm_info  # without a world model the IDM's data name the task
    task, sensor, env_options = data_env(source, cfg.task, cfg.sensor)
    out = Path(cfg.out) if cfg.out else Path(cfg.model or cfg.idm) / f"wm_eval_{task}_{sensor}.json"
    tqdm = require("tqdm", "progress bars").tqdm if cfg.progress else None
    simulator = cfg.predictor == "simulator"
    res: dict[str, Any] = {"protocol": PROTOCOL, "model": "simulator" if simulator else source["name"],
                           "run": str(cfg.model or cfg.idm), "task": task, "sensor": sensor,
                           "checkpoint_step": None if simulator else source["step"],
                           "env_options": sorted(env_options.items()), "metrics": list(cfg.metrics),
                           "fvd": None, "tactile_fd": None, "clrs": None, "reachability_gain": None}
    if idm is not None:  # what the IDM reads besides the goal frame (`wm train --idm-inputs`)
        res["idm_inputs"] = ["camera", *(["touch"] if idm.tactile_keys else []),
                             *(["proprio"] if idm.use_proprio else [])]
        res["idm_action_noise"] = action_noise_sigma(_store_meta(idm_info["train_cfg"]))
    env = make(task, sensor=sensor, **env_options)  # the controlled env (FVD: its tactile reference)
    # The expert's rollouts (oracle and random goals, the goal image) run in a second env.
    needs_goals = "reachability" in cfg.metrics or ("clrs" in cfg.metrics and set(cfg.clrs_goals) - {"model"})
    goal_env = make(task, sensor=sensor, **env_options) if needs_goals else None
    if "fvd" in cfg.metrics:
        from tacbench.worldmodels.prediction import measure_fvd

        res.update(measure_fvd(wm, info, cfg, out.with_name(out.stem + "_videos"),
                               env.unwrapped.tactile_reference()))

    jobs = [(s, e) for s in range(cfg.seeds) for e in range(cfg.episodes)]
    max_steps = cfg.max_steps or int(env.unwrapped.max_episode_steps)
    if "clrs" in cfg.metrics or "reachability" in cfg.metrics:
        res.update(episodes_per_seed=cfg.episodes, seeds=cfg.seeds, max_steps=max_steps)
    if "clrs" in cfg.metrics:
        from tacbench.worldmodels.clrs import ExpertGoals, ModelGoals, RandomGoals, clrs_episodes
        from tacbench.worldmodels.rollout import expert_rollout, success_stats

        for kind in cfg.clrs_goals:
            if kind == "model":
                goals = ModelGoals(wm, info, cfg.device)
            elif kind == "oracle":
                goals = ExpertGoals(goal_env, idm_info["cfg"].k)
            else:
                goals = RandomGoals([o for seed in RANDOM_GOAL_SEEDS for o in expert_rollout(goal_env, seed)[0]])
            name = "clrs" if kind == "model" else f"clrs_{kind}"
            bar = tqdm(total=len(jobs), desc=f"CLRS ({kind} goals) on {task}", unit="ep") if tqdm else None
            eps = clrs_episodes(env, goals, idm, idm_info, jobs, max_steps, cfg.device, bar)
            if bar is not None:
                bar.close()
            res[name] = {**success_stats(eps, cfg.seeds), "episodes": eps, "idm": str(cfg.idm)}
    if "reachability" in cfg.metrics:
        from tacbench.policies.runner import PolicyRunner, RunnerConfig
        from tacbench.worldmodels import reachability as rc

        horizon = cfg.plan_horizon or info["cfg"].horizon
        if simulator:  # rolled out in a render-free twin; only each final frame is rendered
            twin = make(task, sensor=sensor, **{**env_options, "observe_rgb": False})
            predictor = rc.SimulatorPredictor(twin=twin)
        else:
            predictor = rc.ModelPredictor(wm, info, cfg.device)
        eps = []
        bar = tqdm(total=len(jobs), desc=f"R {res['model']} on {task}", unit="ep") if tqdm else None
        for s in range(cfg.seeds):  # the policy's sampling seed is the seed index, as in `tacbench eval`
            runner = PolicyRunner.from_run(cfg.policy, RunnerConfig(n_action_steps=1, seed=s, device=cfg.device))
            eps += rc.reachability_episodes(env, goal_env, runner, predictor,
                                         [j for j in jobs if j[0] == s], cfg.candidates, horizon, max_steps, bar,
                                         cfg.goal_frame)
        if bar is not None:
            bar.close()
        stats = rc.gain_stats(eps, cfg.seeds)
        res["reachability_gain"] = stats.pop("reachability_gain")
        res["reachability"] = {**stats, "policy": str(cfg.policy), "candidates": cfg.candidates,
                               "goal_frame": cfg.goal_frame,
                               "plan_horizon": horizon, "predictor": cfg.predictor, "episodes": eps}
        if simulator:
            twin.close()
    env.close()
    if goal_env is not None:
        goal_env.close()
    res["wall_s"] = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(res, indent=2))
    res["out"] = str(out)
    return res
