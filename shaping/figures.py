"""Figures of the shaping functions: the toy example (paper Fig. 1 b, c) and slices of Phi_FV (paper Fig. 7).

Headless: figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas (no
pyplot, no display) and written atomically (``sim.atomic_file``: a temporary file, then a rename).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from planning.plan import Plan
from shaping.rewards import RewardShaper, sigma_value
from shaping.toy import ACTIONS, SHAPINGS, ToyConfig, toy_tables
from sim.atomic_file import atomic_open
from sim.layout import EE, EE_XY, OBJ_XY
from sim.scene import BoxObject, Scene

logger = logging.getLogger(__name__)

PANDA_FINGERTIP_RADIUS = 0.015  # m: the marker of a Panda plan's end effector (its closed fingertips)
SHAPING_TITLES = {"none": "no shaping", "pb": "PB-RS", "fv": "FV-RS"}


def save_png(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` as PNG atomically: a temporary file in the same folder, then a rename."""
    path = Path(path)
    FigureCanvasAgg(fig)
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=dpi)
    logger.info("wrote %s", path)
    return path


TABLE_CMAP = "RdBu"


def text_colour(rgba: tuple[float, ...]) -> str:
    """Black or white, whichever reads better on a cell of colour ``rgba``.

    The one of higher WCAG contrast ratio with the cell: black above a relative luminance of
    about 0.18 (where both contrast 4.6:1), so every number is at least 4.5:1 (WCAG AA).
    """
    luminance = relative_luminance(rgba)
    return "black" if (luminance + 0.05) / 0.05 >= 1.05 / (luminance + 0.05) else "white"


def relative_luminance(rgba: tuple[float, ...]) -> float:
    """WCAG 2 relative luminance of an sRGB colour (components in 0..1): 0 black, 1 white."""
    lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgba[:3]]
    return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]


def toy_figure(cfg: ToyConfig | None = None) -> Figure:
    """Fig. 1 (b, c): reward tables (top row) and Q tables of pi = right (bottom row), one column per shaping."""
    cfg = (cfg or ToyConfig()).validate()
    rewards, q = toy_tables(cfg)
    fig = Figure(figsize=(4.0 * len(SHAPINGS), 5.2), layout="constrained")
    axes = fig.subplots(2, len(SHAPINGS))
    rows = (("reward R(s, a)", "R(s, a)", rewards), ("Q(s, a), pi(s) = right", "Q(s, a)", q))
    for row, (label, bar, tables) in enumerate(rows):
        vmax = max(1e-9, max(float(np.abs(t).max()) for t in tables.values()))
        for col, name in enumerate(SHAPINGS):
            ax = axes[row, col]
            t = tables[name].T  # actions as rows, states as columns
            image = ax.imshow(t, cmap=TABLE_CMAP, vmin=-vmax, vmax=vmax, aspect="auto")
            for (i, j), v in np.ndenumerate(t):
                ax.text(
                    j, i, f"{v:.2f}".replace("-0.00", "0.00"), ha="center", va="center", fontsize=8,
                    color=text_colour(image.cmap(image.norm(v))),
                )  # fmt: skip
            ax.set_xticks(range(cfg.n_states))
            ax.set_xticklabels(
                [
                    ("S" if s == cfg.start_cell else "F" if s == cfg.finish_cell else str(s))
                    for s in range(cfg.n_states)
                ]
            )
            ax.set_yticks(range(len(ACTIONS)))
            ax.set_yticklabels(ACTIONS)
            ax.set_title(f"{SHAPING_TITLES[name]}: {label}", fontsize=9)
        fig.colorbar(image, ax=list(axes[row]), shrink=0.9, label=bar)
    fig.suptitle(
        f"toy chain: {cfg.n_states} cells, start S = {cfg.start_cell}, flag F = {cfg.finish_cell}, "
        f"gamma = {cfg.gamma}, two {cfg.episode_steps}-step rollouts (right, left)",
        fontsize=10,
    )
    return fig


def potential_slices(
    plan: Plan,
    indices: list[int],
    vary: Literal["ee", "object"] = "ee",
    ee_z: float = 0.14,
    sigma: float | None = None,
    resolution: int = 121,
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Phi_FV on an x-y grid over the table for each plan index in ``indices``.

    ``vary="ee"`` (paper Fig. 7's caption): the object is fixed at its planned pose
    p_i (position, orientation and, for pick-and-place, grasp flag) and the end
    effector moves over the grid at height ``ee_z``. ``vary="object"``: the end
    effector is fixed at its planned position p_i and the object's x-y moves over
    the grid at p_i's object height. ``sigma`` None: the task's (``shaping.rewards.default_sigma``).
    Returns (xs, ys, [Phi grid (ny, nx) per index]).
    """
    half_x, half_y = plan.scene.table.half_size[:2]
    xs = np.linspace(-half_x, half_x, resolution)
    ys = np.linspace(-half_y, half_y, resolution)
    gx, gy = np.meshgrid(xs, ys)
    shaper = RewardShaper(plan, mode="fv", sigma=sigma)
    grids = []
    for i in indices:
        states = np.repeat(plan.states[i][None, :], gx.size, axis=0)
        if vary == "ee":
            states[:, EE] = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, ee_z)])
        else:
            states[:, OBJ_XY] = np.column_stack([gx.ravel(), gy.ravel()])
        grids.append(shaper.potential(states).reshape(gx.shape))
    return xs, ys, grids


def potential_slices_figure(
    plan: Plan,
    indices: list[int],
    vary: Literal["ee", "object"] = "ee",
    ee_z: float = 0.14,
    sigma: float | None = None,
    resolution: int = 121,
) -> Figure:
    """Paper Fig. 7: one panel of Phi_FV per plan index, each with its own colour scale."""
    sigma = sigma_value(sigma, plan.task)
    xs, ys, grids = potential_slices(plan, indices, vary, ee_z, sigma, resolution)
    scene = plan.scene
    fig = Figure(figsize=(4.6 * len(indices), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(indices)))
    extent = (xs[0], xs[-1], ys[0], ys[-1])
    for ax, i, grid in zip(axes, indices, grids):
        im = ax.imshow(grid, origin="lower", extent=extent, cmap="viridis")
        fig.colorbar(im, ax=ax, shrink=0.85, label="Phi_FV")
        ee_path, obj_path = plan.states[:, EE_XY], plan.states[:, OBJ_XY]
        ax.plot(*ee_path.T, color="white", lw=1.0, label="planned end effector")
        ax.plot(*obj_path.T, color="orange", lw=1.0, ls="--", label="planned object")
        gx, gy = scene.example.goal
        ax.add_patch(Circle((gx, gy), scene.goal_tolerance, fill=False, color="lime", lw=1.5))
        (ex, ey), (ox, oy) = plan.states[i][EE_XY], plan.states[i][OBJ_XY]
        if vary == "ee":
            o = scene.object
            w, h = (o.size_x, o.size_y) if isinstance(o, BoxObject) else (2 * o.radius, 2 * o.radius)
            ax.add_patch(Rectangle((ox - w / 2, oy - h / 2), w, h, color="0.25", alpha=0.8))
            ax.set_title(f"object at p_{i}, end effector at z = {ee_z}", fontsize=9)
        else:
            radius = scene.ee.radius if isinstance(scene, Scene) else PANDA_FINGERTIP_RADIUS
            ax.add_patch(Circle((ex, ey), radius, color="0.25"))
            ax.set_title(f"end effector at p_{i}, object x-y varying", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    axes[0].legend(loc="lower left", fontsize=7)
    fig.suptitle(
        f"Phi_FV (sigma = {sigma}) of a {scene.task} plan, L = {len(plan)}, example {scene.example.name}",
        fontsize=10,
    )
    return fig
