"""The phantom-contact metric on synthetic windows with a known answer."""

import numpy as np
import pytest

from tacbench.worldmodels.contact import contact_errors, contact_mask, phantom_contact

H, W = 12, 16


def _windows(contact_frames: list[set[int]], t: int = 8, seed: int = 0) -> np.ndarray:
    """uint8 (N, T, H, W, 3): a grey no-contact image with 2/255 noise, and a bright 3x3 blob
    in the frames listed per window."""
    rng = np.random.default_rng(seed)
    x = np.full((len(contact_frames), t, H, W, 3), 100.0) + rng.normal(0, 2, (len(contact_frames), t, H, W, 3))
    for i, frames in enumerate(contact_frames):
        for f in frames:
            x[i, f, 5:8, 6:9] += 80
    return np.clip(x, 0, 255).round().astype(np.uint8)


REF = np.full((H, W, 3), 100, np.uint8)


def test_contact_mask_sees_a_blob_and_not_the_noise():
    win = _windows([{2, 3}, set()])
    mask = contact_mask(win, REF)
    assert mask.tolist() == [[f in (2, 3) for f in range(8)], [False] * 8]
    # a single pixel 40 levels off is below the threshold after the blur (40 / 255 / 9 = 0.017)
    one = _windows([set()])
    one[0, 4, 3, 3] = 140
    assert not contact_mask(one, REF).any()


def test_known_rates_and_onset_error():
    # Real: window 0 touches at frames 3-7 (onset 3), window 1 never, window 2 from frame 0.
    real = [set(range(3, 8)), set(), set(range(8))]
    # Imagined: window 0 touches from frame 5 (onset error 2, misses frames 3-4),
    # window 1 has a phantom at frames 6-7, window 2 is right.
    fake = [set(range(5, 8)), {6, 7}, set(range(8))]
    win = {"real/tactile_left": _windows(real), "fake/tactile_left": _windows(fake, seed=1)}
    res = phantom_contact(win, {"tactile_left": REF})
    # frames 1-7 only: real free = window 0 frames 1-2 (2) + window 1 (7) = 9; phantoms 2
    assert res["real_free_frames"] == 9 and res["phantom_rate"] == pytest.approx(2 / 9)
    # real contact = window 0 frames 3-7 (5) + window 2 frames 1-7 (7) = 12; missed 2
    assert res["real_contact_frames"] == 12 and res["missed_rate"] == pytest.approx(2 / 12)
    assert res["onsets"] == 1 and res["onsets_missed"] == 0 and res["onset_error_steps"] == 2.0
    assert res["per_pad"]["tactile_left"]["phantom_rate"] == res["phantom_rate"]


def test_a_perfect_model_scores_zero_and_a_blind_one_misses_every_onset():
    real = np.zeros((4, 6), bool)
    real[:2, 3:] = True
    perfect = contact_errors(real, real.copy())
    assert perfect["phantom_rate"] == 0 and perfect["missed_rate"] == 0 and perfect["onset_error_steps"] == 0
    blind = contact_errors(real, np.zeros_like(real))
    assert blind["missed_rate"] == 1 and blind["onsets_missed"] == 2 and blind["onset_error_steps"] is None


def test_input_errors():
    with pytest.raises(ValueError, match="same size"):
        contact_mask(np.zeros((1, 2, 4, 4, 3), np.uint8), np.zeros((5, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="fraction"):
        contact_mask(np.zeros((1, 2, 4, 4, 3), np.uint8), np.zeros((4, 4, 3), np.uint8), threshold=2)
    with pytest.raises(ValueError, match="tactile key"):
        phantom_contact({}, {})
