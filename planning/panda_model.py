"""The planner's kinematic and collision model of a Panda scene, built with pinocchio and coal.

The arm is the example-robot-data URDF the SAPIEN scene loads (``sim.panda_robot``): its 9
joints (7 arm joints, 2 fingers) and 17 collision geometries, each link's STL mesh taken as its
convex hull, as SAPIEN's PhysX takes it (and so that coal's distances are signed), and the
fingers' boxes. The table and the object come from the scene description. The model answers
signed distances (m, negative when penetrating) between the arm's links and the table and the
object, and the end effector's position (forward kinematics) of a joint configuration: what the
joint-space planner (OMPL in 7-D) and the contact optimiser need.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from planning.model import QuatWXYZ, object_shape, table_geometry
from sim.layout import IDENTITY_QUAT_WXYZ
from sim.panda_robot import ARM_JOINTS, EE_FRAME, package_dir, urdf_path
from sim.panda_scene import PandaScene


@dataclass(frozen=True)
class ArmDistances:
    """Smallest signed distances (m, negative when penetrating) of the arm's links, and which link."""

    arm_table: float
    arm_object: float
    closest_to_table: str
    closest_to_object: str


class PandaCollisionModel:
    """Pinocchio/coal model of a Panda scene: the arm's links against the table and the object.

    Configuration ``q`` (nq = 9): the 7 arm joints (``ARM_JOINTS`` order, rad) and the two finger
    joints (m). The arm's base stands at ``scene.arm.base_xyz`` (world frame); positions in and
    out are world-frame. The base link (link 0) stands beside the table and never moves, so it
    is left out of the pairs.
    """

    def __init__(self, scene: PandaScene) -> None:
        self.scene = scene
        self.base = np.asarray(scene.arm.base_xyz, dtype=np.float64)
        model, geom = pin.buildModelsFromUrdf(
            str(urdf_path()), package_dirs=[str(package_dir())], geometry_types=pin.COLLISION
        )
        names = tuple(model.names[i] for i in range(1, 8))
        if names != ARM_JOINTS:
            raise RuntimeError(f"unexpected Panda joints in {urdf_path()}: {names}")
        self.model, self.data = model, model.createData()
        self.ee_frame = model.getFrameId(EE_FRAME)
        self.mesh_paths = sorted(
            {g.meshPath for g in geom.geometryObjects if isinstance(g.geometry, coal.BVHModelBase)}
        )
        for g in geom.geometryObjects:
            if isinstance(g.geometry, coal.BVHModelBase):
                g.geometry.buildConvexRepresentation(False)
                g.geometry = g.geometry.convex
        arm_ids = [i for i, g in enumerate(geom.geometryObjects) if not g.name.startswith("panda_link0")]

        # The model's frame is the arm's base: world positions less the base.
        self._table_id = geom.addGeometryObject(table_geometry(scene.table, self.base))
        self._object_id = geom.addGeometryObject(
            pin.GeometryObject("object", 0, 0, pin.SE3.Identity(), object_shape(scene.object))
        )
        for i in arm_ids:
            geom.addCollisionPair(pin.CollisionPair(i, self._table_id))
            geom.addCollisionPair(pin.CollisionPair(i, self._object_id))
        pairs = list(geom.collisionPairs)
        self._table_pairs = [k for k, p in enumerate(pairs) if p.second == self._table_id]
        self._object_pairs = [k for k, p in enumerate(pairs) if p.second == self._object_id]
        self._pair_link = [geom.geometryObjects[p.first].name for p in pairs]
        self.geometry = geom
        self.geometry_data = pin.GeometryData(geom)
        for req in self.geometry_data.distanceRequests:
            req.enable_signed_distance = True

    def configuration(self, arm_q: np.ndarray, finger: float) -> np.ndarray:
        """Model configuration (nq = 9) of 7 arm joint positions and one finger opening (m, both fingers)."""
        return np.concatenate([np.asarray(arm_q, dtype=np.float64), [finger, finger]])

    def ee_position(self, q: np.ndarray) -> np.ndarray:
        """End-effector position (world frame) at configuration ``q`` (7 arm joints, optionally the fingers)."""
        q9 = np.asarray(q, dtype=np.float64)
        if q9.shape == (7,):
            q9 = self.configuration(q9, 0.0)
        pin.framesForwardKinematics(self.model, self.data, q9)
        return self.data.oMf[self.ee_frame].translation + self.base

    def distances(
        self, q: np.ndarray, object_position: np.ndarray, object_quat_wxyz: QuatWXYZ = IDENTITY_QUAT_WXYZ
    ) -> ArmDistances:
        """Smallest signed distances of the arm's links to the table and to the object at the given pose."""
        q = np.asarray(q, dtype=np.float64)
        pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data, q)
        w, x, y, z = object_quat_wxyz
        rot = pin.Quaternion(w, x, y, z).toRotationMatrix()
        self.geometry_data.oMg[self._object_id] = pin.SE3(rot, np.asarray(object_position, float) - self.base)
        pin.computeDistances(self.geometry, self.geometry_data)
        res = self.geometry_data.distanceResults
        kt = min(self._table_pairs, key=lambda k: res[k].min_distance)
        ko = min(self._object_pairs, key=lambda k: res[k].min_distance)
        return ArmDistances(
            res[kt].min_distance, res[ko].min_distance, self._pair_link[kt], self._pair_link[ko]
        )
