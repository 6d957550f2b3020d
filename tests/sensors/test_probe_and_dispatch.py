import builtins
import zlib

import numpy as np
import pytest

from tacbench import sensors
from tacbench.sensors import get_sensor, list_sensors, observation_dtype, observation_space_shape, render_tactile
from tacbench.sensors.probe import PROBES, render_probe_strip, write_png


def _read_png(path):
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return w, h


@pytest.mark.parametrize("name", ["gelsight_mini", "flexitac"])
def test_probe_strip_png(tmp_path, name):
    out = tmp_path / f"{name}.png"
    strip = render_probe_strip(name, "sphere", (0.5, 1.0), out)
    assert _read_png(out) == (strip.shape[1], strip.shape[0])
    width = get_sensor(name).image_shape[1] if name != "flexitac" else 240
    assert strip.dtype == np.uint8 and strip.shape[0] == 240
    assert strip.shape[1] == 3 * width + 2 * 4                 # two depths + one shear frame, gaps
    first, second = strip[:, :width], strip[:, width + 4: 2 * width + 4]
    assert np.abs(first.astype(int) - second).max() > 10       # deeper press looks different


def test_every_probe_touches():
    for probe in PROBES:
        frames, captions = sensors.probe.probe_frames("gelsight_r15", probe, [0.5], shear_mm=0.2)
        ref = sensors.reference_image(get_sensor("gelsight_r15"))
        assert len(frames) == 2 and "+x" in captions[1]
        assert all(np.abs(f.astype(int) - ref).max() > 20 for f in frames)
    with pytest.raises(ValueError, match="sphere"):
        sensors.probe.build_probe_scene("flexitac", "needle")
    with pytest.raises(ValueError):
        render_probe_strip("none", "sphere", (1.0,), "x.png")


def test_png_writer_without_pil(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_pil(name, *a, **k):
        if name.startswith("PIL"):
            raise ImportError("no PIL")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pil)
    img = (np.arange(5 * 7 * 3) % 256).astype(np.uint8).reshape(5, 7, 3)
    write_png(tmp_path / "a.png", img)
    data = (tmp_path / "a.png").read_bytes()
    assert _read_png(tmp_path / "a.png") == (7, 5)
    idat = data.index(b"IDAT")
    n = int.from_bytes(data[idat - 4:idat], "big")
    raw = zlib.decompress(data[idat + 4: idat + 4 + n])
    rows = np.frombuffer(raw, np.uint8).reshape(5, 1 + 7 * 3)
    assert (rows[:, 0] == 0).all() and (rows[:, 1:].reshape(5, 7, 3) == img).all()


@pytest.mark.parametrize("name", ["gelsight_r15", "gelsight_mini", "flexitac", "none"])
def test_render_tactile_matches_the_declared_space(name):
    spec = get_sensor(name)
    shape, dtype = observation_space_shape(spec), observation_dtype(spec)
    if spec.has_touch:
        h, w = spec.depth_shape
        depth = np.zeros((2, h, w))
        depth[:, h // 2, w // 2] = 1e-3
        obs = render_tactile(spec, depth, np.zeros((2, h, w, 2)), np.random.default_rng(0), np.ones(2))
    else:
        obs = render_tactile(spec, np.zeros((2, 0, 0)), None, None)
        assert shape == (0,)
    assert obs.shape == (2,) + shape and obs.dtype == dtype
    assert name in list_sensors()
