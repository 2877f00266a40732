"""fvrs.planning: noise-free approximate plans (kinematic model, OMPL, CasADi, toppra) and plan files.

Stages compose: :class:`KinematicModel` -> :class:`MotionPlanner` ->
:class:`ContactOptimizer` -> :class:`Retimer` -> :class:`Plan`, with
:class:`Planner` / :func:`plan_scene` running them all; the Panda tasks' planner
(:class:`PandaPlanner`, ``planning.panda_*``) composes the same stages in the arm's
joint space, and :func:`plan_scene` takes their scenes too. :func:`make_bank` plans many random
configurations of a task on a process pool into one :class:`PlanBank` file
(``planning.bank``). The heavy stages import their libraries lazily, so ``from planning import
Plan`` stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from planning.errors import PlanningError
from planning.plan import SCHEMA_VERSION, Plan, PlanError

if TYPE_CHECKING:
    from planning.bank import BankError, PlanBank, make_bank
    from planning.contact import ContactOptimizer
    from planning.model import KinematicModel
    from planning.motion import MotionPlanner
    from planning.panda_planner import PandaPlanner, plan_panda_scene
    from planning.planner import Planner, PlannerSettings, plan_scene
    from planning.replay import replay_open_loop
    from planning.retime import Retimer

__all__ = [
    "SCHEMA_VERSION",
    "BankError",
    "ContactOptimizer",
    "KinematicModel",
    "MotionPlanner",
    "PandaPlanner",
    "Plan",
    "PlanBank",
    "PlanError",
    "Planner",
    "PlannerSettings",
    "PlanningError",
    "Retimer",
    "make_bank",
    "plan_panda_scene",
    "plan_scene",
    "replay_open_loop",
]

_LAZY = {
    "BankError": "planning.bank",
    "PlanBank": "planning.bank",
    "make_bank": "planning.bank",
    "ContactOptimizer": "planning.contact",
    "KinematicModel": "planning.model",
    "MotionPlanner": "planning.motion",
    "PandaPlanner": "planning.panda_planner",
    "plan_panda_scene": "planning.panda_planner",
    "Planner": "planning.planner",
    "PlannerSettings": "planning.planner",
    "plan_scene": "planning.planner",
    "replay_open_loop": "planning.replay",
    "Retimer": "planning.retime",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'planning' has no attribute {name!r}")
