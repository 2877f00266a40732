"""The pure-planning baselines (``planning.execution``): a bank's plans executed by a controller in the env.

Without noise the closed-loop tracker follows the plan's end-effector path exactly and reaches the goal,
and the open loop is the replay (``replay_open_loop``); in the noisy scene the tracker does better than
the open loop (measured with several seeds before the bounds here were written: push, closed d_a
0.12..0.36 m against open 0.87..1.36 m, success at any time at least the open loop's for noise seeds
0..29; pick-and-place, closed success at the end 0.67..1.0 against open 0..0.17); the same seed gives
the same outcome and another seed other distances; bad input is one clear line.

Real SAPIEN, OMPL, CasADi and toppra: small banks (4 push, 3 pick-and-place configurations).
"""

from __future__ import annotations

import numpy as np
import pytest

from planning.bank import make_bank
from planning.execution import (
    LIFT_HEIGHT,
    LiftingTracker,
    PlanExecutionOutcome,
    PlanExecutor,
    PlanTracker,
    ReplanningTracker,
    execute_plans,
    execution_modes,
    make_executor,
)
from planning.replay import replay_open_loop
from sim.errors import ConfigError
from sim.layout import EE, GRASP, OBJ_XY
from sim.panda_robot import INSTALL_HINT, have_robot_files


@pytest.fixture(scope="module")
def push_bank():
    bank = make_bank("push", 4, seed=3, workers=1)
    assert len(bank.plans) == 4
    return bank


@pytest.fixture(scope="module")
def pick_place_bank():
    bank = make_bank("pick-place", 3, seed=2, workers=1)
    assert len(bank.plans) == 3
    return bank


def _one_line(error: pytest.ExceptionInfo) -> str:
    text = str(error.value)
    assert text and "\n" not in text
    return text


# -- the controllers ----------------------------------------------------------------------------------
def test_open_loop_commands_the_plans_displacements_then_stands_still(push_bank):
    plan = push_bank.plans[0]
    executor = PlanExecutor(plan, mode="open")
    path = plan.states[:, EE]
    far = np.full(plan.states.shape[1], 9.0)  # the open loop does not look at the observation
    actions = np.array([executor(far) for _ in range(len(plan) + 2)])
    assert actions.dtype == np.float32
    np.testing.assert_allclose(actions[: len(plan) - 1], np.diff(path, axis=0), atol=1e-7)
    assert not actions[len(plan) - 1 :].any()
    executor.reset()
    np.testing.assert_allclose(executor(far), path[1] - path[0], atol=1e-7)


def test_the_tracker_steps_toward_the_next_waypoint_from_the_observed_position(push_bank):
    plan = push_bank.plans[1]
    tracker = PlanTracker(plan, gain=0.5)
    m = plan.scene.control.max_step
    state = plan.states[0].copy()
    np.testing.assert_allclose(tracker(state), 0.5 * (plan.states[1, EE] - state[EE]), atol=1e-7)
    state[EE] += [1.0, -1.0, 0.01]  # thrown far off: a full step back, clipped to the action bounds
    a = tracker(state)
    np.testing.assert_allclose(a[:2], [-m, m], atol=1e-7)
    assert abs(a[0]) <= m and abs(a[1]) <= m
    tracker.t = 10 * len(plan)  # long after the plan's end it holds the last waypoint
    held = plan.states[-1].copy()
    held[EE] += [0.02, 0.0, 0.0]
    np.testing.assert_allclose(tracker(held), [-0.01, 0.0, 0.0], atol=1e-7)


def test_the_lifting_tracker_tracks_the_plan_then_rises_clear_of_the_box(push_bank, pick_place_bank):
    plan = push_bank.plans[2]
    lifting, tracker = make_executor(plan, "lift"), PlanTracker(plan)
    assert isinstance(lifting, LiftingTracker) and lifting.mode == "lift" and lifting.lift == LIFT_HEIGHT
    last, m = len(plan) - 1, plan.scene.control.max_step
    for t in range(last + 1):
        np.testing.assert_array_equal(lifting.waypoint(t), tracker.waypoint(t))
    rises = [lifting.waypoint(last + k)[2] - plan.states[-1, 2] for k in range(1, 12)]
    np.testing.assert_allclose(rises, np.minimum(np.arange(1, 12) * m, LIFT_HEIGHT), atol=1e-12)
    np.testing.assert_array_equal(lifting.waypoint(last + 50)[:2], plan.states[-1, :2])  # straight up
    lifting.t = last  # at the plan's last step it heads one step limit up
    np.testing.assert_allclose(lifting(plan.states[-1]), [0.0, 0.0, m], atol=1e-7)
    assert execution_modes("push") == ("closed", "open", "lift", "replan")
    assert execution_modes("panda-push") == ("closed", "open", "lift")
    assert execution_modes("pick-place") == ("closed", "open", "replan")
    with pytest.raises(ConfigError, match="never released") as e:
        make_executor(pick_place_bank.plans[0], "lift")
    _one_line(e)
    for mode in ("lift", "replan"):
        with pytest.raises(ConfigError, match="make_executor makes"):
            PlanExecutor(plan, mode=mode)


def test_the_replanning_tracker_plans_from_the_observed_box_with_the_end_effector_clear_of_it(
    push_bank, pick_place_bank
):
    plan = push_bank.plans[0]
    tracker = make_executor(plan, "replan", seed=3)
    assert isinstance(tracker, ReplanningTracker) and tracker.threshold == plan.scene.goal_tolerance
    state = plan.states[0].copy()
    assert not tracker._strayed(state)  # the box where the plan has it
    state[OBJ_XY] += [0.3, -0.2]
    assert tracker._strayed(state)
    state[EE] = [*state[OBJ_XY], 0.1]  # the end effector inside the box: the new plan starts above it
    scene = tracker._scene_from(state)
    assert scene.start_distance() > 0 and scene.example.ee_start[:2] == tuple(state[EE][:2])
    assert (
        scene.example.object_start == tuple(state[OBJ_XY]) and scene.example.goal == plan.scene.example.goal
    )
    a = tracker(state)
    assert tracker.replans == 1 and tracker.plan is not plan and tracker.t == 1
    np.testing.assert_allclose(tracker.plan.states[0, OBJ_XY], state[OBJ_XY], atol=1e-9)
    assert np.abs(a).max() <= plan.scene.control.max_step + 1e-7
    assert not tracker._strayed(state)  # the cooldown: no second call at the next step
    again = make_executor(plan, "replan", seed=3)
    again(state)
    np.testing.assert_array_equal(again.plan.states, tracker.plan.states)  # the seed gives the same plan
    tracker.reset()
    assert tracker.plan is plan and tracker.replans == tracker.failed_replans == 0 and tracker.t == 0
    pick = make_executor(pick_place_bank.plans[0], "replan")  # no lift: the disk is never released
    assert pick.lift == 0.0 and pick.waypoint(10**4).tolist() == pick.plan.states[-1, EE].tolist()
    held = pick.plan.states[-1].copy()  # the plan's end: the disk held at the goal
    held[OBJ_XY] += 0.5
    assert not pick._strayed(held)  # a held disk is never planned for again
    held[GRASP] = 0.0
    assert pick._strayed(held)
    pick.t = int(np.argmax(pick.plan.states[:, GRASP] > 0.5))  # the plan holds the disk from here on
    missed = pick.plan.states[pick.t].copy()
    missed[GRASP] = 0.0  # the grasp missed, the disk where the plan has it
    assert pick._strayed(missed)
    with pytest.raises(ConfigError, match="threshold"):
        ReplanningTracker(plan, threshold=0.0)
    with pytest.raises(ConfigError, match="max_replans"):
        ReplanningTracker(plan, max_replans=-1)


# -- noise off ------------------------------------------------------------------------------------------
def test_without_noise_the_tracker_follows_the_plan_and_reaches_the_goal(push_bank):
    out = execute_plans(push_bank, "closed", noise_p=0.0)
    assert isinstance(out, PlanExecutionOutcome) and out.mode == "closed"
    assert out.configs == [0, 1, 2, 3] and out.steps == [300] * 4 and out.noisy_steps == [0] * 4
    assert out.success_rate >= 0.75 and out.success_any_rate >= 0.75
    assert out.d_a < push_bank.plans[0].scene.goal_tolerance
    assert max(out.max_ee_deviation) < 0.01  # m: on the plan's path at every step (measured: 0)


def test_without_noise_lifting_leaves_the_box_where_the_tracker_put_it(push_bank):
    closed = execute_plans(push_bank, "closed", noise_p=0.0)
    lifted = execute_plans(push_bank, "lift", noise_p=0.0)
    assert lifted.mode == "lift" and lifted.success == closed.success
    np.testing.assert_allclose(lifted.distances, closed.distances, atol=0.01)  # m: lifting drags no box


def test_without_noise_the_replanning_tracker_needs_no_new_plan(push_bank):
    lifted = execute_plans(push_bank, "lift", noise_p=0.0)
    replanned = execute_plans(push_bank, "replan", noise_p=0.0)
    assert replanned.replans == [0] * 4 and lifted.replans == [0] * 4
    assert replanned.distances == lifted.distances


def test_without_noise_the_open_loop_is_the_replay(push_bank, pick_place_bank):
    for plan in [*push_bank.plans[:2], *pick_place_bank.plans[:1]]:
        replay = replay_open_loop(plan)
        out = execute_plans([plan], "open", noise_p=0.0, max_steps=len(plan) - 1)
        assert out.steps == [len(plan) - 1]
        # float32 actions (the env's action space) against the replay's float64: a few micrometres apart
        assert abs(out.distances[0] - replay.final_distance) < 1e-4
        assert out.success == [replay.success]


def test_pick_and_place_plans_are_executed_by_their_end_effector_path(pick_place_bank):
    for mode in ("closed", "open"):
        out = execute_plans(pick_place_bank, mode, noise_p=0.0)
        assert out.success == [True] * 3, mode


# -- noise on -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_in_the_noisy_scene_the_tracker_does_better_than_the_open_loop(push_bank, seed):
    closed = execute_plans(push_bank, "closed", seed=seed, episodes_per_config=2)
    opened = execute_plans(push_bank, "open", seed=seed, episodes_per_config=2)
    assert closed.configs == opened.configs == [0, 1, 2, 3] * 2
    assert closed.d_a < opened.d_a
    assert closed.success_any_rate >= opened.success_any_rate
    assert np.mean(closed.max_ee_deviation) < np.mean(opened.max_ee_deviation)
    assert sum(closed.noisy_steps) > 0


def test_in_the_noisy_scene_lifting_keeps_more_boxes_at_the_goal(push_bank):
    # The noisy steps after the plan's end push a box the end effector rests against: lifted, fewer leave
    # (measured on a 100-configuration bank: 30 % against 68 % at the end; here 4 configurations x 5).
    closed = execute_plans(push_bank, "closed", seed=0, episodes_per_config=5)
    lifted = execute_plans(push_bank, "lift", seed=0, episodes_per_config=5)
    assert lifted.success_rate > closed.success_rate
    assert lifted.success_rate <= lifted.success_any_rate


@pytest.mark.parametrize("seed", [0, 1])
def test_in_the_noisy_scene_replanning_brings_the_strayed_boxes_back(push_bank, seed):
    # Measured on 100-configuration held-out banks: 100 % at the end against 61-68 % lifted without replanning.
    lifted = execute_plans(push_bank, "lift", seed=seed, episodes_per_config=3)
    replanned = execute_plans(push_bank, "replan", seed=seed, episodes_per_config=3)
    assert replanned.success_rate > lifted.success_rate and replanned.d_a < lifted.d_a
    assert sum(replanned.replans) > 0 and max(replanned.replans) <= 5
    assert execute_plans(push_bank, "replan", seed=seed, episodes_per_config=3) == replanned


def test_in_the_noisy_scene_replanning_grasps_the_disks_the_tracker_misses(pick_place_bank):
    # Measured, seeds 0..2 of 3 configurations x 4: closed 92, 100, 83 % at the end, replanning 100 % each.
    closed = execute_plans(pick_place_bank, "closed", seed=2, episodes_per_config=4)
    replanned = execute_plans(pick_place_bank, "replan", seed=2, episodes_per_config=4)
    assert replanned.success_rate > closed.success_rate and replanned.d_a < closed.d_a
    assert sum(replanned.replans) > 0


def test_the_tracker_puts_the_disk_down_where_the_open_loop_does_not(pick_place_bank):
    for seed in (0, 1):
        closed = execute_plans(pick_place_bank, "closed", seed=seed, episodes_per_config=2)
        opened = execute_plans(pick_place_bank, "open", seed=seed, episodes_per_config=2)
        assert closed.success_rate > opened.success_rate, seed


def test_the_seed_drives_the_noise(push_bank):
    a = execute_plans(push_bank, "closed", seed=7)
    b = execute_plans(push_bank, "closed", seed=7)
    c = execute_plans(push_bank, "closed", seed=8)
    assert a == b  # every field but the wall time
    assert a.distances != c.distances and a.noisy_steps != c.noisy_steps


# -- bad input ------------------------------------------------------------------------------------------
def test_bad_input_is_one_clear_line(push_bank, pick_place_bank, tmp_path):
    push_plan, pick_plan = push_bank.plans[0], pick_place_bank.plans[0]
    with pytest.raises(ConfigError, match="several tasks") as e:
        execute_plans([push_plan, pick_plan], "closed")
    assert "pick-place" in _one_line(e) and "push" in _one_line(e)
    with pytest.raises(ConfigError, match="execution mode") as e:
        execute_plans(push_bank, "sideways")
    assert "closed, open, lift, replan" in _one_line(e)
    with pytest.raises(ValueError, match="execution mode"):
        PlanExecutor(push_plan, mode="sideways")
    with pytest.raises(ConfigError, match="gain"):
        PlanTracker(push_plan, gain=0.0)
    with pytest.raises(ConfigError, match="no planned configuration"):
        execute_plans([], "open")
    with pytest.raises(ConfigError, match="list of plans"):
        execute_plans([push_plan, "plan.npz"], "open")
    with pytest.raises(ConfigError, match="max_steps"):
        execute_plans(push_bank, "open", max_steps=0)
    with pytest.raises(ConfigError, match="noise_p"):
        execute_plans(push_bank, "open", noise_p=1.5)
    with pytest.raises(ConfigError, match="no such"):
        execute_plans(tmp_path / "missing.npz", "open")

    import sim

    env = sim.make_env(pick_plan.scene)
    try:
        with pytest.raises(ConfigError, match="plan is for task 'push', the env is 'pick-place'") as e:
            PlanTracker(push_plan).check_env(env)
        _one_line(e)
        PlanTracker(pick_plan).check_env(env)  # its own task's env is fine
    finally:
        env.close()


def test_a_bank_file_runs_as_the_bank(push_bank, tmp_path):
    path = push_bank.save(tmp_path / "bank.npz")
    assert execute_plans(path, "closed", seed=4) == execute_plans(push_bank, "closed", seed=4)


# -- the Panda --------------------------------------------------------------------------------------------
@pytest.mark.skipif(not have_robot_files(), reason=INSTALL_HINT)
def test_panda_plans_run_through_the_envs_ik_as_the_replay_and_the_tracker_follows_them():
    from planning.panda_planner import plan_panda_scene
    from sim.panda_scene import make_panda_scene

    for task, name in (("panda-push", "easy"), ("panda-pick-place", "paper")):
        plan = plan_panda_scene(make_panda_scene(task, name), seed=0)
        replay = replay_open_loop(plan)
        out = execute_plans([plan], "open", noise_p=0.0, max_steps=len(plan) - 1)
        assert abs(out.distances[0] - replay.final_distance) < 5e-4, task  # measured: under 4e-5 m
        tracked = execute_plans([plan], "closed", noise_p=0.0)
        assert tracked.success == [True], task
        assert tracked.max_ee_deviation[0] < 0.005, task  # m: the IK's tracking error (measured: 1.7 mm)
    # In the noisy scene the tracker puts the disk down (measured: 7..9 of 9 episodes, the open loop none).
    closed = execute_plans([plan], "closed", seed=0, episodes_per_config=3)
    opened = execute_plans([plan], "open", seed=0, episodes_per_config=3)
    assert closed.success_rate > opened.success_rate
