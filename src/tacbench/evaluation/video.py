"""Frame composition and video writing for rollout videos: :mod:`tacbench.video` (one copy,
below the data and world-model layers that use it too), under this module's old name."""

from tacbench.video import colorize, compose_frame, tactile_panel, write_video

__all__ = ["colorize", "compose_frame", "tactile_panel", "write_video"]
