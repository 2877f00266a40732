"""Time-optimal retiming of the Panda's joint paths with toppra, sampled at the control step: the shared
retimer (``planning.retime.PathRetimer``) under the arm's limits.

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
pinocchio's forward kinematics), so toppra handles all four as one problem, on a grid
``grid_step_m`` apart. toppra's constraints hold at its grid points only, hence the margins; the
sampled trajectory is checked after: no step moves the end effector more than ``max_step`` along
an axis, nor a joint faster than its velocity limit (a longer sampling slows the path down until
none does). A path is split where the end effector turns by more than ``corner_deg``; it stops there.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
import toppra
import toppra.constraint as ta_constraint

from planning.panda_arm import PandaArmModel
from planning.retime import PathRetimer, Trajectory
from sim.scene import Control

logger = logging.getLogger(__name__)

# Franka Emika's documented joint acceleration limits (rad/s^2), joints 1-7 ("Robot and interface
# specifications", FCI documentation); the example-robot-data URDF, as any URDF, has none.
PANDA_JOINT_ACCELERATION_LIMITS = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)


@dataclass(frozen=True)
class PandaRetimeSettings:
    """Settings of :class:`PandaRetimer` (see the module docstring for the choice of limits)."""

    joint_margin: float = 0.9  # fraction of the joint velocity and acceleration limits given to toppra
    velocity_margin: float = 0.95  # fraction of max_step / step_s given to toppra per axis
    accel_m_s2: float = 1.0
    corner_deg: float = 20.0
    grid_step_m: float = 0.004  # toppra's grid spacing along the end-effector path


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

    def compute_constraint_params(
        self, path: toppra.SplineInterpolator, gridpoints: np.ndarray
    ) -> tuple[np.ndarray | None, ...]:
        return super().compute_constraint_params(_EndEffectorPath(path, self._arm), gridpoints)


class _EndEffectorAccelerationConstraint(ta_constraint.JointAccelerationConstraint):
    """Per-axis end-effector acceleration bounds (m/s^2) along a joint path."""

    def __init__(self, limit: float, arm: PandaArmModel) -> None:
        super().__init__(np.array([[-limit, limit]] * 3))
        self._arm = arm

    def compute_constraint_params(
        self, path: toppra.SplineInterpolator, gridpoints: np.ndarray, *args: Any, **kwargs: Any
    ) -> tuple[np.ndarray | None, ...]:
        return super().compute_constraint_params(
            _EndEffectorPath(path, self._arm), gridpoints, *args, **kwargs
        )


class PandaRetimer(PathRetimer):
    """Retime joint paths under the arm's joint and end-effector limits; sample them at the control step."""

    distinct_m = 1e-9
    one_step = 0.5

    def __init__(
        self, arm: PandaArmModel, control: Control, settings: PandaRetimeSettings | None = None
    ) -> None:
        self.arm = arm
        self.settings = settings or PandaRetimeSettings()
        super().__init__(control, self.settings.corner_deg)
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
        return self.trajectory(joints, self.positions(joints) if points is None else points)

    def constraints(self) -> list[Any]:
        """The joint velocity and acceleration limits and the end effector's per-axis ones."""
        return self._constraints

    def positions(self, joints: np.ndarray) -> np.ndarray:
        """End-effector positions by forward kinematics."""
        return np.array([self.arm.ee_position(q) for q in joints])

    def steps_ok(self, joints: np.ndarray) -> bool:
        """Whether no joint moves faster than its velocity limit from one sample to the next."""
        return bool(np.all(np.abs(np.diff(joints, axis=0)) <= self.joint_velocity_limit * self.dt))

    def gridpoints(self, length: float) -> np.ndarray:
        """Points ``grid_step_m`` apart (at least 20) along the end-effector path."""
        return np.linspace(0.0, length, max(20, math.ceil(length / self.settings.grid_step_m) + 1))
