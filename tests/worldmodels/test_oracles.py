"""The world-model protocol's closed loops with oracle parts: an oracle goal model makes CLRS
succeed where random goals fail, and an oracle W_cond (the simulator) gives a positive
reachability gain over an imperfect base policy. Both checks are slow (``-m slow``); the
twin-env option of ``SimulatorPredictor`` is checked quickly."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("zarr")
pytest.importorskip("safetensors")

from tacbench.worldmodels import clrs, reachability, rollout


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _rates(episodes, key="success"):
    return float(np.mean([e[key] for e in episodes]))


# --------------------------------------------------------------------------------------------
# CLRS: oracle goals against random goals


@pytest.mark.slow
def test_clrs_with_oracle_goals_clearly_beats_random_goals(tmp_path):
    """sliding_door_open, no tactile sensor, 64x64 camera: 40 expert demonstrations, an IDM
    (k = 8, the default IDM otherwise, 1500 steps of batch 32) that reads only the camera
    frames (``use_proprio=False``), then 8 CLRS episodes on the frozen evaluation seeds with the
    oracle goal model (``ExpertGoals``: the true frame 8 steps ahead on the expert's rollout from
    the same seed) and 8 with ``RandomGoals`` (frames of other expert episodes).

    Why this setting: at 32x32 the IDM cannot resolve the hand (about 3 cm a pixel) and both
    goal models failed on peg_insertion and stack_cube; the door's coarse motion is visible at
    64x64. The IDM that also reads the current proprioception partly acts as a policy of the
    current state: with random goals it still opened the sliding door in 0, 3 and 5 of 8
    episodes (k = 8, three trainings) and 6 of 8 (k = 4), so the margin then says little about
    the goals; without proprioception the action has to come from the current and goal frames.
    Measured (three training seeds, 8 episodes each): oracle 8/8 every time, random 0/8 every
    time, about 3 minutes on a loaded 2-core machine."""
    from tacbench.data import CollectConfig, collect
    from tacbench.envs import make
    from tacbench.worldmodels.models import model_config
    from tacbench.worldmodels.train import WMTrainConfig, load_model, run

    task, size, k = "sliding_door_open", (64, 64), 8
    store = tmp_path / "ds"
    collect(CollectConfig(task=task, sensor="none", episodes=40, workers=1, out=str(store), progress=False,
                          env_options=(("camera_size", size),)))
    cfg = WMTrainConfig(model="idm", model_cfg=model_config("idm", k=k, use_proprio=False), data=str(store),
                        out=str(tmp_path / "idm"), steps=1500, batch_size=32, lr=1e-3, warmup_steps=20,
                        camera_size=size, val_fraction=0.0, checkpoint_every=1500, log_every=50, device="cpu",
                        progress=False)
    summary = run(cfg)
    assert summary["loss_last"] < 0.2 * summary["loss_first"], summary
    idm, info = load_model(cfg.out)
    assert not idm.use_proprio

    env, goal_env = make(task, sensor="none", camera_size=size), make(task, sensor="none", camera_size=size)
    pool = []
    for seed in (10_000, 10_001, 10_002):  # neither collection nor evaluation seeds
        pool += rollout.expert_rollout(goal_env, seed)[0]
    jobs = [(0, e) for e in range(8)]
    steps = env.unwrapped.max_episode_steps
    oracle = clrs.clrs_episodes(env, clrs.ExpertGoals(goal_env, k), idm, info, jobs, steps)
    random = clrs.clrs_episodes(env, clrs.RandomGoals(pool), idm, info, jobs, steps)
    s_oracle, s_random = _rates(oracle), _rates(random)
    print(f"CLRS {task}: oracle goals {s_oracle:.3f}, random goals {s_random:.3f}")
    assert s_oracle >= 0.75, oracle
    assert s_random <= 0.25, random
    assert s_oracle - s_random >= 0.5


# --------------------------------------------------------------------------------------------
# Reachability gain with the simulator as W_cond


class SlippingExpert:
    """A stand-in policy for the reachability gain (``reset`` / ``observe`` /
    ``sample_candidates(m) -> (m, H, 7)``): the task's expert, whose hand with probability
    ``p_slip`` at a step lets go and jerks up (gripper open, a full 1 cm step upwards) instead of
    the expert's action.

    The expert's phase logic runs once per control step on the controlled env, as in a normal
    rollout. A candidate is one such noisy action followed by ``horizon`` - 1 steps of the
    noise-free expert, closed loop, simulated in ``twin`` (a render-free env of the same task)
    from the controlled env's current state; the controlled env is not stepped. S_base executes
    the first action of one candidate at every step, i.e. the slipping expert itself."""

    def __init__(self, env, twin, horizon: int, p_slip: float, seed: int = 0):
        self.env, self.twin, self.horizon, self.p_slip, self.seed = env, twin, horizon, p_slip, seed
        self.rng = np.random.default_rng(seed)

    def reset(self):
        self.rng = np.random.default_rng(self.seed)

    def observe(self, obs):
        pass

    def _noisy(self, action: np.ndarray) -> np.ndarray:
        a = np.array(action, dtype=np.float32)
        if self.rng.random() < self.p_slip:
            a[:3] = (0.0, 0.0, 1.0)
            a[6] = -1.0
        return a

    def sample_candidates(self, m: int) -> np.ndarray:
        first = self.env.unwrapped.expert_action()
        state = self.env.unwrapped.get_state()
        out = np.empty((m, self.horizon, 7), np.float32)
        for i in range(m):
            self.twin.unwrapped.set_state(state)
            a = self._noisy(first)
            for j in range(self.horizon):
                out[i, j] = a
                if j < self.horizon - 1:
                    self.twin.step(a)
                    a = self.twin.unwrapped.expert_action()
        return out


@pytest.mark.slow
def test_reachability_with_the_simulator_as_world_model_is_positive():
    """sliding_door_open, no tactile sensor, 48x48 camera, episodes that end once success has held
    (``terminate_on_success``): the base policy is ``SlippingExpert`` (p_slip = 0.05; a slip
    mid-pull loses the grip bar and the expert must grasp again, so it rarely finishes in time);
    the planner samples M = 4 candidates of H = 10 steps and ranks them by the simulator's own
    final frame (``SimulatorPredictor``) against v*, on 6 evaluation seeds.

    Why ``terminate_on_success``: v* is then the frame at which the expert's success has held
    (the grip bar held, the panel 10 cm open). Without it the expert goes on to let go and lift
    its hand, and v* shows an open, raised hand, which is what a slip looks like: the gain was
    then smaller and less steady (R = 0.17-0.5 over three noise seeds). Designs that did not
    work: open-loop noisy expert actions (peg_insertion, pulling_door_open: R = 0); gripper
    flips or one-step gripper openings alone (R = 0 on two of three noise seeds: the freed hand
    runs ahead towards the goal pose while the panel lags, so the slipped candidate often looked
    nearer v*; a gripper closed in v* also made early closing look good); full-speed backward
    moves (R = 0: the final-frame MSE does not fall monotonically along the reach). Measured
    here (three noise seeds): S_base = 0 each time, S_opt = 5/6, 4/6, 5/6; about 2 minutes on
    a loaded 2-core machine."""
    from tacbench.envs import make

    task, opts = "sliding_door_open", {"camera_size": (48, 48), "terminate_on_success": True}
    env, goal_env = make(task, sensor="none", **opts), make(task, sensor="none", **opts)
    proposal_twin = make(task, sensor="none", observe_rgb=False, **opts)
    predictor_twin = make(task, sensor="none", observe_rgb=False, **opts)
    horizon, m = 10, 4
    runner = SlippingExpert(env, proposal_twin, horizon, p_slip=0.05, seed=0)
    predict = reachability.SimulatorPredictor(twin=predictor_twin)
    episodes = reachability.reachability_episodes(env, goal_env, runner, predict, [(0, e) for e in range(6)], m,
                                                  horizon, env.unwrapped.max_episode_steps)
    stats = reachability.gain_stats(episodes, seeds=1)
    print(f"reachability {task}: S_base {stats['s_base']['mean']:.3f}, S_opt {stats['s_opt']['mean']:.3f}, "
          f"R {stats['reachability_gain']:+.3f}")
    assert stats["skipped_no_goal"] == 0
    assert stats["s_base"]["mean"] <= 0.5, episodes  # the base policy is imperfect
    assert stats["reachability_gain"] >= 1 / 3, episodes
    assert stats["reachability_gain"] == pytest.approx(stats["s_opt"]["mean"] - stats["s_base"]["mean"])


def test_simulator_predictor_on_a_twin_env_gives_the_same_frames():
    """The render-free twin gives the same final frames as stepping the controlled env itself,
    and leaves the controlled env untouched."""
    from tacbench.envs import make

    task, opts = "sliding_door_open", {"camera_size": (32, 32)}
    env = make(task, sensor="none", **opts)
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(env.unwrapped.expert_action())
    rng = np.random.default_rng(0)
    candidates = rng.uniform(-1, 1, size=(3, 4, 7)).astype(np.float32)
    before = env.unwrapped.get_state()
    direct = reachability.SimulatorPredictor()(env, obs, candidates)
    twin = make(task, sensor="none", observe_rgb=False, **opts)
    on_twin = reachability.SimulatorPredictor(twin=twin)(env, obs, candidates)
    assert on_twin.shape == direct.shape == (3, 32, 32, 3)
    np.testing.assert_array_equal(on_twin, direct)
    assert not np.array_equal(direct[0], direct[1])  # the candidates lead to different frames
    after = env.unwrapped.get_state()
    np.testing.assert_array_equal(after["physics"], before["physics"])
    assert after["task"] == before["task"] and after["elapsed"] == before["elapsed"]
    with pytest.raises(ValueError, match="camera size"):
        reachability.SimulatorPredictor(twin=make(task, sensor="none", observe_rgb=False, camera_size=(16, 16)))(
            env, obs, candidates)


def test_goal_image_is_the_frame_at_held_success_by_default():
    """v* defaults to the expert's frame at held success, not its last frame after release."""
    from tacbench.envs import make

    env = make("sliding_door_open", sensor="none", camera_size=(32, 32))
    frames, success, held = rollout.expert_rollout_held(env, 3)
    assert success and held is not None and held < len(frames) - 1  # the expert goes on to let go
    held_img = reachability.expert_goal_image(env, 3)
    final_img = reachability.expert_goal_image(env, 3, "final")
    np.testing.assert_array_equal(held_img, frames[held]["rgb"])
    np.testing.assert_array_equal(final_img, frames[-1]["rgb"])
    assert np.abs(held_img.astype(int) - final_img.astype(int)).max() > 0  # the hand has moved away
    with pytest.raises(ValueError, match="goal frame"):
        reachability.expert_goal_image(env, 3, "last")
