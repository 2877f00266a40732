"""What every planner's stages share: their timings, the grasp rule, the check of the plan they make and
the versions a plan file records. The sphere planner (:mod:`planning.planner`) and the Panda's
(:mod:`planning.panda_planner`) both build on it, so neither imports the other's module.
"""

from __future__ import annotations

import importlib.metadata
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from planning.errors import PlanningError
from planning.plan import Plan
from sim.panda_scene import PandaScene
from sim.scene import Scene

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
