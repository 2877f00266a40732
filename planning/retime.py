"""Time-optimal retiming with toppra, sampled at the control step: the one retimer of every robot
(:class:`PathRetimer`), and the sphere's (:class:`Retimer`).

A path is the robot's configurations (N x d) and the end effector's positions along them (N x 3;
for the sphere, its configuration is its position). It is split where the end effector turns by
more than ``corner_deg``, and it stops there, so the sampled states lie on a polyline exactly and
straight pieces stay straight. Each piece is splined over the end effector's arc length,
retimed from rest to rest under the robot's limits (:meth:`PathRetimer.constraints`), and sampled
at ``n = ceil(T / step_s)`` evenly spaced times (the duration rounded up to whole steps, which
only slows it down). toppra's constraints hold only at its grid points, hence margins on the
limits; a post-check guarantees that no step moves the end effector more than ``max_step`` along
an axis (nor breaks the robot's own step check), adding steps where round-off broke it.

The sphere's limits (per axis, world frame):

- velocity: ``max_step / step_s`` (0.1 m per 0.5 s step = 0.2 m/s), given to toppra
  ``velocity_margin`` lower (0.95);
- acceleration: ``accel_m_s2`` = 0.2 m/s^2 by default, i.e. the end effector
  reaches full speed in 1 s (two control steps) and a step's displacement changes
  by at most about 0.05 m from one step to the next. Faster would add nothing
  (a stop costs about one step already); slower lengthens every plan.

Its pieces are densified before splining (cubic splines through sparse vertices stray from the
polyline). The Panda's retimer is ``planning.panda_retime``.
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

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
class Trajectory:
    """A retimed path sampled every control step: the configurations ``joints`` (M x d), their velocities
    ``velocities`` (M x d, per second) and the end-effector positions ``points`` (M x 3, world frame)."""

    joints: np.ndarray
    velocities: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return len(self.joints)

    def select(self, keep: np.ndarray) -> Trajectory:
        """The samples that the boolean mask (or index array) ``keep`` selects."""
        return Trajectory(self.joints[keep], self.velocities[keep], self.points[keep])

    @staticmethod
    def concatenate(parts: list[Trajectory]) -> Trajectory:
        """One trajectory of ``parts`` that share their boundary samples (each later part's first is dropped)."""
        first, rest = parts[0], parts[1:]
        return Trajectory(
            np.concatenate([first.joints, *(p.joints[1:] for p in rest)]),
            np.concatenate([first.velocities, *(p.velocities[1:] for p in rest)]),
            np.concatenate([first.points, *(p.points[1:] for p in rest)]),
        )


class PathRetimer(ABC):
    """Retime a robot's path under its limits and sample it at the control step (see the module docstring).

    A robot supplies its toppra constraints, the end-effector positions of configurations, and what
    else a sampled step must keep; ``distinct_m`` (end-effector positions closer than this are one:
    toppra's path parameter must increase) and ``one_step`` (a two-point piece whose end effector moves
    at most this fraction of ``max_step`` along every axis is one step, not retimed).
    """

    distinct_m: float
    one_step: float

    def __init__(self, control: Control, corner_deg: float) -> None:
        self.max_step = float(control.max_step)
        self.dt = float(control.step_s)
        self.corner_deg = corner_deg

    @abstractmethod
    def constraints(self) -> list[Any]:
        """toppra's constraints on the path of configurations."""

    @abstractmethod
    def positions(self, joints: np.ndarray) -> np.ndarray:
        """End-effector positions (M x 3) of configurations (M x d)."""

    def steps_ok(self, joints: np.ndarray) -> bool:
        """Whether sampled configurations (one a control step) keep the robot's own step limits."""
        return True

    def refine(self, joints: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The configurations and end-effector positions of a piece that toppra's spline goes through."""
        return joints, points

    def gridpoints(self, length: float) -> np.ndarray | None:
        """toppra's grid along a piece's end-effector arc length ``length`` (None: toppra's own)."""
        return None

    def trajectory(self, joints: np.ndarray, points: np.ndarray) -> Trajectory:
        """Samples, every control step, of the path of configurations ``joints`` (N x d) retimed from rest to
        rest, stopping where its end-effector path ``points`` (N x 3) turns sharply.

        The first and last samples are the path's ends; no step moves the end effector more than
        ``max_step`` along any axis.
        """
        joints = np.asarray(joints, dtype=np.float64)
        points = np.asarray(points, dtype=np.float64)
        keep = _distinct(points, self.distinct_m)
        joints, points = joints[keep], points[keep]
        if len(joints) == 1:
            return Trajectory(joints.copy(), np.zeros_like(joints), points.copy())
        traj = Trajectory.concatenate(
            [
                self._retime_piece(joints[a : b + 1], points[a : b + 1])
                for a, b in _pieces(points, self.corner_deg)
            ]
        )
        steps = np.abs(np.diff(traj.points, axis=0))
        # _retime_piece guarantees it; keep the contract.
        if steps.size and steps.max() > self.max_step + _STEP_SLACK:
            raise PlanningError(f"retiming produced a step of {steps.max():.6f} > {self.max_step}")
        return traj

    def _retime_piece(self, joints: np.ndarray, points: np.ndarray) -> Trajectory:
        if len(joints) == 2 and np.abs(points[1] - points[0]).max() <= self.one_step * self.max_step:
            # One step (a stand-off, a retreat): nothing for toppra to time.
            return Trajectory(joints.copy(), np.zeros_like(joints), points.copy())
        first, last = joints[0], joints[-1]
        q_path, p_path = self.refine(joints, points)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p_path, axis=0), axis=1))])
        path = toppra.SplineInterpolator(s, q_path, bc_type="natural")
        algo = ta_algorithm.TOPPRA(
            self.constraints(), path, gridpoints=self.gridpoints(s[-1]), parametrizer="ParametrizeConstAccel"
        )
        traj = algo.compute_trajectory(0.0, 0.0)
        if traj is None:
            raise PlanningError(f"toppra found no time parametrisation for a path of {len(joints)} points")
        duration = float(traj.duration)
        n = max(1, math.ceil(duration / self.dt - 1e-9))
        for _ in range(50):
            t = np.linspace(0.0, duration, n + 1)
            q = np.asarray(traj(t), dtype=np.float64)
            q[0], q[-1] = first, last
            stretch = duration / (n * self.dt)  # sampling n steps of dt slows the path by this factor
            v = np.asarray(traj(t, 1), dtype=np.float64) * stretch
            v[0] = v[-1] = 0.0
            p = self.positions(q)
            if np.abs(np.diff(p, axis=0)).max() <= self.max_step + _STEP_SLACK and self.steps_ok(q):
                return Trajectory(q, v, p)
            n += 1  # toppra's limits hold at grid points only; a longer sampling slows the path down
        raise PlanningError("the retimed path keeps exceeding the step limit")


@dataclass(frozen=True)
class RetimeSettings:
    """Settings of :class:`Retimer` (see the module docstring for the choice of limits)."""

    accel_m_s2: float = 0.2
    velocity_margin: float = 0.95
    corner_deg: float = 20.0
    densify_m: float = 0.02


class Retimer(PathRetimer):
    """Retime a 3-D end-effector path under per-axis velocity and acceleration limits; sample it at the control step."""

    distinct_m = 1e-12
    one_step = 1.0

    def __init__(self, control: Control, settings: RetimeSettings | None = None) -> None:
        self.control = control
        self.settings = settings or RetimeSettings()
        super().__init__(control, self.settings.corner_deg)
        v = self.settings.velocity_margin * self.max_step / self.dt
        a = self.settings.accel_m_s2
        self._constraints = [
            ta_constraint.JointVelocityConstraint(np.array([[-v, v]] * 3)),
            ta_constraint.JointAccelerationConstraint(np.array([[-a, a]] * 3)),
        ]

    def retime(self, path: np.ndarray) -> np.ndarray:
        """Samples (M x 3) of ``path`` (N x 3) at the control step: first = path[0], last = path[-1].

        No step moves more than ``max_step`` along any axis.
        """
        path = np.asarray(path, dtype=np.float64)
        return self.trajectory(path, path).points

    def constraints(self) -> list[Any]:
        """Per-axis velocity and acceleration bounds of the end effector."""
        return self._constraints

    def positions(self, joints: np.ndarray) -> np.ndarray:
        """The sphere's configurations are its positions."""
        return joints

    def refine(self, joints: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The piece densified to ``densify_m``: a spline through sparse vertices strays from the polyline."""
        dense = _densify(points, self.settings.densify_m)
        return dense, dense


def _distinct(points: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the points that differ from the previous kept one by more than ``tol``, the last point's
    index last (the path ends exactly at its end)."""
    keep = [0]
    for i in range(1, len(points)):
        if np.linalg.norm(points[i] - points[keep[-1]]) > tol:
            keep.append(i)
    if keep[-1] != len(points) - 1 and len(points) > 1:
        keep[-1] = len(points) - 1
    return np.array(keep)


def _pieces(points: np.ndarray, corner_deg: float) -> list[tuple[int, int]]:
    """(first, last) index of each piece between the sharp corners of a polyline."""
    cos_limit = math.cos(math.radians(corner_deg))
    out, start = [], 0
    for i in range(1, len(points) - 1):
        a, b = points[i] - points[i - 1], points[i + 1] - points[i]
        if float(a @ b) < cos_limit * np.linalg.norm(a) * np.linalg.norm(b):
            out.append((start, i))
            start = i
    out.append((start, len(points) - 1))
    return out


def _densify(piece: np.ndarray, spacing: float) -> np.ndarray:
    pts = [piece[:1]]
    for a, b in zip(piece[:-1], piece[1:]):
        n = max(3 if len(piece) == 2 else 1, math.ceil(np.linalg.norm(b - a) / spacing))
        pts.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(pts)
