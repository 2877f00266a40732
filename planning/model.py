"""The planner's kinematic model of a scene, built with pinocchio and coal.

The end effector is three prismatic joints (x, y, z) carrying a sphere; the object
is a free flyer carrying a box or an upright cylinder (the disk); the table is a box
fixed to the world whose top face is z = 0. The model answers signed distances
(negative when penetrating) between end effector, object and table, and converts
between the env's state vector and the model configuration.

Quaternion orders differ: the env (SAPIEN) stores (w, x, y, z), pinocchio's free
flyer (x, y, z, w). Everything here takes and returns env-ordered states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeAlias

import coal
import numpy as np
import pinocchio as pin

from sim.layout import EE, IDENTITY_QUAT_WXYZ, OBJ_POS, OBJ_QUAT
from sim.scene import BoxObject, DiskObject, Scene, Table

# An orientation quaternion in (w, x, y, z) order, as IDENTITY_QUAT_WXYZ.
QuatWXYZ: TypeAlias = Sequence[float] | np.ndarray


def object_shape(o: BoxObject | DiskObject) -> coal.CollisionGeometry:
    """The object's coal shape: a box (coal takes full side lengths) or an upright cylinder (axis along the
    body's z)."""
    if isinstance(o, BoxObject):
        return coal.Box(o.size_x, o.size_y, o.size_z)
    return coal.Cylinder(o.radius, o.height)


def table_geometry(t: Table, origin: np.ndarray) -> pin.GeometryObject:
    """The table, fixed to the world with its top face at z = 0, in a model whose frame stands at ``origin``
    (world frame)."""
    placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, -t.thickness / 2]) - origin)
    return pin.GeometryObject("table", 0, 0, placement, coal.Box(t.size_x, t.size_y, t.thickness))


@dataclass(frozen=True)
class Distances:
    """Signed distances (metres, negative when penetrating) between the model's three bodies."""

    ee_object: float
    ee_table: float
    object_table: float


class KinematicModel:
    """Pinocchio/coal model of ``scene``: end-effector sphere, object, table.

    Configuration ``q`` (nq = 10): end effector (x, y, z), object position (x, y, z),
    object quaternion (x, y, z, w), all in the world frame: the env state's first ten
    coordinates (``sim.layout``'s ``EE``, ``OBJ_POS``, ``OBJ_QUAT``) with the quaternion reordered.
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        model = pin.Model()
        inertia = pin.Inertia.FromSphere(1.0, scene.ee.radius)
        parent = 0
        for name, joint in (
            ("ee_x", pin.JointModelPX()),
            ("ee_y", pin.JointModelPY()),
            ("ee_z", pin.JointModelPZ()),
        ):
            parent = model.addJoint(parent, joint, pin.SE3.Identity(), name)
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
        ee_joint = parent
        obj_joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
        o = scene.object
        model.appendBodyToJoint(obj_joint, pin.Inertia.FromBox(o.mass_kg, 0.1, 0.1, 0.1), pin.SE3.Identity())
        self.model = model
        self.data = model.createData()

        geom = pin.GeometryModel()
        self._ee_id = geom.addGeometryObject(
            pin.GeometryObject("ee", ee_joint, ee_joint, pin.SE3.Identity(), coal.Sphere(scene.ee.radius))
        )
        self._obj_id = geom.addGeometryObject(
            pin.GeometryObject("object", obj_joint, obj_joint, pin.SE3.Identity(), object_shape(o))
        )
        self._table_id = geom.addGeometryObject(table_geometry(scene.table, np.zeros(3)))
        pairs = ((self._ee_id, self._obj_id), (self._ee_id, self._table_id), (self._obj_id, self._table_id))
        for a, b in pairs:
            geom.addCollisionPair(pin.CollisionPair(a, b))
        self.geometry = geom
        self.geometry_data = pin.GeometryData(geom)
        for req in self.geometry_data.distanceRequests:
            req.enable_signed_distance = True
        self._pair_index = {frozenset(p): i for i, p in enumerate(pairs)}

    # -- state <-> configuration -----------------------------------------
    @staticmethod
    def configuration(state: np.ndarray) -> np.ndarray:
        """Model configuration q (nq = 10) of an env state (push 10-D or pick-and-place 11-D)."""
        s = np.asarray(state, dtype=np.float64)
        w, x, y, z = s[OBJ_QUAT]
        return np.concatenate([s[EE], s[OBJ_POS], [x, y, z, w]])

    @staticmethod
    def state(q: np.ndarray, grasp: float | None = None) -> np.ndarray:
        """Env state (w, x, y, z quaternion order) of a configuration; ``grasp`` appends the flag."""
        q = np.asarray(q, dtype=np.float64)
        x, y, z, w = q[OBJ_QUAT]
        tail = [] if grasp is None else [float(grasp)]
        return np.concatenate([q[EE], q[OBJ_POS], [w, x, y, z], tail])

    def configuration_at(
        self, ee: np.ndarray, obj_pos: np.ndarray, quat_wxyz: QuatWXYZ = IDENTITY_QUAT_WXYZ
    ) -> np.ndarray:
        """Configuration from an end-effector position, object position and (w, x, y, z) quaternion."""
        w, x, y, z = quat_wxyz
        return np.concatenate([np.asarray(ee, float), np.asarray(obj_pos, float), [x, y, z, w]])

    # -- distances -----------------------------------------------------------
    def distances(self, q: np.ndarray) -> Distances:
        """Signed distances at configuration ``q`` (metres; negative = penetration depth)."""
        pin.updateGeometryPlacements(
            self.model, self.data, self.geometry, self.geometry_data, np.asarray(q, float)
        )
        pin.computeDistances(self.geometry, self.geometry_data)
        r = self.geometry_data.distanceResults
        return Distances(r[0].min_distance, r[1].min_distance, r[2].min_distance)

    def state_distances(self, state: np.ndarray) -> Distances:
        """Signed distances in an env state."""
        return self.distances(self.configuration(state))

    def ee_object_distance(
        self, ee: np.ndarray, obj_pos: np.ndarray, quat_wxyz: QuatWXYZ = IDENTITY_QUAT_WXYZ
    ) -> float:
        """Signed distance between the end-effector sphere and the object, without updating the table pairs."""
        q = self.configuration_at(ee, obj_pos, quat_wxyz)
        pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data, q)
        return pin.computeDistance(self.geometry, self.geometry_data, 0).min_distance
