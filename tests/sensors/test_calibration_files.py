"""Calibration folders are data from outside the package: they are read without unpickling."""

import numpy as np
import pytest

from tacbench.sensors import photometric


class _Payload:
    """Unpickling this object would create the marker file (what a crafted file could do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _calibration(folder, f0):
    folder.mkdir()
    g = np.zeros((5, 5, 6), np.float64)
    np.savez(folder / "polycalib.npz", grad_r=g, grad_g=g, grad_b=g)
    np.savez(folder / "dataPack.npz", f0=f0)


def test_a_plain_calibration_folder_loads(tmp_path):
    _calibration(tmp_path / "calib", np.full((48, 64, 3), 100.0))
    lut, bg = photometric.tables(str(tmp_path / "calib"), (24, 32))
    assert lut.shape[-1] == 3 and bg.shape == (24, 32, 3) and np.allclose(bg, 100.0)


def test_a_pickle_in_a_calibration_file_is_refused_and_never_run(tmp_path):
    marker = tmp_path / "pwned"
    f0 = np.empty(1, dtype=object)
    f0[0] = _Payload(marker)
    _calibration(tmp_path / "calib", f0)
    with pytest.raises(ValueError, match=r"dataPack\.npz.*object"):
        photometric.tables(str(tmp_path / "calib"), (24, 32))
    assert not marker.exists()


def test_missing_and_non_numeric_arrays_name_the_file(tmp_path):
    (tmp_path / "c").mkdir()
    np.savez(tmp_path / "c" / "polycalib.npz", grad_r=np.zeros(3))
    with pytest.raises(ValueError, match=r"polycalib\.npz: missing arrays \['grad_g', 'grad_b'\]"):
        photometric.tables(str(tmp_path / "c"), (24, 32))
    np.savez(tmp_path / "c" / "polycalib.npz", grad_r=np.array(["a"]), grad_g=np.zeros(3), grad_b=np.zeros(3))
    with pytest.raises(ValueError, match="dtype"):
        photometric.tables(str(tmp_path / "c"), (24, 32))
