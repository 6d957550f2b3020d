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
the configuration and the driver, and imports no torch (the report reads :data:`PROTOCOL`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacbench._deps import require
from tacbench._io import atomic_write_text

PROTOCOL = "tacbench-wm-v2"
METRICS = ("fvd", "clrs", "reachability")
GOAL_FRAMES = ("held_success", "final", "progress")  # the reachability goal (WMEvalConfig.goal_frame)
CLRS_GOALS = ("model", "oracle", "random")  # goal providers for CLRS (WMEvalConfig.clrs_goals)
PREDICTORS = ("model", "simulator")  # final-frame predictors for reachability (WMEvalConfig.predictor)
RANDOM_GOAL_SEEDS = (10_000, 10_001, 10_002)  # expert episodes of the random-goal pool: neither
# collection (0, 1, ...) nor evaluation seeds


@dataclass(frozen=True)
class WMEvalConfig:
    """Attributes:
        model: world-model run directory (``tacbench wm train --out``); may be left empty when
            only the IDM is measured (:attr:`idm_only`) or the simulator is the predictor, the
            IDM's data then defining the task and env (its camera size included).
        idm: inverse-dynamics run (needed for ``clrs``).
        policy: policy run (needed for ``reachability``).
        task, sensor: default: those of the world model's training data.
        metrics: which of ``fvd``, ``clrs``, ``reachability`` to measure.
        episodes: closed-loop episodes per evaluation seed; seeds: evaluation seeds.
        candidates: M, sampled action sequences per planning step (paper: 16).
        plan_horizon: H of the planner (default: the world model's training horizon; needed
            with the simulator as predictor and no world model).
        predictor: what predicts the candidates' final frames for the reachability gain:
            ``"model"`` (the world model) or ``"simulator"`` (the simulator itself from the
            env's state, :class:`~tacbench.worldmodels.reachability.SimulatorPredictor`: the
            ceiling of R for this policy, goal image and planner, against which a world model's
            R is read, as the oracle goals are for CLRS). Results then name the model
            ``simulator``.
        fvd_clips, clip_len: FVD windows from the held-out episodes (the literature uses 256 or
            more; fewer give a wide ``fvd_ci``).
        goal_frame: the reachability goal image: ``"held_success"``, ``"final"``, or
            ``"progress"`` (a sub-goal H steps ahead on the expert's path, moved along it:
            :class:`~tacbench.worldmodels.reachability.ProgressGoal`; not the paper's protocol).
        clrs_goals: goal providers for CLRS: ``model`` (the world model: ``clrs``), ``oracle``
            (the true frames k steps ahead on the expert's rollout from the same seed, k the
            IDM's goal offset: ``clrs_oracle``) and ``random`` (frames of random steps of the
            expert episodes of :data:`RANDOM_GOAL_SEEDS`: ``clrs_random``). The oracle and
            random cells depend on the IDM only: measure them once per task and IDM.
        videos: prediction videos to write; max_steps: default the task's episode length.
        out: results JSON; device: torch device; progress: progress bars.
    """

    model: str = ""
    idm: str | None = None
    policy: str | None = None
    task: str | None = None
    sensor: str | None = None
    metrics: tuple[str, ...] = METRICS
    episodes: int = 50
    seeds: int = 1
    candidates: int = 16
    plan_horizon: int | None = None
    fvd_clips: int = 256
    clip_len: int = 16
    goal_frame: str = "held_success"
    predictor: str = "model"
    clrs_goals: tuple[str, ...] = ("model",)
    videos: int = 2
    max_steps: int | None = None
    out: str = ""
    device: str = "cpu"
    progress: bool = True

    @property
    def idm_only(self) -> bool:
        """Whether the measurements depend on the IDM alone (CLRS with oracle and random goals:
        the IDM's ceiling on a task, measurable before any world model is trained)."""
        return tuple(self.metrics) == ("clrs",) and "model" not in self.clrs_goals

    @property
    def simulator_only(self) -> bool:
        """Whether only the reachability gain is measured, with the simulator as predictor."""
        return tuple(self.metrics) == ("reachability",) and self.predictor == "simulator"

    def __post_init__(self) -> None:
        bad = [m for m in self.metrics if m not in METRICS]
        if bad:
            raise ValueError(f"unknown metrics {bad}; choose from {METRICS}")
        if self.predictor not in PREDICTORS:
            raise ValueError(f"WMEvalConfig.predictor must be one of {PREDICTORS}, got {self.predictor!r}")
        if self.predictor == "simulator" and not self.simulator_only:
            raise ValueError("the simulator predictor measures the reachability gain alone (metrics=('reachability',))")
        if not self.model and not (self.idm and (self.idm_only or self.simulator_only)):
            raise ValueError("WMEvalConfig.model (a world-model run directory) must be given; it may be left out "
                             "only to measure the IDM alone (idm=..., metrics=('clrs',), clrs_goals from "
                             "'oracle', 'random') or the simulator's reachability gain (idm=... for the env, "
                             "predictor='simulator', metrics=('reachability',))")
        if self.simulator_only and not self.model and self.plan_horizon is None:
            raise ValueError("the simulator predictor without a world model needs plan_horizon (H)")
        if "clrs" in self.metrics and not self.idm:
            raise ValueError("CLRS needs an inverse-dynamics run (idm=..., `tacbench wm train --model idm`)")
        if "reachability" in self.metrics and not self.policy:
            raise ValueError("the reachability gain needs a policy run (policy=..., `tacbench train`)")
        for name in ("episodes", "seeds", "candidates", "fvd_clips"):
            if getattr(self, name) < 1:
                raise ValueError(f"WMEvalConfig.{name} must be at least 1, got {getattr(self, name)}")
        if not self.clrs_goals or any(g not in CLRS_GOALS for g in self.clrs_goals):
            raise ValueError(f"WMEvalConfig.clrs_goals must be a non-empty subset of {CLRS_GOALS}, "
                             f"got {self.clrs_goals!r}")
        if self.goal_frame not in GOAL_FRAMES:
            raise ValueError(f"WMEvalConfig.goal_frame must be one of {GOAL_FRAMES}, got {self.goal_frame!r}")
        if self.clip_len < 9:
            raise ValueError(f"clip_len must be at least 9 frames (I3D), got {self.clip_len}")


def _store_meta(train_cfg) -> dict[str, Any]:
    from tacbench.data.store import EpisodeStore

    try:
        return dict(EpisodeStore.open(train_cfg.data).meta)
    except (OSError, ValueError, KeyError):
        return {}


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
    wm = info = None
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
