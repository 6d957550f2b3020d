"""Object search: the object is hidden from the camera, found by touch, grasped and lifted."""

import numpy as np
from taskutil import run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import yaw_quat
from tacbench.tasks.base import set_free_body


def object_pos(env):
    return env.task.privileged_state(env.world)["object_pos"]


def place_object(env, x, y):
    """Stand the cylinder at (x, y) on the table."""
    w = env.world
    set_free_body(w, w.model.joint("search_object_joint").id, [x, y, env.task.HEIGHT / 2], yaw_quat(0.0))
    w.forward()


def test_expert_finds_grasps_lifts_and_reward_rises():
    env = tacbench.make("object_search", observe_rgb=False, terminate_on_success=True)
    run = run_expert(env, seed=0)
    info, rewards, deepest = run.info, run.rewards, run.deepest
    assert info["success"] and not info["sim_unstable"], info
    assert info["lift_height"] >= 0.05 and info["grasped"]
    assert rewards[-1] == 6.0
    # The sweep passes beside the object before touching it, so the distance term is not
    # monotone; seed 0 measures 0.92 (0.65-0.98 over seeds 0-49).
    assert spearman_with_time(rewards) > 0.8
    # Sampled at the control rate: rigid parts < 0.5 mm, the compliant pads < 3 mm.
    assert deepest[0] < 5e-4
    assert deepest[1] < 3e-3


def test_reset_distribution_in_documented_ranges():
    env = tacbench.make("object_search", observe_rgb=False)
    t = env.task
    for seed in range(10):
        env.reset(seed=seed)
        x, y, z = object_pos(env)
        assert t.X_RANGE[0] <= x <= t.X_RANGE[1] and t.Y_RANGE[0] <= y <= t.Y_RANGE[1]
        assert abs(z - t.HEIGHT / 2) < 1e-9
        tcp, _ = env.world.ee_pose()
        lo = np.array([t.START_X[0], t.START_Y[0], t.START_Z[0]]) - 1e-4
        hi = np.array([t.START_X[1], t.START_Y[1], t.START_Z[1]]) + 1e-4
        assert np.all(lo <= tcp) and np.all(tcp <= hi)
        m = t.evaluate(env.world)
        assert not m["success"] and not m["grasped"] and not m["touching"]


def test_camera_cannot_see_the_object():
    """The rendered workspace image does not change when the object moves anywhere in the
    search area (at reset and mid-search with the hand down behind the screen); it does change
    when the object stands in front of the screen, so the render does show the object."""
    env = tacbench.make("object_search", observe_rgb=False)
    env.reset(seed=0)
    w, t = env.world, env.task

    def image_with_object_at(x, y):
        place_object(env, x, y)
        return w.render().astype(int)

    for _ in range(2):
        ref = w.render().astype(int)
        for xy in ((0.40, -0.10), (0.60, 0.10), (0.40, 0.10), (0.60, -0.10), (0.50, 0.0)):
            assert np.abs(image_with_object_at(*xy) - ref).max() == 0
        assert (np.abs(image_with_object_at(0.80, 0.0) - ref).sum(-1) > 30).sum() > 50
        # Second round: mid-search, the fingers down among the search area.
        env.reset(seed=0)
        for _ in range(100):
            if t.expert_phase == "sweep" and t.get_state()["sweep_s"] >= 0.1:
                break
            env.step(env.expert_action())
        assert t.expert_phase == "sweep" and w.ee_pose()[0][2] < 0.05


def test_expert_acts_on_touch_not_on_the_object_pose():
    """Until the hand first feels the object, the expert's actions are the same wherever the
    object is; moved elsewhere in the area, the object is still found and lifted."""
    a = tacbench.make("object_search", observe_rgb=False, terminate_on_success=True)
    b = tacbench.make("object_search", observe_rgb=False, terminate_on_success=True)
    a.reset(seed=0)
    b.reset(seed=0)
    place_object(b, 0.45, 0.085)  # on the last pass
    steps = 0
    for step in range(a.max_episode_steps):
        steps = step
        act_a, act_b = a.expert_action(), b.expert_action()
        if a.task.expert_phase == "touch":  # a has just felt its object
            break
        np.testing.assert_array_equal(act_a, act_b)
        a.step(act_a)
        b.step(act_b)
    assert steps > 50 and b.task.expert_phase == "sweep"
    b.step(act_b)
    info = {}
    for _ in range(b.max_episode_steps - steps - 1):
        _, _, term, trunc, info = b.step(b.expert_action())
        if term or trunc:
            break
    assert info["success"]


def test_grasping_without_touch_fails():
    """What a policy without touch can do: grasp where the object is most likely (the centre of
    the area) without searching. Over 10 seeds the cylinder is almost never there."""
    env = tacbench.make("object_search", observe_rgb=False)
    t = env.task

    def grasp_at(seed, where):
        env.reset(seed=seed)
        state = t.get_state()  # the expert told to grasp at `where`, as if it had felt it there
        state.update(phase=t.EXPERT_PHASES.index("over"), counter=0, estimate=np.asarray(where(), dtype=float))
        t.set_state(env.world, state)
        info = {}
        for _ in range(80):
            _, _, _, _, info = env.step(env.expert_action())
            if t.expert_phase in ("retreat", "hold"):
                break
        for _ in range(12):  # let a lifted grasp hold its 0.5 s
            _, _, _, _, info = env.step(env.expert_action())
        return info["success"]

    centre = (np.mean(t.X_RANGE), np.mean(t.Y_RANGE))
    wins = sum(grasp_at(seed, lambda: centre) for seed in range(10))
    assert wins <= 2, f"a blind grasp at the area centre succeeded on {wins}/10 seeds"
    # Control: the same grasp at the true position (what touch finds) succeeds.
    assert grasp_at(0, lambda: object_pos(env)[:2])


def test_tactile_pads_feel_the_grasp():
    env = tacbench.make("object_search", sensor="flexitac", observe_rgb=False, terminate_on_success=True)
    env.reset(seed=0)
    forces = []
    for _ in range(env.max_episode_steps):
        _, _, term, trunc, info = env.step(env.expert_action())
        forces.append(env.tactile_raw()["normal_force"].min())
        if term or trunc:
            break
    assert info["success"]
    assert forces[0] == 0.0 and forces[-1] > 5.0

