"""Time-optimal retiming of the Panda's joint paths with toppra, sampled at the control step.

A joint path (the env's IK along an end-effector polyline, ``planning.panda_arm``) is splined
in joint space over the end effector's arc length and retimed, starting and ending at rest,
under four limits:

- joint velocity: the URDF's (2.175 rad/s for joints 1-4, 2.61 for 5-7), ``joint_margin`` lower;
- joint acceleration: Franka's documented limits (:data:`PANDA_JOINT_ACCELERATION_LIMITS`; a
  URDF has none), ``joint_margin`` lower;
- end-effector velocity per world axis: ``max_step / step_s`` (0.025 m per 0.1 s step,
  0.25 m/s), ``velocity_margin`` lower: the env's action bound;
- end-effector acceleration per world axis: ``accel_m_s2`` (1 m/s^2: full speed in a
  quarter second, so a step's displacement changes by at most 0.01 m, 0.4 of the bound, from
  one step to the next; gentler than the joint limits allow, so the PD drives track it and a
  pushed box stays against the fingers, friction decelerating it at about 5 m/s^2).

The end-effector limits are toppra's own joint constraints applied to the end-effector path
(:class:`_EndEffectorPath`: its position, first and second derivatives along the path by
pinocchio's forward kinematics), so toppra handles all four as one problem. toppra's
constraints hold at its grid points only, hence the margins; the sampled trajectory is
checked after: no step moves the end effector more than ``max_step`` along an axis, nor a
joint faster than its velocity limit (a longer sampling slows the path down until none does).
A path is split where the end effector turns by more than ``corner_deg``; it stops there.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import toppra
import toppra.algorithm as ta_algorithm
import toppra.constraint as ta_constraint

from planning.errors import PlanningError
from planning.panda_arm import PandaArmModel
from sim.scene import Control

logger = logging.getLogger(__name__)
toppra.setup_logging("WARNING")

# Franka Emika's documented joint acceleration limits (rad/s^2), joints 1-7 ("Robot and interface
# specifications", FCI documentation); the example-robot-data URDF, as any URDF, has none.
PANDA_JOINT_ACCELERATION_LIMITS = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
_STEP_SLACK = 1e-9


@dataclass(frozen=True)
class PandaRetimeSettings:
    """Settings of :class:`PandaRetimer` (see the module docstring for the choice of limits)."""

    joint_margin: float = 0.9  # fraction of the joint velocity and acceleration limits given to toppra
    velocity_margin: float = 0.95  # fraction of max_step / step_s given to toppra per axis
    accel_m_s2: float = 1.0
    corner_deg: float = 20.0
    grid_step_m: float = 0.004  # toppra's grid spacing along the end-effector path


@dataclass(frozen=True)
class Trajectory:
    """A retimed joint trajectory sampled every control step: ``joints`` (M x 7, rad), ``velocities``
    (M x 7, rad/s) and the end-effector positions ``points`` (M x 3, world frame, forward kinematics)."""

    joints: np.ndarray
    velocities: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return len(self.joints)

    @staticmethod
    def concatenate(parts: list[Trajectory]) -> Trajectory:
        """One trajectory of ``parts`` that share their boundary samples (each later part's first is dropped)."""
        first, rest = parts[0], parts[1:]
        return Trajectory(
            np.concatenate([first.joints, *(p.joints[1:] for p in rest)]),
            np.concatenate([first.velocities, *(p.velocities[1:] for p in rest)]),
            np.concatenate([first.points, *(p.points[1:] for p in rest)]),
        )


class _EndEffectorPath:
    """The end effector's position along a joint-space toppra path, with its derivatives along the path.

    Quacks like a toppra geometric path of 3 degrees of freedom, so toppra's joint velocity and
    acceleration constraints bound the end effector's per-axis velocity and acceleration.
    """

    def __init__(self, joint_path: toppra.SplineInterpolator, arm: PandaArmModel) -> None:
        kin = arm.kinematics
        self._path = joint_path
        self._model, self._data, self._frame = kin.model, kin.data, kin.frame_id
        self.dof = 3
        self.path_interval = joint_path.path_interval

    def __call__(self, s: np.ndarray, order: int = 0) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s, dtype=np.float64))
        q, dq, ddq = self._path(s, 0), self._path(s, 1), self._path(s, 2)
        out = np.empty((len(s), 3))
        model, data, frame = self._model, self._data, self._frame
        frame_ref = pin.LOCAL_WORLD_ALIGNED
        for i in range(len(s)):
            if order == 0:
                pin.forwardKinematics(model, data, q[i])
                out[i] = pin.updateFramePlacement(model, data, frame).translation
            elif order == 1:
                pin.forwardKinematics(model, data, q[i], dq[i])
                out[i] = pin.getFrameVelocity(model, data, frame, frame_ref).linear
            else:
                # d2p/ds2 = J q'' + dJ/ds q': the frame's classical acceleration with v = q', a = q''.
                pin.forwardKinematics(model, data, q[i], dq[i], ddq[i])
                out[i] = pin.getFrameClassicalAcceleration(model, data, frame, frame_ref).linear
        return out


class _EndEffectorVelocityConstraint(ta_constraint.JointVelocityConstraint):
    """Per-axis end-effector velocity bounds (m/s) along a joint path."""

    def __init__(self, limit: float, arm: PandaArmModel) -> None:
        super().__init__(np.array([[-limit, limit]] * 3))
        self._arm = arm

    def compute_constraint_params(self, path, gridpoints):
        return super().compute_constraint_params(_EndEffectorPath(path, self._arm), gridpoints)


class _EndEffectorAccelerationConstraint(ta_constraint.JointAccelerationConstraint):
    """Per-axis end-effector acceleration bounds (m/s^2) along a joint path."""

    def __init__(self, limit: float, arm: PandaArmModel) -> None:
        super().__init__(np.array([[-limit, limit]] * 3))
        self._arm = arm

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        return super().compute_constraint_params(
            _EndEffectorPath(path, self._arm), gridpoints, *args, **kwargs
        )


class PandaRetimer:
    """Retime joint paths under the arm's joint and end-effector limits; sample them at the control step."""

    def __init__(
        self, arm: PandaArmModel, control: Control, settings: PandaRetimeSettings | None = None
    ) -> None:
        self.arm = arm
        self.settings = settings or PandaRetimeSettings()
        self.max_step = float(control.max_step)
        self.dt = float(control.step_s)
        st = self.settings
        self.joint_velocity_limit = np.array(arm.velocity_limit)  # rad/s, the URDF's
        self.joint_acceleration_limit = np.array(PANDA_JOINT_ACCELERATION_LIMITS)  # rad/s^2
        self._constraints = [
            ta_constraint.JointVelocityConstraint(st.joint_margin * self.joint_velocity_limit),
            ta_constraint.JointAccelerationConstraint(st.joint_margin * self.joint_acceleration_limit),
            _EndEffectorVelocityConstraint(st.velocity_margin * self.max_step / self.dt, arm),
            _EndEffectorAccelerationConstraint(st.accel_m_s2, arm),
        ]

    def retime(self, joints: np.ndarray, points: np.ndarray | None = None) -> Trajectory:
        """Sample, every control step, the joint path ``joints`` (N x 7) retimed from rest to rest, stopping
        where its end-effector path (``points``, N x 3; default: forward kinematics) turns sharply.

        The first and last samples are the path's ends; no step moves the end effector more than
        ``max_step`` along any axis or a joint faster than its velocity limit.
        """
        joints = np.asarray(joints, dtype=np.float64)
        if points is None:
            points = np.array([self.arm.ee_position(q) for q in joints])
        keep = _distinct(points)
        joints, points = joints[keep], points[keep]
        if len(joints) == 1:
            return Trajectory(joints.copy(), np.zeros_like(joints), points.copy())
        parts = [
            self._retime_piece(joints[a : b + 1], points[a : b + 1])
            for a, b in _pieces(points, self.settings.corner_deg)
        ]
        return Trajectory.concatenate(parts)

    def _retime_piece(self, joints: np.ndarray, points: np.ndarray) -> Trajectory:
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        if len(joints) == 2 and np.abs(points[1] - points[0]).max() <= self.max_step * 0.5:
            # One short step (a stand-off, a retreat): nothing for toppra to time.
            v = np.zeros((2, 7))
            return Trajectory(joints.copy(), v, points.copy())
        path = toppra.SplineInterpolator(s, joints, bc_type="natural")
        n_grid = max(20, math.ceil(s[-1] / self.settings.grid_step_m) + 1)
        algo = ta_algorithm.TOPPRA(
            self._constraints,
            path,
            gridpoints=np.linspace(0.0, s[-1], n_grid),
            parametrizer="ParametrizeConstAccel",
        )
        traj = algo.compute_trajectory(0.0, 0.0)
        if traj is None:
            raise PlanningError(
                f"toppra found no time parametrisation for a joint path of {len(joints)} points"
            )
        duration = float(traj.duration)
        n = max(1, math.ceil(duration / self.dt - 1e-9))
        for _ in range(50):
            t = np.linspace(0.0, duration, n + 1)
            q = np.asarray(traj(t), dtype=np.float64)
            q[0], q[-1] = joints[0], joints[-1]
            stretch = duration / (n * self.dt)  # sampling n steps of dt slows the path by this factor
            v = np.asarray(traj(t, 1), dtype=np.float64) * stretch
            v[0] = v[-1] = 0.0
            p = np.array([self.arm.ee_position(x) for x in q])
            ee_ok = np.abs(np.diff(p, axis=0)).max() <= self.max_step + _STEP_SLACK
            joint_ok = np.all(np.abs(np.diff(q, axis=0)) <= self.joint_velocity_limit * self.dt)
            if ee_ok and joint_ok:
                return Trajectory(q, v, p)
            n += 1
        raise PlanningError("the retimed joint path keeps exceeding the step or joint velocity limit")


def _distinct(points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Indices of the points that differ from the previous kept one (toppra's path parameter must increase)."""
    keep = [0]
    for i in range(1, len(points)):
        if np.linalg.norm(points[i] - points[keep[-1]]) > tol:
            keep.append(i)
    if keep[-1] != len(points) - 1 and len(points) > 1:
        keep[-1] = len(points) - 1  # end exactly at the path's end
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
