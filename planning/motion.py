"""Collision-free end-effector motions in free space with OMPL (RRTConnect), validity from the kinematic model.

The object is an obstacle at a fixed pose, the table a floor, and the workspace
bounds the state space. OMPL checks motions at discrete points, so states are valid
only with a clearance of ``margin`` to the object; the returned path is re-checked
densely against zero clearance (no penetration).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from planning.errors import PlanningError
from planning.model import KinematicModel, QuatWXYZ
from sim.errors import ConfigError
from sim.layout import IDENTITY_QUAT_WXYZ

logger = logging.getLogger(__name__)


def seed_ompl(seed: int) -> None:
    """Restart OMPL's global generator from ``seed`` (an integer >= 0): the samplers created afterwards
    draw the same numbers. OMPL refuses seed 0, so it gets seed + 1."""
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ConfigError(f"seed: expected an integer >= 0, got {seed!r}")
    ou.RNG.setSeed(int(seed) + 1)


def bounded_space(low: np.ndarray, high: np.ndarray) -> ob.RealVectorStateSpace:
    """OMPL's real vector state space of the box from ``low`` to ``high``."""
    space = ob.RealVectorStateSpace(len(low))
    bounds = ob.RealVectorBounds(len(low))
    for i in range(len(low)):
        bounds.setLow(i, float(low[i]))
        bounds.setHigh(i, float(high[i]))
    space.setBounds(bounds)
    return space


class OmplPlanner:
    """What every robot's motion planner shares: OMPL kept quiet (it logs every query to stderr) and its
    random numbers seeded before each plan."""

    def __init__(self) -> None:
        ou.setLogLevel(ou.LogLevel.LOG_NONE)

    def seed(self, seed: int) -> None:
        """Seed OMPL's random numbers; call before each plan for plans that repeat with the seed.

        OMPL seeds every new sampler from one global generator; setting the seed again
        restarts that generator, so the planners created afterwards draw the same numbers.
        """
        seed_ompl(seed)


@dataclass(frozen=True)
class MotionSettings:
    """Settings of :class:`MotionPlanner`.

    ``margin`` (m): clearance to the object that OMPL's states must keep (it checks
    motions only at points ``resolution_m`` apart, so the margin must exceed it).
    ``time_limit_s``: OMPL's time for one query. ``check_step_m``: spacing of the
    dense re-check of a path. ``table_margin`` (m): clearance to the table.
    """

    margin: float = 0.012
    table_margin: float = 0.0
    resolution_m: float = 0.008
    time_limit_s: float = 1.0
    check_step_m: float = 0.005
    simplify: bool = True


class MotionPlanner(OmplPlanner):
    """End-effector motions from one point to another around the object at ``obj_pos``."""

    def __init__(self, model: KinematicModel, settings: MotionSettings | None = None) -> None:
        super().__init__()
        self.model = model
        self.settings = settings or MotionSettings()
        ws = model.scene.workspace
        self._low = np.array(ws.low, dtype=float)
        self._high = np.array(ws.high, dtype=float)

    def clearance(self, p: np.ndarray, obj_pos: np.ndarray, quat: QuatWXYZ = IDENTITY_QUAT_WXYZ) -> float:
        """Clearance of end-effector position ``p`` to the object (world frame)."""
        return self.model.ee_object_distance(p, obj_pos, quat)

    def is_valid(self, p: np.ndarray, obj_pos: np.ndarray, margin: float | None = None) -> bool:
        """Whether ``p`` lies in the workspace with at least ``margin`` clearance to the object and table."""
        m = self.settings.margin if margin is None else margin
        if np.any(p < self._low - 1e-12) or np.any(p > self._high + 1e-12):
            return False
        if p[2] - self.model.scene.ee.radius < self.settings.table_margin:
            return False
        return self.clearance(p, obj_pos) >= m

    def segment_clear(self, a: np.ndarray, b: np.ndarray, obj_pos: np.ndarray, margin: float = 0.0) -> bool:
        """Whether the straight motion a -> b keeps ``margin`` clearance, checked every ``check_step_m``."""
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / self.settings.check_step_m))
        return all(self.is_valid(a + (b - a) * (k / n), obj_pos, margin) for k in range(n + 1))

    def path_clear(self, path: np.ndarray, obj_pos: np.ndarray, margin: float = 0.0) -> bool:
        """Whether every edge of a polyline keeps ``margin`` clearance."""
        return all(self.segment_clear(path[i], path[i + 1], obj_pos, margin) for i in range(len(path) - 1))

    def plan(self, start: np.ndarray, goal: np.ndarray, obj_pos: np.ndarray) -> np.ndarray:
        """A collision-free polyline (N x 3, world frame) from ``start`` to ``goal`` around the object.

        The straight line is returned when it keeps the margin (OMPL would simplify to
        it anyway); otherwise RRTConnect plans and its path is simplified. Raises
        :class:`PlanningError` if either end is invalid or no path is found in time.
        """
        start, goal, obj_pos = (np.asarray(v, dtype=float) for v in (start, goal, obj_pos))
        for what, p in (("start", start), ("goal", goal)):
            if not self.is_valid(p, obj_pos):
                raise PlanningError(
                    f"motion {what} {np.round(p, 4).tolist()} is not free: it must lie in the workspace with "
                    f"{self.settings.margin} m clearance to the object at {np.round(obj_pos, 4).tolist()}"
                )
        if self.segment_clear(start, goal, obj_pos, self.settings.margin):
            return np.stack([start, goal])
        path = self._ompl(start, goal, obj_pos)
        if not self.path_clear(path, obj_pos, 0.0):
            raise PlanningError("OMPL returned a path that penetrates the object (margin too small)")
        return path

    def _shortcut(self, path: np.ndarray, obj_pos: np.ndarray) -> np.ndarray:
        """Greedy, deterministic shortcutting: from each kept vertex jump to the farthest one in free sight."""
        keep, i = [path[0]], 0
        while i < len(path) - 1:
            j = len(path) - 1
            while j > i + 1 and not self.segment_clear(path[i], path[j], obj_pos, self.settings.margin):
                j -= 1
            keep.append(path[j])
            i = j
        return np.stack(keep)

    def _ompl(self, start: np.ndarray, goal: np.ndarray, obj_pos: np.ndarray) -> np.ndarray:
        space = bounded_space(self._low, self._high)
        space.setup()  # before copyFromReals, which crashes on a space that is not set up
        ss = og.SimpleSetup(space)

        def valid(s: ob.State) -> bool:
            return self.is_valid(np.array([s[0], s[1], s[2]]), obj_pos)

        ss.setStateValidityChecker(valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(self.settings.resolution_m / space.getMaximumExtent())
        a, b = space.allocState(), space.allocState()
        space.copyFromReals(a, [float(v) for v in start])
        space.copyFromReals(b, [float(v) for v in goal])
        ss.setStartAndGoalStates(a, b)
        ss.setPlanner(og.RRTConnect(si))
        solved = ss.solve(self.settings.time_limit_s)
        if not solved or not ss.haveExactSolutionPath():
            raise PlanningError(
                f"no collision-free end-effector path from {np.round(start, 3).tolist()} to "
                f"{np.round(goal, 3).tolist()} within OMPL's time limit of {self.settings.time_limit_s} s"
            )
        if self.settings.simplify:
            ss.simplifySolution()
        states = ss.getSolutionPath().getStates()
        path = self._shortcut(np.array([[s[0], s[1], s[2]] for s in states], dtype=float), obj_pos)
        logger.info("OMPL path with %d states from %s to %s", len(path), start.round(3), goal.round(3))
        return path
