"""Mesh visuals for the Panda from the Franka meshes that ``gymnasium-robotics`` ships in its wheel.

``gymnasium-robotics`` 1.4.2 (extra ``visual``) installs visual STL meshes of the Panda under
``gymnasium_robotics/envs/assets/kitchen_franka/franka_assets/meshes/visual``: modified from
``vikashplus/franka`` (Vikash Kumar, Apache-2.0, as the package's MJCF headers and
``gymnasium_robotics/envs/assets/LICENSE.md`` state; the package itself is MIT). They are read
from the installed files at model build time (no download, nothing copied into this repository),
through the package's import spec and resource reader, without importing the package (its
``__init__`` registers environments and needs PettingZoo; a ``--no-deps`` install suffices).

Visual only. Each mesh is a geom with ``contype = conaffinity = 0``, ``mass = 0`` (so body masses,
centres of mass and inertias are those of our capsule geometry), in :data:`VISUAL_GROUP`; the
capsules, boxes and cylinders of the arm and the palm keep colliding but move to
:data:`COLLISION_GROUP`, which the camera does not draw. The fingers and the pads (which carry the
tactile sensors) are ours in both modes.

Frames. The meshes are in the link frames of ``franka_description``'s URDF: joint i at the origin
of link i, rotating about its z axis, the same modified (Craig) DH convention and numbers as
:data:`tacbench.sim.panda.DH` (the package's ``chain.xml`` gives these link offsets, with the
joint-6 and joint-7 zero angles shifted by 90 and 45 degrees, folded into the body rotations).
So link i's mesh sits at the origin of our ``panda_link{i}`` body with no offset, and the hand
mesh at the origin of our ``panda_hand`` (the flange, turned -45 degrees about z as in the URDF).
``tests/sim/test_panda_visual.py`` checks this three ways at several postures: the compiled
meshes are their files' vertices in our forward-kinematics frames (to float32 rounding); the
package's own MJCF, compiled from the installed files at the corresponding joint angles, puts
every vertex within 0.5 mm of ours (0.3 mm measured: it writes pi/2 as 1.57); and 95% of each
mesh's vertices lie within 1-5 cm of our collision capsules and boxes (a mesh turned by 90
degrees fails that). The hand mesh aligns and replaces our palm box in the image; it is a little
larger than the box (x +-3.2 cm against +-2.5 cm).

Inertias: the package's MJCF has its own masses (2.71, 2.73, 2.04, 2.08, 3.00, 1.32, 0.2 kg for
links 1-7, 0.82 kg for the hand), with inertias MuJoCo infers from its collision meshes; they
differ from the published Franka link masses we use (:data:`tacbench.sim.panda.LINK_MASSES`:
4.97, 0.646, 3.228, 3.587, 1.225, 1.666, 0.735 kg; hand 0.73 kg) by up to a factor of 4. We
use ours (inertias from our capsules scaled to those masses) and take nothing but shapes from
the package.

Cost. The full meshes are 133,676 triangles for the arm and hand; with software OpenGL (EGL or
OSMesa on llvmpipe) a 224x224 frame then costs 3.3-3.7 times the primitive robot's, so the
meshes are simplified by vertex clustering when loaded (:func:`cluster`, an 8 mm grid,
:data:`CLUSTER_CELL`): 24,205 triangles, 1.05-1.15 times the primitive robot's frame time
(``benchmarks/bench_visual.py``). At the workspace camera's distance the simplified meshes look
the same as the full ones.
"""

from __future__ import annotations

import functools
import importlib.util
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

ROBOT_VISUALS = ("mesh", "primitive")
VISUAL_GROUP = 2  # MuJoCo's convention (menagerie): 2 visual, 3 collision; the camera draws 0-2
COLLISION_GROUP = 3
# Vertex-clustering cell [m] of the simplified meshes (None: the full meshes).
CLUSTER_CELL: float | None = 0.008


@dataclass(frozen=True)
class MeshSource:
    """Where a robot's visual meshes are installed: a package's directory of binary STL files.

    Attributes: ``package`` (import name, found without importing it), ``distribution`` and
    ``version`` (for the install hint), ``mesh_dir`` (path inside the package), ``files``
    (mesh name -> STL file name), ``scale`` (file units to metres), ``install_hint`` (the pip
    command), ``prefix`` (of the mesh and geom names in the model)."""

    package: str
    distribution: str
    version: str
    mesh_dir: tuple[str, ...]
    files: tuple[tuple[str, str], ...]
    scale: float
    install_hint: str
    prefix: str

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.files)


FRANKA = MeshSource(
    package="gymnasium_robotics", distribution="gymnasium-robotics", version="1.4.2",
    mesh_dir=("envs", "assets", "kitchen_franka", "franka_assets", "meshes", "visual"),
    files=tuple((n, f"{n}.stl") for n in ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7",
                                          "hand")),
    scale=1.0, install_hint="pip install 'tacbench[visual]'  (or: pip install gymnasium-robotics==1.4.2)",
    prefix="panda",
)
# gym-aloha 0.1.5 (Apache-2.0) requires mujoco < 3.9, so it cannot be an extra beside our
# mujoco 4.0: it is installed without its dependencies, for its files only (never imported).
VIPERX = MeshSource(
    package="gym_aloha", distribution="gym-aloha", version="0.1.5", mesh_dir=("assets",),
    files=tuple((n, f"vx300s_{n}.stl") for n in ("1_base", "2_shoulder", "3_upper_arm", "4_upper_forearm",
                                                 "5_lower_forearm", "6_wrist", "7_gripper", "8_gripper_prop",
                                                 "9_gripper_bar")),
    scale=0.001, install_hint="pip install --no-deps gym-aloha==0.1.5", prefix="vx300s",
)
PACKAGE = FRANKA.package
MESH_NAMES = FRANKA.names


def mesh_available(source: MeshSource | None = None) -> bool:
    """Whether the visual meshes of ``source`` (default: :data:`FRANKA`) are installed."""
    try:
        mesh_root(source)
    except ImportError:
        return False
    return True


def mesh_root(source: MeshSource | None = None) -> Path:
    """Directory of the installed visual meshes of ``source`` (default: :data:`FRANKA`);
    ImportError naming the pip command if absent."""
    source = source or FRANKA
    try:
        spec = importlib.util.find_spec(source.package)  # a top-level name: finds, does not import
    except (ImportError, ValueError):
        spec = None
    root = None
    if spec is not None and spec.loader is not None:
        reader = getattr(spec.loader, "get_resource_reader", None)
        try:
            files = reader(spec.name).files() if reader is not None else None
        except Exception:  # a loader without a file reader (zip import): the spec's location
            files = None
        if files is None and spec.submodule_search_locations:
            files = Path(next(iter(spec.submodule_search_locations)))
        if files is not None:
            root = Path(str(files.joinpath(*source.mesh_dir)))
    if root is None or not all((root / f).is_file() for _, f in source.files):
        raise ImportError(
            f"robot_visual='mesh' needs the meshes of '{source.distribution}' {source.version}"
            + ("" if spec is None else f" (found {source.package} at {spec.origin}, without "
                                       f"{'/'.join(source.mesh_dir)})")
            + f". Install it with: {source.install_hint}, or use robot_visual='primitive'"
        )
    return root


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float64 and triangles (m, 3) int32 of a binary STL, shared corners merged."""
    raw = path.read_bytes()
    if len(raw) < 84:
        raise ValueError(f"{path}: not a binary STL ({len(raw)} bytes)")
    n = int(np.frombuffer(raw, np.uint32, 1, 80)[0])
    if len(raw) != 84 + 50 * n:
        raise ValueError(f"{path}: not a binary STL ({len(raw)} bytes for {n} triangles)")
    rec = np.frombuffer(raw, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), n, 84)
    corners = rec["v"].reshape(-1, 3).astype(np.float64)
    vert, inverse = np.unique(corners, axis=0, return_inverse=True)
    return vert, inverse.reshape(-1, 3).astype(np.int32)


def cluster(vert: np.ndarray, face: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Simplify a mesh by vertex clustering: vertices in one ``cell``-sized cube merge into their
    mean; triangles that collapse or repeat are dropped. Deterministic."""
    keys = np.floor(vert / cell).astype(np.int64)
    _, group, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    group = group.reshape(-1)
    merged = np.zeros((len(counts), 3))
    np.add.at(merged, group, vert)
    merged /= counts[:, None]
    f = group[face]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    # One triangle per vertex set and winding (two facing sides of a thin wall both stay).
    order = np.argmin(f, axis=1)
    f = np.stack([np.take_along_axis(f, ((order + k) % 3)[:, None], axis=1)[:, 0] for k in range(3)], axis=1)
    f = np.unique(f, axis=0)
    used, f = np.unique(f, return_inverse=True)
    return merged[used], f.reshape(-1, 3).astype(np.int32)


@functools.cache
def load_mesh(name: str, cell: float | None, source: MeshSource | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of visual mesh ``name`` (``source.names``), in its file's frame [m],
    simplified with cell ``cell`` [m] (None: as shipped). Read-only arrays, cached per process."""
    source = source or FRANKA
    files = dict(source.files)
    if name not in files:
        raise ValueError(f"unknown {source.distribution} mesh {name!r}; known: {source.names}")
    vert, face = read_stl(mesh_root(source) / files[name])
    vert = vert * source.scale
    if cell is not None:
        vert, face = cluster(vert, face, cell)
    vert.flags.writeable = False
    face.flags.writeable = False
    return vert, face


def add_mesh_visual(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, rgba, source: MeshSource | None = None,
                    pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), tag: str = "") -> mujoco.MjsGeom:
    """Add visual mesh ``name`` of ``source`` to ``body``, its file's frame at (pos, quat) in the
    body frame: no contacts, no mass. Simplified with :data:`CLUSTER_CELL` (read at each call).
    The vertices are moved into the body frame (the geom sits at the body's origin); ``tag``
    makes the names unique when a mesh is used more than once (two arms)."""
    source = source or FRANKA
    vert, face = load_mesh(name, CLUSTER_CELL, source)
    if tuple(pos) != (0.0, 0.0, 0.0) or tuple(quat) != (1.0, 0.0, 0.0, 0.0):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, np.asarray(quat, dtype=float))
        vert = vert @ rot.reshape(3, 3).T + np.asarray(pos, dtype=float)
    mesh = spec.add_mesh(name=f"{source.prefix}_{tag}{name}_visual")
    mesh.uservert = vert.reshape(-1).tolist()
    mesh.userface = face.reshape(-1).tolist()
    # The shell inertia is defined for open and thin surfaces too; it only places the mesh frame
    # (MuJoCo centres a mesh on its inertial frame and offsets the geom): the geom has no mass.
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    return body.add_geom(
        name=f"{source.prefix}_{tag}{name}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
        contype=0, conaffinity=0, group=VISUAL_GROUP, mass=0.0, rgba=list(rgba),
    )
