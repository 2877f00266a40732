"""Hand-made straight-line plans, like the authors' (axis-aligned constant moves recorded in a noise-free model).

These are not the planner (``planning.planner``): they ignore the object's yaw and any
obstacle, and serve tests, benchmarks and examples that need a valid :class:`Plan`
without running the planner. Each end-effector step moves at most ``max_step`` per
axis, p_0 is the scene's start and the last object position is the goal, so
:meth:`Plan.validate` accepts them.
"""

from __future__ import annotations

import math

import numpy as np

from planning.plan import Plan
from sim.layout import IDENTITY_QUAT_WXYZ
from sim.scene import BoxObject, Scene


def _segment(a: np.ndarray, b: np.ndarray, max_step: float) -> np.ndarray:
    """Points after a, up to and including b, with per-axis steps <= max_step."""
    n = max(1, math.ceil(float(np.abs(b - a).max()) / max_step - 1e-9))
    f = np.arange(1, n + 1)[:, None] / n
    return a + f * (b - a)


def straight_push_plan(scene: Scene, push_z: float = 0.09, step: float | None = None) -> Plan:
    """A push plan: move behind the box (seen from the goal), then push it straight to the goal.

    The end effector first rises to 0.35 m, moves above the point behind the box on
    the box-goal line, descends to ``push_z`` and pushes; the box moves with it once
    in contact (at :meth:`Scene.push_reach_along` the push direction: the distance to the
    axis-aligned box's edge plus the end-effector radius).
    """
    if scene.task != "push" or not isinstance(scene.object, BoxObject):
        raise ValueError(f"straight_push_plan needs a push scene, got task {scene.task!r}")
    step = scene.control.max_step if step is None else step
    ex, z_obj = scene.example, scene.object.rest_z
    obj0 = np.array([*ex.object_start, z_obj])
    goal = np.array([*ex.goal, z_obj])
    u = (goal - obj0) / max(np.linalg.norm(goal - obj0), 1e-12)
    reach = scene.push_reach_along(u[0], u[1])
    contact = obj0 - reach * u
    contact[2] = push_z
    lift = 0.35
    ee0 = np.array(ex.ee_start, dtype=np.float64)
    pts = [ee0]
    for target in (
        np.array([ee0[0], ee0[1], lift]),
        np.array([contact[0] - 0.05 * u[0], contact[1] - 0.05 * u[1], lift]),
        np.array([contact[0] - 0.05 * u[0], contact[1] - 0.05 * u[1], push_z]),
        contact,
    ):
        pts.extend(_segment(pts[-1], target, step))
    approach = np.array(pts)
    objs = np.repeat(obj0[None], len(approach), axis=0)
    push_ee = _segment(contact, goal - reach * u + np.array([0.0, 0.0, push_z - z_obj]), step)
    push_obj = push_ee + reach * u - np.array([0.0, 0.0, push_z - z_obj])
    ee = np.vstack([approach, push_ee])
    obj = np.vstack([objs, push_obj])
    quat = np.broadcast_to(IDENTITY_QUAT_WXYZ, (len(ee), 4))
    return Plan(np.hstack([ee, obj, quat]), scene, planner={"name": "handmade-straight-push"}).validate()


def straight_pick_place_plan(scene: Scene, step: float | None = None) -> Plan:
    """A pick-and-place plan: above the disk, down into the grasp region, grasp, lift, carry, put down."""
    if scene.task != "pick-place" or scene.grasp is None:
        raise ValueError(f"straight_pick_place_plan needs a pick-place scene, got task {scene.task!r}")
    step = scene.control.max_step if step is None else step
    ex, z_obj = scene.example, scene.object.rest_z
    obj0 = np.array([*ex.object_start, z_obj])
    goal = np.array([*ex.goal, z_obj])
    grasp_dz = 0.6 * scene.grasp.max_dz  # inside the grasp region's height band
    lift = 0.45
    ee0 = np.array(ex.ee_start, dtype=np.float64)
    free = [ee0]
    for target in (np.array([*ee0[:2], lift]), np.array([*obj0[:2], lift]), obj0 + [0.0, 0.0, grasp_dz]):
        free.extend(_segment(free[-1], target, step))
    held = [free[-1]]
    for target in (np.array([*obj0[:2], lift]), np.array([*goal[:2], lift]), goal + [0.0, 0.0, grasp_dz]):
        held.extend(_segment(held[-1], target, step))
    free_ee, held_ee = np.array(free), np.array(held[1:])
    offset = np.array([0.0, 0.0, grasp_dz])
    ee = np.vstack([free_ee, held_ee])
    obj = np.vstack([np.repeat(obj0[None], len(free_ee), axis=0), held_ee - offset])
    grasp = np.concatenate([np.zeros(len(free_ee) - 1), np.ones(len(held_ee) + 1)])
    quat = np.broadcast_to(IDENTITY_QUAT_WXYZ, (len(ee), 4))
    states = np.hstack([ee, obj, quat, grasp[:, None]])
    return Plan(states, scene, planner={"name": "handmade-straight-pick-place"}).validate()


def straight_plan(scene: Scene) -> Plan:
    """The straight-line hand-made plan of ``scene``'s task."""
    return straight_push_plan(scene) if scene.task == "push" else straight_pick_place_plan(scene)
