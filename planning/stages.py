"""What every planner shares: the sequence of its stages (:class:`StagePlanner`), their timings, the grasp
rule, the check of the plan they make and the versions a plan file records. The sphere planner
(:mod:`planning.planner`) and the Panda's (:mod:`planning.panda_planner`) both build on it, so neither
imports the other's module.

The sequence: a free motion (the motion planner, OMPL) to each contact phase (the contact optimiser,
CasADi), the end effector's path of each phase followed by the robot and retimed (toppra). Push: back
off the start if it lies too close to the box, then per push an approach (or reposition) to the
pre-push position, the push, and between pushes a retreat along the face's normal. Pick-and-place:
back off, approach the pre-grasp point, descend into the grasp region (the flag switching at its
last state), carry the disk to where it rests at the goal. The plan's states follow the contact
model: the object stays put in free motions, translates with the end effector while pushed
(identity orientation) and hangs below it once grasped. ``Plan.phases`` names each phase, its kind
(``free`` or ``contact``) and its first and last state index (neighbouring phases share their
boundary state).
"""

from __future__ import annotations

import importlib.metadata
import logging
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from planning.contact import ContactPhaseOptimizer, Grasp
from planning.errors import PlanningError
from planning.motion import OmplPlanner
from planning.plan import Plan
from planning.retime import PathRetimer, Trajectory
from sim.layout import IDENTITY_QUAT_WXYZ
from sim.panda_scene import PandaScene
from sim.scene import Scene

logger = logging.getLogger(__name__)

# The gripper in a motion: closed (pushing), open (about to grasp) or holding the disk.
Gripper = Literal["closed", "open", "holding"]

_VERSIONED = ("ompl", "pin", "coal", "casadi", "toppra", "numpy")


class StageTimings:
    """Seconds a planner spends in each stage of one plan (the plan file's ``timings_s``), and in all."""

    def __init__(self, *stages: str) -> None:
        self.seconds = dict.fromkeys(stages, 0.0)
        self._t0 = time.perf_counter()

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Add the time spent in the ``with`` block to stage ``name``."""
        t = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - t

    def stamp(self, plan: Plan) -> float:
        """Store the stages' times and the total since this object was made (s, to the microsecond) in
        ``plan.timings_s``; the total."""
        self.seconds["total"] = time.perf_counter() - self._t0
        plan.timings_s = {k: round(v, 6) for k, v in self.seconds.items()}
        return self.seconds["total"]


def in_grasp_region(scene: Scene | PandaScene, ee: np.ndarray, obj: np.ndarray) -> bool:
    """Whether the end effector at ``ee`` grasps the object at ``obj`` (world frame) by the scene's grasp rule."""
    g = scene.grasp
    assert g is not None
    dx, dy, dz = (ee - obj).tolist()
    return g.contains(dx, dy, dz)


def validated(plan: Plan) -> Plan:
    """``plan``, validated; a PlanningError (a planner bug, not a user error) if it is invalid."""
    try:
        return plan.validate("planned")
    except Exception as e:  # a planner bug, not a user error; say so
        raise PlanningError(f"the planner produced an invalid plan: {e}") from e


def library_versions() -> dict[str, str]:
    """Versions of the planning libraries (for the plan file's ``versions`` field)."""
    out: dict[str, str] = {}
    for name in _VERSIONED:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


@dataclass
class Phase:
    """One phase of a plan: its name, its kind (``free`` or ``contact``), the robot's trajectory, the object's
    positions (M x 3) and the grasp flag (M) along it."""

    name: str
    kind: str
    trajectory: Trajectory
    objects: np.ndarray
    grasp: np.ndarray


class StagePlanner(ABC):
    """Plans one scene: the stage sequence of the module docstring, the robot's stages supplied by a subclass.

    A subclass builds ``motion`` (with ``seed``), ``contact`` and ``retimer`` from the scene, names its
    plans (``name``, ``source``) and its timed stages (``stages``), and supplies the robot's part: where
    it starts (:meth:`start`), a free motion (:meth:`motion_path`), a straight end-effector path
    followed (:meth:`follow`), the end effector of a configuration (:meth:`ee_position`), the held disk
    along the carry (:meth:`hold`), and the plan's first state and robot columns (:meth:`first_sample`,
    :meth:`robot_fields`). A configuration is a row of a :class:`Trajectory`'s ``joints``.
    """

    name: ClassVar[str]  # the plan file's planner name
    source: ClassVar[str]  # the plan file's source
    stages: ClassVar[tuple[str, ...]]  # the timed stages, in the plan file's timings_s

    scene: Scene | PandaScene
    settings: Any  # a dataclass of the stages' settings, stored in the plan file
    motion: OmplPlanner
    contact: ContactPhaseOptimizer
    retimer: PathRetimer

    def __init__(self) -> None:
        self._timings = StageTimings()

    # -- the robot's part ------------------------------------------------------------
    @abstractmethod
    def start(self, obj: np.ndarray, gripper: Gripper) -> tuple[np.ndarray, list[Phase]]:
        """The configuration the plan leaves from and the phases that get there from the example's start
        (backing off an object at ``obj`` too close to it)."""

    @abstractmethod
    def motion_path(
        self, q: np.ndarray, goal: np.ndarray, obstacle: np.ndarray, gripper: Gripper
    ) -> tuple[np.ndarray, np.ndarray]:
        """A free motion's configurations and end-effector positions from configuration ``q`` to the
        end-effector position ``goal``, around the object at ``obstacle``."""

    @abstractmethod
    def follow(
        self, q: np.ndarray, vertices: np.ndarray, gripper: Gripper, obstacle: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Configurations and end-effector positions along the end-effector polyline ``vertices`` from
        configuration ``q`` (at its first vertex), clear of the table (and of the object at ``obstacle``)."""

    @abstractmethod
    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """The end effector's position at configuration ``q``."""

    @abstractmethod
    def hold(self, carry: Trajectory, grasp: Grasp) -> tuple[Trajectory, np.ndarray]:
        """The carry's trajectory and the held disk's positions along it (never below the table top)."""

    @abstractmethod
    def first_sample(self) -> Trajectory:
        """The plan's first state: the env's start."""

    @abstractmethod
    def robot_fields(self, path: Trajectory) -> tuple[list[np.ndarray], dict[str, Any]]:
        """The robot's state columns of the plan's ``path`` and its fields of the plan file."""

    # -- the stage sequence ----------------------------------------------------------
    def plan(self, seed: int = 0) -> Plan:
        """A validated plan from the scene's start to its goal; raises :class:`PlanningError` if none exists."""
        self._timings = StageTimings(*self.stages)
        self.motion.seed(seed)
        phases = self._pick_place_phases() if self.scene.picks else self._push_phases()
        plan = self._assemble(phases, seed)
        total = self._timings.stamp(plan)
        logger.info("%s: plan with %d states in %.3f s", self.name, len(plan), total)
        return plan

    def retime(self, joints: np.ndarray, points: np.ndarray) -> Trajectory:
        """The retimed path (timed as ``toppra``)."""
        with self._timings.stage("toppra"):
            return self.retimer.trajectory(joints, points)

    def free_phase(self, name: str, trajectory: Trajectory, obj: np.ndarray) -> Phase:
        """A free phase along ``trajectory``, the object resting at ``obj``."""
        n = len(trajectory)
        return Phase(name, "free", trajectory, np.tile(obj, (n, 1)), np.zeros(n))

    def _free(
        self, name: str, q: np.ndarray, goal: np.ndarray, obstacle: np.ndarray, gripper: Gripper
    ) -> Phase:
        with self._timings.stage("ompl"):
            joints, points = self.motion_path(q, goal, obstacle, gripper)
        return self.free_phase(name, self.retime(joints, points), obstacle)

    def _straight(
        self, q: np.ndarray, vertices: np.ndarray, gripper: Gripper, obstacle: np.ndarray | None = None
    ) -> Trajectory:
        return self.retime(*self.follow(q, vertices, gripper, obstacle))

    # -- push ------------------------------------------------------------------------
    def _push_phases(self) -> list[Phase]:
        obj = np.array(self.scene.object_start_position, dtype=float)
        q, phases = self.start(obj, "closed")
        with self._timings.stage("casadi"):
            segments = self.contact.push_segments(self.ee_position(q))
        for i, seg in enumerate(segments):
            move = self._free(
                "approach" if i == 0 else "reposition", q, seg.pre_push, seg.box_start, "closed"
            )
            phases.append(move)
            push = self._straight(move.trajectory.joints[-1], np.stack([seg.pre_push, seg.end]), "closed")
            objects = np.array([seg.object_position(p) for p in push.points])
            objects[-1] = seg.box_end
            phases.append(Phase(f"push {i + 1}", "contact", push, objects, np.zeros(len(push))))
            q = push.joints[-1]
            if i + 1 < len(segments):
                back = seg.end - seg.direction * seg.gap  # back off along the normal before moving around
                retreat = self._straight(q, np.stack([seg.end, back]), "closed")
                phases.append(self.free_phase("retreat", retreat, seg.box_end))
                q = retreat.joints[-1]
        return phases

    # -- pick and place ----------------------------------------------------------------
    def _pick_place_phases(self) -> list[Phase]:
        obj = np.array(self.scene.object_start_position, dtype=float)
        q, phases = self.start(obj, "open")
        with self._timings.stage("casadi"):
            grasp = self.contact.grasp()
        approach = self._free("approach", q, grasp.pre_grasp, obj, "open")
        phases.append(approach)
        # The open fingers pass beside the disk: checked against it.
        descent = np.stack([grasp.pre_grasp, grasp.grasp_point])
        down = self._straight(approach.trajectory.joints[-1], descent, "open", obstacle=obj)
        # The env grasps at the first substep inside the region; keep only the grasp point inside it so
        # the plan's flag switches exactly where its descent ends.
        inside = np.array([in_grasp_region(self.scene, p, obj) for p in down.points])
        inside[-1] = False
        down = down.select(~inside)
        flag = np.zeros(len(down))
        flag[-1] = 1.0
        phases.append(Phase("grasp", "contact", down, np.tile(obj, (len(down), 1)), flag))

        with self._timings.stage("casadi"):
            knots = self.contact.carry(grasp)
        carry, held = self.hold(self._straight(down.joints[-1], knots, "holding"), grasp)
        phases.append(Phase("carry", "contact", carry, held, np.ones(len(carry))))
        return phases

    # -- assembly --------------------------------------------------------------------
    def _assemble(self, phases: list[Phase], seed: int) -> Plan:
        start_obj = np.array(self.scene.object_start_position, dtype=float)
        parts, objs, flags = [self.first_sample()], [start_obj[None]], [np.zeros(1)]
        records = []
        index = 0
        for ph in phases:
            n = len(ph.trajectory)
            if n < 2:
                continue
            parts.append(ph.trajectory)
            objs.append(ph.objects[1:])
            flags.append(ph.grasp[1:])
            records.append({"name": ph.name, "kind": ph.kind, "start": index, "end": index + n - 1})
            index += n - 1
        path = Trajectory.concatenate(parts)
        quat = np.tile(np.array(IDENTITY_QUAT_WXYZ), (len(path), 1))
        cols = [path.points, np.concatenate(objs), quat]
        if self.scene.picks:
            cols.append(np.concatenate(flags)[:, None])
        robot_cols, fields = self.robot_fields(path)
        plan = Plan(
            states=np.concatenate([*cols, *robot_cols], axis=1),
            scene=self.scene,
            planner={"name": self.name, "settings": asdict(self.settings)},
            seed=int(seed),
            versions=library_versions(),
            source=self.source,
            phases=records,
            **fields,
        )
        return validated(plan)
