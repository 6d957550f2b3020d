import numpy as np
import pytest

from tacbench.evaluation.video import colorize, compose_frame


def test_compose_camera_and_panels():
    obs = {"rgb": np.zeros((224, 224, 3), np.uint8), "tactile_left": np.zeros((240, 320, 3), np.uint8),
           "tactile_right": np.full((16, 16), 0.5, np.float32)}
    frame = compose_frame(obs)
    assert frame.shape == (224, 224 + 4 + 299 + 4 + 224, 3) and frame.dtype == np.uint8


def test_compose_panels_without_camera():
    frame = compose_frame({"tactile_left": np.zeros((16, 16), np.float32), "tactile_right": np.ones((16, 16), np.float32)})
    assert frame.shape == (224, 224 + 4 + 224, 3)
    with pytest.raises(ValueError):
        compose_frame({"proprio": np.zeros(22)})


def test_colorize_ramp_ends():
    out = colorize(np.array([[0.0, 1.0, 2.0]]))
    np.testing.assert_array_equal(out[0, 1], out[0, 2])  # clipped
    assert out[0, 0].sum() < out[0, 1].sum()
