"""Human-readable summaries of a plan, shared by ``fvrs plan`` and ``fvrs plan-check``.

The commands add the FV-RS line (``shaping.theory.fv_bound_line``) after these:
planning does not depend on shaping.
"""

from __future__ import annotations

import numpy as np

from planning.plan import Plan
from sim.layout import EE, GRASP


def summary_lines(plan: Plan) -> list[str]:
    """Lines describing ``plan``: task, example, length, per-stage timings, phases, final object distance."""
    sc = plan.scene
    ex = sc.example
    steps = np.abs(np.diff(plan.states[:, EE], axis=0))
    lines = [
        f"task {plan.task}, example {ex.name}: end effector {tuple(ex.ee_start)}, object {tuple(ex.object_start)}, "
        f"goal {tuple(ex.goal)}",
        f"plan length L = {len(plan)} states ({len(plan) - 1} control steps of {plan.control_step_s} s); "
        f"largest step {steps.max() if steps.size else 0.0:.4f} per axis (limit {sc.control.max_step})",
    ]
    if plan.timings_s:
        stages = ", ".join(f"{k} {v:.3f} s" for k, v in plan.timings_s.items())
        lines.append(f"planning time: {stages}")
    if plan.phases:
        lines.append("phases: " + ", ".join(f"{p['name']} [{p['start']}..{p['end']}]" for p in plan.phases))
    if plan.joint_velocities is not None and plan.joint_trajectory is not None:
        lines.append(_joint_line(plan, plan.joint_velocities, plan.joint_trajectory))
    if "grasp" in plan.layout:
        flag = plan.states[:, GRASP]
        at = int(np.argmax(flag > 0.5)) if flag.max() > 0.5 else None
        lines.append(f"grasp at state {at}" if at is not None else "no grasp in the plan")
    lines.append(
        f"final object distance to goal: {plan.final_distance:.4f} (goal tolerance {sc.goal_tolerance})"
    )
    if plan.seed is not None or plan.source:
        lines.append(f"source {plan.source}, seed {plan.seed}")
    return lines


def _joint_line(plan: Plan, velocities: np.ndarray, limits: dict) -> str:
    """The joint trajectory's fastest joint against its limit and its closest approach to a position limit."""
    v = np.abs(velocities) / np.asarray(limits["velocity_limits_rad_s"])
    q = plan.joints
    assert q is not None
    bounds = np.asarray(limits["position_limits_rad"])
    room = float(np.minimum(q - bounds[:, 0], bounds[:, 1] - q).min())
    j = int(np.unravel_index(np.argmax(v), v.shape)[1])
    return (
        f"joint trajectory: fastest joint q{j + 1} at {v.max():.0%} of its velocity limit; closest to a position "
        f"limit: {room:.3f} rad"
    )
