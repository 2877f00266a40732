"""The scene description's derived geometry is what the simulator, the planner and the scripts all use.

The push reach (half size + end-effector radius), the top-contact height, the grasp region
test, the identity quaternion and the state layout's slices are each defined once
(``sim.scene``, ``sim.layout``); these tests check that every user agrees with that one
definition instead of a copy of its own.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import sim
from pipelines.commands.scripted_push import scripted_push_waypoints
from planning.contact import ContactOptimizer
from planning.handmade import straight_pick_place_plan, straight_push_plan
from planning.model import KinematicModel
from planning.planner import plan_scene
from planning.stages import in_grasp_region
from sim.layout import (
    EE,
    EE_XY,
    GRASP,
    IDENTITY_QUAT_WXYZ,
    OBJ_POS,
    OBJ_QUAT,
    OBJ_XY,
    PICK_PLACE_LAYOUT,
    PUSH_LAYOUT,
)
from sim.scene import BoxObject, make_scene


def test_layout_slices_name_the_coordinates_they_index():
    assert PUSH_LAYOUT[EE] == ("ee_x", "ee_y", "ee_z")
    assert PUSH_LAYOUT[EE_XY] == ("ee_x", "ee_y")
    assert PUSH_LAYOUT[OBJ_POS] == ("obj_x", "obj_y", "obj_z")
    assert PUSH_LAYOUT[OBJ_XY] == ("obj_x", "obj_y")
    assert PUSH_LAYOUT[OBJ_QUAT] == ("obj_qw", "obj_qx", "obj_qy", "obj_qz")
    assert PICK_PLACE_LAYOUT[GRASP] == "grasp"
    assert dict(zip(PUSH_LAYOUT[OBJ_QUAT], IDENTITY_QUAT_WXYZ)) == {
        "obj_qw": 1.0,
        "obj_qx": 0.0,
        "obj_qy": 0.0,
        "obj_qz": 0.0,
    }


def test_push_reach_is_the_half_size_plus_the_end_effector_radius():
    scene = make_scene("push")
    box, r = scene.object, scene.ee.radius
    assert isinstance(box, BoxObject)
    hx, hy, hz = box.half_size
    assert (hx, hy, hz) == (box.size_x / 2, box.size_y / 2, box.size_z / 2)
    assert scene.push_reach == (hx + r, hy + r) == (pytest.approx(0.26), pytest.approx(0.26))
    assert scene.push_reach_along(0.6, -0.8) == pytest.approx(min(hx / 0.6, hy / 0.8) + r)
    assert scene.top_contact_height == box.top_z + r
    disk = make_scene("pick-place")
    assert disk.push_reach == (disk.object.radius + disk.ee.radius,) * 2


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_the_kinematic_model_touches_the_object_at_the_push_reach_and_the_top_contact_height(task):
    scene = make_scene(task)
    model = KinematicModel(scene)
    obj = np.array(scene.object_start_position)
    (rx, ry), top = scene.push_reach, scene.top_contact_height
    for offset in ([rx, 0.0, 0.0], [-rx, 0.0, 0.0], [0.0, ry, 0.0], [0.0, -ry, 0.0], [0.0, 0.0, top]):
        assert model.ee_object_distance(obj + offset, obj) == pytest.approx(0.0, abs=1e-9), offset


@pytest.mark.parametrize("example", ["paper", "hard"])
def test_planned_and_hand_made_pushes_touch_the_box_at_the_push_reach(example):
    scene = make_scene("push", example)
    segments = ContactOptimizer(scene).push_segments(np.array(scene.example.ee_start))
    assert segments
    for seg in segments:
        axis = int(np.argmax(np.abs(seg.direction)))
        assert (seg.box_start - seg.contact) @ seg.direction == pytest.approx(scene.push_reach[axis])
        assert (seg.box_end - seg.end) @ seg.direction == pytest.approx(scene.push_reach[axis])
    plan = straight_push_plan(scene)
    s = plan.states
    ux, uy = u = (np.array(scene.example.goal) - scene.example.object_start) / np.linalg.norm(
        np.array(scene.example.goal) - scene.example.object_start
    )
    pushing = np.linalg.norm(s[:, OBJ_XY] - scene.example.object_start, axis=1) > 1e-9
    assert pushing.any()
    gaps = (s[pushing][:, OBJ_XY] - s[pushing][:, EE_XY]) @ u
    np.testing.assert_allclose(gaps, scene.push_reach_along(ux, uy), atol=1e-12)


def test_the_scripted_push_stops_the_end_effector_one_push_reach_before_the_goal():
    scene = make_scene("push", "paper")
    (gx, gy), (rx, ry) = scene.example.goal, scene.push_reach
    points = scripted_push_waypoints(scene)
    end_of_x_push, end_of_y_push = points[3], points[-1]
    assert abs(gx - end_of_x_push[0]) == pytest.approx(rx)
    assert abs(gy - end_of_y_push[1]) == pytest.approx(ry)


def test_the_sim_and_the_planner_grasp_on_the_same_points():
    scene = make_scene("pick-place", "paper", noise_p=0.0)
    g = scene.grasp
    assert g is not None
    env = sim.make_env(scene).unwrapped
    r, h, eps = g.radius_xy, g.max_dz, 1e-9
    radial = [0.0, r / 2, r - eps, r, r + eps, 1.5 * r]
    heights = [-0.01, 0.0, eps, h / 2, h - eps, h, h + eps]
    seen = set()
    for d, (cx, cy), dz in itertools.product(radial, [(1.0, 0.0), (0.6, -0.8)], heights):
        env.reset(seed=0)
        disk = np.asarray(env.physics.obj.pose.p)
        ee = disk + np.array([d * cx, d * cy, dz])
        # The env's grasp hook, run on this one end-effector position (as after a physics substep).
        env._ee = tuple(ee.tolist())
        env._after_substep()
        in_sim = env.grasped
        in_planner = in_grasp_region(scene, ee, disk.astype(np.float64))  # both planners' test
        assert in_sim == in_planner == g.contains(*(ee - disk)), (d, (cx, cy), dz)
        seen.add(in_sim)
    assert seen == {True, False}
    # Resting on the disk's top, the end effector is inside the region (the planner's grasp relies on it).
    assert g.contains(0.0, 0.0, scene.top_contact_height)


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_plans_and_the_env_start_share_the_identity_quaternion(task):
    scene = make_scene(task, "paper")
    hand_made = straight_push_plan(scene) if task == "push" else straight_pick_place_plan(scene)
    for plan in (plan_scene(scene), hand_made):
        np.testing.assert_array_equal(plan.states[:, OBJ_QUAT], np.tile(IDENTITY_QUAT_WXYZ, (len(plan), 1)))
    start = sim.make_env(scene).unwrapped.start_state
    np.testing.assert_allclose(start[OBJ_QUAT], IDENTITY_QUAT_WXYZ, atol=1e-3)
