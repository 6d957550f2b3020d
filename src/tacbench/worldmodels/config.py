"""The world-model protocol's configuration (``WMEvalConfig``) and its vocabularies, in a module
of their own so that the protocol's parts (:mod:`.prediction`, :mod:`.reachability`) and its
driver (:mod:`.protocol`) all import them from here, and none imports the driver."""

from __future__ import annotations

from dataclasses import dataclass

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
