"""The task contract and the helpers that tasks and their experts share.

A task adds its objects to the scene spec, samples its reset distribution from the episode's
random generator, evaluates its success predicate and dense reward from the true state, and
provides a privileged expert that acts through the normal action space.
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from tacbench.sim import World
from tacbench.sim.transforms import quat_conj, quat_mul, quat_to_rotvec, yaw_quat

# The gripper pointing straight down with zero yaw (hand frame = Rx(pi) in the world).
DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])


class Task:
    """Base class of all tasks. Subclasses document, in their class docstring: the task, the
    reset distribution, the success condition, the expert, and the touch phase.

    Subclasses also document their dense reward: each term, its range per control step and
    what it measures, as :meth:`dense_reward` computes it.

    Class attributes:
        name: registry name (snake_case); the Gymnasium id is ``TacBench/<CamelName>-v0``.
        platform: the robot platform the task runs on (``tacbench.sim.PLATFORMS``): ``"panda"``
            (default; the 14 tasks of the paper) or ``"aloha"`` (two arms).
        max_episode_steps: episode length in control steps.
        success_hold_s: how long [s] the success predicate must hold to count as success.
        REWARD_RANGE: (low, high), the bounds of :meth:`dense_reward` per control step. The
            base class's default, (-inf, inf), promises nothing; every registered task
            declares its own finite range, ``high`` being the reward it pays while the success
            predicate holds (at that instant, before the hold time has passed), which no other
            state reaches (tests/tasks/test_reward_audit.py).
        rl_tuned: whether the dense reward is shaped for reinforcement learning, so that
            ``list_tasks(rl_tuned=True)`` lists the task (default False). The paper says only
            that "a subset of tasks have tuned RL reward shaping" and names none, so the mark
            follows the reward audit (``benchmarks/reward_audit.py``; evaluation seed 0's first
            episodes): a task is marked when its reward is well-formed, i.e. bounded with
            success paying the most (all tasks), no farming attempt (the expert stopped at a
            partial state, then holding still) out-earns the expert's successful episode (all
            tasks), it is monotone in the expert's progress (its mean over a phase of the
            expert's episode never falls by more than 5 % of ``REWARD_RANGE[1]`` from one phase
            to the next before success) and doing nothing does not pay (the zero action earns
            less than 10 % of ``max_episode_steps * REWARD_RANGE[1]``). All fourteen tasks
            of the paper are marked (the insertion family, peg, plug, USB, blind and bulb,
            since its reward stopped paying a dropped connector: see
            :class:`~tacbench.tasks._insertion.InsertionTask`), and so is the ALOHA handover.
    """

    name: ClassVar[str] = ""
    platform: ClassVar[str] = "panda"
    max_episode_steps: ClassVar[int] = 200
    success_hold_s: ClassVar[float] = 0.5
    REWARD_RANGE: ClassVar[tuple[float, float]] = (-np.inf, np.inf)
    rl_tuned: ClassVar[bool] = False
    # Named phases of the privileged expert, in order (see expert_phase, _advance, _goto).
    EXPERT_PHASES: ClassVar[tuple[str, ...]] = ()
    _phase: int = 0
    _counter: int = 0  # steps spent in the current phase, for phases that wait or time out

    # --- scene ------------------------------------------------------------------------------
    def build(self, spec: mujoco.MjSpec) -> None:
        """Add the task's bodies, geoms and joints to ``spec`` (before compilation)."""
        raise NotImplementedError

    def bind(self, world: World) -> None:
        """Resolve ids of the task's elements in the compiled ``world.model``."""
        raise NotImplementedError

    # --- episode ----------------------------------------------------------------------------
    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        """Sample the reset distribution (the robot has just been placed at home)."""
        raise NotImplementedError

    def evaluate(self, world: World) -> dict[str, Any]:
        """Metrics of the current state; must contain ``success`` (bool, this instant)."""
        raise NotImplementedError

    def dense_reward(self, world: World, metrics: dict[str, Any]) -> float:
        """The reward of this control step, from the true state in ``world`` and ``metrics``
        (this state's :meth:`evaluate`), within ``REWARD_RANGE``."""
        raise NotImplementedError

    def expert_action(self, world: World) -> np.ndarray:
        """The privileged expert's action for the current state ((7,) on the Panda)."""
        raise NotImplementedError

    # --- visible state (the opt-in ``state`` observation) -----------------------------------
    # Names and sizes of the low-dimensional quantities a perfect workspace camera could see
    # (object, goal and fixture poses in view), in the order :meth:`visible_state` returns them.
    # Never what only touch can reveal (in-hand offset and tilt, stiffness, an occluded object,
    # a hole in the dark). Each task declares its own and documents the choice.
    STATE_FIELDS: ClassVar[tuple[tuple[str, int], ...]] = ()

    @classmethod
    def state_dim(cls) -> int:
        return sum(n for _, n in cls.STATE_FIELDS)

    def visible_state(self, world: World) -> np.ndarray:
        """(state_dim,) float32 of the quantities named in ``STATE_FIELDS``."""
        raise NotImplementedError(f"task {self.name!r} declares no visible state")

    # --- expert phases ----------------------------------------------------------------------
    @property
    def expert_phase(self) -> str:
        """Name of the expert's current phase ('' for a task without phases)."""
        return self.EXPERT_PHASES[self._phase] if self.EXPERT_PHASES else ""

    def reset_expert(self) -> None:
        self._phase, self._counter = 0, 0

    def _advance(self) -> None:
        """Go on to the next phase (the last one is kept)."""
        self._phase = min(self._phase + 1, len(self.EXPERT_PHASES) - 1)
        self._counter = 0

    def _count_grip(self, world: World) -> bool:
        """Count one step of a grasp phase once the closing fingers have settled on the object
        (or closed completely): the fingers close at a finite speed, so how long a grasp takes
        depends on how far they had to travel, and a fixed step count would not fit every
        object. Returns whether this step counted."""
        settled = world.gripper_settled()
        if settled:
            self._counter += 1
        return settled

    def _goto(self, phase: str) -> None:
        self._phase = self.EXPERT_PHASES.index(phase)
        self._counter = 0

    # A goal counts as reached when the controller target is within this of it [m] (and the
    # TCP within a tolerance of the phase's own).
    TARGET_TOL: ClassVar[float] = 1e-3

    def _reached(self, world: World, pos, tol: float) -> bool:
        """Whether the controller target is within ``TARGET_TOL`` of ``pos`` and the TCP within
        ``tol`` [m] of it: the hand has arrived, not only its target."""
        target = world.data.mocap_pos[world.mocap_id]
        tcp = world.data.site_xpos[world.tcp_id]
        return bool(np.linalg.norm(target - pos) < self.TARGET_TOL and np.linalg.norm(tcp - pos) < tol)

    # --- privileged state (the truth behind the observations) --------------------------------
    def privileged_state(self, world: World) -> dict[str, Any]:
        """What a privileged expert can see: the true poses of the task's objects (held and
        occluded ones included) and the hidden quantities of the episode (friction, compliance,
        a hidden object's place, ...), read from ``world``. A dict of named numpy arrays and
        floats (copies: writing to them changes nothing), declared and documented by each task
        in its own ``privileged_state``; positions [m] and quaternions (w, x, y, z) are in the
        world frame unless the name says otherwise. Each task's expert documents which of these
        it reads (some read none and find out by touch). For experts, tests and analysis, never
        an observation: a policy sees ``visible_state``, the images and touch. The values drawn
        at reset (in-hand offsets and the like) are in :meth:`get_state`; the task's MuJoCo
        bodies, joints and geoms are public through their names in ``world.model``."""
        raise NotImplementedError(f"task {self.name!r} declares no privileged state")

    # --- internal state (expert phase and the like); must round-trip exactly ----------------
    def get_state(self) -> dict[str, Any]:
        return {"phase": self._phase, "counter": self._counter} if self.EXPERT_PHASES else {}

    def set_state(self, world: World, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot; ``world`` already holds the matching physics
        state, and tasks that draw model parameters per episode write them back into it."""
        if not self.EXPERT_PHASES:
            if state:
                raise ValueError(f"task {self.name!r} has no internal state, got keys {sorted(state)}")
            return
        self._phase = int(state["phase"])
        self._counter = int(state["counter"])


# -------------------------------------------------------------------------------------------
# Shared helpers


def gripper_down_quat(yaw: float) -> np.ndarray:
    """Gripper pointing down, rotated by ``yaw`` about world z."""
    return quat_mul(yaw_quat(yaw), DOWN_QUAT)


def set_free_body(world: World, joint_id: int, pos, quat) -> None:
    """Place a free-jointed body and zero its velocity."""
    m, d = world.model, world.data
    adr = m.jnt_qposadr[joint_id]
    d.qpos[adr : adr + 3] = pos
    d.qpos[adr + 3 : adr + 7] = quat
    dof = m.jnt_dofadr[joint_id]
    d.qvel[dof : dof + 6] = 0.0


def place_in_grasp(world: World, joint_id: int, pos, quat, half_width: float, settle_steps: int) -> None:
    """Start an episode with a free body held in the hand: place it at (pos, quat), close the
    fingers to ``half_width`` less 0.3 mm (a light initial squeeze), hold the arm's pose and let
    the closed grip settle for ``settle_steps`` control steps."""
    d = world.data
    adr = world.model.jnt_qposadr[joint_id]
    d.qpos[adr : adr + 3] = pos
    d.qpos[adr + 3 : adr + 7] = quat
    world.fingers.place(d, half_width - 0.0003)
    world.command_gripper(close=True)
    d.qvel[:] = 0.0
    world.forward()
    world.hold_current_pose()
    for _ in range(settle_steps):
        world.apply_action(np.array([0, 0, 0, 0, 0, 0, 1.0]))
        world.step()


def geoms_touching(world: World, geom_a: int, geom_b: int) -> bool:
    """Whether the two geoms have an active contact."""
    return (min(geom_a, geom_b), max(geom_a, geom_b)) in world.contact_pairs()


def is_grasped(world: World, geom: int) -> bool:
    """Both finger pads touch ``geom``."""
    left, right = (world.model.geom(g).id for g in world.names.pad_geoms)
    return geoms_touching(world, left, geom) and geoms_touching(world, right, geom)


def pose_action(
    world: World, pos: np.ndarray, quat: np.ndarray, close: bool, speed: float = 1.0
) -> np.ndarray:
    """Action that moves the controller target towards (pos, quat) at most ``speed`` of the
    per-step limits, with the gripper command ``close``. Shape (7,), in [-1, 1]."""
    c = world.cfg.controller
    d = world.data
    dpos = (np.asarray(pos) - d.mocap_pos[world.mocap_id]) / c.pos_limit
    n = np.linalg.norm(dpos)
    if n > speed:
        dpos *= speed / n
    drot = quat_to_rotvec(quat_mul(np.asarray(quat), quat_conj(d.mocap_quat[world.mocap_id]))) / c.rot_limit
    n = np.linalg.norm(drot)
    if n > speed:
        drot *= speed / n
    return np.concatenate([dpos, drot, [1.0 if close else -1.0]])


def pad_indentation(world: World, pad_geoms, geom: int) -> np.ndarray:
    """Deepest penetration [m] of ``geom`` into each finger pad, from the active MuJoCo contacts
    (0 for a pad that does not touch it).

    This is the quantity the tactile sensors image: :class:`tacbench.sensors.TouchReader`
    clips each pad's depth map to the deepest contact penetration on that pad, and for a
    sphere the map's peak equals it (the SDF depth of a sphere is exact), so the peak of the
    depth map behind ``obs["tactile_*"]`` is this number; the contact patch around it (what
    the optical images and the FlexiTac taxels spread over) grows as sqrt(2 R depth)."""
    d = world.data
    out = np.zeros(len(pad_geoms))
    n = d.ncon
    if not n:
        return out
    g1, g2, dist = d.contact.geom1[:n], d.contact.geom2[:n], d.contact.dist[:n]
    for k, pad in enumerate(pad_geoms):
        hit = ((g1 == pad) & (g2 == geom)) | ((g2 == pad) & (g1 == geom))
        if hit.any():
            out[k] = max(0.0, float(-dist[hit].min()))
    return out
