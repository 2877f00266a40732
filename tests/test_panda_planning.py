"""The Panda planner's claims: plans end in the goal in the kinematic model, keep the joint and end-effector
limits, their end effector is the forward kinematics of their joints, the same seed gives the same plan,
plan files round-trip (and old sphere files still load), and the open-loop replay in SAPIEN, through the
env's IK control, pushes the box to the goal.

Real pinocchio, coal, OMPL, CasADi, toppra and SAPIEN with the example-robot-data Panda; skipped (with the
install command) without it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_helpers import fvrs_in_process

from planning.plan import Plan, PlanError
from sim.layout import EE, GRASP, OBJ_POS
from sim.panda_layout import joints_slice
from sim.panda_robot import INSTALL_HINT, have_robot_files
from sim.panda_scene import PANDA_EXAMPLES, make_panda_scene

pytestmark = pytest.mark.skipif(not have_robot_files(), reason=INSTALL_HINT)

CASES = [(task, name) for task, examples in PANDA_EXAMPLES.items() for name in examples]
_PLANS: dict[tuple[str, str, int], Plan] = {}


def _plan(task: str, name: str, seed: int = 0) -> Plan:
    from planning.panda_planner import plan_panda_scene

    key = (task, name, seed)
    if key not in _PLANS:
        _PLANS[key] = plan_panda_scene(make_panda_scene(task, name), seed=seed)
    return _PLANS[key]


@pytest.fixture(scope="module")
def collision_models():
    from planning.panda_model import PandaCollisionModel

    return {task: PandaCollisionModel(make_panda_scene(task)) for task in PANDA_EXAMPLES}


@pytest.mark.parametrize(("task", "name"), CASES)
def test_plan_ends_with_the_object_in_the_goal_region_in_the_kinematic_model(task, name, collision_models):
    plan = _plan(task, name)
    scene = plan.scene
    assert plan.final_distance < 1e-7 < scene.goal_tolerance  # aimed at the goal, to the IK's tolerance
    np.testing.assert_allclose(plan.states[0, EE], scene.example.ee_start, atol=1e-8)
    np.testing.assert_allclose(plan.states[0, OBJ_POS], scene.object_start_position, atol=1e-12)
    # In the collision model the arm never enters the table, nor the object outside contact phases.
    model = collision_models[task]
    finger = scene.start_finger_position
    free = np.zeros(len(plan), dtype=bool)  # states of free phases only (not a boundary with a contact phase)
    for ph in plan.phases:
        if ph["kind"] == "free":
            free[ph["start"] : ph["end"] + 1] = True
    for ph in plan.phases:
        if ph["kind"] == "contact":
            free[ph["start"] : ph["end"] + 1] = False
    joints = plan.joints
    assert joints is not None
    for i, (q, state) in enumerate(zip(joints, plan.states)):
        held = "grasp" in plan.layout and state[GRASP] == 1.0
        d = model.distances(model.configuration(q, scene.object.radius if held else finger), state[OBJ_POS])
        assert d.arm_table > 0.0, (i, d)
        if free[i]:
            assert d.arm_object > 0.0, (i, d)
    if task == "panda-pick-place":
        flag = plan.states[:, GRASP]
        assert flag[0] == 0.0 and flag[-1] == 1.0 and np.all(np.diff(flag) >= 0)


@pytest.mark.parametrize(("task", "name"), CASES)
def test_joint_and_end_effector_limits_hold_along_the_retimed_trajectory(task, name):
    from planning.panda_retime import PANDA_JOINT_ACCELERATION_LIMITS

    plan = _plan(task, name)
    dt = plan.control_step_s
    limits = plan.joint_trajectory
    assert limits is not None and plan.joint_velocities is not None
    lower, upper = np.array(limits["position_limits_rad"]).T
    vmax = np.array(limits["velocity_limits_rad_s"])
    amax = np.array(PANDA_JOINT_ACCELERATION_LIMITS)
    assert np.allclose(vmax, [2.175] * 4 + [2.61] * 3)  # the URDF's
    assert limits["acceleration_limits_rad_s2"] == list(amax)
    q = plan.joints
    assert q is not None
    assert np.all(q >= lower) and np.all(q <= upper)
    assert np.all(np.abs(plan.joint_velocities) <= vmax)
    # What the env sees every control step: mean joint velocities and accelerations over a step and two.
    assert np.all(np.abs(np.diff(q, axis=0)) / dt <= vmax)
    second = np.abs(q[2:] - 2 * q[1:-1] + q[:-2]) / dt**2
    assert np.all(second <= amax), second.max(axis=0)
    # The end effector keeps the env's action bound on every axis.
    assert np.abs(np.diff(plan.states[:, EE], axis=0)).max() <= plan.scene.control.max_step + 1e-9


@pytest.mark.parametrize(("task", "name"), CASES)
def test_end_effector_states_are_the_forward_kinematics_of_the_joints(task, name, collision_models):
    plan = _plan(task, name)
    model = collision_models[task]
    joints = plan.joints
    assert joints is not None and joints.shape == (len(plan), 7)
    assert plan.states[:, joints_slice(task)].base is not None  # the states' own columns
    fk = np.array([model.ee_position(q) for q in joints])
    np.testing.assert_allclose(plan.states[:, EE], fk, atol=1e-9)


def _random_scenes(task: str, n: int, seed: int) -> list:
    """n seeded random starts and goals in the workspace's inner part (an object within a push reach of
    the workspace's edge cannot be pushed away from it), as ``make_panda_scene`` accepts them."""
    from sim.errors import ConfigError

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        obj, goal = rng.uniform([-0.12, -0.2], [0.17, 0.2], size=(2, 2))
        if np.linalg.norm(goal - obj) < 0.08:
            continue
        ee = (*rng.uniform([-0.2, -0.3], [0.25, 0.3]), rng.uniform(0.03, 0.2))
        try:
            out.append(make_panda_scene(task, None, ee_start=ee, object_start=tuple(obj), goal=tuple(goal)))
        except ConfigError:
            continue
    return out


@pytest.mark.parametrize("task", list(PANDA_EXAMPLES))
def test_plans_are_found_for_random_starts_and_goals(task):
    from planning.panda_planner import PandaPlanner

    for scene in _random_scenes(task, 4, seed=13):
        plan = PandaPlanner(scene).plan(seed=0)
        assert plan.final_distance < 1e-7  # (its time is `fvrs bench plan`'s: a busy machine slows it)
        q = plan.joints
        assert q is not None and np.all(np.abs(np.diff(q, axis=0)) / plan.control_step_s <= 2.61)


def test_ompl_stops_at_its_budget_of_state_checks_not_at_a_time():
    from planning.errors import PlanningError
    from planning.panda_motion import PandaMotionSettings
    from planning.panda_planner import PandaPlanner, PandaPlannerSettings

    scene = make_panda_scene("panda-push", "paper")  # two free motions that need OMPL
    settings = PandaPlannerSettings(motion=PandaMotionSettings(check_budget=5))
    with pytest.raises(PlanningError, match="within OMPL's budget of 5 state checks"):
        PandaPlanner(scene, settings).plan(seed=0)


def test_the_same_seed_gives_the_same_plan():
    from planning.panda_planner import PandaPlanner

    scene = make_panda_scene("panda-push", "paper")  # two free motions that need OMPL
    a = PandaPlanner(scene).plan(seed=3)
    b = PandaPlanner(scene).plan(seed=3)
    c = PandaPlanner(scene).plan(seed=4)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.joint_velocities, b.joint_velocities)
    assert a.phases == b.phases
    assert not (a.states.shape == c.states.shape and np.array_equal(a.states, c.states))


def test_a_panda_plan_round_trips_through_its_file_exactly(tmp_path):
    plan = _plan("panda-pick-place", "paper")
    path = plan.save(tmp_path / "pp.npz")
    with np.load(path) as z:
        assert set(z.files) == {"states", "metadata", "joint_velocities"}
    back = Plan.load(path)
    assert back.scene == plan.scene and back.task == "panda-pick-place"
    assert np.array_equal(back.states, plan.states)
    assert back.joint_velocities is not None and plan.joint_velocities is not None
    assert np.array_equal(back.joint_velocities, plan.joint_velocities)
    assert back.joint_trajectory == plan.joint_trajectory and back.phases == plan.phases
    assert back.layout == plan.layout and back.compared == plan.compared
    assert back.seed == plan.seed and back.timings_s == plan.timings_s


def test_an_old_sphere_plan_file_still_loads(tmp_path):
    from planning.handmade import straight_push_plan
    from sim.scene import make_scene

    # The file as fvrs wrote it before Panda plans existed: two arrays, no joint fields in the metadata.
    plan = straight_push_plan(make_scene("push", "easy"))
    meta = plan.metadata()
    assert "joint_trajectory" not in meta
    path = tmp_path / "old.npz"
    np.savez(path, states=plan.states, metadata=np.array(json.dumps(meta)))
    back = Plan.load(path)
    assert np.array_equal(back.states, plan.states) and back.joints is None
    assert back.joint_velocities is None and back.joint_trajectory is None
    plan.save(tmp_path / "new.npz")
    with np.load(tmp_path / "new.npz") as z:
        assert set(z.files) == {"states", "metadata"}  # a sphere plan's file is unchanged


def _corrupt(tmp_path, change) -> str:
    plan = _plan("panda-push", "easy")
    path = plan.save(tmp_path / "p.npz")
    with np.load(path) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    meta = json.loads(str(arrays["metadata"]))
    change(arrays, meta)
    arrays["metadata"] = np.array(json.dumps(meta))
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    return str(bad)


def _drop_velocities(a, m):
    del a["joint_velocities"]


def _bad_shape(a, m):
    a["joint_velocities"] = a["joint_velocities"][:, :6]


def _nan(a, m):
    a["joint_velocities"][3, 2] = np.nan


def _too_fast(a, m):
    a["joint_velocities"][5, 4] = 3.0


def _outside_limit(a, m):
    a["states"][7, 13] = 0.5  # q4 must stay below -0.0698


def _bad_names(a, m):
    m["joint_trajectory"]["joints"][0] = "shoulder"


def _bad_limits(a, m):
    m["joint_trajectory"]["velocity_limits_rad_s"] = [2.0] * 6


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (_drop_velocities, "joint_trajectory is given without joint_velocities"),
        (_bad_shape, "joint_velocities must be an L x 7 array"),
        (_nan, "joint_velocities: non-finite value at step 3, joint 3"),
        (_too_fast, "joint 5 at step 5 moves at 3.0000 rad/s, beyond its limit 2.6100"),
        (_outside_limit, "joint q4 at step 7 is 0.5000 rad, outside its limits"),
        (_bad_names, "joint_trajectory.joints: expected the Panda's arm joints"),
        (_bad_limits, "joint_trajectory.velocity_limits_rad_s: expected 7 positive numbers"),
    ],
)
def test_bad_joint_trajectory_fields_are_refused_with_the_field_named(tmp_path, change, match):
    bad = _corrupt(tmp_path, change)
    with pytest.raises(PlanError, match=match):
        Plan.load(bad)


def test_a_sphere_plan_carrying_joints_is_refused(tmp_path):
    from planning.handmade import straight_push_plan
    from sim.scene import make_scene

    plan = straight_push_plan(make_scene("push", "easy"))
    plan.joint_velocities = np.zeros((len(plan), 7))
    plan.joint_trajectory = {"joints": []}
    with pytest.raises(PlanError, match="a push plan has no arm joints"):
        plan.validate()


@pytest.mark.slow
def test_open_loop_replay_of_the_straight_push_moves_the_box_into_the_goal_region():
    from planning.replay import replay_open_loop

    plan = _plan("panda-push", "easy")
    start = float(np.linalg.norm(np.subtract(plan.scene.object_start_position, plan.scene.goal_position)))
    r = replay_open_loop(plan)
    # The goal tolerance (0.025 m, 9 % of the 0.275 m push): success, as the plan promises; measured 0.0001.
    assert r.final_distance < plan.scene.goal_tolerance < 0.1 * start
    assert r.success
    # The env's own IK, fed only end-effector displacements, follows the plan's joints closely.
    assert r.max_joint_deviation is not None and r.max_joint_deviation < 0.05


@pytest.mark.slow
def test_plan_check_replays_a_panda_plan_through_the_env(tmp_path, capsys):
    out = tmp_path / "pp.npz"
    _plan("panda-pick-place", "second").save(out)
    code, stdout, stderr = fvrs_in_process(capsys, "plan-check", str(out), "--replay")
    assert code == 0, stderr
    assert "grasp at state" in stdout and "success True" in stdout
    assert "largest joint deviation" in stdout


def test_fvrs_plan_and_plan_check_take_a_panda_task(tmp_path, capsys):
    out = tmp_path / "easy.npz"
    code, stdout, stderr = fvrs_in_process(capsys, "plan", "panda-push", "--example", "easy", "-o", str(out))
    assert code == 0, stderr
    assert "joint trajectory: fastest joint" in stdout and "ik" in stdout and "ompl" in stdout
    assert "final object distance to goal: 0.0000 (goal tolerance 0.025)" in stdout
    code, stdout, stderr = fvrs_in_process(capsys, "plan-check", str(out))
    assert code == 0 and "valid plan" in stdout, stderr


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("plan", "panda-push", "--example", "nope", "-o", "x.npz"), "unknown panda-push example 'nope'"),
        (("plan", "panda-push", "--goal", "0.3,0", "-o", "x.npz"), "outside the workspace"),
        (("plan", "panda-pick-place", "--goal=-0.5,0", "-o", "x.npz"), "off the table"),
        (
            ("plan", "panda-push", "--example", "easy", "--goal", "-0.1,0.01", "-o", "x.npz"),
            "starts inside the goal",
        ),
        (("plan", "panda-push", "--ee-start", "0.25,0.3,0.1", "-o", "x.npz"), "beyond its reach"),
    ],
)
def test_bad_input_gives_one_clear_line_and_exit_2(tmp_path, capsys, monkeypatch, args, match):
    monkeypatch.chdir(tmp_path)
    code, _, stderr = fvrs_in_process(capsys, *args)
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1 and match in lines[0], stderr
    assert not (tmp_path / "x.npz").exists()


def test_plan_check_refuses_a_broken_panda_plan_in_one_line(tmp_path, capsys):
    bad = _corrupt(tmp_path, _too_fast)
    code, _, stderr = fvrs_in_process(capsys, "plan-check", bad)
    lines = stderr.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "joint_velocities" in lines[0], stderr
