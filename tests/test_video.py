import numpy as np
import pytest

from tacbench.video import colorize, compose_frame, write_video


def test_compose_camera_and_panels():
    obs = {"rgb": np.zeros((224, 224, 3), np.uint8), "tactile_left": np.zeros((240, 320, 3), np.uint8),
           "tactile_right": np.full((16, 16), 0.5, np.float32)}
    frame = compose_frame(obs)
    assert frame.shape == (224, 224 + 4 + 299 + 4 + 224, 3) and frame.dtype == np.uint8


def test_compose_panels_without_camera():
    frame = compose_frame({"tactile_left": np.zeros((16, 16), np.float32),
                           "tactile_right": np.ones((16, 16), np.float32)})
    assert frame.shape == (224, 224 + 4 + 224, 3)
    with pytest.raises(ValueError):
        compose_frame({"proprio": np.zeros(22)})


def test_colorize_ramp_ends():
    out = colorize(np.array([[0.0, 1.0, 2.0]]))
    np.testing.assert_array_equal(out[0, 1], out[0, 2])  # clipped
    assert out[0, 0].sum() < out[0, 1].sum()


def test_write_video_gif_and_mp4_round_trip(tmp_path):
    imageio = pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    frames = [np.full((9, 11, 3), 40 * i, np.uint8) for i in range(3)]
    gif = imageio.mimread(write_video(frames, tmp_path / "a" / "v.gif", fps=10))
    assert len(gif) == 3 and np.asarray(gif[2]).shape[:2] == (9, 11)
    mp4 = imageio.mimread(write_video(frames, tmp_path / "v.mp4", fps=10))
    assert len(mp4) == 3 and np.asarray(mp4[0]).shape[:2] == (8, 10)  # even sizes for yuv420p
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "empty.gif", fps=10)
