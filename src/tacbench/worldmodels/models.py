"""Latent visuotactile world models and the inverse-dynamics model (torch).

**What we chose, and why.** A deterministic latent model: a small convolutional autoencoder per
modality (camera; the two tactile pads stacked as one image) maps each frame to a grid of latent
tokens, and a transformer (or, for the concatenation baseline, an MLP) predicts the next latent
state from the current one and the action. Decoding is one deconvolution pass, so imagining 16
candidate futures over a planning horizon costs milliseconds on a CPU, which the reachability
protocol (16 candidates at every control step) needs; video diffusion models are out of reach
on a CPU. The price: predictions trained with MSE are blurry where the future is uncertain.

Two modes share the encoder, the dynamics core and the decoder:

* action-conditioned ``rollout(obs, actions)``: z_{t+1} = z_t + f(z_t, a_t), unrolled over the
  given actions (normalised, as the datasets serve them);
* goal imagination ``imagine_goal(obs)``: z_g = z_t + f(z_t, g) with a learned goal token g in
  place of the action, trained to predict the frame ``horizon`` steps ahead on the expert's
  demonstrations (the "where will the expert be in k steps" goal).

Three fusion variants (registry ``WORLD_MODELS``):

* ``visual_only``: camera tokens only (the tactile streams are not read);
* ``vt_concat``: camera and tactile latents flattened and concatenated with the action, one MLP
  predicts the change of both;
* ``vt_crossattn``: one transformer stream per modality (own self-attention and FFN) with
  cross-modal attention in both directions in every layer, as in the ``cma`` policy.

Training loss (all MSE, pixels in [0, 1]): reconstruction, the decoded rollout against the real
frames, the decoded goal against frame H, and latent consistency of every rollout step with the
encoded real frames (targets detached); see ``LatentWorldModel.loss``.

``InverseDynamics`` I(v_t, tau_t, v_g, tau_g) -> a_t ... a_{t+k-1}: convolutional encoders shared
between the current and the goal frame, concatenated with the current proprioception (the
state the robot knows; the goal has none), an MLP to the normalised action chunk.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from tacbench._deps import require
from tacbench.data.features import FeatureSpec
from tacbench.worldmodels import MODELS, WORLD_MODELS

torch = require("torch", "world models")
from tacbench._torch import dense  # noqa: E402  (after the helpful ImportError above)

nn = torch.nn

CAMERA_KEY = "rgb"
TACTILE_KEYS = ("tactile_left", "tactile_right")
PROPRIO_KEY = "proprio"
FUSIONS = ("none", "concat", "crossattn")


@dataclass(frozen=True)
class WorldModelConfig:
    """Attributes:
        fusion: ``none`` (camera only), ``concat`` or ``crossattn``.
        base_channels: width of the first autoencoder stage (doubles per stage, max 4x).
        latent_channels: channels of a latent token.
        d: token width of the transformer cores (the concat MLP's hidden width is 4 d).
        n_layers, n_heads: dynamics core depth and heads.
        horizon: rollout steps in training, and the goal offset k (control steps).
        latent_weight: weight of the latent-consistency loss.
    """

    fusion: str = "crossattn"
    base_channels: int = 16
    latent_channels: int = 8
    d: int = 64
    n_layers: int = 2
    n_heads: int = 4
    horizon: int = 8
    latent_weight: float = 1.0

    def __post_init__(self) -> None:
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS}, got {self.fusion!r}")
        if self.horizon < 1 or self.d % self.n_heads:
            raise ValueError(f"need horizon >= 1 and d divisible by n_heads, "
                             f"got {self.horizon}, {self.d}/{self.n_heads}")


@dataclass(frozen=True)
class IDMConfig:
    """Attributes:
        base_channels: encoder width; d: feature width; k: goal offset = predicted actions;
        use_proprio: also read the current proprioception; use_touch: also read the current and
        goal tactile frames (when the data has them); hidden: MLP width."""

    base_channels: int = 16
    d: int = 128
    k: int = 8
    use_proprio: bool = True
    use_touch: bool = True
    hidden: int = 256




def model_config(name: str, **kw) -> WorldModelConfig | IDMConfig:
    if name == "idm":
        return IDMConfig(**kw)
    if name not in WORLD_MODELS:
        raise ValueError(f"unknown world model {name!r}; choose from {', '.join(MODELS)}")
    return WorldModelConfig(fusion=WORLD_MODELS[name], **kw)


# --------------------------------------------------------------------------------------------
# Autoencoder


def _stages(h: int, w: int) -> int:
    """Stride-2 stages that keep at least a 3-pixel latent side and exact halvings."""
    n = 0
    while min(h, w) // 2 >= 3 and h % 2 == 0 and w % 2 == 0 and n < 4:
        h, w, n = h // 2, w // 2, n + 1
    return n


def _block(cin: int, cout: int, stride: int) -> nn.Module:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.GroupNorm(min(8, cout), cout), nn.SiLU())


class ConvAE(nn.Module):
    """(B, C, H, W) in [0, 1] <-> latent grid (B, latent, H/2^n, W/2^n)."""

    def __init__(self, channels: int, size: tuple[int, int], base: int, latent: int):
        super().__init__()
        n = _stages(*size)
        widths = [min(base * 2**i, base * 4) for i in range(max(n, 1))]
        enc, c = [], channels
        for i in range(n):
            enc.append(_block(c, widths[i], 2))
            c = widths[i]
        enc.append(nn.Conv2d(c, latent, 3, 1, 1))
        self.encoder = nn.Sequential(*enc)
        dec: list[nn.Module] = [_block(latent, c, 1)]
        for i in reversed(range(n)):
            cout = widths[i - 1] if i > 0 else base
            dec += [nn.Upsample(scale_factor=2, mode="nearest"), _block(c, cout, 1)]
            c = cout
        dec.append(nn.Conv2d(c, channels, 3, 1, 1))
        self.decoder = nn.Sequential(*dec)
        self.grid = (size[0] // 2**n, size[1] // 2**n)
        self.size = tuple(size)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(dense(x) * 2 - 1)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.decoder(z))


# --------------------------------------------------------------------------------------------
# Dynamics cores: state {modality: (B, N, latent)} + conditioning (B, d) -> change of the state


class _Mlp(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, 4 * d), nn.GELU(), nn.Linear(4 * d, d))

    def forward(self, x):
        return self.net(x)


class _CrossLayer(nn.Module):
    """Per-stream self-attention and FFN, then each stream queries the other."""

    def __init__(self, d: int, heads: int, streams: tuple[str, ...]):
        super().__init__()
        self.streams = streams
        self.norm1 = nn.ModuleDict({s: nn.LayerNorm(d) for s in streams})
        self.self_attn = nn.ModuleDict({s: nn.MultiheadAttention(d, heads, batch_first=True) for s in streams})
        self.norm2 = nn.ModuleDict({s: nn.LayerNorm(d) for s in streams})
        self.cross = nn.ModuleDict({s: nn.MultiheadAttention(d, heads, batch_first=True) for s in streams})
        self.ffn = nn.ModuleDict({s: _Mlp(d) for s in streams})

    def forward(self, x: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        x = dict(x)
        for s in self.streams:
            h = self.norm1[s](x[s])
            x[s] = x[s] + self.self_attn[s](h, h, h, need_weights=False)[0]
        if len(self.streams) == 2:
            a, b = self.streams
            qa, qb = self.norm2[a](x[a]), self.norm2[b](x[b])
            x[a] = x[a] + self.cross[a](qa, qb, qb, need_weights=False)[0]
            x[b] = x[b] + self.cross[b](qb, qa, qa, need_weights=False)[0]
        for s in self.streams:
            x[s] = x[s] + self.ffn[s](x[s])
        return x


class _TokenCore(nn.Module):
    """Transformer over each modality's tokens plus a conditioning token (``none``: one camera
    stream; ``crossattn``: two streams with cross-modal attention)."""

    def __init__(self, cfg: WorldModelConfig, tokens: Mapping[str, int]):
        super().__init__()
        self.streams = tuple(tokens)
        d = cfg.d
        self.inp = nn.ModuleDict({s: nn.Linear(cfg.latent_channels, d) for s in tokens})
        self.pos = nn.ParameterDict({s: nn.Parameter(torch.randn(1, n + 1, d) * 0.02) for s, n in tokens.items()})
        self.layers = nn.ModuleList([_CrossLayer(d, cfg.n_heads, self.streams) for _ in range(cfg.n_layers)])
        self.out = nn.ModuleDict({s: nn.Sequential(nn.LayerNorm(d), nn.Linear(d, cfg.latent_channels))
                                  for s in tokens})
        for s in tokens:  # start as the identity dynamics (zero change)
            nn.init.zeros_(self.out[s][1].weight)
            nn.init.zeros_(self.out[s][1].bias)

    def forward(self, z: Mapping[str, torch.Tensor], cond: torch.Tensor) -> dict[str, torch.Tensor]:
        x = {s: torch.cat([self.inp[s](z[s]), cond[:, None]], 1) + self.pos[s] for s in self.streams}
        for layer in self.layers:
            x = layer(x)
        return {s: self.out[s](x[s][:, :-1]) for s in self.streams}


class _ConcatCore(nn.Module):
    """MLP on [flat camera latent || flat tactile latent || conditioning]."""

    def __init__(self, cfg: WorldModelConfig, tokens: Mapping[str, int]):
        super().__init__()
        self.sizes = {s: n * cfg.latent_channels for s, n in tokens.items()}
        total = sum(self.sizes.values())
        h = 4 * cfg.d
        layers: list[nn.Module] = [nn.Linear(total + cfg.d, h), nn.GELU()]
        for _ in range(cfg.n_layers - 1):
            layers += [nn.Linear(h, h), nn.GELU()]
        last = nn.Linear(h, total)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.net = nn.Sequential(nn.LayerNorm(total + cfg.d), *layers, last)

    def forward(self, z: Mapping[str, torch.Tensor], cond: torch.Tensor) -> dict[str, torch.Tensor]:
        flat = torch.cat([z[s].flatten(1) for s in self.sizes] + [cond], 1)
        out = self.net(flat).split(list(self.sizes.values()), 1)
        return {s: o.view_as(z[s]) for s, o in zip(self.sizes, out)}


# --------------------------------------------------------------------------------------------
# The world model


def _tactile_shape(spec: FeatureSpec) -> tuple[int, int, int] | None:
    keys = [k for k in TACTILE_KEYS if k in spec.obs]
    if not keys:
        return None
    shapes = {spec.obs[k].shape for k in keys}
    if len(shapes) != 1:
        raise ValueError(f"the tactile pads must have one shape, got {sorted(shapes)}")
    c, h, w = next(iter(shapes))
    return c * len(keys), h, w


def _tactile(obs: Mapping[str, torch.Tensor], keys: tuple[str, ...]) -> torch.Tensor:
    return torch.cat([obs[k] for k in keys], -3)


class LatentWorldModel(nn.Module):
    """See the module docstring. Frames are dicts {"rgb": (B, 3, H, W), tactile keys: (B, C, H, W)}
    in [0, 1] (the datasets' layout); actions are normalised (B, T, A)."""

    def __init__(self, cfg: WorldModelConfig, spec: FeatureSpec):
        super().__init__()
        if CAMERA_KEY not in spec.obs:
            raise ValueError(f"a world model needs the camera observation {CAMERA_KEY!r}; "
                             f"the data has {sorted(spec.obs)}")
        self.cfg, self.spec = cfg, spec
        self.action_dim = spec.action.shape[0]
        self.tactile_keys = tuple(k for k in TACTILE_KEYS if k in spec.obs) if cfg.fusion != "none" else ()
        if cfg.fusion != "none" and not self.tactile_keys:
            raise ValueError(f"the {cfg.fusion} world model needs tactile observations; the data has none "
                             "(collect with a tactile sensor, or use visual_only)")
        ae = {"v": ConvAE(3, spec.obs[CAMERA_KEY].shape[1:], cfg.base_channels, cfg.latent_channels)}
        if self.tactile_keys:
            c, h, w = _tactile_shape(spec)
            ae["tau"] = ConvAE(c, (h, w), cfg.base_channels, cfg.latent_channels)
        self.ae = nn.ModuleDict(ae)
        tokens = {s: a.grid[0] * a.grid[1] for s, a in self.ae.items()}
        self.core = _ConcatCore(cfg, tokens) if cfg.fusion == "concat" else _TokenCore(cfg, tokens)
        self.action_in = nn.Sequential(nn.Linear(self.action_dim, cfg.d), nn.GELU(), nn.Linear(cfg.d, cfg.d))
        self.goal_token = nn.Parameter(torch.randn(1, cfg.d) * 0.02)

    # --- frames <-> latent state (B, N, latent) per modality ---------------------------------
    def encode(self, frames: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        z = {"v": self.ae["v"].encode(frames[CAMERA_KEY])}
        if self.tactile_keys:
            z["tau"] = self.ae["tau"].encode(_tactile(frames, self.tactile_keys))
        return {s: g.flatten(2).transpose(1, 2) for s, g in z.items()}

    def _decode_tokens(self, s: str, tok: torch.Tensor) -> torch.Tensor:
        h, w = self.ae[s].grid
        return self.ae[s].decode(tok.transpose(1, 2).reshape(tok.shape[0], -1, h, w))

    def decode(self, z: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        out = {}
        for s, tok in z.items():
            img = self._decode_tokens(s, tok)
            if s == "v":
                out[CAMERA_KEY] = img
            else:
                for k, part in zip(self.tactile_keys, img.chunk(len(self.tactile_keys), 1)):
                    out[k] = part
        return out

    def step(self, z: Mapping[str, torch.Tensor], cond: torch.Tensor) -> dict[str, torch.Tensor]:
        dz = self.core(z, cond)
        return {s: z[s] + dz[s] for s in z}

    # --- the two modes ---------------------------------------------------------------------
    def rollout_latent(self, z: Mapping[str, torch.Tensor], actions: torch.Tensor) -> list[dict[str, torch.Tensor]]:
        states = []
        for i in range(actions.shape[1]):
            z = self.step(z, self.action_in(actions[:, i]))
            states.append(z)
        return states

    @torch.no_grad()
    def rollout(self, frames: Mapping[str, torch.Tensor], actions: torch.Tensor) -> dict[str, torch.Tensor]:
        """Predicted frames after each action: {key: (B, T, C, H, W)}."""
        decoded = [self.decode(z) for z in self.rollout_latent(self.encode(frames), actions)]
        return {k: torch.stack([d[k] for d in decoded], 1) for k in decoded[0]}

    @torch.no_grad()
    def final_camera(self, frames: Mapping[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
        """The camera frame after the last action, (B, 3, H, W): ``rollout(...)["rgb"][:, -1]``
        with one decode instead of one per step and modality (the planner's hot path)."""
        return self._decode_tokens("v", self.rollout_latent(self.encode(frames), actions)[-1]["v"])

    def goal_latent(self, z: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return self.step(z, self.goal_token.expand(next(iter(z.values())).shape[0], -1))

    @torch.no_grad()
    def imagine_goal(self, frames: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """W(v_t, tau_t) -> (v_g, tau_g): the frames ``horizon`` steps ahead."""
        return self.decode(self.goal_latent(self.encode(frames)))

    # --- training ----------------------------------------------------------------------------
    def frame_keys(self) -> tuple[str, ...]:
        return (CAMERA_KEY, *self.tactile_keys)

    def loss(self, batch: Mapping[str, object]) -> tuple[torch.Tensor, dict[str, float]]:
        """``batch["obs"][key]``: (B, H+1, ...) frames t..t+H; ``batch["action"]``: (B, H, A).

        To keep a CPU step cheap, pixels are decoded at a few points only: reconstruction of
        frames 0 and H, the rollout at steps H/2 and H, the goal at H; the latent-consistency
        term supervises every rollout step (targets: the encoded real frames, no gradient)."""
        obs, actions = batch["obs"], batch["action"]
        horizon = actions.shape[1]
        keys = self.frame_keys()
        first = {k: obs[k][:, 0] for k in keys}
        last = {k: obs[k][:, horizon] for k in keys}
        z0, z_last = self.encode(first), self.encode(last)
        mse = nn.functional.mse_loss
        rec0, rec_last = self.decode(z0), self.decode(z_last)
        l_rec = sum(mse(rec0[k], first[k]) + mse(rec_last[k], last[k]) for k in keys) / 2
        with torch.no_grad():
            b = actions.shape[0]
            targets = self.encode({k: obs[k][:, 1:].flatten(0, 1) for k in keys})
            targets = {s: t.view(b, horizon, *t.shape[1:]) for s, t in targets.items()}
        states = self.rollout_latent(z0, actions)
        l_lat = sum(mse(z[s], targets[s][:, i]) for i, z in enumerate(states) for s in z) / horizon
        checkpoints = sorted({max(1, horizon // 2), horizon})
        l_roll = 0.0
        for i in checkpoints:
            pred = self.decode(states[i - 1])
            l_roll = l_roll + sum(mse(pred[k], obs[k][:, i]) for k in keys)
        l_roll = l_roll / len(checkpoints)
        goal = self.decode(self.goal_latent(z0))
        l_goal = sum(mse(goal[k], last[k]) for k in keys)
        total = l_rec + l_roll + l_goal + self.cfg.latent_weight * l_lat
        parts = {"recon": l_rec, "rollout": l_roll, "goal": l_goal, "latent": l_lat}
        return total, {k: float(v.detach()) for k, v in parts.items()}


class InverseDynamics(nn.Module):
    """I(v_t, tau_t, v_g, tau_g[, proprio_t]) -> normalised actions a_t .. a_{t+k-1} (B, k, A)."""

    def __init__(self, cfg: IDMConfig, spec: FeatureSpec):
        super().__init__()
        self.cfg, self.spec = cfg, spec
        self.action_dim = spec.action.shape[0]
        self.tactile_keys = tuple(k for k in TACTILE_KEYS if k in spec.obs) if cfg.use_touch else ()
        encs = {"v": self._encoder(3, spec.obs[CAMERA_KEY].shape[1:])}
        if self.tactile_keys:
            c, h, w = _tactile_shape(spec)
            encs["tau"] = self._encoder(c, (h, w))
        self.enc = nn.ModuleDict(encs)
        n_in = 2 * cfg.d * len(encs)
        self.use_proprio = cfg.use_proprio and PROPRIO_KEY in spec.obs
        if self.use_proprio:
            n_in += spec.obs[PROPRIO_KEY].shape[0]
        self.head = nn.Sequential(nn.Linear(n_in, cfg.hidden), nn.GELU(), nn.Linear(cfg.hidden, cfg.hidden), nn.GELU(),
                                  nn.Linear(cfg.hidden, cfg.k * self.action_dim))

    def _encoder(self, c: int, size) -> nn.Module:
        n = max(_stages(*size), 1)
        layers, cin = [], c
        for i in range(n):
            cout = min(self.cfg.base_channels * 2**i, self.cfg.base_channels * 4)
            layers.append(_block(cin, cout, 2))
            cin = cout
        layers += [nn.AdaptiveAvgPool2d(2), nn.Flatten(), nn.Linear(cin * 4, self.cfg.d)]
        return nn.Sequential(*layers)

    def forward(self, current: Mapping[str, torch.Tensor], goal: Mapping[str, torch.Tensor]) -> torch.Tensor:
        feats = []
        for frames in (current, goal):
            feats.append(self.enc["v"](frames[CAMERA_KEY] * 2 - 1))
            if self.tactile_keys:
                feats.append(self.enc["tau"](_tactile(frames, self.tactile_keys) * 2 - 1))
        if self.use_proprio:
            feats.append(current[PROPRIO_KEY])
        return self.head(torch.cat(feats, 1)).view(-1, self.cfg.k, self.action_dim)

    def frame_keys(self) -> tuple[str, ...]:
        return (CAMERA_KEY, *self.tactile_keys)

    def loss(self, batch: Mapping[str, object]) -> tuple[torch.Tensor, dict[str, float]]:
        obs, actions = batch["obs"], batch["action"]
        k = self.cfg.k
        current = {key: obs[key][:, 0] for key in self.frame_keys()}
        if self.use_proprio:
            current[PROPRIO_KEY] = obs[PROPRIO_KEY][:, 0]
        goal = {key: obs[key][:, k] for key in self.frame_keys()}
        loss = nn.functional.mse_loss(self(current, goal), actions[:, :k])
        return loss, {"action_mse": float(loss.detach())}


def build(name: str, cfg, spec: FeatureSpec) -> nn.Module:
    """The model ``name`` (a world model or ``idm``) for data of ``spec``."""
    if name == "idm":
        return InverseDynamics(cfg, spec)
    if name not in WORLD_MODELS:
        raise ValueError(f"unknown world model {name!r}; choose from {', '.join(MODELS)}")
    return LatentWorldModel(cfg, spec)


def n_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


__all__ = ["MODELS", "WORLD_MODELS", "IDMConfig", "InverseDynamics", "LatentWorldModel", "WorldModelConfig",
           "build", "model_config", "n_parameters"]
