"""The opt-in ``state`` observation: shape, dtype and space for every task, and that it shows what
a camera could see (a visible change moves it) but nothing that only touch can reveal (a change of
a hidden quantity leaves it exactly as it was); and the contract of every task's privileged state."""

import numpy as np
import pytest

import tacbench
from tacbench.sim.transforms import quat_mul, rotvec_to_quat, yaw_quat

TASKS = tacbench.list_tasks()
INSERTION = ("peg_insertion", "usb_insertion", "plug_insertion", "bulb_assembly")
DOORS = ("hinge_door_open", "pulling_door_open", "sliding_door_open")
# The held body of each in-hand task: its pose in the hand is hidden.
HELD_JOINT = {
    **{t: "plug_joint" for t in ("peg_insertion", "usb_insertion", "plug_insertion", "blind_insertion")},
    "bulb_assembly": "bulb_joint",
    "gears_assembly": "gear_joint",
    "screw_nut_bolt": "nut_joint",
    "test_tube_arrangement": "tube_joint",
}
SOCKET_BODY = {"bulb_assembly": "lamp_socket"}


def _make(task, **kw):
    return tacbench.make(task, obs_state=True, observe_rgb=False, sensor="none", render_mode=None, **kw)


def _state(env):
    """The env's ``state`` observation of the current world (visible state + TCP-relative)."""
    from tacbench.envs.env import _state_obs

    return _state_obs(env.task, env.world)


def _free(env, joint):
    """qpos address of ``joint``."""
    m = env.world.model
    return m.jnt_qposadr[m.joint(joint).id]


def _nudge_free(env, joint, dpos=(0.002, -0.0015, 0.001), rotvec=(0.04, -0.03, 0.02)):
    """Shift and turn a free body (for a held one: its in-hand offset and tilt)."""
    d = env.world.data
    adr = _free(env, joint)
    d.qpos[adr : adr + 3] += dpos
    d.qpos[adr + 3 : adr + 7] = quat_mul(d.qpos[adr + 3 : adr + 7].copy(), rotvec_to_quat(np.asarray(rotvec)))


def _move_mocap(env, body, dpos=(0.01, -0.01, 0.0), dyaw=0.0):
    m, d = env.world.model, env.world.data
    k = m.body(body).mocapid[0]
    d.mocap_pos[k] += dpos
    d.mocap_quat[k] = quat_mul(yaw_quat(dyaw), d.mocap_quat[k].copy())


def _set_task_state(env, **entries):
    """Change entries of the task's internal state (hidden episode parameters and the like)."""
    state = env.task.get_state()
    state.update(entries)
    env.task.set_state(env.world, state)


def _hidden(task, env):
    """Change only quantities a camera cannot see."""
    t, m = env.task, env.world.model
    if task in HELD_JOINT:
        _nudge_free(env, HELD_JOINT[task])
    if task == "blind_insertion":  # the hole itself, in the dark (and the plate centred on it)
        _move_mocap(env, "socket", dpos=(0.006, -0.004, 0.0))
    elif task == "ball_classification":  # swap the balls' classes and compliances
        classes = ["soft" if c == "hard" else "hard" for c in t.privileged_state(env.world)["ball_class"]]
        tcs = [t.SOFT_TC[1] if c == "soft" else t.HARD_TC[0] for c in classes]
        _set_task_state(env, props={"classes": classes, "timeconst": tcs})
    elif task == "object_search":  # the cylinder elsewhere behind the screen
        adr = _free(env, "search_object_joint")
        env.world.data.qpos[adr : adr + 2] = [0.58 if env.world.data.qpos[adr] < 0.5 else 0.42, 0.07]
    elif task in DOORS:  # friction and damping of the joint
        p = t.get_state()["params"]
        _set_task_state(env, params={**p, "frictionloss": 2 * p["frictionloss"], "damping": 0.5 * p["damping"]})
    elif task == "stack_cube":  # nothing is occluded: the masses (felt when lifting) are hidden
        m.body_mass[m.body("cube_pick").id] *= 2.0
        m.body_mass[m.body("cube_base").id] *= 0.5
    elif task == "bimanual_handover":  # the bar's mass, felt when lifting
        m.body_mass[m.body("bar").id] *= 2.0
    env.world.forward()


def _visible(task, env):
    """Move something a camera sees."""
    t, m, d = env.task, env.world.model, env.world.data
    if task in INSERTION:
        _move_mocap(env, SOCKET_BODY.get(task, "socket"))
    elif task == "blind_insertion":
        _set_task_state(env, prior=t.get_state()["prior"] + np.array([0.005, 0.0, 0.0]))
    elif task in DOORS:
        d.qpos[m.jnt_qposadr[m.joint("door_joint").id]] += 0.2 if t.JOINT_TYPE == "hinge" else 0.03
    elif task == "stack_cube":
        _nudge_free(env, "cube_base_joint", dpos=(0.01, 0.0, 0.0), rotvec=(0.0, 0.0, 0.2))
    elif task == "bimanual_handover":
        _nudge_free(env, "bar_joint", dpos=(0.01, 0.0, 0.0), rotvec=(0.0, 0.0, 0.2))
    elif task == "ball_classification":
        _nudge_free(env, "ball_a_joint", dpos=(0.01, 0.0, 0.0))
    elif task == "object_search":
        m.geom_pos[m.geom("search_screen").id] += [0.02, 0.0, 0.0]
    elif task == "gears_assembly":
        d.qpos[_free(env, "neighbour_hinge")] += 0.1
    elif task == "screw_nut_bolt":
        _move_mocap(env, "bolt", dyaw=0.3)
    elif task == "test_tube_arrangement":
        _move_mocap(env, "rack_target", dpos=(0.032, 0.0, 0.0))
    else:
        raise AssertionError(f"no visible perturbation for {task}")
    env.world.forward()


def _check(env, state):
    from tacbench.envs.env import state_layout

    assert state.shape == (sum(n for _, n in state_layout(env.task)),)
    assert state[: env.task.state_dim()].tolist() == np.asarray(env.task.visible_state(env.world), np.float32).tolist()
    assert state.dtype == np.float32
    assert np.all(np.isfinite(state))
    assert env.observation_space["state"].contains(state)


@pytest.mark.parametrize("task", TASKS)
def test_state_observation(task):
    env = _make(task)
    assert len(env.task.STATE_FIELDS) > 0
    assert all(isinstance(n, str) and size > 0 for n, size in env.task.STATE_FIELDS)
    obs, _ = env.reset(seed=0)
    _check(env, obs["state"])
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["state"], _state(env))
    for _ in range(4):
        obs, *_ = env.step(env.expert_action())
        _check(env, obs["state"])
    saved = env.get_state()
    other, _ = env.reset(seed=1)
    if task != "object_search":  # its visible scene is the same every episode
        assert not np.array_equal(obs["state"], other["state"])
    env.set_state(saved)  # the state follows the restored physics and task state
    np.testing.assert_array_equal(_state(env), obs["state"])
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_state_hides_what_only_touch_reveals(task):
    env = _make(task)
    env.reset(seed=5)
    before = _state(env)
    _hidden(task, env)
    np.testing.assert_array_equal(_state(env), before)
    _visible(task, env)
    assert not np.allclose(_state(env), before, atol=1e-4)
    env.close()


@pytest.mark.parametrize(("task", "turn"), [
    ("plug_insertion", lambda env: _move_mocap(env, "socket", dpos=(0, 0, 0), dyaw=np.pi)),
    ("stack_cube", lambda env: _nudge_free(env, "cube_pick_joint", dpos=(0, 0, 0), rotvec=(0, 0, np.pi / 2))),
    ("test_tube_arrangement", lambda env: _move_mocap(env, "rack", dpos=(0, 0, 0), dyaw=np.pi)),
    ("bimanual_handover", lambda env: _nudge_free(env, "bar_joint", dpos=(0, 0, 0), rotvec=(0, 0, np.pi))),
    ("gears_assembly", lambda env: env.world.data.qpos.__setitem__(_free(env, "neighbour_hinge"),
                                                                   env.task.neighbour_angle(env.world) + np.pi / 6)),
], ids=["plug_half_turn", "cube_quarter_turn", "rack_half_turn", "bar_half_turn", "neighbour_one_pitch"])
def test_state_ignores_symmetric_turns(task, turn):
    """A turn after which the thing looks the same leaves the state unchanged."""
    env = _make(task)
    env.reset(seed=2)
    before = _state(env)
    turn(env)
    env.world.forward()
    np.testing.assert_allclose(_state(env), before, atol=1e-5)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_no_state_by_default(task):
    env = tacbench.make(task, observe_rgb=False)
    obs, _ = env.reset(seed=0)
    assert "state" not in obs and "state" not in env.observation_space.spaces
    env.close()


@pytest.mark.parametrize("task", ["stack_cube", "peg_insertion", "ball_classification"])
def test_positions_relative_to_the_tcp_follow_the_hand(task):
    from tacbench.envs.env import state_layout

    env = _make(task)
    obs, _ = env.reset(seed=0)
    names = [n for n, _ in state_layout(env.task)]
    offsets = np.cumsum([0] + [k for _, k in state_layout(env.task)])
    tcp = obs["proprio"][14:17]
    rel = [n for n in names if n.endswith("_from_tcp")]
    assert rel and len(rel) == sum(1 for n, k in env.task.STATE_FIELDS if k == 3 and n.endswith("_pos"))
    for n in rel:
        i, j = names.index(n), names.index(n[: -len("_from_tcp")])
        np.testing.assert_allclose(obs["state"][offsets[i]:offsets[i] + 3],
                                   obs["state"][offsets[j]:offsets[j] + 3] - tcp, atol=1e-6)


@pytest.mark.parametrize("task", TASKS)
def test_privileged_state_contract(task):
    """Named floats and arrays, finite, copies (writing to them changes nothing), and restored
    with the env's state."""
    env = _make(task)
    env.reset(seed=3)
    truth = env.task.privileged_state(env.world)
    assert truth and all(isinstance(k, str) for k in truth)
    kept = {}
    for name, value in truth.items():
        assert isinstance(value, (float, np.ndarray)), (name, type(value))
        if isinstance(value, float) or value.dtype.kind == "f":
            assert np.all(np.isfinite(value)), name
        kept[name] = np.copy(value)
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            value += 1.0
    again = env.task.privileged_state(env.world)
    assert again.keys() == kept.keys() and all(np.array_equal(again[k], kept[k]) for k in kept)
    saved = env.get_state()
    for _ in range(3):
        env.step(env.expert_action())
    env.reset(seed=4)
    env.set_state(saved)
    restored = env.task.privileged_state(env.world)
    assert all(np.array_equal(restored[k], kept[k]) for k in kept)
    env.close()
