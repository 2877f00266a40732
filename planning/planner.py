"""The planner: kinematic model -> motion planner (OMPL) -> contact optimiser (CasADi) -> retimer (toppra) -> Plan.

:func:`plan_scene` is the one-call entry point; :class:`Planner` exposes the stages.
The plan's states follow the contact model: the object stays put in free motions,
translates with the end effector while pushed (identity orientation), and hangs
below it once grasped. ``Plan.phases`` names each phase, its kind (``free`` or
``contact``) and its first and last state index (neighbouring phases share their
boundary state).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field

import numpy as np

from planning.contact import ContactOptimizer, ContactSettings, PushSegment
from planning.errors import PlanningError
from planning.model import KinematicModel
from planning.motion import MotionPlanner, MotionSettings
from planning.plan import Plan
from planning.retime import Retimer, RetimeSettings
from planning.stages import StageTimings, in_grasp_region, library_versions, validated
from sim.layout import IDENTITY_QUAT_WXYZ
from sim.panda_scene import PandaScene
from sim.scene import Scene

logger = logging.getLogger(__name__)

PLANNER_NAME = "fvrs-ompl-casadi-toppra"


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of every stage; stored in the plan file's ``planner`` field."""

    motion: MotionSettings = field(default_factory=MotionSettings)
    contact: ContactSettings = field(default_factory=ContactSettings)
    retime: RetimeSettings = field(default_factory=RetimeSettings)
    escape_clearance: float = 0.03  # a start closer than the motion margin first backs off to this clearance


@dataclass
class _Phase:
    name: str
    kind: str  # "free" or "contact"
    samples: np.ndarray  # end-effector positions, M x 3
    objects: np.ndarray  # object positions, M x 3
    grasp: np.ndarray  # flag per sample, M


class Planner:
    """Plans one scene: builds the stages from the scene and composes them in :meth:`plan`."""

    def __init__(self, scene: Scene, settings: PlannerSettings | None = None) -> None:
        self.scene = scene
        self.settings = settings or PlannerSettings()
        self.model = KinematicModel(scene)
        self.motion = MotionPlanner(self.model, self.settings.motion)
        self.contact = ContactOptimizer(scene, self.settings.contact)
        self.retimer = Retimer(scene.control, self.settings.retime)
        self._timings = StageTimings()

    def plan(self, seed: int = 0) -> Plan:
        """A validated plan from the scene's start to its goal; raises :class:`PlanningError` if none exists."""
        self._timings = StageTimings("ompl", "casadi", "toppra")
        self.motion.seed(seed)
        if self.scene.task == "push":
            phases = self._push_phases()
        else:
            phases = self._pick_place_phases()
        plan = self._assemble(phases, seed)
        total = self._timings.stamp(plan)
        logger.info("plan with %d states in %.3f s", len(plan), total)
        return plan

    # -- stage wrappers with timing ------------------------------------------------
    def _move(self, a: np.ndarray, b: np.ndarray, obj: np.ndarray) -> np.ndarray:
        with self._timings.stage("ompl"):
            return self.motion.plan(a, b, obj)

    def _retime(self, path: np.ndarray) -> np.ndarray:
        with self._timings.stage("toppra"):
            return self.retimer.retime(path)

    def _free(self, name: str, path: np.ndarray, obj: np.ndarray, grasp: float = 0.0) -> _Phase:
        ee = self._retime(path)
        return _Phase(name, "free", ee, np.tile(obj, (len(ee), 1)), np.full(len(ee), grasp))

    def _start(self, obj: np.ndarray) -> tuple[np.ndarray, list[_Phase]]:
        """The end-effector start, backed off from the object first if it lies within the motion margin."""
        ee = np.array(self.scene.example.ee_start, dtype=float)
        if self.motion.is_valid(ee, obj):
            return ee, []
        away = ee - obj
        away[2] = 0.0
        if np.linalg.norm(away) < 1e-9:
            away = np.array([0.0, 0.0, 1.0])
        away /= np.linalg.norm(away)
        target = ee.copy()
        for _ in range(200):
            target = target + 0.005 * away
            if self.motion.clearance(target, obj) >= self.settings.escape_clearance:
                break
        if not (self.motion.is_valid(target, obj) and self.motion.segment_clear(ee, target, obj)):
            raise PlanningError(
                f"the end-effector start {ee.round(3).tolist()} is too close to the object and cannot back off "
                "inside the workspace"
            )
        return target, [self._free("back off", np.stack([ee, target]), obj)]

    # -- push ------------------------------------------------------------------
    def _push_phases(self) -> list[_Phase]:
        obj = np.array(self.scene.object_start_position, dtype=float)
        ee, phases = self._start(obj)
        with self._timings.stage("casadi"):
            segments = self.contact.push_segments(ee)
        for i, seg in enumerate(segments):
            name = "approach" if i == 0 else "reposition"
            phases.append(self._free(name, self._move(ee, seg.pre_push, seg.box_start), seg.box_start))
            phases.append(self._push(f"push {i + 1}", seg))
            ee = seg.end
            if i + 1 < len(segments):
                back = seg.end - seg.direction * seg.gap  # back off along the normal before moving around
                phases.append(self._free("retreat", np.stack([seg.end, back]), seg.box_end))
                ee = back
        return phases

    def _push(self, name: str, seg: PushSegment) -> _Phase:
        ee = self._retime(np.stack([seg.pre_push, seg.end]))
        objects = np.array([seg.object_position(p) for p in ee])
        objects[-1] = seg.box_end
        return _Phase(name, "contact", ee, objects, np.zeros(len(ee)))

    # -- pick and place -----------------------------------------------------------
    def _pick_place_phases(self) -> list[_Phase]:
        obj = np.array(self.scene.object_start_position, dtype=float)
        ee, phases = self._start(obj)
        with self._timings.stage("casadi"):
            grasp = self.contact.grasp()
        phases.append(self._free("approach", self._move(ee, grasp.pre_grasp, obj), obj))

        down = self._retime(np.stack([grasp.pre_grasp, grasp.grasp_point]))
        # The env grasps at the first substep inside the region; keep only the grasp point
        # inside it so the plan's flag switches exactly where its descent ends.
        inside = np.array([in_grasp_region(self.scene, p, obj) for p in down])
        inside[-1] = False
        down = down[~inside]
        flag = np.zeros(len(down))
        flag[-1] = 1.0
        phases.append(_Phase("grasp", "contact", down, np.tile(obj, (len(down), 1)), flag))

        with self._timings.stage("casadi"):
            knots = self.contact.carry(grasp)
        ee = self._retime(knots)
        ee[:, 2] = np.maximum(ee[:, 2], grasp.grasp_point[2])  # the disk never below the table top
        phases.append(_Phase("carry", "contact", ee, ee - grasp.offset, np.ones(len(ee))))
        return phases

    # -- assembly --------------------------------------------------------------------
    def _assemble(self, phases: list[_Phase], seed: int) -> Plan:
        start_ee = np.array(self.scene.example.ee_start, dtype=float)
        start_obj = np.array(self.scene.object_start_position, dtype=float)
        ee, objs, flags = [start_ee[None]], [start_obj[None]], [np.zeros(1)]
        records = []
        index = 0
        for ph in phases:
            if len(ph.samples) < 2:
                continue
            ee.append(ph.samples[1:])
            objs.append(ph.objects[1:])
            flags.append(ph.grasp[1:])
            records.append(
                {"name": ph.name, "kind": ph.kind, "start": index, "end": index + len(ph.samples) - 1}
            )
            index += len(ph.samples) - 1
        ee_a, obj_a, flag_a = np.concatenate(ee), np.concatenate(objs), np.concatenate(flags)
        quat = np.tile(np.array(IDENTITY_QUAT_WXYZ), (len(ee_a), 1))
        cols = [ee_a, obj_a, quat]
        if self.scene.task == "pick-place":
            cols.append(flag_a[:, None])
        states = np.concatenate(cols, axis=1)
        plan = Plan(
            states=states,
            scene=self.scene,
            planner={"name": PLANNER_NAME, "settings": asdict(self.settings)},
            seed=int(seed),
            versions=library_versions(),
            source="fvrs planning.plan_scene",
            phases=records,
        )
        return validated(plan)


def plan_scene(scene: Scene | PandaScene, seed: int = 0, settings: PlannerSettings | None = None) -> Plan:
    """Plan ``scene`` (start to goal) with the default stages; raises :class:`PlanningError` if no plan exists.

    A Panda scene is planned by ``planning.panda_planner`` (in the arm's joint space; ``settings`` are
    the sphere planner's and do not apply to it).
    """
    if isinstance(scene, PandaScene):
        from planning.panda_planner import plan_panda_scene

        return plan_panda_scene(scene, seed=seed)
    return Planner(scene, settings).plan(seed=seed)
