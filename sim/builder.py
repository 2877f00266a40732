"""Builds a physics-only SAPIEN 3 scene (``PhysxCpuSystem``, no renderer) from a :class:`~sim.scene.Scene`.

:func:`build_table_scene` builds what every task's scene has (the table, the object, the goal marker)
around the robot a caller adds: the sphere here, the Panda in ``sim.panda_builder``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import sapien

from sim.errors import MissingDependencyError
from sim.scene import BoxObject, DiskObject, Scene, TaskScene

# The cylinder's axis is x in SAPIEN; this turns it upright so that the disk actor's
# identity orientation is the disk lying flat on the table.
CYLINDER_UPRIGHT = sapien.Pose(q=[np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])


def _table_top_plane(thickness: float) -> sapien.Pose:
    """The table top as a PhysX plane (normal +x locally, turned to +z) in the table actor's frame."""
    return sapien.Pose([0.0, 0.0, thickness / 2], [np.cos(np.pi / 4), 0.0, -np.sin(np.pi / 4), 0.0])


@dataclass
class TableScene:
    """The SAPIEN objects every task scene has: the scene, its table and the object."""

    scene: sapien.Scene
    table: sapien.Entity
    obj: sapien.Entity
    obj_body: sapien.physx.PhysxRigidDynamicComponent


S = TypeVar("S", bound=TableScene)


@dataclass
class PhysicsScene(TableScene):
    """The SAPIEN objects of one sphere task scene: the table, the object and the end effector."""

    ee: sapien.Entity
    ee_body: sapien.physx.PhysxRigidDynamicComponent


VULKAN_HINT = (
    "SAPIEN's renderer found no Vulkan device; on a machine without a GPU install Mesa 25 lavapipe "
    "(apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1), see the README"
)


def make_render_system() -> sapien.render.RenderSystem:
    """A SAPIEN render system, or MissingDependencyError when no Vulkan device exists."""
    try:
        return sapien.render.RenderSystem()
    except RuntimeError as e:
        raise MissingDependencyError(f"{VULKAN_HINT} ({e})") from None


def physx_material(friction: float) -> sapien.physx.PhysxMaterial:
    """A PhysX material of static and dynamic friction ``friction`` that does not bounce."""
    return sapien.physx.PhysxMaterial(static_friction=friction, dynamic_friction=friction, restitution=0.0)


def new_sapien_scene(dt_s: float, renderer: bool) -> sapien.Scene:
    """An empty SAPIEN scene stepping ``dt_s`` seconds, physics only or, with ``renderer``, rendered too."""
    systems: list = [sapien.physx.PhysxCpuSystem()]
    if renderer:
        systems.append(make_render_system())
    scene = sapien.Scene(systems)
    scene.set_timestep(dt_s)
    return scene


def build_object(
    scene: sapien.Scene, o: BoxObject | DiskObject, position: tuple[float, ...], renderer: bool
) -> sapien.Entity:
    """The task's object (dynamic): a box, or an upright disk, of the object's mass, placed at ``position``."""
    b = scene.create_actor_builder()
    if isinstance(o, BoxObject):
        half = list(o.half_size)
        volume = o.size_x * o.size_y * o.size_z
        b.add_box_collision(half_size=half, material=physx_material(o.friction), density=o.mass_kg / volume)
        if renderer:
            b.add_box_visual(half_size=half, material=[0.3, 0.3, 0.3, 1.0])
    else:
        volume = np.pi * o.radius**2 * o.height
        b.add_cylinder_collision(
            pose=CYLINDER_UPRIGHT,
            radius=o.radius,
            half_length=o.height / 2,
            material=physx_material(o.friction),
            density=o.mass_kg / volume,
        )
        if renderer:
            b.add_cylinder_visual(
                pose=CYLINDER_UPRIGHT,
                radius=o.radius,
                half_length=o.height / 2,
                material=[0.3, 0.3, 0.3, 1.0],
            )
    obj = b.build(name=o.kind)
    obj.set_pose(sapien.Pose(list(position)))
    return obj


def add_goal_marker(
    scene: sapien.Scene, goal_xy: tuple[float, ...], radius: float, half_height: float
) -> None:
    """The goal region, drawn as a flat green disc of ``radius`` on the table at ``goal_xy`` (no collision)."""
    b = scene.create_actor_builder()
    b.add_cylinder_visual(
        pose=CYLINDER_UPRIGHT,
        radius=radius,
        half_length=half_height,
        material=[0.1, 0.8, 0.2, 1.0],
    )
    marker = b.build_kinematic(name="goal")
    marker.set_pose(sapien.Pose([*goal_xy, half_height]))


def build_table_scene(
    kind: type[S],
    desc: TaskScene,
    renderer: bool,
    add_robot: Callable[[sapien.Scene], dict[str, Any]],
    *,
    table_top_plane: bool,
    marker_half_height: float,
) -> S:
    """A new SAPIEN scene of ``desc``, as ``kind``: the table (static; a box, or with ``table_top_plane`` the
    half-space below its top, drawn as the box), the object (dynamic) at its start, the robot (the fields of
    ``kind`` that ``add_robot`` returns) and, with ``renderer``, the goal marker ``marker_half_height`` thick.

    Nothing is stepped. With ``renderer`` the scene also gets a render system and visual shapes (needs a
    Vulkan device).
    """
    scene = new_sapien_scene(desc.control.dt_s, renderer)

    t = desc.table
    b = scene.create_actor_builder()
    half = list(t.half_size)
    if table_top_plane:
        b.add_plane_collision(pose=_table_top_plane(t.thickness), material=physx_material(t.friction))
    else:
        b.add_box_collision(half_size=half, material=physx_material(t.friction))
    if renderer:
        b.add_box_visual(half_size=half, material=[0.8, 0.8, 0.8, 1.0])
    b.set_physx_body_type("static")
    table = b.build(name="table")
    table.set_pose(sapien.Pose([0.0, 0.0, -t.thickness / 2]))

    obj = build_object(scene, desc.object, desc.object_start_position, renderer)
    robot = add_robot(scene)
    if renderer:
        add_goal_marker(scene, desc.example.goal, desc.goal_tolerance, marker_half_height)
    body = obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    return kind(scene=scene, table=table, obj=obj, obj_body=body, **robot)


def build_physics_scene(desc: Scene, renderer: bool = False) -> PhysicsScene:
    """Create the table (static), the object (dynamic) and the end effector (kinematic) of ``desc``.

    Bodies are placed at the example's start; nothing is stepped. With ``renderer``
    the scene also gets a render system and visual shapes (needs a Vulkan device).
    """

    def add_sphere(scene: sapien.Scene) -> dict[str, Any]:
        b = scene.create_actor_builder()
        b.add_sphere_collision(radius=desc.ee.radius, material=physx_material(desc.ee.friction))
        if renderer:
            b.add_sphere_visual(radius=desc.ee.radius, material=[0.1, 0.1, 0.1, 1.0])
        b.set_physx_body_type("kinematic")
        ee = b.build(name="end_effector")
        ee.set_pose(sapien.Pose(list(desc.example.ee_start)))
        return {"ee": ee, "ee_body": ee.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)}

    # Under the disk the table collides as the half-space below its top. PhysX's contact
    # manifold between the cylinder and the 3 m table box now and then degenerates to two
    # points on a chord, and the disk, pushed at its side, tips up to 3 cm into the table for
    # a substep (40,000 random steps, as in tests/test_physics_stress.py); against a plane at
    # most 2 mm. Nothing changes on the table: the episode ends when the disk's centre leaves
    # it. The box keeps the box table: box-box contacts are sound (at most 3 mm), and a
    # plane would change every push (the paper plan's replay ends 0.022 from the goal, not 0.003).
    return build_table_scene(
        PhysicsScene,
        desc,
        renderer,
        add_sphere,
        table_top_plane=not isinstance(desc.object, BoxObject),
        marker_half_height=0.002,
    )
