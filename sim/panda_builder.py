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

import sapien

from sim.builder import add_goal_marker, build_object, new_sapien_scene, physx_material
from sim.panda_robot import ARM_JOINTS, EE_FRAME, FINGER_JOINTS, package_dir, srdf_path, urdf_path
from sim.panda_scene import PandaScene

# A bit of collision group word 2 that the arm's shapes carry: PhysX (SAPIEN's filter) skips pairs
# whose word-2 bits overlap while their word 3 is equal, so the arm's links skip each other, and an
# object given the bit too (a held disk, set_arm_collisions) skips the arm.
ARM_COLLISION_BIT = 1 << 30


@dataclass
class PandaPhysicsScene:
    """The SAPIEN objects of one Panda task scene."""

    scene: sapien.Scene
    table: sapien.Entity
    robot: sapien.physx.PhysxArticulation
    arm_joints: list[sapien.physx.PhysxArticulationJoint]  # in ARM_JOINTS order
    finger_joints: list[sapien.physx.PhysxArticulationJoint]
    ee_link: sapien.physx.PhysxArticulationLinkComponent  # the EE_FRAME link
    obj: sapien.Entity
    obj_body: sapien.physx.PhysxRigidDynamicComponent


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
    scene = new_sapien_scene(desc.control.dt_s, renderer)

    t = desc.table
    b = scene.create_actor_builder()
    # The table is a box also under the disk: the disk here is carried kinematically, rarely pushed.
    b.add_box_collision(half_size=list(t.half_size), material=physx_material(t.friction))
    if renderer:
        b.add_box_visual(half_size=list(t.half_size), material=[0.8, 0.8, 0.8, 1.0])
    b.set_physx_body_type("static")
    table = b.build(name="table")
    table.set_pose(sapien.Pose([0.0, 0.0, -t.thickness / 2]))

    obj = build_object(scene, desc.object, desc.object_start_position, renderer)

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
    ee_link = robot.find_link_by_name(EE_FRAME)

    if renderer:
        add_goal_marker(scene, desc.example.goal, desc.goal_tolerance, 0.001)

    return PandaPhysicsScene(
        scene=scene,
        table=table,
        robot=robot,
        arm_joints=arm_joints,
        finger_joints=finger_joints,
        ee_link=ee_link,
        obj=obj,
        obj_body=obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent),
    )
