"""Hindsight Experience Replay (Andrychowicz et al. 2017) as the strategy ``her``: DDPG on [state | goal].

The paper compares FV-RS with PB-RS and no shaping only; ``her`` is what a researcher
would try instead of a plan: the task's sparse reward, with every rollout also stored
under goals the object actually reached later in it (the "future" strategy), so that
even a rollout that misses the goal teaches the critic something.

- **Input.** The networks see ``[observation | desired_goal]`` (:class:`GoalInObservation`
  over the goal-conditioned view of :mod:`sim.goal_env`): 13 numbers for push, 14 for
  pick-and-place (20 and 21 on the Panda, whose states add the 7 joints). Rollouts and test
  episodes use the task's fixed goal, so the test protocol is the other strategies'; a saved
  policy gets the goal appended by :func:`task_policy`.
- **Relabelling** happens when a rollout is stored (:meth:`HindsightDDPG.observe_rollout`,
  the paper's Algorithm 1): each of its T transitions t is stored once as it happened and
  k more times (default :data:`learning.runs.strategies.HER_K` = 4, ``her[k=8]`` to change it),
  each time with the goal replaced by the achieved goal after a step j drawn uniformly from
  t..T-1 of the same rollout, so (1 + k) T rows per rollout. A relabelled row's reward is the
  task's sparse reward recomputed for its goal by the goal env's ``compute_reward``, the one
  definition the env's own reward uses.
- **TD targets** of a relabelled row bootstrap from ``[s_{t+1} | g]`` with the real row's
  discount: termination is taken as goal-independent (the training env never terminates on
  success).
- **Learner.** Everything else is the other strategies' DDPG (hyper-parameters, epsilon-greedy
  exploration, gradient steps per real transition, the fast hand-written update, which only
  sees a wider input). ``buffer_size`` and ``learning_starts`` count real transitions, as SB3's
  ``HerReplayBuffer`` counts them: the buffer holds ``(1 + k) buffer_size`` rows, so it keeps the
  same stretch of experience as the other strategies' buffers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import DDPGConfig

RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class GoalColumns:
    """Where the goals lie in a :class:`GoalInObservation` observation, and the reward they give.

    ``achieved``: the achieved goal (the object's centre) inside the task observation;
    ``desired``: the desired goal, appended after it; ``compute_reward(achieved, desired)``:
    the task's sparse reward of (..., 3) arrays, batched.
    """

    achieved: slice
    desired: slice
    compute_reward: RewardFn


class GoalInObservation(gym.ObservationWrapper):
    """The flat observation ``[observation | desired_goal]`` (float32) of a goal-conditioned env.

    ``env`` follows the Gymnasium-Robotics convention (:class:`sim.goal_env.GoalConditionedEnv`)
    and says where its achieved goal lies in ``"observation"`` (``achieved_goal_columns``); rewards,
    ``info`` and termination are the env's. :attr:`columns` tells HER where the goals are.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Dict) or "desired_goal" not in space.spaces:
            raise TypeError(f"GoalInObservation needs a goal-conditioned env (Dict observation), got {space}")
        task, goal = space["observation"], space["desired_goal"]
        assert isinstance(task, gym.spaces.Box) and isinstance(goal, gym.spaces.Box)
        n, g = int(task.shape[0]), int(goal.shape[0])
        self.observation_space = gym.spaces.Box(
            np.concatenate([task.low, goal.low]).astype(np.float32),
            np.concatenate([task.high, goal.high]).astype(np.float32),
            dtype=np.float32,
        )
        reward = env.get_wrapper_attr("compute_reward")
        self.columns = GoalColumns(
            achieved=env.get_wrapper_attr("achieved_goal_columns"),
            desired=slice(n, n + g),
            compute_reward=lambda achieved, desired: reward(achieved, desired, None),
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        # The contract HER relies on: the achieved goal is read from the observation itself.
        if not np.array_equal(obs["observation"][self.columns.achieved], obs["achieved_goal"]):
            raise ValueError(
                f"{type(self.env.unwrapped).__name__}: achieved_goal is not observation"
                f"[{self.columns.achieved.start}:{self.columns.achieved.stop}]"
            )
        return self.observation(obs), info

    def observation(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([observation["observation"], observation["desired_goal"]]).astype(np.float32)


def task_policy(act: Callable[[np.ndarray], np.ndarray], goal: Any) -> Callable[[np.ndarray], np.ndarray]:
    """A goal-conditioned policy as a policy of the task's own observation: ``act([obs | goal])``."""
    g = np.asarray(goal, dtype=np.float32)
    return lambda obs: act(np.concatenate([np.asarray(obs, dtype=np.float32), g]))


def relabel_future(
    rollout: dict[str, np.ndarray],
    k: int,
    columns: GoalColumns,
    rng: np.random.Generator,
    gamma: float,
) -> dict[str, np.ndarray]:
    """HER's "future" relabelling of one rollout: k rows per transition, goals achieved later in it.

    Row i relabels transition ``step[i]`` (each t appears k times, in order) with the goal
    ``achieved_{goal_step[i]}``, the achieved goal after step ``goal_step[i]``, drawn uniformly from
    ``step[i]..T-1``. Returns ``obs``, ``actions``, ``rewards``, ``next_obs``, ``discount`` (the
    arguments of :meth:`learning.agents.ddpg.DDPG.store`) and ``step``, ``goal_step``.
    """
    obs, next_obs = rollout["obs"], rollout["next_obs"]
    steps = len(obs)
    step = np.repeat(np.arange(steps), k)
    goal_step = rng.integers(step, steps) if len(step) else step.copy()
    achieved = np.asarray(next_obs[:, columns.achieved], dtype=np.float64)  # after each step
    goals = achieved[goal_step]
    # The real rows' discounts (0 after a terminal step), for any goal.
    discount = np.where(np.asarray(rollout["terminated"], dtype=bool), 0.0, gamma).astype(np.float32)
    # 0.0 + r: a reward of -0.0 is stored as +0.0, as it was when rows were sums of rewards.
    rewards = np.zeros(len(step)) + columns.compute_reward(achieved[step], goals)
    new_obs = obs[step].copy()
    new_obs[:, columns.desired] = goals
    new_next = next_obs[step].copy()
    new_next[:, columns.desired] = goals
    return {
        "obs": new_obs,
        "actions": rollout["actions"][step],
        "rewards": rewards.astype(np.float32),
        "next_obs": new_next,
        "discount": discount[step],
        "step": step,
        "goal_step": goal_step,
    }


def store_relabelled(
    store: Callable[..., object],
    rollout: dict[str, np.ndarray],
    k: int,
    columns: GoalColumns,
    rng: np.random.Generator,
    gamma: float,
) -> None:
    """Pass a rollout's k future-goal copies of each step (:func:`relabel_future`) to ``store``
    (:meth:`learning.agents.ddpg.DDPG.store`'s arguments); nothing for k = 0 or an empty rollout."""
    if k == 0 or len(rollout["obs"]) == 0:
        return
    rel = relabel_future(rollout, k, columns, rng, gamma)
    store(rel["obs"], rel["actions"], rel["rewards"], rel["next_obs"], rel["discount"])


class HindsightDDPG(DDPG):
    """fvrs's DDPG whose replay buffer also gets each rollout relabelled with k future goals.

    ``obs_dim`` is the width of ``[observation | desired_goal]``; ``columns`` says where the goals
    lie in it (:attr:`GoalInObservation.columns`). ``config.buffer_size`` and
    ``config.learning_starts`` count real transitions (the buffer holds ``1 + k`` rows per real
    one); ``self.config`` holds them in rows. Exploration, updates and checkpoints are DDPG's; the
    goal draws come from ``rng``, the agent's generator, which its checkpoint saves.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_limit: float,
        columns: GoalColumns,
        k: int,
        config: DDPGConfig | None = None,
        rng: np.random.Generator | None = None,
        buffer_path: str | Path | None = None,
    ) -> None:
        c = config or DDPGConfig()
        self.k, self.columns = int(k), columns
        self.rows_per_transition = 1 + self.k
        rows = dataclasses.replace(
            c,
            buffer_size=c.buffer_size * self.rows_per_transition,
            learning_starts=c.learning_starts * self.rows_per_transition,
        )
        super().__init__(obs_dim, act_dim, act_limit, rows, rng=rng, buffer_path=buffer_path)

    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store the rollout as it happened, then k relabelled copies of each step."""
        super().observe_rollout(rollout)
        store_relabelled(self.store, rollout, self.k, self.columns, self.rng, self.config.gamma)
