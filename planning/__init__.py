"""fvrs.planning: noise-free approximate plans (kinematic model, OMPL, CasADi, toppra) and plan files."""

from planning.plan import SCHEMA_VERSION, Plan, PlanError

__all__ = ["SCHEMA_VERSION", "Plan", "PlanError"]
