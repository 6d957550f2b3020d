"""Guard against the oneDNN heap corruption in CPU training (see ``tacbench._torch``).

oneDNN's AVX2 1x1 backward-weights kernel writes out of bounds on channels-last input with
fewer than 8 channels (one thread): the process aborts, or memory is silently corrupted. The
training path must never hand a convolution channels-last memory. Training runs in a subprocess
so that an abort is a test failure, not a dead suite; oneDNN's verbose log proves the layout on
any CPU (the crash itself only shows on CPUs that pick the AVX2 kernel, e.g. AMD EPYC)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from conftest import tiny_config, tiny_spec  # noqa: E402

from tacbench.policies import list_policies  # noqa: E402


def _nhwc_convolutions(log: str) -> list[str]:
    """oneDNN convolution primitives that ran on channels-last (``acdb``) source memory."""
    return [line for line in log.splitlines()
            if line.startswith("onednn_verbose") and ",exec," in line and ",convolution," in line
            and "src:f32::blocked:acdb" in line]


@pytest.mark.parametrize("policy", list_policies())
def test_one_thread_training_runs_no_channels_last_convolution(tiny_store, tmp_path, policy):
    script = Path(__file__).with_name("ddp_train.py")  # tiny config, one torch thread, 4 steps
    env = {**os.environ, "OMP_NUM_THREADS": "1", "ONEDNN_VERBOSE": "1"}
    env.pop("WORLD_SIZE", None)
    proc = subprocess.run([sys.executable, str(script), str(tiny_store), str(tmp_path / "run"), policy],
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-3000:]}"
    if torch.backends.mkldnn.is_available() and "onednn_verbose" in proc.stdout:
        assert "convolution" in proc.stdout  # the log is the one we think it is
        bad = _nhwc_convolutions(proc.stdout)
        assert not bad, f"{len(bad)} oneDNN convolutions on channels-last memory, e.g. {bad[0]}"


def test_encoders_make_channels_last_input_contiguous():
    from tacbench.policies.encoders import ObsEncoder

    spec = tiny_spec()
    enc = ObsEncoder(spec, tiny_config("early_fusion").encoder, ("vision", "touch", "proprio"))
    seen = []
    for net in enc.nets.values():
        first = net.stem[0] if hasattr(net, "stem") else net.net[0]
        first.register_forward_pre_hook(lambda m, args: seen.append(args[0].is_contiguous()))
    obs = {}
    for k, f in spec.obs.items():
        x = torch.rand((2, spec.obs_horizon, *f.shape))
        if f.kind == "image":  # what permute(0, 3, 1, 2) of (H, W, C) frames gives
            x = torch.rand((2 * spec.obs_horizon, *f.shape[1:], f.shape[0])).permute(0, 3, 1, 2)
            assert not x.is_contiguous()
            x = x.reshape(2, spec.obs_horizon, *f.shape)
        obs[k] = x
    enc(obs)
    assert seen and all(seen)


def test_dataset_serves_contiguous_images(tiny_store):
    from tacbench.data.dataset import DatasetConfig, WindowDataset

    sample = WindowDataset(DatasetConfig(path=str(tiny_store), obs_horizon=2, action_horizon=8))[0]
    for key in ("rgb", "tactile_left"):
        assert sample["obs"][key].is_contiguous(), key
