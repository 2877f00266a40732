"""The goal-conditioned tasks: Gymnasium-Robotics' GoalEnv convention, the task's sparse reward, SB3 HER."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sim
from planning.handmade import straight_plan
from sim.goal_env import GoalConditionedEnv
from sim.layout import EE
from sim.push import PushGoalEnv
from sim.scene import make_scene

CASES = [("push", "easy"), ("pick-place", "paper")]


def _lockstep(task, example, seed=0, noise_p=0.1):
    """Follow the straight plan in the task env and its goal view with the same seed and actions."""
    plan = straight_plan(make_scene(task, example))
    bare = gym.make(sim.ENV_IDS[task], example=example, noise_p=noise_p)
    goal = gym.make(sim.GOAL_ENV_IDS[task], example=example, noise_p=noise_p)
    obs, _ = bare.reset(seed=seed)
    gobs, _ = goal.reset(seed=seed)
    rec = {"r_env": [], "r_goal": [], "achieved": [], "desired": [], "info": []}
    for t in range(len(plan) + 15):
        np.testing.assert_array_equal(gobs["observation"], obs)
        a = np.clip(plan.states[min(t + 1, len(plan) - 1), EE] - obs[EE], -0.1, 0.1)
        obs, r, *_, info = bare.step(a)
        gobs, gr, *_, ginfo = goal.step(a)
        assert isinstance(gr, float) and ginfo == info
        rec["r_env"].append(r)
        rec["r_goal"].append(gr)
        rec["achieved"].append(gobs["achieved_goal"])
        rec["desired"].append(gobs["desired_goal"])
        rec["info"].append(ginfo)
    return goal, {k: np.asarray(v) for k, v in rec.items()}


@pytest.mark.parametrize("task,example", CASES)
def test_compute_reward_equals_the_env_sparse_reward_on_recorded_transitions(task, example):
    env, rec = _lockstep(task, example)
    assert set(rec["r_env"]) == {0.0, 1.0}, "the straight plan reaches the goal region"
    assert np.array_equal(rec["r_goal"], rec["r_env"])
    compute = env.unwrapped.compute_reward  # on the env itself, as Fetch's
    batched = compute(rec["achieved"], rec["desired"], rec["info"])
    assert batched.dtype == np.float64 and batched.shape == rec["r_env"].shape
    assert np.array_equal(batched, rec["r_env"])
    single = [compute(a, g, i) for a, g, i in zip(rec["achieved"], rec["desired"], rec["info"], strict=True)]
    assert all(np.shape(r) == () for r in single)
    assert np.array_equal(single, rec["r_env"])
    assert np.array_equal(
        rec["desired"], np.broadcast_to(make_scene(task, example).goal_position, rec["desired"].shape)
    )


def test_compute_reward_decides_the_border_as_the_env_does():
    env = PushGoalEnv(example="paper")
    g = np.asarray(env.goal_position)
    tol = env.goal_tolerance
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = tol * (1.0 + rng.integers(-4, 5, size=(2000, 1)) * np.finfo(float).eps)
    achieved = g + u * r
    want = [float(math.dist(a.tolist(), g.tolist()) < tol) for a in achieved]
    assert 0 < sum(want) < len(want), "points on both sides of the border"
    assert np.array_equal(env.compute_reward(achieved, g, None), want)
    # Broadcast over a batch of desired goals as well: (B, 3) against (3,) and (2, B, 3).
    stacked = np.stack([achieved, achieved])
    assert np.array_equal(env.compute_reward(stacked, np.broadcast_to(g, stacked.shape), None), [want, want])


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_goal_envs_pass_gymnasium_and_sb3_checkers_on_the_unwrapped_env(task, capsys):
    made = gym.make(sim.GOAL_ENV_IDS[task])
    env = made.unwrapped
    assert isinstance(env, GoalConditionedEnv) and callable(env.compute_reward)
    space = env.observation_space
    assert set(space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert space["observation"] == env.state_space == gym.make(sim.ENV_IDS[task]).observation_space
    assert made.observation_space == space
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning but SB3's advice on the action range
        # The action is the paper's displacement bound per step, [-0.1, 0.1]^3 m, not [-1, 1].
        warnings.filterwarnings("ignore", message="We recommend you to use a symmetric and normalized Box")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    assert "We detected your env to be a GoalEnv" in capsys.readouterr().out


def test_compute_reward_on_the_unwrapped_env_is_what_fetch_users_call():
    env = gym.make("fvrs/PushGoal-v0", example="paper")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    assert base.compute_reward(obs["achieved_goal"], obs["achieved_goal"], {}) == 1.0
    assert base.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}) == 0.0
    assert env.get_wrapper_attr("compute_reward") == base.compute_reward


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_same_seed_gives_same_goal_rollout_and_other_seed_differs(task):
    def rollout(seed):
        env = gym.make(sim.GOAL_ENV_IDS[task], noise_p=0.5)
        obs, _ = env.reset(seed=seed)
        acts = np.random.default_rng(123).uniform(-0.1, 0.1, size=(40, 3))
        steps = [obs] + [env.step(a)[0] for a in acts]
        return {k: np.stack([o[k] for o in steps]) for k in obs}

    a, b, c = rollout(7), rollout(7), rollout(8)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["observation"], c["observation"])


def test_goal_option_sets_the_episode_goal_and_the_reward_follows_it():
    env = gym.make("fvrs/PushGoal-v0", example="paper", noise_p=0.0)
    obs, _ = env.reset(seed=0)
    here = obs["achieved_goal"]
    obs, info = env.reset(seed=0, options={"goal": here})
    np.testing.assert_array_equal(obs["desired_goal"], here)
    assert info["is_success"] and info["distance"] == 0.0
    # The end effector moves up, away from the box: the box stays in the goal region around itself.
    obs, r, *_, info = env.step(np.array([0.0, 0.0, 0.1], dtype=np.float32))
    assert r == 1.0 and info["is_success"]
    obs, _ = env.reset(seed=0)  # no option: the scene's goal again
    np.testing.assert_array_equal(obs["desired_goal"], make_scene("push", "paper").goal_position)


def test_goal_option_is_checked():
    env = PushGoalEnv(example="paper")
    with pytest.raises(ValueError, match="3 finite numbers"):
        env.reset(options={"goal": (0.1, 0.2)})
    with pytest.raises(ValueError, match="outside the observation bounds"):
        env.reset(options={"goal": (0.0, 0.0, 50.0)})
    with pytest.raises(ValueError, match="terminate_on_success"):
        PushGoalEnv(example="paper", terminate_on_success=True).reset(options={"goal": (0, 0, 0.1)})


def test_sb3_td3_with_her_replay_buffer_learns_on_the_goal_view():
    torch.set_num_threads(1)
    env = gym.make("fvrs/PushGoal-v0", example="easy", max_episode_steps=50)
    model = TD3(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=100,
        batch_size=64,
        gamma=0.9,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=300)
    assert model.num_timesteps == 300
    buf = model.replay_buffer
    assert isinstance(buf, HerReplayBuffer) and buf.size() == 300
    sample = buf.sample(512)
    rewards = sample.rewards.numpy()[:, 0]
    assert set(np.unique(rewards)) <= {0.0, 1.0}
    # The scene's goal is far from where a random policy leaves the box: the ones are relabelled goals,
    # rewarded by compute_reward.
    assert rewards.max() == 1.0
    achieved = sample.next_observations["achieved_goal"].numpy()
    desired = sample.observations["desired_goal"].numpy()
    np.testing.assert_array_equal(rewards, env.get_wrapper_attr("compute_reward")(achieved, desired, None))


def test_make_env_builds_the_goal_view_of_a_plan_scene():
    scene = make_scene("pick-place", "paper")
    env = sim.make_env(scene, goal_conditioned=True)
    obs, _ = env.reset(seed=0)
    assert env.spec.id == "fvrs/PickPlaceGoal-v0" and obs["observation"].shape == (11,)
    np.testing.assert_array_equal(obs["desired_goal"], scene.goal_position)
