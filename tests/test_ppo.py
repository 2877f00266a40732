"""PPO (paper App. A.3): bounded mean, fixed std, and it learns a small task."""

from __future__ import annotations

import math

import numpy as np
import torch
from point_env import PointReachEnv

from learning.agents.ppo import PPO, PPOConfig
from learning.runs.evaluation import EvalConfig
from learning.runs.training import TrainConfig, train_agent

torch.set_num_threads(1)


def test_ppo_defaults_are_the_papers():
    c = PPOConfig()
    assert (c.clip, c.action_std, c.gamma) == (0.1, 0.015, 0.9)


def test_policy_mean_is_bounded_and_std_fixed():
    torch.manual_seed(0)
    a = PPO(3, 3, 0.1, rng=np.random.default_rng(0))
    with torch.no_grad():
        for p in a.policy.parameters():
            p.mul_(100.0)  # saturate the mean
    obs = np.random.default_rng(1).normal(size=(100, 3)).astype(np.float32)
    assert np.abs(a.act(obs)).max() <= 0.1 + 1e-7
    o = obs[0]
    samples = np.array([a.explore(o) for _ in range(2000)])
    np.testing.assert_allclose(samples.std(axis=0), 0.015, rtol=0.1)
    mean = torch.as_tensor(a.act(o))
    logp = a._log_prob(mean, mean)
    assert math.isclose(float(logp), 3 * (-math.log(0.015) - 0.5 * math.log(2 * math.pi)), rel_tol=1e-5)


def test_ppo_learns_point_reaching_to_consistent_success():
    torch.manual_seed(0)
    agent = PPO(3, 3, 0.1, PPOConfig(steps_per_update=256, actor_lr=1e-3), rng=np.random.default_rng(0))
    result = train_agent(
        agent,
        PointReachEnv(goal=(0.25, 0.15, 0.0)),
        PointReachEnv(goal=(0.25, 0.15, 0.0), terminate_on_success=True),
        TrainConfig(rollouts=600, max_rollout_steps=40, tensorboard=False),
        EvalConfig(every=10, episodes=10, max_steps=40),
        seed=0,
    )
    assert result.history[0].d_a > 0.2
    assert result.rollouts_to_success is not None, [round(h.d_a, 3) for h in result.history]
    assert agent.updates >= 1
