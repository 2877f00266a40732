"""HER as a strategy: relabelled transitions carry goals from their rollout's future and the sparse
reward recomputed for them, TD targets bootstrap under their own goal, and HER learns a sparse task."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from learning_helpers import short_push_plan
from point_env import PointReachGoalEnv

from learning.agents.ddpg_config import DDPGConfig
from learning.agents.her import GoalInObservation, HindsightDDPG, relabel_future, task_policy
from learning.runs.agent_task import make_goal_env
from learning.runs.evaluation import EvalConfig
from learning.runs.experiment_config import ExperimentConfig
from learning.runs.strategies import HER_K, parse_strategy
from learning.runs.training import TrainConfig, collect_rollout, train_agent
from sim.errors import ConfigError
from sim.layout import OBJ_POS

torch.set_num_threads(1)

K = 4


class _PushAlongX:
    """Pushes the box of ``short_push_plan`` along +x, a random action now and then: the object
    moves, so future goals differ from the present one and relabelled rewards are both 0 and 1."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(3)

    def explore(self, obs: np.ndarray) -> np.ndarray:
        if self.rng.random() < 0.3:
            return self.rng.uniform(-0.1, 0.1, 3).astype(np.float32)
        return np.array([0.1, 0.0, 0.0], np.float32)


@pytest.fixture(scope="module")
def push_rollout():
    plan = short_push_plan(goal_x=0.6)
    env = make_goal_env(plan.scene, max_episode_steps=60)
    env.reset(seed=0)
    rollout = collect_rollout(env, _PushAlongX(), 30)
    yield env, plan.scene, rollout
    env.close()


def _stored(agent: HindsightDDPG) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(x) for x in agent.buffer.split(agent.buffer.data[: len(agent.buffer)]))


def _her_agent(env, k: int = K, **kw) -> HindsightDDPG:
    torch.manual_seed(0)
    obs_dim = env.observation_space.shape[0]
    return HindsightDDPG(obs_dim, 3, 0.1, env.columns, k, DDPGConfig(**kw), rng=np.random.default_rng(0))


def test_the_networks_see_the_task_state_then_the_fixed_goal(push_rollout):
    env, scene, rollout = push_rollout
    assert env.observation_space.shape == (13,)
    assert env.columns.achieved == OBJ_POS and env.columns.desired == slice(10, 13)
    goal = np.asarray(scene.goal_position, np.float32)
    np.testing.assert_array_equal(rollout["obs"][:, 10:], np.tile(goal, (len(rollout["obs"]), 1)))
    np.testing.assert_array_equal(rollout["next_obs"][:, OBJ_POS], rollout["next_obs"][:, 3:6])


def test_each_transition_is_stored_once_as_it_happened_and_k_times_relabelled(push_rollout):
    env, _, rollout = push_rollout
    steps = len(rollout["obs"])
    agent = _her_agent(env)
    agent.observe_rollout(rollout)
    assert len(agent.buffer) == (1 + K) * steps
    obs, act, rew, next_obs, discount = _stored(agent)
    np.testing.assert_array_equal(obs[:steps], rollout["obs"])  # the real rows, first and unchanged
    np.testing.assert_array_equal(rew[:steps], rollout["rewards"])
    # k relabelled rows per transition: the same state, action and next state, another goal
    np.testing.assert_array_equal(obs[steps:, :10], np.repeat(rollout["obs"][:, :10], K, axis=0))
    np.testing.assert_array_equal(act[steps:], np.repeat(rollout["actions"], K, axis=0))
    np.testing.assert_array_equal(next_obs[steps:, :10], np.repeat(rollout["next_obs"][:, :10], K, axis=0))
    np.testing.assert_array_equal(next_obs[:, 10:], obs[:, 10:])  # s' is judged by the row's own goal
    np.testing.assert_allclose(discount, 0.9)


def test_relabelled_rewards_are_the_sparse_reward_recomputed_for_the_new_goal(push_rollout):
    env, _, rollout = push_rollout
    steps = len(rollout["obs"])
    agent = _her_agent(env)
    agent.observe_rollout(rollout)
    obs, _, rew, next_obs, _ = _stored(agent)
    goal_env_reward = env.get_wrapper_attr("compute_reward")  # sim.goal_env's, the env's own rule
    expected = goal_env_reward(next_obs[:, OBJ_POS], obs[:, 10:], None)
    np.testing.assert_array_equal(rew, expected)
    np.testing.assert_array_equal(rew[:steps], rollout["rewards"])  # the real rows: the env's reward
    assert set(rew[steps:]) == {0.0, 1.0}  # the object moved: some future goals are out of reach


def test_relabelled_goals_are_achieved_later_in_the_same_rollout(push_rollout):
    env, _, rollout = push_rollout
    steps = len(rollout["obs"])
    agent = _her_agent(env)
    agent.observe_rollout(rollout)
    obs = _stored(agent)[0][steps:]
    achieved = rollout["next_obs"][:, OBJ_POS]  # after each step
    later = []
    for row, t in zip(obs, np.repeat(np.arange(steps), K), strict=True):
        same = np.flatnonzero((achieved == row[10:]).all(axis=1))
        assert len(same) and same.max() >= t, (t, row[10:])  # a goal from step t on
        later.append(same.max() - t)
    assert max(later) > 0 and min(later) == 0  # from later steps, the transition's own included


def test_relabelled_rows_bootstrap_from_the_next_state_under_their_own_goal(push_rollout):
    env, _, rollout = push_rollout
    gamma = 0.9
    rel = relabel_future(rollout, K, env.columns, np.random.default_rng(1), gamma)
    achieved = rollout["next_obs"][:, OBJ_POS].astype(np.float64)
    for i, (t, j) in enumerate(zip(rel["step"], rel["goal_step"], strict=True)):
        np.testing.assert_array_equal(rel["next_obs"][i, :10], rollout["next_obs"][t, :10])
        np.testing.assert_array_equal(rel["next_obs"][i, 10:], achieved[j].astype(np.float32))
        assert rel["discount"][i] == pytest.approx(gamma)  # the training env never terminates


def test_k_zero_stores_the_real_rollout_only(push_rollout):
    env, _, rollout = push_rollout
    agent = _her_agent(env, k=0)
    agent.observe_rollout(rollout)
    assert len(agent.buffer) == len(rollout["obs"])


def test_buffer_size_and_learning_starts_count_real_transitions(push_rollout):
    env, _, _ = push_rollout
    agent = _her_agent(env, buffer_size=1000, learning_starts=50)
    assert agent.buffer.capacity == 1000 * (1 + K) and agent.config.learning_starts == 50 * (1 + K)


def test_fast_update_runs_on_the_wider_input(push_rollout):
    env, _, rollout = push_rollout
    agent = _her_agent(env, learning_starts=8, batch_size=16)
    assert agent._work is not None  # the hand-written update, not autograd
    agent.observe_rollout(rollout)
    stats = agent.update(len(rollout["obs"]))
    assert agent.gradient_steps == len(rollout["obs"]) and np.isfinite(stats["critic_loss"])


def test_a_saved_policy_acts_on_the_task_state_with_the_goal_appended(push_rollout):
    env, scene, rollout = push_rollout
    agent = _her_agent(env)
    policy = task_policy(agent.act, scene.goal_position)
    state = rollout["obs"][0, :10]
    np.testing.assert_array_equal(policy(state), agent.act(rollout["obs"][0]))


def test_her_strategy_string():
    assert parse_strategy("her").her_k == HER_K == 4
    assert parse_strategy("her[k=8]").her_k == 8
    assert not parse_strategy("her").shaped and parse_strategy("none").shaped
    for bad, text in [
        ("her[k=-1]", "whole number from 0 to 64"),
        ("her[k=2.5]", "whole number from 0 to 64"),
        ("her[sigma=0.3]", "known for her: k"),
        ("fv[k=3]", "known for fv"),
    ]:
        with pytest.raises(ConfigError, match=text.replace("[", r"\[")):
            parse_strategy(bad)


def test_her_needs_ddpg():
    with pytest.raises(ConfigError, match="needs --algo ddpg"):
        ExperimentConfig(strategies=("fv", "her"), algo="ppo")


@pytest.mark.slow
def test_her_learns_sparse_point_reaching_that_the_unrelabelled_agent_does_not_yet():
    def env(**kw) -> GoalInObservation:
        return GoalInObservation(PointReachGoalEnv(**kw))

    def train(k: int):
        train_env = env()
        torch.manual_seed(0)
        agent = HindsightDDPG(6, 3, 0.1, train_env.columns, k, DDPGConfig(), rng=np.random.default_rng(0))
        return train_agent(
            agent,
            train_env,
            env(terminate_on_success=True),
            TrainConfig(rollouts=120, max_rollout_steps=60, tensorboard=False),
            EvalConfig(every=5, episodes=10, max_steps=60),
            seed=0,
        )

    her, plain = train(K), train(0)  # the same agent, seeds and sparse reward, with and without relabelling
    assert her.history[0].d_a > 0.3  # the untrained agent does not reach the goal
    assert her.rollouts_to_success is not None, [h.d_a for h in her.history]
    assert plain.rollouts_to_success is None or plain.rollouts_to_success > her.rollouts_to_success


TINY = ["--agents", "1", "--rollouts", "4", "--eval-every", "2", "--test-episodes", "2", "--test-steps", "40",
        "--train.max-rollout-steps", "40", "--workers", "1", "--no-progress"]  # fmt: skip


def _fvrs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args], capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
def test_fvrs_train_her_writes_results_report_summary_and_a_loadable_policy(tmp_path):
    from learning.runs import rundir
    from learning.runs.policy import load_policy

    plan_file = short_push_plan().save(tmp_path / "short.npz")
    run = tmp_path / "run"
    r = _fvrs("train", "--plan", str(plan_file), "--strategies", "her,none", *TINY, "--out", str(run))
    assert r.returncode == 0, r.stderr
    assert any(line.strip().startswith("her: 0/1 agents") or line.strip().startswith("her: 1/1 agents")
               for line in r.stdout.splitlines()), r.stdout  # fmt: skip
    done = rundir.read_json(rundir.agent_dir(run, "her", 0) / rundir.DONE)
    assert done["rollouts"] >= 1 and done["history"][0]["rollouts"] == 0
    ck = torch.load(rundir.agent_dir(run, "her", 0) / rundir.CHECKPOINT, weights_only=False)
    assert ck["replay"]["size"] == (1 + K) * done["transitions"]  # the real rows and k relabelled each

    assert _fvrs("report", str(run)).returncode == 0
    summary = json.loads((run / "summary.json").read_text())
    assert list(summary["strategies"]) == ["her", "none"]
    report = (run / "report.md").read_text()
    assert "| her | sparse, HER relabelling (future, k = 4" in report

    policy = load_policy(run, "her", 0)  # as fvrs video loads it: the task's 10-D state in, an action out
    assert policy(np.zeros(10, np.float32)).shape == (3,)

    # A larger budget continues from the checkpoint: its (1 + k)-row replay buffer is accepted.
    r = _fvrs("train", "--resume", "--out", str(run), "--rollouts", "6", "--no-progress")
    assert r.returncode == 0, r.stderr
    done = rundir.read_json(rundir.agent_dir(run, "her", 0) / rundir.DONE)
    ck = torch.load(rundir.agent_dir(run, "her", 0) / rundir.CHECKPOINT, weights_only=False)
    assert done["rollouts"] == 6 or done["rollouts_to_success"] is not None  # (halted at success)
    assert ck["replay"]["size"] == (1 + K) * done["transitions"]


@pytest.mark.parametrize(
    "strategy,text",
    [("her[k=-1]", "whole number from 0 to 64"), ("her[K=4]", "known for her: k"), ("her[k=x]", "got 'x'")],
)
def test_a_bad_her_parameter_is_one_line_and_exit_2(tmp_path, strategy, text):
    r = _fvrs(
        "run", "push", "--example", "easy", "--strategies", f"fv,{strategy}", "--out", str(tmp_path / "r")
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "r" / "config.json").exists()
