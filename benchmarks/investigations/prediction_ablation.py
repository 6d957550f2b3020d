"""Why the diffusion policies failed on CPU: the prediction target, isolated from the encoders.

On one episode store collected with the visible state (``--env-option obs_state=True``), train
three heads on identical features (state + proprio, optionally the flattened pressure maps),
the same 3 x 512 MLP trunk, optimiser, batch and number of steps, and run each closed loop on
the frozen evaluation seeds (``eval_env_seed(0, e)``):

- ``regress``: deterministic regression of the action chunk (MSE);
- ``epsilon``: a DDPM head predicting the noise, 10 DDIM steps (the Diffusion Policy default);
- ``sample``: the same DDPM head predicting the clean chunk.

The diffusion schedule and sampler are the package's (:mod:`tacbench.policies.diffusion`);
only the network is a plain MLP. Chunks of 16 actions, 8 executed, the gripper thresholded at
0 (binary). One torch thread.

    python benchmarks/investigations/prediction_ablation.py --data runs/table2/stack_cube/data_image \\
        --steps 4000 --episodes 20
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch
from torch import nn

import tacbench
from tacbench._protocol import eval_env_seed
from tacbench.data.store import EpisodeStore
from tacbench.policies.diffusion import add_noise, cosine_alphas_cumprod, ddim_sample, target

TA, N_EXEC = 16, 8


def features(ep: dict, touch: bool) -> np.ndarray:
    parts = [ep["state"], ep["proprio"]]
    if touch:
        parts += [ep[k].reshape(len(ep[k]), -1) for k in ("tactile_left", "tactile_right")]
    return np.concatenate(parts, -1).astype(np.float32)


def windows(store: EpisodeStore, touch: bool) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for rec in store.episodes(success_only=True):
        ep = store.read_episode(rec)
        f, a = features(ep, touch), ep["action"]
        for t in range(len(a)):
            xs.append(f[t])
            ys.append(a[np.minimum(np.arange(t, t + TA), len(a) - 1)].reshape(-1))
    return np.array(xs), np.clip(np.array(ys), -1, 1)


class Head(nn.Module):
    def __init__(self, obs_dim: int, out_dim: int, diffusion: bool):
        super().__init__()
        self.diffusion = diffusion
        extra = out_dim + 64 if diffusion else 0
        self.obs = nn.Sequential(nn.Linear(obs_dim, 256), nn.GELU(), nn.Linear(256, 256))
        self.net = nn.Sequential(nn.Linear(256 + extra, 512), nn.GELU(), nn.Linear(512, 512), nn.GELU(),
                                 nn.Linear(512, 512), nn.GELU(), nn.Linear(512, out_dim))

    def forward(self, o, x=None, t=None):
        h = self.obs(o)
        if self.diffusion:
            freqs = torch.exp(-math.log(10000.0) * torch.arange(32) / 32)
            arg = t.float()[:, None] * freqs[None]
            h = torch.cat([h, x, arg.sin(), arg.cos()], -1)
        return self.net(h)


def train(head: str, x: torch.Tensor, y: torch.Tensor, steps: int, abar: torch.Tensor) -> tuple[Head, float]:
    torch.manual_seed(0)
    net = Head(x.shape[1], y.shape[1], head != "regress")
    opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        b = torch.randint(0, len(x), (256,))
        if head == "regress":
            loss = (net(x[b]) - y[b]).square().mean()
        else:
            noise, t = torch.randn_like(y[b]), torch.randint(0, len(abar), (256,))
            loss = (net(x[b], add_noise(abar, y[b], noise, t), t) - target(head, y[b], noise)).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return net, float(loss)


@torch.no_grad()
def evaluate(net: Head, head: str, store: EpisodeStore, touch: bool, mu, sd, episodes: int, abar) -> int:
    env = tacbench.make(store.task, sensor=store.sensor, **dict(store.meta["env_options"]))
    gen = torch.Generator().manual_seed(0)
    successes = 0
    for e in range(episodes):
        obs, info = env.reset(seed=eval_env_seed(0, e))
        for step in range(store.meta["max_episode_steps"]):
            if step % N_EXEC == 0:
                o = torch.from_numpy((features({k: v[None] for k, v in obs.items()}, touch)[0] - mu) / sd)[None]
                if head == "regress":
                    chunk = net(o)
                else:
                    chunk = ddim_sample(abar, lambda x_, t_: net(o, x_, t_), torch.randn(1, TA * 7, generator=gen),
                                        10, clip=True, prediction=head)
                chunk = chunk[0].numpy().reshape(TA, 7)
            a = chunk[step % N_EXEC].copy()
            a[6] = 1.0 if a[6] > 0 else -1.0
            obs, _, terminated, truncated, info = env.step(np.clip(a, -1, 1))
            if terminated or truncated:
                break
        successes += bool(info["success"])
    env.close()
    return successes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="episode store with the visible state")
    ap.add_argument("--heads", default="regress,epsilon,sample")
    ap.add_argument("--touch", action="store_true", help="add the flattened pressure maps to the features")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--episodes", type=int, default=20)
    args = ap.parse_args()
    torch.set_num_threads(1)
    store = EpisodeStore.open(args.data)
    xs, ys = windows(store, args.touch)
    mu, sd = xs.mean(0), xs.std(0) + 1e-3
    x, y = torch.from_numpy((xs - mu) / sd), torch.from_numpy(ys.astype(np.float32))
    abar = cosine_alphas_cumprod(100)
    for head in args.heads.split(","):
        t0 = time.time()
        net, loss = train(head, x, y, args.steps, abar)
        train_s = time.time() - t0
        ok = evaluate(net, head, store, args.touch, mu, sd, args.episodes, abar)
        print(json.dumps({"task": store.task, "head": head, "touch": args.touch, "steps": args.steps,
                          "final_loss": round(loss, 4), "train_s": round(train_s, 1), "successes": ok,
                          "episodes": args.episodes}), flush=True)


if __name__ == "__main__":
    main()
