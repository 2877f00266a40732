"""The Panda planner's arm model: the env's IK and forward kinematics, and fast collision checks.

One object answers what every Panda planning stage asks of the arm, all in the world frame:

- forward kinematics of the end effector (``sim.panda_robot.EE_FRAME``, between the fingertip
  pads) and how far the hand is turned from pointing down (``EE_ROTATION``, the orientation the
  env's controller holds);
- inverse kinematics with the hand pointing down: the env's own damped least-squares solver
  (``sim.panda_robot.ArmKinematics.solve``, the solver that puts the env's arm at its start),
  warm-started from the previous configuration, every result within the joint limits less the
  env's ``joint_margin``; so a path of end-effector positions becomes the joint path the env's
  controller would follow (minimum-norm steps along the one redundant degree of freedom);
- whether a configuration keeps a clearance to the table and the object: coal collision
  queries with a security margin on ``planning.panda_model``'s geometry (the links' convex
  hulls and the fingers' boxes), about 10x cheaper than its signed distances, which remain
  the tool for reporting how close a link comes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from planning.errors import PlanningError
from planning.panda_model import PandaCollisionModel
from sim.layout import IDENTITY_QUAT_WXYZ
from sim.panda_robot import EE_ROTATION, ArmKinematics
from sim.panda_scene import PandaScene

IK_TOLERANCE_M = 1e-6  # an IK solution further than this from its target (or turned more, in rad) is none


@dataclass(frozen=True)
class Clearance:
    """Clearances (m) a configuration must keep: to the table's top and to the object."""

    table: float
    object: float


class PandaArmModel:
    """Forward and inverse kinematics (hand pointing down) and collision checks of a Panda scene's arm.

    Joint vectors are the 7 arm joints in ``sim.panda_robot.ARM_JOINTS`` order (rad); the
    finger opening (m, each finger) is given per query, as the gripper is open or closed.
    """

    def __init__(self, scene: PandaScene) -> None:
        self.scene = scene
        arm = scene.arm
        self.kinematics = ArmKinematics(arm.base_xyz, arm.ik_damping, arm.joint_margin, arm.ik_iterations)
        self.collision = PandaCollisionModel(scene)
        self.lower = np.array(self.kinematics.lower, dtype=np.float64)  # URDF limits less joint_margin
        self.upper = np.array(self.kinematics.upper, dtype=np.float64)
        self.velocity_limit = np.array(self.kinematics.velocity_limit, dtype=np.float64)  # rad/s, URDF
        self._rotation = np.array(EE_ROTATION)
        self._base = np.asarray(arm.base_xyz, dtype=np.float64)
        self._ws_low = np.array(scene.workspace.low, dtype=np.float64)
        self._ws_high = np.array(scene.workspace.high, dtype=np.float64)
        geom, data = self.collision.geometry, self.collision.geometry_data
        self._object_id = geom.getGeometryId("object")
        pairs = list(geom.collisionPairs)
        self._object_pairs = [k for k, p in enumerate(pairs) if p.second == self._object_id]
        self._table_pairs = [k for k, p in enumerate(pairs) if p.second != self._object_id]
        for req in data.collisionRequests:
            req.enable_contact = False
        self._margins: Clearance | None = None
        self._object_placement = pin.SE3.Identity()

    # -- kinematics ----------------------------------------------------------------
    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """End-effector position (world frame, m) at joint positions ``q``."""
        return self.kinematics.forward(np.asarray(q, dtype=np.float64))[0]

    def tilt(self, q: np.ndarray) -> float:
        """Angle (rad) between the hand's orientation at ``q`` and the held one (pointing down)."""
        rot = self.kinematics.forward(np.asarray(q, dtype=np.float64))[1]
        return float(np.linalg.norm(pin.log3(self._rotation @ rot.T)))

    def ik(self, target: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray:
        """Joint positions that put the end effector at ``target`` with the hand pointing down, from ``q0``
        (default: the env's home posture, as for the env's start); PlanningError if out of reach."""
        r = self.kinematics.solve(np.asarray(target, dtype=np.float64), q0)
        if r.position_error > IK_TOLERANCE_M or r.rotation_error > IK_TOLERANCE_M:
            raise PlanningError(
                f"the arm cannot reach {np.round(target, 4).tolist()} with the hand pointing down within its "
                f"joint limits (the IK ends {r.position_error:.4f} m and {r.rotation_error:.4f} rad from it)"
            )
        return r.q

    def ik_path(self, points: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """Joint positions (N x 7) along end-effector ``points`` (N x 3, closely spaced), each solve
        warm-started from the previous ones, the first from ``q0``; PlanningError at the first point out of
        reach."""
        out = np.empty((len(points), 7))
        q = prev = np.asarray(q0, dtype=np.float64)
        for i, p in enumerate(np.asarray(points, dtype=np.float64)):
            # From the last step extrapolated: a third fewer iterations along a dense path.
            q, prev = self.ik(p, 2.0 * q - prev), q
            out[i] = q
        return out

    def in_workspace(self, p: np.ndarray) -> bool:
        """Whether the env lets the end effector go to ``p``: inside the workspace and the arm's reach."""
        if np.any(p < self._ws_low - 1e-9) or np.any(p > self._ws_high + 1e-9):
            return False
        return math.hypot(p[0] - self._base[0], p[1] - self._base[1]) <= self.scene.arm.max_reach + 1e-9

    # -- collisions ------------------------------------------------------------------
    def set_obstacle(self, object_position: np.ndarray | None, clearance: Clearance) -> None:
        """Where the object stands (world frame, upright; None: held, so not an obstacle) and the clearances
        that :meth:`collision_free` demands until the next call."""
        if self._margins != clearance:
            reqs = self.collision.geometry_data.collisionRequests
            for k in self._table_pairs:
                reqs[k].security_margin = clearance.table
            for k in self._object_pairs:
                reqs[k].security_margin = clearance.object
            self._margins = clearance
        data = self.collision.geometry_data
        for k in self._object_pairs:
            if object_position is None:
                data.deactivateCollisionPair(k)
            else:
                data.activateCollisionPair(k)
        if object_position is not None:
            w, x, y, z = IDENTITY_QUAT_WXYZ
            rot = pin.Quaternion(w, x, y, z).toRotationMatrix()
            self._object_placement = pin.SE3(rot, np.asarray(object_position, dtype=np.float64) - self._base)

    def collision_free(self, q: np.ndarray, finger: float) -> bool:
        """Whether every link keeps :meth:`set_obstacle`'s clearances at joint positions ``q`` with the
        fingers open ``finger`` (m)."""
        m = self.collision
        q9 = np.empty(9)
        q9[:7] = q
        q9[7:] = finger
        pin.updateGeometryPlacements(m.model, m.data, m.geometry, m.geometry_data, q9)
        m.geometry_data.oMg[self._object_id] = self._object_placement
        return not pin.computeCollisions(m.geometry, m.geometry_data, True)
