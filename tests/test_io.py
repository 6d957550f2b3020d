"""tacbench._io.atomic_write_text: all or nothing."""

import pytest

from tacbench._io import atomic_write_text


def test_replaces_the_file_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "r.json"
    p.write_text("old")
    assert atomic_write_text(p, "new") == p and p.read_text() == "new"
    assert [x.name for x in tmp_path.iterdir()] == ["r.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "r.json"
    p.write_text("old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("tacbench._io.os.replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(p, "new")
    assert p.read_text() == "old" and [x.name for x in tmp_path.iterdir()] == ["r.json"]
