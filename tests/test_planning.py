"""The planner's claims: plans exist, start at the env's start, end in the goal, respect the step limit,
never penetrate outside contact, grasp once; stages work alone; same seed, same plan."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planning import PlanningError
from planning.contact import ContactOptimizer, ContactSettings
from planning.model import KinematicModel
from planning.motion import MotionPlanner, MotionSettings
from planning.planner import Planner, plan_scene
from planning.replay import replay_open_loop
from planning.retime import Retimer
from sim.errors import ConfigError
from sim.layout import EE, GRASP, IDENTITY_QUAT_WXYZ, OBJ_POS, OBJ_QUAT, OBJ_XY
from sim.scene import EXAMPLES, Table, Workspace, make_scene

STEP_LIMIT = 0.1 + 1e-9
N_RANDOM = 20
_PLANS: dict[tuple, object] = {}


def _random_scenes(task: str, n: int, seed: int) -> list:
    """n seeded random start/goal configurations that ``make_scene`` accepts."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        obj = rng.uniform(-1.2, 1.2, 2)
        goal = rng.uniform(-1.2, 1.2, 2)
        if np.linalg.norm(goal - obj) < 0.2:
            continue
        ee = (*rng.uniform(-1.4, 1.4, 2), rng.uniform(0.065, 0.4))
        try:
            out.append(make_scene(task, None, ee_start=ee, object_start=tuple(obj), goal=tuple(goal)))
        except ConfigError:
            continue
    return out


CASES = [(t, n) for t in EXAMPLES for n in EXAMPLES[t]] + [
    (t, f"random-{i}") for t in EXAMPLES for i in range(N_RANDOM)
]
_RANDOM = {t: _random_scenes(t, N_RANDOM, seed=1234 + k) for k, t in enumerate(EXAMPLES)}


def _scene(task: str, name: str):
    if name.startswith("random-"):
        return _RANDOM[task][int(name.split("-")[1])]
    return make_scene(task, name)


def _plan(task: str, name: str, seed: int = 0):
    key = (task, name, seed)
    if key not in _PLANS:
        _PLANS[key] = plan_scene(_scene(task, name), seed=seed)
    return _PLANS[key]


def _phase_of(plan) -> list[str]:
    """Kind of the phase that each step i -> i+1 belongs to."""
    kinds = ["?"] * (len(plan) - 1)
    for ph in plan.phases:
        for i in range(ph["start"], ph["end"]):
            kinds[i] = ph["kind"]
    return kinds


@pytest.mark.parametrize(("task", "name"), CASES)
def test_plan_is_found_and_ends_inside_goal_region(task, name):
    plan = _plan(task, name)
    assert plan.final_distance < plan.scene.goal_tolerance
    assert plan.final_distance < 1e-6  # aimed at the goal exactly
    np.testing.assert_allclose(plan.states[0, EE], plan.scene.example.ee_start, atol=1e-12)
    np.testing.assert_allclose(plan.states[0, OBJ_POS], plan.scene.object_start_position, atol=1e-12)


@pytest.mark.parametrize(("task", "name"), CASES)
def test_no_step_exceeds_the_per_axis_limit(task, name):
    plan = _plan(task, name)
    assert np.abs(np.diff(plan.states[:, EE], axis=0)).max() <= STEP_LIMIT


@pytest.mark.parametrize(("task", "name"), CASES)
def test_nothing_penetrates_between_states_and_free_motions_keep_off_the_object(task, name):
    plan = _plan(task, name)
    model = KinematicModel(plan.scene)
    kinds = _phase_of(plan)
    assert "?" not in kinds, "every step belongs to a phase"
    s = plan.states
    for i in range(len(s) - 1):
        for f in np.linspace(0.0, 1.0, 11):
            d = model.state_distances((1 - f) * s[i] + f * s[i + 1])
            assert d.ee_table >= -1e-9 and d.object_table >= -1e-9, (i, f, d)
            assert d.ee_object >= -1e-9, (i, f, kinds[i], d)


@pytest.mark.parametrize(("task", "name"), CASES)
def test_object_moves_only_in_contact_phases_and_only_when_touched(task, name):
    plan = _plan(task, name)
    model = KinematicModel(plan.scene)
    kinds = _phase_of(plan)
    s = plan.states
    moved = np.linalg.norm(np.diff(s[:, OBJ_POS], axis=0), axis=1) > 1e-12
    for i in np.flatnonzero(moved):
        assert kinds[i] == "contact", i
        assert model.state_distances(s[i + 1]).ee_object < 0.01, i  # the end effector is at the object
    np.testing.assert_allclose(s[:, OBJ_QUAT], np.tile(IDENTITY_QUAT_WXYZ, (len(s), 1)))


@pytest.mark.parametrize(("task", "name"), [c for c in CASES if c[0] == "push"])
def test_pushed_box_translates_with_the_end_effector_along_a_face_normal(task, name):
    plan = _plan(task, name)
    s = plan.states
    d_obj = np.diff(s[:, OBJ_POS], axis=0)
    d_ee = np.diff(s[:, EE], axis=0)
    for i in np.flatnonzero(np.linalg.norm(d_obj, axis=1) > 1e-12):
        assert np.count_nonzero(np.abs(d_obj[i]) > 1e-12) == 1, "axis-aligned push"
        assert np.all(np.abs(d_obj[i]) <= np.abs(d_ee[i]) + 1e-12)


@pytest.mark.parametrize(("task", "name"), [c for c in CASES if c[0] == "pick-place"])
def test_grasp_flag_changes_once_at_the_grasp(task, name):
    plan = _plan(task, name)
    s = plan.states
    flag = s[:, GRASP]
    assert set(np.unique(flag)) == {0.0, 1.0}
    changes = np.flatnonzero(np.diff(flag) != 0)
    assert len(changes) == 1 and flag[-1] == 1.0
    k = changes[0] + 1
    g = plan.scene.grasp
    assert g.contains(*(s[k, EE] - s[k, OBJ_POS]))
    for j in range(k):  # as in the env: the first state in the grasp region is the grasp
        assert not g.contains(*(s[j, EE] - s[j, OBJ_POS])), j
    offsets = s[k:, EE] - s[k:, OBJ_POS]
    np.testing.assert_allclose(offsets, np.tile(offsets[0], (len(offsets), 1)), atol=1e-12)
    np.testing.assert_allclose(s[-1, OBJ_POS], plan.scene.goal_position, atol=1e-9)  # resting at the goal
    carried = s[k:, OBJ_POS]
    lifted = carried[np.linalg.norm(carried[:, :2] - carried[0, :2], axis=1) > plan.scene.object.radius]
    lifted = lifted[np.linalg.norm(lifted[:, :2] - s[-1, OBJ_XY], axis=1) > plan.scene.object.radius]
    assert np.all(lifted[:, 2] > plan.scene.object.rest_z + 0.05), "carried clear of the table"


@pytest.mark.parametrize(("task", "name"), [("push", "paper"), ("push", "hard"), ("pick-place", "paper")])
def test_same_seed_gives_the_same_plan(task, name):
    scene = _scene(task, name)
    a = plan_scene(scene, seed=3)
    plan_scene(scene, seed=4)  # another plan in between must not change what seed 3 gives
    b = plan_scene(scene, seed=3)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.phases == b.phases and a.seed == 3


def test_plan_records_stage_timings_settings_and_versions():
    plan = _plan("push", "paper")
    assert {"ompl", "casadi", "toppra", "total"} <= set(plan.timings_s)
    assert plan.planner["settings"]["retime"]["accel_m_s2"] > 0
    assert {"ompl", "casadi", "toppra", "pin"} <= set(plan.versions)


def test_a_start_touching_the_box_backs_off_first():
    scene = make_scene("push", None, ee_start=(-0.865, 0.0, 0.1), object_start=(-0.6, 0.0), goal=(0.5, 0.0))
    plan = plan_scene(scene)
    assert plan.phases[0]["name"] == "back off"
    assert plan.final_distance < 1e-6


# -- stages used alone ---------------------------------------------------------------------------------
@pytest.mark.parametrize("task", list(EXAMPLES))
def test_model_converts_between_env_state_and_configuration(task):
    scene = make_scene(task)
    state = np.array(
        [0.1, 0.2, 0.3, 0.4, 0.5, 0.06, 0.5, 0.5, 0.5, 0.5] + ([1.0] if task == "pick-place" else [])
    )
    q = KinematicModel.configuration(state)
    np.testing.assert_array_equal(q[6:10], [0.5, 0.5, 0.5, 0.5][1:] + [0.5])  # (x, y, z, w)
    back = KinematicModel.state(q, grasp=state[GRASP] if task == "pick-place" else None)
    np.testing.assert_array_equal(back, state)
    model = KinematicModel(scene)
    assert model.model.nq == 10


def test_model_signed_distances_match_the_scene_geometry():
    scene = make_scene("push")
    model = KinematicModel(scene)
    box = np.array([0.0, 0.0, 0.1])
    assert model.ee_object_distance(np.array([0.3, 0.0, 0.1]), box) == pytest.approx(
        0.3 - scene.push_reach[0]
    )
    assert model.ee_object_distance(np.array([0.22, 0.0, 0.1]), box) < 0.0
    d = model.distances(model.configuration_at(np.array([1.0, 1.0, 0.05]), box))
    assert d.ee_table == pytest.approx(-0.01) and d.object_table == pytest.approx(0.0, abs=1e-9)


def test_motion_planner_goes_around_the_object_without_touching_it():
    scene = make_scene("push")
    mp = MotionPlanner(KinematicModel(scene))
    mp.seed(0)
    box = np.array([0.0, 0.0, 0.1])
    path = mp.plan(np.array([-0.5, 0.0, 0.1]), np.array([0.5, 0.0, 0.1]), box)
    assert len(path) > 2 and mp.path_clear(path, box, margin=0.0)


def test_motion_planner_rejects_a_goal_inside_the_object():
    scene = make_scene("push")
    mp = MotionPlanner(KinematicModel(scene))
    with pytest.raises(PlanningError, match="not free"):
        mp.plan(np.array([-0.5, 0.0, 0.1]), np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 0.1]))


def test_retimer_keeps_steps_within_the_limit_and_hits_the_ends():
    scene = make_scene("push")
    r = Retimer(scene.control)
    path = np.array([[0.0, 0.0, 0.1], [1.0, 0.0, 0.1], [1.0, 0.7, 0.3], [-0.4, 0.2, 0.1]])
    samples = r.retime(path)
    np.testing.assert_array_equal(samples[0], path[0])
    np.testing.assert_array_equal(samples[-1], path[-1])
    assert np.abs(np.diff(samples, axis=0)).max() <= STEP_LIMIT
    for corner in path[1:-1]:  # the end effector stops at sharp corners, so they are sampled exactly
        assert np.min(np.linalg.norm(samples - corner, axis=1)) < 1e-12


def test_contact_optimizer_pushes_straight_when_the_goal_is_along_a_face_normal():
    scene = make_scene("push", "easy")
    segs = ContactOptimizer(scene).push_segments(np.array(scene.example.ee_start))
    assert len(segs) == 1
    np.testing.assert_allclose(segs[0].direction, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(segs[0].box_end[:2], scene.example.goal)


def test_infeasible_push_names_the_reason():
    scene = make_scene("push", None, ee_start=(0.0, 0.9, 0.1), object_start=(0.0, 0.0), goal=(1.0, 0.5))
    small = dataclasses.replace(scene, table=Table(size_x=1.6, size_y=3.0))  # the goal is off this table
    with pytest.raises(PlanningError, match="infeasible"):
        Planner(small).plan()


def test_unreachable_grasp_region_names_the_reason():
    scene = make_scene("pick-place")
    opt = ContactOptimizer(scene, ContactSettings(grasp_depth=0.05))
    with pytest.raises(PlanningError, match="grasp region"):
        opt.grasp()


def test_no_path_within_the_time_limit_names_the_reason():
    scene = make_scene("push")
    narrow = dataclasses.replace(scene, workspace=Workspace(x=(-1.5, 1.5), y=(-0.1, 0.1), z=(0.065, 0.15)))
    mp = MotionPlanner(KinematicModel(narrow), MotionSettings(time_limit_s=0.05))
    mp.seed(0)
    with pytest.raises(PlanningError, match="within OMPL's time limit"):
        mp.plan(np.array([-0.5, 0.0, 0.1]), np.array([0.5, 0.0, 0.1]), np.array([0.0, 0.0, 0.1]))


@pytest.mark.parametrize(("task", "name"), [(t, n) for t in EXAMPLES for n in EXAMPLES[t]])
def test_open_loop_replay_of_each_example_reaches_the_goal_without_noise(task, name):
    result = replay_open_loop(_plan(task, name))
    assert result.final_distance < 0.05, result.final_distance
