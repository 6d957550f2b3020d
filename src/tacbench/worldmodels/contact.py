"""Phantom and missed contacts: does the imagined touch show contact when, and only when, the
real touch does? FVD and the tactile Frechet distance compare distributions, so a model that
hallucinates a contact in one clip and misses one in another can still score well; this
measures the contact events clip by clip.

A pad is *in contact* in a frame when its tactile frame differs from the pad's no-contact
reference (:meth:`tacbench.envs.TacBenchEnv.tactile_reference`, at the model's resolution) by
more than ``threshold`` (a fraction of full scale, default 0.03) somewhere, after a ``blur`` x
``blur`` box filter that averages single-pixel noise away; for an optical image the difference
is the mean over the colour channels. The same test is applied to the real and the imagined
frames. The threshold was set from expert rollouts of sliding_door_open at the world models'
resolutions, with the pad's penetration telling contact from none: GelSight Mini at 24x32
reads at most 0.002 without contact and at least 0.037 in contact; FlexiTac (16x16) at most
0.019 without (its noise and baseline) and at least 0.042 in contact.

Over windows ``(N, T)`` of real and imagined frames of one pad (frame 0, the shared initial
frame, excluded):

- ``phantom_rate``: of the frames where the real pad has no contact, the fraction where the
  imagined one has;
- ``missed_rate``: of the frames where the real pad has contact, the fraction where the
  imagined one has none;
- ``onset_error_steps``: for windows whose real pad makes contact inside the window (no contact
  at frame 0, contact later), the mean absolute difference in control steps between the first
  real and the first imagined contact frame; windows whose imagined pad never makes contact are
  counted in ``onsets_missed`` instead.

Only numpy; :func:`tacbench.worldmodels.prediction.measure_fvd` feeds it the FVD windows.
"""

from __future__ import annotations

from typing import Any

import numpy as np

CONTACT_THRESHOLD = 0.03  # fraction of full scale (module docstring)
CONTACT_BLUR = 3  # box filter size [pixels]


def _box_blur(x: np.ndarray, k: int) -> np.ndarray:
    """Mean over k x k neighbourhoods of (..., H, W) (edge-padded), by cumulative sums."""
    if k <= 1:
        return x
    lo, hi = k // 2, k - 1 - k // 2
    pad = [(0, 0)] * (x.ndim - 2) + [(lo + 1, hi), (lo + 1, hi)]
    c = np.pad(x, pad, mode="edge").cumsum(-1).cumsum(-2)
    return (c[..., k:, k:] - c[..., :-k, k:] - c[..., k:, :-k] + c[..., :-k, :-k]) / (k * k)


def contact_mask(frames: np.ndarray, reference: np.ndarray, threshold: float = CONTACT_THRESHOLD,
                 blur: int = CONTACT_BLUR) -> np.ndarray:
    """Per frame, whether the pad is in contact: ``frames`` uint8 (N, T, H, W, C) or float in
    [0, 1], ``reference`` (H, W, C) likewise; returns bool (N, T)."""
    frames, reference = np.asarray(frames), np.asarray(reference)
    if frames.ndim != 5 or reference.shape != frames.shape[2:]:
        raise ValueError(f"frames must be (N, T, H, W, C) and the reference (H, W, C) of the same size; got "
                         f"{frames.shape} and {reference.shape}")
    if not 0 < threshold < 1:
        raise ValueError(f"threshold is a fraction of full scale in (0, 1), got {threshold}")
    scale = 255.0 if frames.dtype == np.uint8 else 1.0
    diff = np.abs(frames.astype(np.float32) - reference.astype(np.float32)[None, None]).mean(-1) / scale
    return _box_blur(diff, blur).max(axis=(-2, -1)) > threshold


def contact_errors(real: np.ndarray, fake: np.ndarray) -> dict[str, Any]:
    """Phantom and missed rates and the onset error from bool contact masks (N, T) of the real
    and the imagined frames of one pad (see the module docstring; frame 0 is excluded)."""
    real, fake = np.asarray(real, bool), np.asarray(fake, bool)
    if real.shape != fake.shape or real.ndim != 2:
        raise ValueError(f"masks must both be (N, T); got {real.shape} and {fake.shape}")
    r, f = real[:, 1:], fake[:, 1:]
    free, touch = ~r, r
    onsets = [i for i in range(len(real)) if not real[i, 0] and r[i].any()]
    errors, missed = [], 0
    for i in onsets:
        if f[i].any():
            errors.append(abs(int(np.argmax(f[i])) - int(np.argmax(r[i]))))
        else:
            missed += 1
    return {
        "phantom_rate": float(f[free].mean()) if free.any() else None,
        "missed_rate": float((~f[touch]).mean()) if touch.any() else None,
        "onset_error_steps": float(np.mean(errors)) if errors else None,
        "onsets": len(onsets), "onsets_missed": missed,
        "real_contact_frames": int(touch.sum()), "real_free_frames": int(free.sum()),
    }


def phantom_contact(windows: dict[str, np.ndarray], references: dict[str, np.ndarray],
                    threshold: float = CONTACT_THRESHOLD, blur: int = CONTACT_BLUR) -> dict[str, Any]:
    """The metric per pad and pooled over the pads, from FVD windows {"real/<key>": (N, T, H, W,
    C), "fake/<key>": ...} and the no-contact reference of each tactile key."""
    per_pad, real_all, fake_all = {}, [], []
    for key, ref in references.items():
        real = contact_mask(windows[f"real/{key}"], ref, threshold, blur)
        fake = contact_mask(windows[f"fake/{key}"], ref, threshold, blur)
        per_pad[key] = contact_errors(real, fake)
        real_all.append(real)
        fake_all.append(fake)
    if not per_pad:
        raise ValueError("phantom_contact needs at least one tactile key")
    pooled = contact_errors(np.concatenate(real_all), np.concatenate(fake_all))
    return {**pooled, "per_pad": per_pad, "threshold": threshold, "blur": blur}
