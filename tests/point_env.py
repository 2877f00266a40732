"""A tiny point-reaching env with the fvrs env contract, for fast learning tests.

A point starts at the origin and must reach ``goal`` (within 0.1); actions are
displacements in [-0.1, 0.1]^3, replaced by a random one with probability
``noise_p``. The reward is FV-RS-like: 1 in the goal region, else a Gaussian of
the distance below 1/2. ``info`` has ``distance``, ``is_success`` and ``sparse_reward``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class PointReachEnv(gym.Env):
    def __init__(
        self,
        goal=(0.4, 0.3, 0.0),
        noise_p: float = 0.1,
        terminate_on_success: bool = False,
        max_episode_steps: int = 300,
        sigma: float = 0.3,
    ) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)
        self.noise_p, self.terminate_on_success, self.max_steps, self.sigma = (
            noise_p,
            terminate_on_success,
            max_episode_steps,
            sigma,
        )
        self.action_space = gym.spaces.Box(-0.1, 0.1, (3,), np.float32)
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p, self.t = np.zeros(3), 0
        return self.p.astype(np.float32), self._info()

    def _info(self):
        d = float(np.linalg.norm(self.p - self.goal))
        return {"distance": d, "is_success": d < 0.1, "sparse_reward": float(d < 0.1)}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -0.1, 0.1)
        if self.np_random.random() < self.noise_p:
            a = self.np_random.uniform(-0.1, 0.1, 3)
        self.p = np.clip(self.p + a, -2.0, 2.0)
        self.t += 1
        info = self._info()
        reward = 1.0 if info["is_success"] else 0.5 * np.exp(-(info["distance"] ** 2) / (2 * self.sigma**2))
        terminated = self.terminate_on_success and info["is_success"]
        return self.p.astype(np.float32), float(reward), terminated, self.t >= self.max_steps, info


class PointReachGoalEnv(PointReachEnv):
    """The goal-conditioned view of point reaching (the Gymnasium-Robotics convention, as
    ``sim.goal_env``): Dict observation, the sparse reward (1 within 0.1 of the goal, else 0) and
    its batched ``compute_reward``; the achieved goal is the point, ``observation[0:3]``."""

    achieved_goal_columns = slice(0, 3)

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        box = self.observation_space
        self.observation_space = gym.spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box}
        )

    def _dict(self, p):
        return {"observation": p, "achieved_goal": p.copy(), "desired_goal": self.goal.astype(np.float32)}

    def compute_reward(self, achieved_goal, desired_goal, info=None):
        d = np.linalg.norm(np.asarray(achieved_goal, float) - np.asarray(desired_goal, float), axis=-1)
        return (d < 0.1).astype(np.float64)

    def reset(self, *, seed=None, options=None):
        p, info = super().reset(seed=seed, options=options)
        return self._dict(p), info

    def step(self, action):
        p, _, terminated, truncated, info = super().step(action)
        return self._dict(p), float(info["sparse_reward"]), terminated, truncated, info


def train_and_act(agent, env: PointReachEnv, rollouts: int, steps: int = 15) -> np.ndarray:
    """Train ``agent`` on ``rollouts`` rollouts of ``steps`` steps (store, then update after each);
    returns its deterministic action at the origin after each one."""
    from learning.runs.training import collect_rollout

    acts = []
    for _ in range(rollouts):
        r = collect_rollout(env, agent, steps)
        agent.observe_rollout(r)
        agent.update(len(r["rewards"]))
        acts.append(agent.act(np.zeros(3, np.float32)))
    return np.array(acts)


def train_point_reaching(agent):
    """``learning.runs.training.train_agent`` on point reaching with the learning tests' budget: 80
    rollouts of up to 60 steps, 10 test episodes every 5 rollouts, seed 0."""
    from learning.runs.evaluation import EvalConfig
    from learning.runs.training import TrainConfig, train_agent

    return train_agent(
        agent,
        PointReachEnv(),
        PointReachEnv(terminate_on_success=True),
        TrainConfig(rollouts=80, max_rollout_steps=60, tensorboard=False),
        EvalConfig(every=5, episodes=10, max_steps=60),
        seed=0,
    )
