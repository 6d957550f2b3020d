"""The Panda's mesh visuals (``robot_visual="mesh"``, :mod:`tacbench.sim.visual`): visual only
(same masses, inertias and trajectory as the primitive robot), placed on our DH link frames as in
the mesh package's own model, inside our collision envelope, and a clear error without the
package."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import tacbench
from tacbench.envs import make_config
from tacbench.sim import SimConfig, World, new_scene, visual
from tacbench.sim.panda import JOINT_LIMITS, PandaConfig

needs_meshes = pytest.mark.skipif(not visual.mesh_available(), reason="pip install 'tacbench[visual]'")
G = mujoco.mjtGeom


def _postures(n: int = 3, seed: int = 0) -> list[np.ndarray]:
    lo, hi = np.array(JOINT_LIMITS).T
    home = np.asarray(PandaConfig().home_qpos)
    return [home, *np.random.default_rng(seed).uniform(lo, hi, (n, 7))]


def _world(robot_visual: str) -> World:
    cfg = SimConfig(robot_visual=robot_visual)
    spec, names = new_scene(cfg)
    return World(spec, names, cfg)


def _quat_mat(q) -> np.ndarray:
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(q, dtype=float))
    return r.reshape(3, 3)


def _mesh_world_verts(m, d, g, verts=None) -> np.ndarray:
    """World coordinates of mesh geom ``g``'s vertices as compiled, or of ``verts`` given in the
    mesh file's frame (MuJoCo moved the file's vertices to the mesh's inertial frame, by
    ``mesh_pos``/``mesh_quat``, and offset the geom to match)."""
    mid = m.geom_dataid[g]
    if verts is None:
        a, n = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        local = m.mesh_vert[a:a + n]
    else:
        local = (np.asarray(verts) - m.mesh_pos[mid]) @ _quat_mat(m.mesh_quat[mid])
    return d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T


def _signed_distance(m, d, g, p) -> np.ndarray:
    """Signed distance [m] of world points ``p`` to capsule, box or cylinder geom ``g``."""
    x = (p - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
    s, t = m.geom_size[g], m.geom_type[g]
    if t == G.mjGEOM_CAPSULE:
        z = np.clip(x[:, 2], -s[1], s[1])
        return np.linalg.norm(x - np.stack([0 * z, 0 * z, z], axis=1), axis=1) - s[0]
    if t == G.mjGEOM_BOX:
        q = np.abs(x) - s[:3]
    elif t == G.mjGEOM_CYLINDER:
        q = np.stack([np.linalg.norm(x[:, :2], axis=1) - s[0], np.abs(x[:, 2]) - s[1]], axis=1)
    else:
        raise AssertionError(f"unexpected collision geom type {t}")
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def test_robot_visual_option_and_default():
    assert SimConfig().robot_visual == "primitive"
    assert make_config(robot_visual="primitive").sim.robot_visual == "primitive"
    with pytest.raises(ValueError, match="robot_visual must be one of"):
        SimConfig(robot_visual="cad")
    with pytest.raises(ValueError, match="robot_visual must be one of"):
        tacbench.make("stack_cube", robot_visual="Mesh")


def test_mesh_without_the_package_names_the_pip_command(monkeypatch):
    import dataclasses

    missing = dataclasses.replace(visual.FRANKA, package="gymnasium_robotics_not_installed")
    monkeypatch.setattr(visual, "FRANKA", missing)
    assert not visual.mesh_available()
    cfg = make_config(robot_visual="mesh")  # a config is fine: it fails at build
    with pytest.raises(ImportError, match=r"pip install 'tacbench\[visual\]'.*gymnasium-robotics==1\.4\.2"):
        new_scene(cfg.sim)
    with pytest.raises(ImportError, match="robot_visual='primitive'"):
        tacbench.make("stack_cube", robot_visual="mesh")


@needs_meshes
def test_mesh_visuals_change_no_physics():
    """Same body masses, inertias and inertial frames; the mesh geoms never collide and weigh
    nothing; a seeded expert trajectory is bit-identical."""
    prim, mesh = _world("primitive").model, _world("mesh").model
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "dof_armature", "jnt_range"):
        assert np.array_equal(getattr(prim, field), getattr(mesh, field)), field
    assert mesh.ngeom == prim.ngeom + len(visual.MESH_NAMES) and mesh.nmesh == len(visual.MESH_NAMES)
    for name in visual.MESH_NAMES:
        g = mesh.geom(f"panda_{name}_visual")
        assert g.contype[0] == 0 and g.conaffinity[0] == 0 and g.group[0] == visual.VISUAL_GROUP
    # Collision geoms keep their contact settings; the arm's and palm's move out of the camera.
    coll = [i for i in range(mesh.ngeom) if mesh.geom_type[i] != G.mjGEOM_MESH or mesh.geom_contype[i]]
    assert np.array_equal(mesh.geom_contype[coll], prim.geom_contype) and np.array_equal(
        mesh.geom_conaffinity[coll], prim.geom_conaffinity)
    assert (mesh.geom_group[coll] == visual.COLLISION_GROUP).sum() == 16  # 2 base, 12 link capsules, palm, flange

    traj = {}
    for vis in ("primitive", "mesh"):
        env = tacbench.make("stack_cube", sensor="none", robot_visual=vis, observe_rgb=False)
        env.reset(seed=7)
        for _ in range(50):
            env.step(env.unwrapped.expert_action())
        traj[vis] = (env.unwrapped.world.data.qpos.copy(), env.unwrapped.world.data.qvel.copy())
        env.close()
    assert np.array_equal(traj["primitive"][0], traj["mesh"][0])
    assert np.array_equal(traj["primitive"][1], traj["mesh"][1])


@needs_meshes
def test_meshes_sit_on_our_link_frames():
    """Each mesh, as compiled, is its file's vertices in our body frame (forward kinematics of
    our DH chain) with no offset, at several postures."""
    w = _world("mesh")
    m, d = w.model, w.data
    for q in _postures():
        d.qpos[w.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        for name in visual.MESH_NAMES:
            g = m.geom(f"panda_{name}_visual").id
            b = m.geom_bodyid[g]
            assert m.body(b).name == ("panda_hand" if name == "hand" else f"panda_{name}")
            verts = visual.load_mesh(name, visual.CLUSTER_CELL)[0]
            expect = d.xpos[b] + verts @ d.xmat[b].reshape(3, 3).T
            np.testing.assert_allclose(_mesh_world_verts(m, d, g), expect, rtol=0, atol=1e-6)  # float32 mesh


@needs_meshes
def test_meshes_match_the_packages_own_franka_model():
    """The package's MJCF (``chain.xml``: link offsets, its 90/45 degree zero shifts of joints
    6/7) places every full mesh where we do, vertex for vertex, within 0.5 mm (its rotations are
    written as 1.57 rad, not pi/2), at the corresponding joint angles of several postures."""
    root = visual.mesh_root().parents[1]
    xml = (f'<mujoco><include file="{root / "assets.xml"}"/><compiler meshdir="{root / "meshes"}"/>'
           f'<worldbody><include file="{root / "chain.xml"}"/></worldbody></mujoco>')
    theirs_m = mujoco.MjSpec.from_string(xml).compile()
    theirs_d = mujoco.MjData(theirs_m)
    zero_shift = np.array([0, 0, 0, 0, 0, np.pi / 2, np.pi / 4])
    w = _world("mesh")
    m, d = w.model, w.data
    worst = 0.0
    for q in _postures(seed=1):
        d.qpos[w.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        theirs_d.qpos[:7] = q - zero_shift
        mujoco.mj_kinematics(theirs_m, theirs_d)
        for name in visual.MESH_NAMES:
            verts = visual.load_mesh(name, None)[0]
            b = m.body("panda_hand" if name == "hand" else f"panda_{name}").id
            ours = d.xpos[b] + verts @ d.xmat[b].reshape(3, 3).T
            g = next(i for i in range(theirs_m.ngeom) if theirs_m.geom_type[i] == G.mjGEOM_MESH
                     and theirs_m.mesh(theirs_m.geom_dataid[i]).name == f"{name}_viz")
            err = np.linalg.norm(ours - _mesh_world_verts(theirs_m, theirs_d, g, verts), axis=1).max()
            assert err < 5e-4, (name, q, err)
            worst = max(worst, err)
    assert worst > 0  # the comparison is not vacuous (the 1.57 rad rounding shows)


# 95th percentile [m] of how far a link's (simplified) mesh vertices lie outside the union of the
# arm's and hand's collision geoms; measured 4.7, 0.9, 0.9, 0.6, 1.0, 3.0, 1.9, 2.8, 1.6 cm at the
# home posture (the base's cable socket, the wrist's and hand's shells stick out of the capsules).
ENVELOPE_P95 = {"link0": 0.055, "link5": 0.04, "link6": 0.03, "link7": 0.035, "hand": 0.025}
ENVELOPE_P95_DEFAULT = 0.02


def _outside(m, d, coll, g, turn=None) -> float:
    v = _mesh_world_verts(m, d, g)
    if turn is not None:  # turn the mesh about its body's origin, in the body frame
        b = m.geom_bodyid[g]
        rb = d.xmat[b].reshape(3, 3)
        v = d.xpos[b] + ((v - d.xpos[b]) @ rb) @ turn.T @ rb.T
    dist = np.min([_signed_distance(m, d, c, v) for c in coll], axis=0)
    return float(np.percentile(dist, 95))


@needs_meshes
def test_meshes_fill_our_collision_envelope():
    """What the camera sees is where the robot collides: at several postures, 95% of each mesh's
    vertices lie within a few centimetres of our collision capsules and boxes; a mesh turned by
    90 degrees about its link's x axis fails that for most links."""
    w = _world("mesh")
    m, d = w.model, w.data
    coll = [g for g in range(m.ngeom) if m.geom_group[g] == visual.COLLISION_GROUP]
    meshes = {n: m.geom(f"panda_{n}_visual").id for n in visual.MESH_NAMES}
    for q in _postures():
        d.qpos[w.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        for name, g in meshes.items():
            p95 = _outside(m, d, coll, g)
            assert p95 < ENVELOPE_P95.get(name, ENVELOPE_P95_DEFAULT), (name, q, p95)
    turn = _quat_mat([np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0])
    limit = {n: ENVELOPE_P95.get(n, ENVELOPE_P95_DEFAULT) for n in meshes}
    failed = [n for n, g in meshes.items() if _outside(m, d, coll, g, turn) >= limit[n]]
    assert len(failed) >= 7, failed


@needs_meshes
def test_mesh_camera_image():
    """The mesh robot renders (a different image from the primitive robot's, same scene)."""
    imgs = {}
    for vis in ("primitive", "mesh"):
        env = tacbench.make("stack_cube", sensor="none", robot_visual=vis)
        obs, _ = env.reset(seed=0)
        imgs[vis] = obs["rgb"].astype(int)
        env.close()
    diff = np.abs(imgs["mesh"] - imgs["primitive"]).max(axis=2) > 30
    assert 0.005 < diff.mean() < 0.3  # the robot changed, not the whole scene


def test_stl_reader_and_clustering(tmp_path):
    """Binary STL corners merge into shared vertices; clustering merges close vertices and drops
    the triangles that collapse."""
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 0], [0, 1, 0]],
                    [[0, 0, 0], [0.001, 0, 0], [0, 0.001, 0.001]]], dtype="<f4")
    rec = np.zeros(len(tri), np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["v"] = tri
    path = tmp_path / "t.stl"
    path.write_bytes(b"\0" * 80 + np.uint32(len(tri)).tobytes() + rec.tobytes())
    vert, face = visual.read_stl(path)
    assert vert.shape == (6, 3) and face.shape == (3, 3)
    np.testing.assert_array_equal(vert[face], tri.astype(np.float64))
    v2, f2 = visual.cluster(vert, face, 0.1)
    assert f2.shape == (2, 3) and v2.shape == (4, 3)
    with pytest.raises(ValueError, match="not a binary STL"):
        (tmp_path / "bad.stl").write_bytes(b"solid ascii\n")
        visual.read_stl(tmp_path / "bad.stl")
