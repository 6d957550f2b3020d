"""Run by the data-parallel test under torchrun: train the tiny config on a given store.
Usage: ddp_train.py STORE OUT POLICY"""

import dataclasses
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from conftest import tiny_config  # noqa: E402

from tacbench.policies.train import TrainConfig, run  # noqa: E402

torch.set_num_threads(1)
store, out, policy = sys.argv[1:4]
cfg = TrainConfig(policy=policy, policy_cfg=tiny_config(policy), data=store, out=out, steps=4, batch_size=8,
                  lr=1e-3, warmup_steps=2, ema_decay=0.9, action_horizon=8, checkpoint_every=2, log_every=1,
                  progress=False, device="cpu")
summary = run(dataclasses.replace(cfg))
# One write per rank (a line under PIPE_BUF is atomic): print(a, b, ...) writes its pieces one
# by one, and two ranks sharing the pipe interleaved them ("world_sizeworld_size 2 rank 0").
sys.stdout.write(f"world_size {summary['world_size']} rank {summary['rank']}\n")
sys.stdout.flush()
