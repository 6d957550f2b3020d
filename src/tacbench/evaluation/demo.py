"""Run a task's privileged expert for one episode and record a video."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacbench._deps import require
from tacbench.envs import make
from tacbench.video import compose_frame, write_video


@dataclass(frozen=True)
class DemoConfig:
    """Attributes:
        task: registry name of the task.
        sensor: tactile sensor on both pads.
        seed: episode seed.
        out: video file (.mp4 or .gif).
        max_steps: cap on control steps (default: the task's episode length).
        stop_on_success: end the video a second after success has held.
        robot_visual: how the camera draws the robot: ``"primitive"`` (default) or ``"mesh"``
            (the Franka meshes; ``pip install 'tacbench[visual]'``). Visual only.
        progress: show a progress bar.
    """

    task: str = "stack_cube"
    sensor: str = "none"
    seed: int = 0
    out: str = "demo.mp4"
    max_steps: int | None = None
    stop_on_success: bool = True
    robot_visual: str = "primitive"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"DemoConfig.max_steps must be at least 1, got {self.max_steps}")


def run(cfg: DemoConfig) -> dict[str, Any]:
    """Roll out the expert, write the video, return the outcome."""
    tqdm = require("tqdm", "progress bars").tqdm
    env = make(cfg.task, sensor=cfg.sensor, robot_visual=cfg.robot_visual)
    try:
        obs, info = env.reset(seed=cfg.seed)
        frames = [compose_frame(obs)]
        steps = cfg.max_steps or env.max_episode_steps
        total, after = 0.0, None
        bar = tqdm(range(steps), desc=f"{cfg.task}/{cfg.sensor}", unit="step", disable=not cfg.progress)
        for t in bar:
            obs, reward, terminated, truncated, info = env.step(env.expert_action())
            total += reward
            frames.append(compose_frame(obs))
            bar.set_postfix(reward=f"{reward:.2f}", success=info["success"], refresh=False)
            if info["success"] and after is None:
                after = t
            if terminated or truncated or info["sim_unstable"]:
                break
            if cfg.stop_on_success and after is not None and t - after >= env.metadata["render_fps"]:
                break
        bar.close()
        path = write_video(frames, cfg.out, fps=env.metadata["render_fps"])
        return {
            "task": cfg.task,
            "sensor": cfg.sensor,
            "seed": cfg.seed,
            "robot_visual": cfg.robot_visual,
            "steps": t + 1,
            "success": bool(info["success"]),
            "success_ever": bool(info["success_ever"]),
            "return": total,
            "video": str(Path(path)),
        }
    finally:
        env.close()
