"""Figures of a plan, like the paper's Fig. 2b: the top view (table, paths, start, goal, tolerance) and,
for pick-and-place, the heights along the plan (the lift and put-down a top view cannot show).

Headless: drawn on ``matplotlib.figure.Figure`` with the Agg canvas (no pyplot, no display),
written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from planning.plan import Plan
from sim.atomic_file import atomic_path
from sim.layout import EE as EE_POS
from sim.layout import EE_XY, GRASP, OBJ_POS, OBJ_XY
from sim.scene import BoxObject

EE, OBJECT, GOAL = "tab:blue", "tab:orange", "tab:green"


def plan_figure(plan: Plan) -> Any:
    """The plan's figure: the top view, with a heights panel beside it for pick-and-place.

    One legend, below the axes and their labels, names what both panels draw, so it covers neither the
    goal, a path nor the heights panel's "grasped" label.
    """
    from matplotlib.figure import Figure

    heights = "grasp" in plan.layout  # pick-and-place, the sphere's or the Panda's
    fig = Figure(figsize=(11.5 if heights else 7.0, 5.2), layout="constrained")
    if heights:
        top, side = fig.subplots(1, 2, width_ratios=[1.0, 0.9])
    else:
        top, side = fig.subplots(1, 1), None
    _top_view(top, plan)
    handles, labels = top.get_legend_handles_labels()
    if side is not None:
        _heights(side, plan)
        more, names = side.get_legend_handles_labels()
        handles, labels = handles + more, labels + names
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=7, framealpha=0.9)
    fig.suptitle(f"{plan.task} plan, example {plan.scene.example.name}: L = {len(plan)}")
    return fig


def _top_view(ax: Any, plan: Plan) -> None:
    import matplotlib.patches as mpatches

    sc, s = plan.scene, plan.states
    tx, ty, _ = sc.table.half_size
    ax.add_patch(mpatches.Rectangle((-tx, -ty), 2 * tx, 2 * ty, fill=False, lw=1.5, ec="0.3", label="table"))
    o = sc.object
    start = sc.example.object_start
    shape: mpatches.Patch
    if isinstance(o, BoxObject):
        shape = mpatches.Rectangle(
            (start[0] - o.half_size[0], start[1] - o.half_size[1]), o.size_x, o.size_y, fc=OBJECT, alpha=0.35
        )
    else:
        shape = mpatches.Circle((start[0], start[1]), o.radius, fc=OBJECT, alpha=0.35)
    ax.add_patch(shape)
    gx, gy = sc.example.goal
    ax.add_patch(
        mpatches.Circle(
            (gx, gy), sc.goal_tolerance, fill=False, ec=GOAL, lw=1.5, ls="--", label="goal tolerance"
        )
    )
    ax.plot(*s[:, EE_XY].T, "-o", ms=2, lw=0.8, color=EE, label="end effector", zorder=3)
    ax.plot(*s[:, OBJ_XY].T, "-o", ms=2.5, lw=1.5, color=OBJECT, label="object")
    ax.plot(*sc.example.ee_start[:2], "s", color=EE, ms=7, label="end-effector start")
    ax.plot(*start, "s", color=OBJECT, ms=7, label="object start")
    ax.plot(gx, gy, "*", color=GOAL, ms=12, label="goal", zorder=4)
    ax.set_xlim(-tx - 0.1, tx + 0.1)
    ax.set_ylim(-ty - 0.1, ty + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("top view")


def _heights(ax: Any, plan: Plan) -> None:
    s = plan.states
    steps = np.arange(len(plan))
    ax.plot(steps, s[:, EE_POS][:, 2], "-o", ms=2, lw=0.8, color=EE, label="end effector z")
    ax.plot(steps, s[:, OBJ_POS][:, 2], "-o", ms=2.5, lw=1.5, color=OBJECT, label="object z")
    held = s[:, GRASP] > 0.5
    if held.any():
        first = int(np.argmax(held))
        ax.axvspan(first, len(plan) - 1, color="0.85", zorder=0, label="grasped")
        ax.text(first, ax.get_ylim()[1], " grasped", va="top", ha="left", fontsize=8, color="0.35")
    ax.axhline(plan.scene.object.rest_z, color=GOAL, lw=0.8, ls="--", label="object at rest on the table")
    ax.set_xlabel("plan step k")
    ax.set_ylabel("height z (m, table top z = 0)")
    ax.set_title("heights along the plan")
    ax.grid(alpha=0.3)


def plot_top_view(plan: Plan, path: str | os.PathLike) -> Path:
    """Draw :func:`plan_figure` into an image file (format from the suffix), written atomically, headless."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plan_figure(plan)
    FigureCanvasAgg(fig)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    return path
