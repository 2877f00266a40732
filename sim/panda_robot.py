"""The Franka Panda: its URDF from ``example-robot-data``, its named frames and the IK controller.

The robot files come from the pinocchio team's ``example-robot-data`` package (the ``panda``
extra: ``pip install -e ".[panda]"``). Since 4.4 that package ships the robot files only, with
no Python module (the loaders, ``example-robot-data-loaders``, pin an older release and record
the directory they were built in); so the files are found through the installed distribution's
own file list (``importlib.metadata``), wherever pip put it. The one URDF loads into pinocchio
(:class:`ArmKinematics` here, and the collision model in ``planning.panda_model``) and into
SAPIEN (``sim.panda_builder``); its ``package://example-robot-data/...`` mesh paths resolve
against :func:`package_dir` in both.

Frames: the end effector is the URDF's ``panda_hand_tcp``, the point midway between the two
fingertip pads (0.1034 m beyond the hand along its axis; the pads' centres lie 0.3 mm further).
The controller holds the hand pointing straight down, fingers opening along world y.
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from sim.errors import MissingDependencyError

DISTRIBUTION: Final = "example-robot-data"
_SHARE: Final = "cmeel.prefix/share"  # where the distribution installs its data, under site-packages
_PANDA: Final = "example-robot-data/robots/panda_description"
INSTALL_HINT: Final = 'the Panda tasks need the example-robot-data package: pip install -e ".[panda]"'

ARM_JOINTS: Final = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS: Final = ("panda_finger_joint1", "panda_finger_joint2")
EE_FRAME: Final = "panda_hand_tcp"

# The SRDF's "default" posture (arm only): the hand 0.49 m above the base, pointing down.
HOME_Q: Final = (0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398)
# The end effector's orientation the controller holds (world frame): hand x along world x,
# hand z (towards the fingertips) down, so the fingers open and close along world y.
EE_ROTATION: Final = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))

FINGER_OPEN: Final = 0.04  # finger joint position (m) of an open gripper: an 8 cm gap between the pads
# Half sizes (m) of the block the two closed fingertip pads make, in world axes with the hand held in
# EE_ROTATION, centred on the end effector (the URDF's "rubber tip" boxes: 17.5 x 15.2 x 18.5 mm each,
# 7.58 mm either side of the hand's axis). Pushing, these touch the object: a push reach is the
# object's half size plus these.
PAD_HALF_SIZE: Final = (0.00875, 0.01518, 0.00925)
# The lowest other part of the gripper (the fingers' screw mounts, +-11 mm wide along x) lies this
# far above the end effector: objects lower than the end effector's height plus this meet the pads only.
MOUNT_CLEARANCE: Final = 0.024


@functools.cache
def package_dir() -> Path:
    """The directory ``package://`` mesh paths of example-robot-data's URDFs are relative to.

    Raises MissingDependencyError (with the install command) when the package is missing.
    """
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        raise MissingDependencyError(INSTALL_HINT) from None
    share = Path(str(dist.locate_file(_SHARE)))
    if not (share / _PANDA).is_dir():
        raise MissingDependencyError(
            f"{DISTRIBUTION} {dist.version} is installed but has no {_PANDA} under {share}; {INSTALL_HINT}"
        )
    return share


def urdf_path() -> Path:
    """The Panda's URDF (arm, hand and two fingers; collision meshes STL, visual meshes DAE)."""
    return package_dir() / _PANDA / "urdf" / "panda.urdf"


def srdf_path() -> Path:
    """The Panda's SRDF: link pairs that never collide, whose collisions SAPIEN then skips."""
    return package_dir() / _PANDA / "srdf" / "panda.srdf"


def have_robot_files() -> bool:
    """Whether example-robot-data is installed (tests and benchmarks skip the Panda otherwise)."""
    try:
        package_dir()
    except MissingDependencyError:
        return False
    return True


@dataclass(frozen=True)
class IKResult:
    """A converged (or given-up) inverse kinematics solve."""

    q: np.ndarray  # the 7 arm joint positions (rad)
    position_error: float  # m, end effector to target
    rotation_error: float  # rad, end effector's orientation to EE_ROTATION
    iterations: int


class ArmKinematics:
    """The arm's 7 joints in pinocchio (fingers locked; they do not move the end effector).

    Positions are in the world frame: the arm's base stands at ``base_xyz``, unrotated.
    :meth:`ik_step` is the env's controller: up to ``iterations`` damped least-squares steps
    of the 6-D task (end-effector position, and orientation held at ``EE_ROTATION``),

        dq = J^T (J J^T + damping^2 I)^-1 e,

    with e the position error (m) and the orientation error (rad, world frame) and J the
    frame Jacobian (world-aligned), stopping once |e| < ``tol``; each joint's change over the
    control step is clipped to its velocity limit times the step, and the result to its
    position limits less ``joint_margin``.
    """

    def __init__(
        self,
        base_xyz: tuple[float, ...],
        damping: float,
        joint_margin: float,
        iterations: int = 2,
        tol: float = 1e-5,
    ) -> None:
        import pinocchio as pin
        from scipy.linalg import lapack

        self._pin, self._dposv = pin, lapack.dposv
        full = pin.buildModelFromUrdf(str(urdf_path()))
        lock = [full.getJointId(name) for name in FINGER_JOINTS]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(EE_FRAME)
        names = [self.model.names[i] for i in range(1, self.model.njoints)]
        if tuple(names) != ARM_JOINTS:
            raise RuntimeError(f"unexpected Panda joints in {urdf_path()}: {names}")
        self.base = np.asarray(base_xyz, dtype=np.float64)
        self.lower = self.model.lowerPositionLimit + joint_margin
        self.upper = self.model.upperPositionLimit - joint_margin
        self.velocity_limit = np.array(self.model.velocityLimit, dtype=np.float64)
        self.iterations = int(iterations)
        self._tol_sq = float(tol) ** 2
        self._rotation = np.array(EE_ROTATION)
        self._damping_sq = np.eye(6) * float(damping) ** 2

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (world frame, m) and rotation matrix at joint positions ``q``."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        m = pin.updateFramePlacement(self.model, self.data, self.frame_id)
        return m.translation + self.base, m.rotation.copy()

    def _error_and_jacobian(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pin = self._pin
        jac = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, pin.LOCAL_WORLD_ALIGNED)
        m = self.data.oMf[self.frame_id]
        rot = pin.log3(self._rotation @ m.rotation.T)
        pos = target - self.base - m.translation
        return np.concatenate((pos, rot)), jac

    def ik_step(self, q0: np.ndarray, target: np.ndarray, dt_s: float) -> np.ndarray:
        """Joint positions that move the end effector from where ``q0`` puts it towards ``target`` in one
        control step of ``dt_s`` seconds (see the class docstring)."""
        limit = self.velocity_limit * dt_s
        low, high = np.maximum(q0 - limit, self.lower), np.minimum(q0 + limit, self.upper)
        q = q0
        for _ in range(self.iterations):
            e, jac = self._error_and_jacobian(q, target)
            if float(e @ e) < self._tol_sq:
                break
            y = self._dposv(jac @ jac.T + self._damping_sq, e)[1]
            q = np.minimum(np.maximum(q + jac.T @ y, low), high)
        return q

    def solve(
        self, target: np.ndarray, q0: np.ndarray | None = None, iterations: int = 300, tol: float = 1e-8
    ) -> IKResult:
        """Damped least-squares steps (no velocity limit) from ``q0`` (default: ``HOME_Q``) until the error
        is below ``tol``: for start configurations and reachability checks, not per control step."""
        q = np.array(HOME_Q if q0 is None else q0, dtype=np.float64)
        target = np.asarray(target, dtype=np.float64)
        done = 0
        e, jac = self._error_and_jacobian(q, target)
        while done < iterations and math.sqrt(float(e @ e)) >= tol:
            y = self._dposv(jac @ jac.T + self._damping_sq, e)[1]
            q = np.minimum(np.maximum(q + jac.T @ y, self.lower), self.upper)
            e, jac = self._error_and_jacobian(q, target)
            done += 1
        return IKResult(q, float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])), done)
