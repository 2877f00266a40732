"""Learning on the Panda tasks: their shaping width and success distance are the sphere tasks' at the arm
scene's 1/4 scale (K is dimensionless and stays the sphere task's), the shaped reward compares the sphere's
coordinates of a Panda state (never the joints), an explicit setting wins, and ``fvrs run`` / ``fvrs train``
plan, train and report on both Panda tasks end to end (tiny budgets).

Real SAPIEN, planners and DDPG with the example-robot-data Panda; skipped (with the install command) without it.
"""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from cli_helpers import fvrs_in_process

import sim
from learning.runs.evaluation import default_success_distance
from learning.runs.experiment_config import ExperimentConfig
from learning.runs.run_setup import prepare_run
from learning.runs.strategies import ShapingConfig
from planning.plan import Plan
from shaping import PlanShapingWrapper, RewardShaper
from shaping.rewards import DEFAULT_K, default_sigma
from sim.layout import OBJ_POS, compared_indices
from sim.panda_layout import SPHERE_TASK, joints_slice
from sim.panda_robot import INSTALL_HINT, have_robot_files
from sim.panda_scene import PANDA_SCALE, length_scale, make_panda_scene
from sim.scene import make_scene

pytestmark = pytest.mark.skipif(not have_robot_files(), reason=INSTALL_HINT)

# The smallest protocol: one agent, at most two 20-step rollouts, one 20-step test episode at the start and end.
TINY = ["--agents", "1", "--rollouts", "2", "--eval-every", "2", "--test-episodes", "1", "--test-steps", "20",
        "--train.max-rollout-steps", "20", "--workers", "1", "--no-progress"]  # fmt: skip
_PLANS: dict[tuple[str, str], Plan] = {}


def _plan(task: str, example: str) -> Plan:
    from planning.panda_planner import plan_panda_scene

    if (task, example) not in _PLANS:
        _PLANS[task, example] = plan_panda_scene(make_panda_scene(task, example), seed=0)
    return _PLANS[task, example]


def _config(run) -> dict:
    return json.loads((run / "config.json").read_text())


@pytest.mark.parametrize("task", ["panda-push", "panda-pick-place"])
def test_the_panda_scene_is_the_sphere_scene_at_its_scale(task):
    # PANDA_SCALE is what the task defaults derive from: it must be the scene's real scale.
    panda, sphere = make_panda_scene(task), make_scene(SPHERE_TASK[task])
    assert length_scale(task) == PANDA_SCALE == 0.25 and length_scale(SPHERE_TASK[task]) == 1.0
    assert panda.goal_tolerance == sphere.goal_tolerance * PANDA_SCALE
    assert panda.control.max_step == sphere.control.max_step * PANDA_SCALE
    if task == "panda-push":
        assert panda.object.half_size == tuple(h * PANDA_SCALE for h in sphere.object.half_size)


@pytest.mark.parametrize("task", ["panda-push", "panda-pick-place"])
def test_a_panda_task_takes_a_quarter_of_the_sphere_tasks_lengths_and_their_K(task):
    sphere = SPHERE_TASK[task]
    assert (default_sigma(sphere), default_success_distance(sphere)) == (0.2, 0.1)
    assert (default_sigma(task), default_success_distance(task)) == (0.05, 0.025)
    assert DEFAULT_K[task] == DEFAULT_K[sphere] == {"panda-push": 50.0, "panda-pick-place": 30.0}[task]
    cfg = ExperimentConfig().for_task(task)
    assert (cfg.shaping.sigma, cfg.eval.success_distance) == (0.05, 0.025)


def test_the_shaped_reward_compares_the_sphere_coordinates_of_a_panda_state_never_the_joints():
    plan = _plan("panda-push", "easy")
    env = sim.make_env(plan.scene, max_episode_steps=5)
    try:
        pb = PlanShapingWrapper(env, plan, mode="pb")
        assert (pb.shaper.sigma, pb.shaper.K) == (0.05, 50.0)
        assert tuple(pb.shaper.compared_indices) == compared_indices("push")
        obs, info = pb.reset(seed=0)
        assert info["potential"] == pytest.approx(50.0 * pb.shaper.potential(obs))
        _, reward, *_ = pb.step(np.zeros(3, dtype=np.float32))
        assert np.isfinite(reward)
    finally:
        env.close()
    fv = RewardShaper(plan, mode="fv")
    states = plan.states.copy()
    # On the plan, d = 0: Phi_FV = 1/2 (k+1)/L at p_k (outside the goal region), whatever the joints are.
    k = len(plan) // 2
    assert float(fv.potential(states[k])) == pytest.approx(0.5 * (k + 1) / len(plan))
    states[:, joints_slice("panda-push")] += 0.3
    assert np.array_equal(fv.potential(states), fv.potential(plan.states))
    # 1 cm off the plan in the object's x costs exp(-0.01^2 / (2 0.05^2)), not the sphere's sigma 0.2.
    off = plan.states[k].copy()
    off[OBJ_POS.start] += 0.01
    assert float(fv.potential(off)) == pytest.approx(0.5 * (k + 1) / len(plan) * np.exp(-(0.01**2) / 0.005))


def test_her_sees_the_panda_state_then_the_goal_and_rewards_the_objects_centre():
    from learning.runs.agent_task import make_goal_env

    scene = make_panda_scene("panda-pick-place", "second")
    env = make_goal_env(scene, max_episode_steps=5)
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == env.observation_space.shape == (18 + 3,)
        cols = env.columns
        assert np.array_equal(obs[cols.desired], np.float32(scene.goal_position))
        assert (cols.achieved, cols.desired) == (OBJ_POS, slice(18, 21))
        goal = np.asarray(scene.goal_position)
        off = goal + [scene.goal_tolerance * 1.01, 0, 0]
        assert cols.compute_reward(np.stack([goal, off]), goal).tolist() == [1.0, 0.0]
    finally:
        env.close()


def _prepare(tmp_path, **changes) -> dict:
    plan_file = tmp_path / "easy.npz"
    _plan("panda-push", "easy").save(plan_file)
    cfg = ExperimentConfig(plan=str(plan_file), agents=1, out=str(tmp_path / "run"), **changes)
    with contextlib.ExitStack() as held:
        run, resolved = prepare_run(cfg, held)
    stored = _config(run)
    assert (stored["shaping"]["sigma"], stored["eval"]["success_distance"]) == (
        resolved.shaping.sigma,
        resolved.eval.success_distance,
    )
    return stored


def test_a_panda_run_records_the_tasks_defaults_in_its_config(tmp_path):
    stored = _prepare(tmp_path)
    assert stored["task"] == "panda-push"
    assert (stored["shaping"]["sigma"], stored["eval"]["success_distance"]) == (0.05, 0.025)
    assert stored["shaping"]["K"] is None  # resolved per strategy as before: 50 for push
    # the learner sees scale-free inputs: normalised observations, actions divided by the bound
    assert stored["ddpg"]["normalize_obs"] is True and stored["ddpg"]["scale_critic_action"] is True


def test_an_explicit_sigma_and_success_distance_win_over_the_panda_tasks_defaults(tmp_path):
    from learning.agents.ddpg_config import DDPGConfig
    from learning.runs.evaluation import EvalConfig

    stored = _prepare(
        tmp_path,
        shaping=ShapingConfig(sigma=0.1),
        eval=EvalConfig(success_distance=0.05),
        ddpg=DDPGConfig(normalize_obs=False),
    )
    assert (stored["shaping"]["sigma"], stored["eval"]["success_distance"]) == (0.1, 0.05)
    assert stored["ddpg"]["normalize_obs"] is False and stored["ddpg"]["scale_critic_action"] is True


@pytest.mark.slow
def test_fvrs_run_panda_push_plans_trains_every_strategy_and_reports(tmp_path, capsys):
    run = tmp_path / "run"
    code, out, err = fvrs_in_process(
        capsys, "run", "panda-push", "--example", "easy", "--strategies", "fv,pb,none,her", *TINY,
        "--out", str(run),
    )  # fmt: skip
    assert code == 0, err
    assert "planned panda-push example easy" in out
    stored = _config(run)
    assert (stored["task"], stored["example"]) == ("panda-push", "easy")
    assert (stored["shaping"]["sigma"], stored["eval"]["success_distance"]) == (0.05, 0.025)
    for strategy in ("fv", "pb", "none", "her"):
        done = json.loads((run / "agents" / strategy / "000" / "done.json").read_text())
        assert done["rollouts"] == 2 or done["rollouts_to_success"] is not None, (strategy, done)
    report = (run / "report.md").read_text()
    assert "Task **panda-push**, example **easy**" in report and "box from (-0.1, 0)" in report
    assert "d_a < 0.025" in report
    assert "| pb | PB-RS | gauss | 0.05 | 50 | 0.9 |" in report


@pytest.mark.slow
def test_fvrs_train_learns_on_a_saved_panda_pick_place_plan(tmp_path, capsys):
    plan_file = tmp_path / "second.npz"
    _plan("panda-pick-place", "second").save(plan_file)
    run = tmp_path / "run"
    code, _, err = fvrs_in_process(
        capsys, "train", "--plan", str(plan_file), "--strategies", "fv,pb", "--shaping.sigma", "0.1", *TINY,
        "--out", str(run),
    )  # fmt: skip
    assert code == 0, err
    stored = _config(run)
    assert stored["task"] == "panda-pick-place"
    assert (stored["shaping"]["sigma"], stored["eval"]["success_distance"]) == (0.1, 0.025)
    metrics = [
        json.loads(x) for x in (run / "agents" / "pb" / "000" / "metrics.jsonl").read_text().splitlines()
    ]
    assert [m["rollouts"] for m in metrics if m["type"] == "rollout"] == [1, 2]
    code, _, err = fvrs_in_process(capsys, "report", str(run))
    assert code == 0, err
    report = (run / "report.md").read_text()
    assert "disk from" in report and "| pb | PB-RS | gauss | 0.1 | 30 |" in report


@pytest.mark.slow
def test_sb3_peers_on_a_panda_plan_take_the_tasks_sigma():
    pytest.importorskip("stable_baselines3")
    from learning.runs.evaluation import EvalConfig
    from learning.runs.peers import PeerSettings, train_peer
    from learning.runs.training import TrainConfig

    small = PeerSettings(td3_kwargs={"policy_kwargs": {"net_arch": [8]}, "learning_starts": 1000})
    short, tests = TrainConfig(rollouts=1, max_rollout_steps=5), EvalConfig(every=1, episodes=1, max_steps=5)
    plan = _plan("panda-push", "easy")
    out = train_peer("td3-fv", plan, seed=0, train=short, evaluation=tests, settings=small)
    assert out.settings["sigma"] == default_sigma("panda-push") == 0.05
    wide = PeerSettings(td3_kwargs=small.td3_kwargs, sigma=0.1)
    explicit = train_peer("td3-fv", plan, seed=0, train=short, evaluation=tests, settings=wide)
    assert explicit.settings["sigma"] == 0.1


def test_plot_shaping_of_a_panda_plan_takes_the_tasks_width_and_height(tmp_path, capsys):
    plan_file, png = tmp_path / "easy.npz", tmp_path / "phi.png"
    _plan("panda-push", "easy").save(plan_file)
    code, out, err = fvrs_in_process(
        capsys, "plot-shaping", str(plan_file), "-o", str(png), "--resolution", "11"
    )
    assert code == 0, err
    assert "end effector at z 0.035), sigma 0.05," in out and png.is_file()
