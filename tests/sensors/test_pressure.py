import numpy as np
import pytest

from tacbench.sensors import get_sensor, pressure_to_force, render_pressure
from tacbench.sensors.pressure import taxel_forces
from tacbench.sensors.probe import build_probe_scene

FLEX = get_sensor("flexitac")


def test_no_load_reads_the_baseline():
    norm, raw = render_pressure(FLEX, np.zeros((2,) + FLEX.depth_shape))
    assert norm.shape == raw.shape == (2, 16, 16)
    assert norm.dtype == np.float32 and raw.dtype == np.uint8
    np.testing.assert_allclose(norm, FLEX.baseline, rtol=1e-6)
    assert (raw == round(FLEX.baseline * 255)).all()


def test_winkler_taxel_force_and_saturation():
    depth = np.full((1,) + FLEX.depth_shape, 0.4e-3)
    f = taxel_forces(FLEX, depth)
    np.testing.assert_allclose(f, FLEX.stiffness_n_per_m * 0.4e-3)       # 2 N per taxel
    norm, _ = render_pressure(FLEX, depth)
    np.testing.assert_allclose(pressure_to_force(FLEX, norm), 2.0, rtol=1e-5)
    deep = np.full((1,) + FLEX.depth_shape, 0.9e-3)                       # 4.5 N -> below Fmax
    assert render_pressure(FLEX, deep)[0].max() < 1.0
    # The film is 1 mm thick, so the depth clip alone keeps a taxel below Fmax (5 N); a large
    # contact force spread over the patch saturates it.
    clipped = np.full((1,) + FLEX.depth_shape, 5e-3)
    np.testing.assert_allclose(taxel_forces(FLEX, clipped), FLEX.stiffness_n_per_m * FLEX.max_depth_mm * 1e-3)
    sat = render_pressure(FLEX, deep, normal_force=np.array([1e4]))
    assert sat[0].min() == pytest.approx(1.0)
    assert sat[1].min() == 255


def test_block_average_and_crosstalk_conserve_the_total():
    depth = np.zeros((1,) + FLEX.depth_shape)
    depth[0, 28:36, 28:36] = 0.2e-3                                      # 2 x 2 taxels
    total = taxel_forces(FLEX, depth).sum()
    assert total == pytest.approx(4 * FLEX.stiffness_n_per_m * 0.2e-3)
    norm, _ = render_pressure(FLEX, depth)
    f = pressure_to_force(FLEX, norm)
    assert f.sum() == pytest.approx(total, rel=1e-5)
    assert (f > 1e-3).sum() > 4                                           # blur spread it


def test_total_force_matches_mujoco_contact_force():
    """Probe pushed with a known force settles on the pad; the FlexiTac total agrees with the
    contact normal force MuJoCo applies (and with the applied force). The map is rescaled to
    MuJoCo's force, so this checks the force extraction and that blur, baseline and saturation
    conserve the total, not the spring stiffness (which then sets only the distribution)."""
    for probe in ("peg", "sphere", "cylinder"):
        scene = build_probe_scene(FLEX, probe)
        for force in (2.0, 6.0):
            reading = scene.push(force)
            assert reading.normal_force[0] == pytest.approx(force, rel=0.02)
            norm, _ = render_pressure(FLEX, reading.depth, None, reading.normal_force)
            total = pressure_to_force(FLEX, norm).sum()
            assert total == pytest.approx(reading.normal_force[0], rel=0.10)


def test_noise_is_seeded():
    z = np.zeros((1,) + FLEX.depth_shape)
    a = render_pressure(FLEX, z, np.random.default_rng(0))[0]
    b = render_pressure(FLEX, z, np.random.default_rng(0))[0]
    assert (a == b).all() and a.std() > 0 and a.min() >= 0


def test_wrong_kind_or_shape_raises():
    with pytest.raises(ValueError):
        render_pressure(get_sensor("gelsight_mini"), np.zeros((1, 60, 80)))
    with pytest.raises(ValueError, match="depth"):
        render_pressure(FLEX, np.zeros((1, 60, 80)))
