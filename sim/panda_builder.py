"""Builds the physics-only SAPIEN 3 scene of a Panda task (``PhysxCpuSystem``) from a :class:`PandaScene`.

The arm is the example-robot-data URDF loaded as a fixed-base articulation: its collision
meshes (convex hulls of the STL files) and the fingers' boxes; the visual meshes are dropped
without a renderer (SAPIEN's loader would otherwise build render components, which need a
Vulkan device). The arm's links never collide with each other: SAPIEN's loader filters only the
SRDF's "Default" pairs, and the hand's and link 7's convex hulls, "Adjacent" in the SRDF but with
the massless link 8 between them in the URDF, overlap by 2.3 cm in every posture (a contact that
made each physics step 6x slower and pushed the hand). The links collide with the table and the object.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import sapien

from sim.builder import TableScene, build_table_scene
from sim.panda_robot import ARM_JOINTS, EE_FRAME, FINGER_JOINTS, package_dir, srdf_path, urdf_path
from sim.panda_scene import PandaScene

# A bit of collision group word 2 that the arm's shapes carry: PhysX (SAPIEN's filter) skips pairs
# whose word-2 bits overlap while their word 3 is equal, so the arm's links skip each other, and an
# object given the bit too (a held disk, set_arm_collisions) skips the arm.
ARM_COLLISION_BIT = 1 << 30


@dataclass
class PandaPhysicsScene(TableScene):
    """The SAPIEN objects of one Panda task scene: the table, the object and the arm."""

    robot: sapien.physx.PhysxArticulation
    arm_joints: list[sapien.physx.PhysxArticulationJoint]  # in ARM_JOINTS order
    finger_joints: list[sapien.physx.PhysxArticulationJoint]
    ee_link: sapien.physx.PhysxArticulationLinkComponent  # the EE_FRAME link


def set_arm_collisions(body: sapien.physx.PhysxRigidDynamicComponent, enabled: bool) -> None:
    """Let ``body`` collide with the arm's links (``enabled``) or pass through them (a held object)."""
    for shape in body.collision_shapes:
        g = shape.get_collision_groups()
        bit = 0 if enabled else ARM_COLLISION_BIT
        shape.set_collision_groups([g[0], g[1], (g[2] & ~ARM_COLLISION_BIT) | bit, g[3]])


def build_panda_physics_scene(desc: PandaScene, renderer: bool = False) -> PandaPhysicsScene:
    """Create the table (static), the object (dynamic) and the arm (articulation with joint drives).

    The object rests at the example's start; the arm's joints are left at zero with drives
    set and gravity off for its links (the env puts it at its start). Nothing is stepped.
    """

    def add_arm(scene: sapien.Scene) -> dict[str, Any]:
        arm = desc.arm
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.set_material(arm.friction, arm.friction, 0.0)
        builders, _, _ = loader.parse(str(urdf_path()), str(srdf_path()), package_dir=str(package_dir()))
        if not renderer:
            for link_builder in builders[0].link_builders:
                link_builder.visual_records = []
        robot = builders[0].build()
        robot.name = "panda"
        robot.set_root_pose(sapien.Pose(list(arm.base_xyz)))
        for link in robot.links:
            link.disable_gravity = True
            for shape in link.collision_shapes:
                g = shape.get_collision_groups()
                shape.set_collision_groups([g[0], g[1], g[2] | ARM_COLLISION_BIT, g[3]])
        by_name = {j.name: j for j in robot.active_joints}
        arm_joints = [by_name[n] for n in ARM_JOINTS]
        finger_joints = [by_name[n] for n in FINGER_JOINTS]
        for j in arm_joints:
            j.set_drive_property(arm.stiffness, arm.damping, arm.force_limit, "force")
        for j in finger_joints:
            j.set_drive_property(arm.finger_stiffness, arm.finger_damping, arm.finger_force_limit, "force")
        return {
            "robot": robot,
            "arm_joints": arm_joints,
            "finger_joints": finger_joints,
            "ee_link": robot.find_link_by_name(EE_FRAME),
        }

    # The table is a box also under the disk: the disk here is carried kinematically, rarely pushed.
    return build_table_scene(
        PandaPhysicsScene, desc, renderer, add_arm, table_top_plane=False, marker_half_height=0.001
    )
