"""The Ray backend on a private local cluster bound to 127.0.0.1 (shut down afterwards)."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest
from conftest import NO_RGB

# Ray reads this at import: with it, every Ray port listens on 127.0.0.1 only.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
pytest.importorskip("zarr")  # the episode store needs zarr v3 (the `data` extra)
ray = pytest.importorskip("ray")

from test_data_collect import assert_same_dataset  # noqa: E402

from tacbench.data import CollectConfig, collect  # noqa: E402


def _ray_listeners() -> list[str]:
    """Listening TCP addresses of processes whose name mentions ray / gcs / raylet."""
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
    addrs = []
    for line in out.splitlines():
        if any(name in line for name in ("ray", "gcs_server", "raylet", f"pid={os.getpid()},")):
            addrs.append(line.split()[3])
    return addrs


@pytest.fixture()
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


@pytest.mark.skipif(shutil.which("ss") is None, reason="needs `ss` to check the bound addresses")
def test_ray_backend_collects_the_same_dataset_on_loopback_only(tmp_path, local_ray, lowdim_reference):
    listeners = _ray_listeners()
    assert listeners, "expected Ray to listen on some ports"
    exposed = [a for a in listeners if not (a.startswith("127.0.0.1:") or a.startswith("[::ffff:127.0.0.1]:"))]
    assert not exposed, f"Ray listens beyond loopback: {exposed}"
    summary = collect(CollectConfig(episodes=5, workers=2, out=str(tmp_path / "ds"), backend="ray",
                                    progress=False, env_options=NO_RGB))
    assert summary["target_met"] and summary["backend"] == "ray"
    assert_same_dataset(lowdim_reference, tmp_path / "ds")


def test_ray_without_a_cluster_is_a_clear_error(tmp_path, monkeypatch):
    if ray.is_initialized():
        ray.shutdown()
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with pytest.raises(RuntimeError, match="no Ray cluster at 'auto'"):
        collect(CollectConfig(episodes=1, out=str(tmp_path / "ds"), backend="ray", ray_address="auto",
                              progress=False, env_options=NO_RGB))


@pytest.mark.slow
def test_private_local_ray_is_started_and_shut_down(tmp_path, lowdim_reference):
    if ray.is_initialized():
        ray.shutdown()
    summary = collect(CollectConfig(episodes=5, workers=2, out=str(tmp_path / "ds"), backend="ray",
                                    ray_address="local", progress=False, env_options=NO_RGB))
    assert summary["target_met"] and not ray.is_initialized()
    assert_same_dataset(lowdim_reference, tmp_path / "ds")
