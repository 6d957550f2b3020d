"""The PPO baseline: observations, training files, resume, pickle-free loading, evaluation."""

import json
import os

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

import torch  # noqa: E402

from tacbench.rl import ppo  # noqa: E402

os.environ.setdefault("OMP_NUM_THREADS", "1")
TASK = "sliding_door_open"


def _cfg(out, **kw):
    base = dict(task=TASK, sensor="flexitac", obs=("state", "touch"), timesteps=128, out=str(out), n_envs=2,
                vectorization="dummy", n_steps=32, batch_size=32, n_epochs=2, checkpoint_every=64,
                max_episode_steps=40, net_arch=(32, 32), progress=False)
    base.update(kw)
    return ppo.RLConfig(**base)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.mark.parametrize("kw,match", [
    ({"obs": ("touch",)}, "state"),
    ({"obs": ("state", "vision")}, "state"),
    ({"vectorization": "ray"}, "vectorization"),
    ({"batch_size": 48}, "multiple"),
    ({"timesteps": 0}, "timesteps"),
])
def test_bad_configs_are_refused(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        _cfg(tmp_path, **kw)


def test_flat_obs_is_state_proprio_and_the_touch_summary():
    state = ppo.make_flat_env(TASK, "flexitac", ("state",))
    touch = ppo.make_flat_env(TASK, "flexitac", ("state", "touch"))
    a, _ = state.reset(seed=3)
    b, _ = touch.reset(seed=3)
    assert a.dtype == np.float32 and state.observation_space.contains(a)
    assert b.shape[0] == a.shape[0] + 12                    # two pads x 6 summary channels
    np.testing.assert_array_equal(b[: a.shape[0]], a)       # the same physics, more seen
    import tacbench

    raw, _ = tacbench.make(TASK, sensor="flexitac", **ppo.env_options("flexitac")).reset(seed=3)
    np.testing.assert_array_equal(b[a.shape[0]:], np.concatenate([raw["tactile_left"], raw["tactile_right"]]))
    with pytest.raises(ValueError, match="touch"):
        ppo.obs_keys(("state", "touch"), "none")


def test_training_writes_resumable_pickle_free_files_and_the_agent_matches_sb3(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from tacbench.training.checkpoint import load_weights

    run = tmp_path / "run"
    out = ppo.train(_cfg(run))
    assert out["env_steps"] == 128
    meta = json.loads((run / "config.json").read_text())
    assert meta["kind"] == "rl" and meta["obs_keys"] == ["state", "proprio", "tactile_left", "tactile_right"]
    ck = sorted(p.name for p in (run / "checkpoints").iterdir() if p.name.startswith("step_"))
    assert ck == ["step_0000064", "step_0000128"]
    state = torch.load(run / "checkpoints" / "step_0000128" / "state.pt", weights_only=True)  # no pickle
    assert state["step"] == 128
    rows = ppo.read_curve(run)
    assert rows and all(r["length"] == 40 for r in rows)      # 40-step training episodes
    assert [r["env_steps"] for r in rows] == sorted(r["env_steps"] for r in rows)

    # resume: continues from 128, keeps the curve; other settings are refused
    more = ppo.train(_cfg(run, timesteps=192))
    assert more["env_steps"] == 192 and len(ppo.read_curve(run)) >= len(rows)
    with pytest.raises(ValueError, match="other settings"):
        ppo.train(_cfg(run, timesteps=256, learning_rate=1e-3))
    assert ppo.train(_cfg(run, timesteps=192))["env_steps"] == 192  # done: returns at once

    # the agent = SB3's own policy on VecNormalize-normalised observations
    agent = ppo.PPOAgent(run)
    assert agent.step == 192
    cfg = _cfg(run)
    venv = VecNormalize(DummyVecEnv([lambda: ppo.make_flat_env(TASK, "flexitac", cfg.obs)]), norm_reward=False)
    final = torch.load(run / "checkpoints" / "step_0000192" / "state.pt", weights_only=True)
    venv.obs_rms.mean, venv.obs_rms.var = final["obs_mean"].numpy(), final["obs_var"].numpy()
    model = PPO("MlpPolicy", venv, policy_kwargs=ppo._policy_kwargs(cfg), n_steps=32, batch_size=32, device="cpu")
    load_weights(model.policy, run / "checkpoints" / "step_0000192" / "model.safetensors")
    import tacbench

    env = tacbench.make(TASK, sensor="flexitac", **ppo.env_options("flexitac"))
    obs, _ = env.reset(seed=1)
    flat = ppo.flatten(obs, agent.keys)[None]
    expected, _ = model.predict(venv.normalize_obs(flat), deterministic=True)
    np.testing.assert_allclose(agent.act(obs), np.clip(expected[0], -1, 1), atol=1e-5)
    np.testing.assert_array_equal(agent.act(obs), agent.act(obs))


def test_rl_eval_uses_the_frozen_protocol_and_reports(tmp_path):
    from tacbench.cli.main import main
    from tacbench.evaluation.policy_eval import PROTOCOL
    from tacbench.evaluation.report import load_results, report

    run = tmp_path / "run"
    ppo.train(_cfg(run, timesteps=64, obs=("state",)))
    out = tmp_path / "eval.json"
    assert main(["rl", "eval", "--run", str(run), "--episodes", "2", "--seeds", "1", "--max-steps", "5",
                 "--video-episodes", "0", "--out", str(out), "--no-progress"]) == 0
    res = json.loads(out.read_text())
    assert res["protocol"] == PROTOCOL and res["policy"] == "ppo" and res["label"] == "ppo (state)"
    assert res["task"] == TASK and res["episodes_per_seed"] == 2 and res["mean_episode_length"] == 5
    assert res["env_options"] == [list(p) for p in ppo.env_options("flexitac").items()]
    md, _ = report([str(out)], load_results([str(out)], (PROTOCOL,)))
    assert "ppo (state)" in md
    # `tacbench rl eval` refuses a run that is not an RL run
    (tmp_path / "notrl").mkdir()
    (tmp_path / "notrl" / "config.json").write_text("{}")
    assert main(["rl", "eval", "--run", str(tmp_path / "notrl"), "--no-progress"]) == 2
