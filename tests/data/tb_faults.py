"""Episode functions for fault-injection tests (imported by collection worker processes).

``TB_FAULT_SEED``: the seed to misbehave on; ``TB_FAULT_MODE``: crash | hang | raise (once,
remembered by a marker file in ``TB_FAULT_DIR``) or always (raise on every try);
``TB_SLOW_S``: seconds to sleep before each episode (slow_expert).
"""

import os
import time
from pathlib import Path

from tacbench.data.collect import run_expert_episode


def slow_expert(env, seed, stop_on_success):
    time.sleep(float(os.environ.get("TB_SLOW_S", "0.3")))
    return run_expert_episode(env, seed, stop_on_success)


def flaky_expert(env, seed, stop_on_success):
    if str(seed) == os.environ.get("TB_FAULT_SEED"):
        mode = os.environ["TB_FAULT_MODE"]
        if mode == "always":
            raise RuntimeError("injected persistent failure")
        marker = Path(os.environ["TB_FAULT_DIR"]) / f"fault-{seed}"
        if not marker.exists():
            marker.write_text(mode)
            if mode == "crash":
                os._exit(3)
            if mode == "hang":
                time.sleep(600)
            if mode == "raise":
                raise RuntimeError("injected one-off failure")
    return run_expert_episode(env, seed, stop_on_success)
