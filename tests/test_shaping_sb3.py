"""A real client: Stable-Baselines3 TD3 trains on fvrs/Push-v0 wrapped with FV-RS shaping."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.monitor import Monitor

import sim  # noqa: F401  (registers the envs)
from planning.handmade import straight_plan
from shaping import PlanShapingWrapper, RewardShaper
from sim.scene import make_scene


@pytest.mark.slow
def test_sb3_td3_trains_on_push_with_fv_shaping():
    torch.set_num_threads(1)
    plan = straight_plan(make_scene("push", "easy"))
    env = Monitor(
        PlanShapingWrapper(gym.make("fvrs/Push-v0", example="easy", max_episode_steps=100), plan, mode="fv")
    )
    model = TD3(
        "MlpPolicy",
        env,
        learning_starts=200,
        batch_size=64,
        gamma=0.9,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=2000)
    assert model.num_timesteps == 2000
    assert len(env.get_episode_rewards()) == 20
    # The replay buffer holds the wrapper's shaped rewards: relabelling it reproduces them.
    buf = model.replay_buffer
    n = buf.size()
    rewards = buf.rewards[:n, 0]
    relabelled = RewardShaper(plan, mode="fv").reward(None, None, buf.next_observations[:n, 0])
    assert np.all((rewards > 0) & (rewards <= 1))
    np.testing.assert_allclose(rewards, relabelled, rtol=1e-6)  # the buffer stores float32
    action = model.predict(env.reset(seed=0)[0], deterministic=True)[0]
    assert action.shape == (3,) and np.all(np.abs(action) <= 0.1 + 1e-6)
