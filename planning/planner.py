"""The sphere planner: kinematic model -> motion planner (OMPL) -> contact optimiser (CasADi) -> retimer
(toppra) -> Plan.

:func:`plan_scene` is the one-call entry point; :class:`Planner` exposes the stages, composed in the
sequence every planner shares (``planning.stages.StagePlanner``, which describes the plan's phases
and states). The sphere's configuration is its position: it follows an end-effector path as it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planning.contact import ContactOptimizer, ContactSettings, Grasp
from planning.errors import PlanningError
from planning.model import KinematicModel
from planning.motion import MotionPlanner, MotionSettings
from planning.plan import Plan
from planning.retime import Retimer, RetimeSettings, Trajectory
from planning.stages import Gripper, Phase, StagePlanner
from sim.panda_scene import PandaScene
from sim.scene import Scene

PLANNER_NAME = "fvrs-ompl-casadi-toppra"


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of every stage; stored in the plan file's ``planner`` field."""

    motion: MotionSettings = field(default_factory=MotionSettings)
    contact: ContactSettings = field(default_factory=ContactSettings)
    retime: RetimeSettings = field(default_factory=RetimeSettings)
    escape_clearance: float = 0.03  # a start closer than the motion margin first backs off to this clearance


class Planner(StagePlanner):
    """Plans one sphere scene: builds the stages from the scene and composes them in :meth:`plan`."""

    name = PLANNER_NAME
    source = "fvrs planning.plan_scene"
    stages = ("ompl", "casadi", "toppra")
    motion: MotionPlanner
    contact: ContactOptimizer
    retimer: Retimer

    def __init__(self, scene: Scene, settings: PlannerSettings | None = None) -> None:
        super().__init__()
        self.scene: Scene = scene
        self.settings = settings or PlannerSettings()
        self.model = KinematicModel(scene)
        self.motion = MotionPlanner(self.model, self.settings.motion)
        self.contact = ContactOptimizer(scene, self.settings.contact)
        self.retimer = Retimer(scene.control, self.settings.retime)

    def start(self, obj: np.ndarray, gripper: Gripper) -> tuple[np.ndarray, list[Phase]]:
        """The end-effector start, backed off horizontally from the object first if it lies within the
        motion margin."""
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
        path = np.stack([ee, target])
        return target, [self.free_phase("back off", self.retime(path, path), obj)]

    def motion_path(
        self, q: np.ndarray, goal: np.ndarray, obstacle: np.ndarray, gripper: Gripper
    ) -> tuple[np.ndarray, np.ndarray]:
        """OMPL's polyline around the object."""
        path = self.motion.plan(q, goal, obstacle)
        return path, path

    def follow(
        self, q: np.ndarray, vertices: np.ndarray, gripper: Gripper, obstacle: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The polyline itself."""
        return vertices, vertices

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """The configuration itself."""
        return q

    def hold(self, carry: Trajectory, grasp: Grasp) -> tuple[Trajectory, np.ndarray]:
        """The end effector kept at or above the grasp point's height (the disk never below the table top),
        the disk ``grasp.offset`` below it."""
        ee = carry.points.copy()
        ee[:, 2] = np.maximum(ee[:, 2], grasp.grasp_point[2])
        return Trajectory(ee, carry.velocities, ee), ee - grasp.offset

    def first_sample(self) -> Trajectory:
        """The example's end-effector start."""
        ee = np.array(self.scene.example.ee_start, dtype=float)[None]
        return Trajectory(ee, np.zeros_like(ee), ee)

    def robot_fields(self, path: Trajectory) -> tuple[list[np.ndarray], dict[str, Any]]:
        """None: the end effector's columns are the state's."""
        return [], {}


def plan_scene(scene: Scene | PandaScene, seed: int = 0, settings: PlannerSettings | None = None) -> Plan:
    """Plan ``scene`` (start to goal) with the default stages; raises :class:`PlanningError` if no plan exists.

    A Panda scene is planned by ``planning.panda_planner`` (in the arm's joint space; ``settings`` are
    the sphere planner's and do not apply to it).
    """
    if isinstance(scene, PandaScene):
        from planning.panda_planner import plan_panda_scene

        return plan_panda_scene(scene, seed=seed)
    return Planner(scene, settings).plan(seed=seed)
