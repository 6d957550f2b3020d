import dataclasses

import pytest

from tacbench import sensors
from tacbench.sensors.spec import SensorSpec, get_sensor, list_sensors


def test_registry_lists_the_sensors():
    assert list_sensors() == ["flexitac", "gelsight_mini", "gelsight_r15", "none"]
    for name in list_sensors():
        assert get_sensor(name).name == name


def test_unknown_sensor_lists_valid_names():
    with pytest.raises(ValueError) as e:
        get_sensor("digit")
    for name in list_sensors():
        assert name in str(e.value)


def test_facts_table():
    r15, mini, flex = get_sensor("gelsight_r15"), get_sensor("gelsight_mini"), get_sensor("flexitac")
    assert r15.image_shape == mini.image_shape == (240, 320, 3)
    assert r15.mm_per_px == pytest.approx(0.0877, rel=1e-6)
    assert 0.0634 <= mini.mm_per_px <= 0.065
    assert mini.marker_grid == (7, 9)
    assert flex.image_shape == (16, 16) and flex.mm_per_px == pytest.approx(2.0)
    assert (flex.stiffness_n_per_m, flex.saturation_n) == (5000.0, 10.0)
    w, h = r15.pad_size_m
    assert w == pytest.approx(0.02806, abs=1e-5) and h == pytest.approx(0.02105, abs=1e-5)
    fw, fh = r15.footprint_size_m
    assert fw == pytest.approx(0.032, abs=2e-4) and fh == pytest.approx(0.024, abs=2e-4)
    assert not get_sensor("none").has_touch


@pytest.mark.parametrize("field,value", [
    ("pad_size_mm", (-1.0, 10.0)),
    ("depth_shape", (0, 80)),
    ("image_shape", (240, 0, 3)),
    ("gel_thickness_mm", -2.0),
    ("noise_std", float("nan")),
    ("marker_radius_mm", 5.0),        # markers would overlap
    ("kind", "magnetic"),
])
def test_bad_optical_spec_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"'{field}'"):
        dataclasses.replace(get_sensor("gelsight_mini"), **{field: value})


@pytest.mark.parametrize("field,value", [
    ("depth_shape", (60, 64)),        # not a multiple of 16
    ("stiffness_n_per_m", 0.0),
    ("saturation_n", -1.0),
    ("baseline", 1.5),
])
def test_bad_pressure_spec_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"'{field}'"):
        dataclasses.replace(get_sensor("flexitac"), **{field: value})


def test_variant_and_register():
    v = dataclasses.replace(get_sensor("flexitac"), name="flexitac32", image_shape=(32, 32), depth_shape=(64, 64))
    assert v.mm_per_px == pytest.approx(1.0)
    sensors.register_sensor(v)
    try:
        assert "flexitac32" in list_sensors()
        with pytest.raises(ValueError):
            sensors.register_sensor(v)
    finally:
        sensors.SENSORS.pop("flexitac32")


def test_spec_is_frozen_and_hashable():
    s = get_sensor("gelsight_r15")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.noise_std = 0.0
    # hashable by value: an equal copy is the same dict key (the renderers' caches rely on it)
    copy = dataclasses.replace(s)
    assert copy is not s and hash(copy) == hash(s) and {s: "model"}[copy] == "model"
    assert dataclasses.replace(s, noise_std=s.noise_std + 1.0) not in {s: "model"}
    from tacbench.sensors.optical import optical_model

    assert optical_model(copy) is optical_model(s)
    assert isinstance(s, SensorSpec)
