"""Time-optimal retiming of end-effector paths with toppra, sampled at the control step.

Limits (per axis, world frame):

- velocity: ``max_step / step_s`` (0.1 m per 0.5 s step = 0.2 m/s), given to toppra
  ``velocity_margin`` lower (0.95) because toppra's constraints hold only at its
  grid points;
- acceleration: ``accel_m_s2`` = 0.2 m/s^2 by default, i.e. the end effector
  reaches full speed in 1 s (two control steps) and a step's displacement changes
  by at most about 0.05 m from one step to the next. Faster would add nothing
  (a stop costs about one step already); slower lengthens every plan.

A path is split at sharp corners (turn above ``corner_deg``); the end effector stops
there, so the sampled states lie on the polyline exactly and straight pieces stay
straight. Each piece is densified (cubic splines through sparse vertices stray
from the polyline), splined, retimed, and sampled at ``n = ceil(T / step_s)``
evenly spaced times (the duration rounded up to whole steps, which only slows it
down). A post-check guarantees that no step exceeds ``max_step`` per axis, adding
steps where round-off broke it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import toppra
import toppra.algorithm as ta_algorithm
import toppra.constraint as ta_constraint

from planning.errors import PlanningError
from sim.scene import Control

logger = logging.getLogger(__name__)
toppra.setup_logging("WARNING")

_STEP_SLACK = 1e-9


@dataclass(frozen=True)
class RetimeSettings:
    """Settings of :class:`Retimer` (see the module docstring for the choice of limits)."""

    accel_m_s2: float = 0.2
    velocity_margin: float = 0.95
    corner_deg: float = 20.0
    densify_m: float = 0.02


class Retimer:
    """Retime a 3-D end-effector path under per-axis velocity and acceleration limits; sample it at the control step."""

    def __init__(self, control: Control, settings: RetimeSettings | None = None) -> None:
        self.control = control
        self.settings = settings or RetimeSettings()
        self.max_step = float(control.max_step)
        self.dt = float(control.step_s)

    def retime(self, path: np.ndarray) -> np.ndarray:
        """Samples (M x 3) of ``path`` (N x 3) at the control step: first = path[0], last = path[-1].

        No step moves more than ``max_step`` along any axis.
        """
        path = _dedupe(np.asarray(path, dtype=float))
        if len(path) == 1:
            return path.copy()
        out = [path[:1]]
        for piece in _split_at_corners(path, self.settings.corner_deg):
            out.append(self._retime_piece(piece)[1:])
        samples = np.concatenate(out)
        steps = np.abs(np.diff(samples, axis=0))
        # _retime_piece guarantees it; keep the contract.
        if steps.size and steps.max() > self.max_step + _STEP_SLACK:
            raise PlanningError(f"retiming produced a step of {steps.max():.6f} > {self.max_step}")
        return samples

    def _retime_piece(self, piece: np.ndarray) -> np.ndarray:
        extent = np.abs(piece[-1] - piece[0]).max()
        if len(piece) == 2 and extent <= self.max_step:
            return piece.copy()  # one step does it; nothing to retime
        dense = _densify(piece, self.settings.densify_m)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        spline = toppra.SplineInterpolator(s, dense, bc_type="natural")
        v = self.settings.velocity_margin * self.max_step / self.dt
        a = self.settings.accel_m_s2
        constraints = [
            ta_constraint.JointVelocityConstraint(np.array([[-v, v]] * 3)),
            ta_constraint.JointAccelerationConstraint(np.array([[-a, a]] * 3)),
        ]
        algo = ta_algorithm.TOPPRA(constraints, spline, parametrizer="ParametrizeConstAccel")
        traj = algo.compute_trajectory(0.0, 0.0)
        if traj is None:
            raise PlanningError(f"toppra found no time parametrisation for a path of {len(piece)} vertices")
        duration = float(traj.duration)
        n = max(1, math.ceil(duration / self.dt - 1e-9))
        for _ in range(50):
            samples = np.asarray(traj(np.linspace(0.0, duration, n + 1)), dtype=float)
            samples[0], samples[-1] = piece[0], piece[-1]
            if np.abs(np.diff(samples, axis=0)).max() <= self.max_step + _STEP_SLACK:
                return samples
            n += 1  # toppra's limits hold at grid points only; a longer sampling slows the path down
        raise PlanningError("retimed path keeps exceeding the step limit")


def _dedupe(path: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    keep = [0]
    for i in range(1, len(path)):
        if np.linalg.norm(path[i] - path[keep[-1]]) > tol:
            keep.append(i)
    return path[keep]


def _split_at_corners(path: np.ndarray, corner_deg: float) -> list[np.ndarray]:
    cos_limit = math.cos(math.radians(corner_deg))
    pieces, start = [], 0
    for i in range(1, len(path) - 1):
        a, b = path[i] - path[i - 1], path[i + 1] - path[i]
        if float(a @ b) < cos_limit * np.linalg.norm(a) * np.linalg.norm(b):
            pieces.append(path[start : i + 1])
            start = i
    pieces.append(path[start:])
    return pieces


def _densify(piece: np.ndarray, spacing: float) -> np.ndarray:
    pts = [piece[:1]]
    for a, b in zip(piece[:-1], piece[1:]):
        n = max(3 if len(piece) == 2 else 1, math.ceil(np.linalg.norm(b - a) / spacing))
        pts.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(pts)
