"""Errors of the planning stages."""

from __future__ import annotations

from sim.errors import FvrsError


class PlanningError(FvrsError, RuntimeError):
    """No plan exists or none was found (goal unreachable, object off the table, no path in time); the message says why."""
