"""The paper's evaluation protocol: d_a over M test episodes, the 0.1 criterion, halting."""

from __future__ import annotations

import numpy as np
from point_env import PointReachEnv

from learning.runs.evaluation import EvalConfig, consistently_successful, evaluate
from learning.runs.training import TrainConfig, train_agent


class Scripted:
    """An 'algorithm' whose policy heads for a target; it never learns."""

    def __init__(self, target):
        self.target = np.asarray(target, dtype=np.float32)
        self.updates = 0

    def act(self, obs):
        return np.clip(self.target - obs, -0.1, 0.1)

    explore = act

    def observe_rollout(self, rollout):
        pass

    def update(self, n):
        self.updates += 1
        return {}

    def state_dict(self):
        return {"updates": self.updates}

    def load_state_dict(self, st):
        self.updates = st["updates"]


def test_consistently_successful_is_strictly_below_the_threshold():
    assert consistently_successful(0.0999)
    assert not consistently_successful(0.1)
    assert not consistently_successful(0.3)


def test_evaluate_averages_final_distances_and_stops_at_success():
    env = PointReachEnv(noise_p=0.0, terminate_on_success=True)
    env.reset(seed=0)
    steps = []

    def policy(obs):
        steps.append(1)
        return np.clip(env.goal - obs, -0.1, 0.1)

    d_a, rate, dists = evaluate(policy, env, episodes=4, max_steps=300)
    assert len(dists) == 4 and rate == 1.0 and d_a < 0.1
    assert len(steps) == 4 * 4  # 0.5 m away at 0.1 per axis per step: success after 4 steps, then stop
    far = PointReachEnv(noise_p=0.0, terminate_on_success=True)
    far.reset(seed=0)
    d_a, rate, dists = evaluate(lambda o: np.zeros(3), far, episodes=3, max_steps=7)
    assert rate == 0.0 and np.allclose(dists, 0.5)  # |(0.4, 0.3, 0)| = 0.5


def test_training_halts_once_consistently_successful():
    env, test = PointReachEnv(), PointReachEnv(terminate_on_success=True)
    result = train_agent(
        Scripted(env.goal),
        env,
        test,
        TrainConfig(rollouts=50, max_rollout_steps=20, tensorboard=False),
        EvalConfig(every=5, episodes=5, max_steps=30, at_start=False),
    )
    assert result.rollouts_to_success == 5 and result.rollouts == 5
    assert [h.rollouts for h in result.history] == [5]


def test_an_unsuccessful_agent_trains_to_the_budget_with_a_full_history():
    env, test = PointReachEnv(), PointReachEnv(terminate_on_success=True)
    result = train_agent(
        Scripted((-1.0, -1.0, 0.0)),
        env,
        test,
        TrainConfig(rollouts=12, max_rollout_steps=10, tensorboard=False),
        EvalConfig(every=5, episodes=2, max_steps=10),
    )
    assert result.rollouts_to_success is None and result.rollouts == 12
    assert [h.rollouts for h in result.history] == [0, 5, 10, 12]
    assert all(h.d_a > 0.4 for h in result.history)
    assert 12 <= result.transitions <= 120
    assert [h.transitions for h in result.history] == sorted(h.transitions for h in result.history)
