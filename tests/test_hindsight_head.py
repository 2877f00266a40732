"""The goal-conditioned head (``--ddpg.hindsight-goals k``): HER's relabelled rows on its own buffer,
exploring with the task's goal, never tested, checkpointed with the heads."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from cli_helpers import TINY_TRAIN_ARGS, fvrs_in_process
from learning_helpers import short_push_plan

import sim
from learning import checkpoint, rundir
from learning.algorithms import task_goal
from learning.ddpg_config import DDPGConfig
from learning.experiment_config import ExperimentConfig
from learning.heads import HeadsDDPG
from learning.training import collect_rollout
from shaping import PlanShapingWrapper
from sim.errors import ConfigError
from sim.layout import OBJ_POS

torch.set_num_threads(1)


def _push_env():
    plan = short_push_plan()
    env = PlanShapingWrapper(sim.make_env(plan.scene, terminate_on_success=False, max_episode_steps=30), plan)
    return plan, env


def _agent(env, seed: int = 0, k: int = 2, **kw) -> HeadsDDPG:
    torch.manual_seed(seed)
    cfg = DDPGConfig(**{"heads": 3, "hindsight_goals": k, "learning_starts": 8, "batch_size": 16, **kw})
    obs_dim = int(env.observation_space.shape[0])
    return HeadsDDPG(obs_dim, 3, 0.1, cfg, rng=np.random.default_rng(seed), goal=task_goal(env))


def test_the_goal_conditioned_head_stores_the_sparse_reward_and_k_future_goals_per_transition():
    plan, env = _push_env()
    a = _agent(env, k=2)
    assert len(a.heads) == 2 and a.exploiting == 2 and a.hindsight is not None
    goal = np.asarray(plan.scene.goal_position, dtype=np.float32)
    np.testing.assert_array_equal(a.hindsight.goal, goal)
    env.reset(seed=0)
    rollout = collect_rollout(env, a, 12)
    rollout["next_obs"][-1, OBJ_POS] = goal  # the last step ends at the goal: a sparse reward of 1
    a.observe_rollout(rollout)
    steps = len(rollout["obs"])
    assert len(a.buffer) == steps  # the reward heads' buffer: the rollout once, as it happened
    own = a.hindsight.agent.buffer
    assert len(own) == 3 * steps and own.capacity == 3 * a.config.buffer_size
    obs, actions, returns, next_obs, _ = own.split(own.data[: len(own)])
    width = rollout["obs"].shape[1]
    # The real rows: [state | the task's goal], the sparse reward of the object's next position.
    np.testing.assert_array_equal(obs[:steps, :width], rollout["obs"])
    np.testing.assert_array_equal(obs[:steps, width:], np.tile(goal, (steps, 1)))
    np.testing.assert_array_equal(actions[:steps], rollout["actions"])
    tol = plan.scene.goal_tolerance
    near = np.linalg.norm(rollout["next_obs"][:, OBJ_POS] - goal, axis=1) < tol
    assert near[-1] and not near[0]
    np.testing.assert_array_equal(returns[:steps], near.astype(np.float32))
    # The relabelled rows: each step twice, with the object's position after the same or a later step
    # as the goal, and reward 1 exactly where the goal is where the object got to.
    rel_obs, rel_next, rel_ret = obs[steps:], next_obs[steps:], returns[steps:]
    step = np.repeat(np.arange(steps), 2)
    np.testing.assert_array_equal(rel_obs[:, :width], rollout["obs"][step])
    reached = rollout["next_obs"][:, OBJ_POS]
    later = [
        np.flatnonzero(np.all(reached[t:] == g, axis=1))
        for t, g in zip(step, rel_obs[:, width:], strict=True)
    ]
    assert all(len(x) for x in later)  # every goal is a position the object reached at step t or after
    np.testing.assert_array_equal(rel_next[:, width:], rel_obs[:, width:])
    hit = np.linalg.norm(reached[step] - rel_obs[:, width:], axis=1) < tol
    np.testing.assert_array_equal(rel_ret, hit.astype(np.float32))
    assert rel_ret.sum() > 0  # a goal at the step's own next position always counts
    env.close()


def test_its_rollouts_explore_towards_the_task_goal_and_the_tests_never_use_it():
    _, env = _push_env()
    a = _agent(env, seed=1, epsilon=0.0)
    obs, _ = env.reset(seed=0)
    a.explorer = 2  # the goal-conditioned head's turn
    expected = a.hindsight.agent.act(np.concatenate([obs, a.hindsight.goal]))
    np.testing.assert_array_equal(a.explore(obs), expected)
    np.testing.assert_array_equal(a.hindsight.act(obs), expected)
    a.explorer = 0
    np.testing.assert_array_equal(a.explore(obs), a.heads[0].act(obs))
    seen = set()
    for _ in range(6):
        env.reset(seed=len(seen))
        a.observe_rollout(collect_rollout(env, a, 10))
        stats = a.update(10)
        seen.add(a.explorer)
        assert a.tested in (0, 1)
        assert "hindsight_critic_loss" in stats or not stats
    assert a.hindsight.agent.gradient_steps > 0
    assert a.gradient_steps == a.hindsight.agent.gradient_steps + sum(h.gradient_steps for h in a.heads)
    env.close()


def test_a_checkpoint_keeps_the_goal_conditioned_head_and_its_buffer(tmp_path):
    _, env = _push_env()
    a = _agent(env, seed=2)
    for i in range(3):
        env.reset(seed=i)
        a.observe_rollout(collect_rollout(env, a, 10))
        a.update(10)
    checkpoint.save(tmp_path / "ck.pt", {"algo": a.state_dict(), "loop": {}})
    b = _agent(env, seed=9)
    b.load_state_dict(checkpoint.load(tmp_path / "ck.pt")["algo"])
    own_a, own_b = a.hindsight.agent.buffer, b.hindsight.agent.buffer
    assert len(own_b) == len(own_a) > 0
    np.testing.assert_array_equal(own_b.data[: len(own_b)], own_a.data[: len(own_a)])
    for env_seed in (5, 6):  # both continue identically
        env.reset(seed=env_seed)
        ra = collect_rollout(env, a, 10)
        env.reset(seed=env_seed)
        rb = collect_rollout(env, b, 10)
        np.testing.assert_array_equal(ra["actions"], rb["actions"])
        a.observe_rollout(ra)
        b.observe_rollout(rb)
        a.update(10)
        b.update(10)
    x = np.concatenate([ra["obs"][0], a.hindsight.goal])
    np.testing.assert_array_equal(a.hindsight.agent.act(x), b.hindsight.agent.act(x))
    without = _agent(env, seed=2, k=0)
    with pytest.raises(ConfigError, match="saved with a goal-conditioned head"):
        without.load_state_dict(a.state_dict())
    env.close()


def test_the_goal_conditioned_head_refuses_what_it_cannot_work_with():
    with pytest.raises(ConfigError, match=r"hindsight-goals\): the goal-conditioned head only explores"):
        DDPGConfig(heads=1, hindsight_goals=4).validate()
    with pytest.raises(ConfigError, match="heads must be > 2, got 2"):
        DDPGConfig(heads=2, novelty=1.0, hindsight_goals=4).validate()
    with pytest.raises(ConfigError, match="needs the task's goal"):
        HeadsDDPG(10, 3, 0.1, DDPGConfig(heads=3, hindsight_goals=2))
    with pytest.raises(ConfigError, match="this observation has 3 columns"):
        HeadsDDPG(3, 3, 0.1, DDPGConfig(heads=3, hindsight_goals=2), goal=(np.zeros(3), 0.1))
    with pytest.raises(ConfigError, match="her is goal-conditioned already"):
        ExperimentConfig(strategies=("fv", "her"), ddpg=DDPGConfig.paper(hindsight_goals=4)).validate()


def test_fvrs_train_with_a_goal_conditioned_head_runs_and_resumes(tmp_path, capsys):
    plan = short_push_plan().save(tmp_path / "short.npz")
    out = tmp_path / "run"
    code, _, err = fvrs_in_process(
        capsys, "train", "--plan", str(plan), "--strategies", "fv", "--agents", "1", "--workers", "1",
        "--rollouts", "3", "--eval-every", "1", "--ddpg.hindsight-goals", "2", "--out", str(out),
        "--no-progress", *TINY_TRAIN_ARGS,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["ddpg"]["hindsight_goals"] == 2
    code, _, err = fvrs_in_process(
        capsys, "train", "--resume", "--out", str(out), "--rollouts", "5", "--no-progress"
    )
    assert code == 0, err
    adir = rundir.agent_dir(out, "fv", 0)
    assert rundir.read_json(adir / rundir.DONE)["rollouts"] == 5
    code, _, err = fvrs_in_process(
        capsys, "train", "--plan", str(plan), "--strategies", "fv", "--ddpg.heads", "2",
        "--ddpg.novelty", "1", "--ddpg.hindsight-goals", "2", "--out", str(tmp_path / "bad"),
        "--no-progress", *TINY_TRAIN_ARGS,
    )  # fmt: skip
    assert code == 2 and "hindsight-goals): the goal-conditioned head" in err and "Traceback" not in err
