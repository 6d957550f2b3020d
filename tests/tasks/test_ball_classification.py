import numpy as np
import pytest
from taskutil import run_expert, spearman_with_time

import tacbench
from tacbench.tasks.ball_classification import CLASSES, combined_timeconst
from tacbench.tasks.base import pad_indentation


def force_classes(env, classes, timeconsts):
    """Give the balls these hidden classes and compliances (through the task's state)."""
    state = env.task.get_state()
    state["props"] = {"classes": list(classes), "timeconst": list(timeconsts)}
    env.task.set_state(env.world, state)


def ball_geoms(env):
    return [env.world.model.geom(f"ball_{k}_geom").id for k in "ab"]


def pad_ids(env):
    return [env.world.model.geom(g).id for g in env.world.names.pad_geoms]


def _squeeze_first_ball(env):
    """Run the expert until the end of ball A's squeeze; returns the last observation."""
    task = env.task
    obs = None
    for _ in range(120):
        obs, *_ = env.step(env.expert_action())
        if not np.isnan(task.expert_readings[0]):
            return obs
    raise AssertionError("the expert never finished squeezing ball A")


@pytest.fixture(scope="module")
def env():
    e = tacbench.make("ball_classification", observe_rgb=False)
    yield e
    e.close()


@pytest.mark.parametrize("seed, classes", [(0, ["hard", "hard"]), (1, ["soft", "hard"])])
def test_expert_succeeds_and_reward_rises(env, seed, classes):
    run = run_expert(env, seed=seed)
    info, rewards = run.info, run.rewards
    assert info["success"] and info["success_ever"]
    assert env.task.privileged_state(env.world)["ball_class"].tolist() == classes
    assert env.task.expert_decisions == classes
    assert spearman_with_time(rewards) > 0.8
    assert rewards[-1] == 10.0


def test_stable_and_penetration_bounded(env):
    """No instability; balls vs table and bins < 0.5 mm; balls vs pads < 3 mm, except while the
    fingers' impact rings down (the first 2 control steps of a squeeze: the fingers close at
    about 2 m/s, so a control step can end mid-rebound, for either class)."""
    task, m = env.task, env.world.model
    balls, pads = ball_geoms(env), pad_ids(env)
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(env.max_episode_steps):
            _, _, _, _, info = env.step(env.expert_action())
            assert not info["sim_unstable"]
            d = env.world.data
            assert np.isfinite(d.qpos).all()
            impact = task.expert_phase == "squeeze" and task.get_state()["counter"] <= 2
            for i in range(d.ncon):
                c = d.contact[i]
                pen = -c.dist
                for ball in balls:
                    if ball not in (c.geom1, c.geom2):
                        continue
                    other = c.geom2 if c.geom1 == ball else c.geom1
                    if other in pads:
                        if not impact:
                            assert pen < 0.003, (seed, pen)
                    elif m.geom(other).name == "table" or m.geom(other).name.startswith("bin"):
                        assert pen < 0.0005, (seed, m.geom(other).name, pen)
            if info["success"]:
                break


def test_reset_distribution_within_documented_ranges(env):
    task = env.task
    m = env.world.model
    pads = env.world.names.pad_geoms
    pad_tc = m.geom_solref[m.geom(pads[0]).id, 0]
    seen = set()
    for seed in range(10):
        env.reset(seed=seed)
        truth = task.privileged_state(env.world)
        xy = truth["ball_pos"][:, :2]
        for x, y in xy:
            assert task.X_RANGE[0] <= x <= task.X_RANGE[1] and task.Y_RANGE[0] <= y <= task.Y_RANGE[1]
        assert np.linalg.norm(xy[0] - xy[1]) >= task.MIN_SEPARATION
        soft_bin, hard_bin = truth["soft_bin_pos"], truth["hard_bin_pos"]
        assert abs(abs(soft_bin[1]) - task.BIN_Y) < 1e-12 and soft_bin[1] == -hard_bin[1]
        assert task.BIN_X_RANGE[0] <= soft_bin[0] <= task.BIN_X_RANGE[1] and soft_bin[0] == hard_bin[0]
        for k, (cls, tc) in enumerate(zip(truth["ball_class"], truth["ball_timeconst"])):
            seen.add(str(cls))
            lo, hi = task.SOFT_TC if cls == "soft" else task.HARD_TC
            assert lo <= tc <= hi
            for pad in pads:  # the pad-ball contacts carry the episode's compliance
                pair = m.pair(f"{pad}_ball_{'ab'[k]}").id
                assert m.pair_solref[pair][0] == pytest.approx(combined_timeconst(pad_tc, tc))
    assert seen == set(CLASSES)


def test_same_grip_indents_soft_balls_deeper():
    """The physics claim, on the tactile observations themselves: under the same squeeze, a soft
    ball is indented far deeper than a hard one; on the FlexiTac the same grip force spreads over
    more taxels, so the peak taxel reading drops."""
    env = tacbench.make("ball_classification", sensor="flexitac", observe_rgb=False)
    task = env.task
    out = {}
    for cls, tc in (("hard", task.HARD_TC[1]), ("soft", task.SOFT_TC[0])):
        obs, _ = env.reset(seed=0)
        ref = obs["tactile_left"].copy()
        force_classes(env, [cls, cls], [tc, tc])
        obs = _squeeze_first_ball(env)
        depth = env.tactile_raw()["depth"]
        delta = obs["tactile_left"] - ref
        out[cls] = (task.expert_readings[0], depth.max(), float(delta.max()), int((delta > 0.05).sum()))
        assert task.expert_decisions[0] == cls
    (hr, hd, hp, ha), (sr, sd, sp, sa) = out["hard"], out["soft"]
    reference = task.privileged_state(env.world)["reference_indentation"]
    assert hr < 1.2 * reference and sr > 1.6 * reference
    assert hd == pytest.approx(hr, rel=0.02) and sd == pytest.approx(sr, rel=0.02)
    assert hp > 1.2 * sp and sa >= ha, (hp, sp, ha, sa)
    env.close()


def test_decision_follows_touch_not_the_label(env):
    """Labels that contradict the physics: the expert sorts by what it feels (and fails)."""
    env.reset(seed=1)
    task = env.task
    force_classes(env, ["soft", "soft"], [task.HARD_TC[0]] * 2)  # physics: both hard; labels: both soft
    info = {}
    for _ in range(env.max_episode_steps):
        _, _, _, trunc, info = env.step(env.expert_action())
        if trunc:
            break
    assert task.expert_decisions == ["hard", "hard"]
    assert not info["success_ever"]


def test_wrong_bin_fails(env, monkeypatch):
    """Sorting into the other bin never counts as success."""
    swap = {"soft": "hard", "hard": "soft"}
    original = type(env.task).classify_reading
    monkeypatch.setattr(env.task, "classify_reading", lambda r: swap[original(env.task, r)])
    info = run_expert(env, seed=1).info
    assert env.task.expert_decisions == ["hard", "soft"]
    assert not info["success_ever"] and info["n_sorted"] == 0


def test_doing_nothing_fails():
    env = tacbench.make("ball_classification", observe_rgb=False, max_episode_steps=30)
    env.reset(seed=0)
    for _ in range(30):
        _, _, _, trunc, info = env.step(np.zeros(7))
    assert trunc and not info["success_ever"]


def test_camera_cannot_tell_the_classes():
    """Same episode, classes swapped: the workspace images agree to within render noise."""
    env = tacbench.make("ball_classification", observe_rgb=True)
    task = env.task
    imgs = []
    for classes in (["soft", "hard"], ["hard", "soft"]):
        env.reset(seed=1)
        tcs = [task.SOFT_TC[1] if c == "soft" else task.HARD_TC[0] for c in classes]
        force_classes(env, classes, tcs)
        for _ in range(5):
            obs, *_ = env.step(np.zeros(7))
        imgs.append(obs["rgb"].astype(int))
    assert np.abs(imgs[0] - imgs[1]).max() <= 2
    env.close()


def test_set_state_restores_hidden_properties(env):
    env.reset(seed=1)
    state = env.get_state()
    solref = env.world.model.pair_solref.copy()
    env.reset(seed=0)
    assert not np.array_equal(env.world.model.pair_solref, solref)
    env.set_state(state)
    np.testing.assert_array_equal(env.world.model.pair_solref, solref)


def test_pad_indentation_reads_the_depth_map_peak():
    env = tacbench.make("ball_classification", sensor="gelsight_mini", observe_rgb=False)
    env.reset(seed=1)
    _squeeze_first_ball(env)
    reading = pad_indentation(env.world, pad_ids(env), ball_geoms(env)[0])
    depth = env.tactile_raw()["depth"]
    np.testing.assert_allclose(depth.max(axis=(1, 2)), reading, rtol=1e-3)
    env.close()

