"""Top view of a plan, like the paper's Fig. 2b: table outline, end-effector and object paths, start, goal, tolerance."""

from __future__ import annotations

import os
from pathlib import Path

from planning.plan import Plan
from sim.atomic_file import atomic_path
from sim.scene import BoxObject


def plot_top_view(plan: Plan, path: str | os.PathLike) -> Path:
    """Draw ``plan`` from above into an image file (format from the suffix), written atomically, headless."""
    import matplotlib

    matplotlib.use("Agg")  # headless: no display on CI or the cluster
    import matplotlib.patches as mpatches
    import matplotlib.pyplot as plt

    sc = plan.scene
    s = plan.states
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    tx, ty = sc.table.size_x / 2, sc.table.size_y / 2
    ax.add_patch(mpatches.Rectangle((-tx, -ty), 2 * tx, 2 * ty, fill=False, lw=1.5, ec="0.3", label="table"))
    o = sc.object
    start = sc.example.object_start
    if isinstance(o, BoxObject):
        shape = mpatches.Rectangle(
            (start[0] - o.size_x / 2, start[1] - o.size_y / 2),
            o.size_x,
            o.size_y,
            fc="tab:orange",
            alpha=0.35,
        )
    else:
        shape = mpatches.Circle(start, o.radius, fc="tab:orange", alpha=0.35)
    ax.add_patch(shape)
    gx, gy = sc.example.goal
    ax.add_patch(
        mpatches.Circle(
            (gx, gy), sc.goal_tolerance, fill=False, ec="tab:green", lw=1.5, ls="--", label="goal tolerance"
        )
    )
    ax.plot(s[:, 0], s[:, 1], "-o", ms=2, lw=0.8, color="tab:blue", label="end effector", zorder=3)
    ax.plot(s[:, 3], s[:, 4], "-o", ms=2.5, lw=1.5, color="tab:orange", label="object")
    ax.plot(*sc.example.ee_start[:2], "s", color="tab:blue", ms=7, label="end-effector start")
    ax.plot(*start, "s", color="tab:orange", ms=7, label="object start")
    ax.plot(gx, gy, "*", color="tab:green", ms=12, label="goal")
    ax.set_xlim(-tx - 0.1, tx + 0.1)
    ax.set_ylim(-ty - 0.1, ty + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{plan.task} plan, example {sc.example.name}: L = {len(plan)}")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)
    return path
