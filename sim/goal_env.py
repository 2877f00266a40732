"""Goal-conditioned tasks (Gymnasium-Robotics' GoalEnv convention), for HER and its peers.

``fvrs/PushGoal-v0`` and ``fvrs/PickPlaceGoal-v0`` are :class:`~sim.push.PushGoalEnv` and
:class:`~sim.pick_place.PickPlaceGoalEnv`: ``fvrs/Push-v0`` and ``fvrs/PickPlace-v0`` with
:class:`GoalConditionedEnv` in front, so the same physics, noise, start state and sparse reward,
with a Dict observation and ``compute_reward`` on the env itself, as Fetch's
(``env.unwrapped.compute_reward(...)`` works, and SB3's ``HerReplayBuffer`` finds it).
``fvrs/PandaPushGoal-v0`` and ``fvrs/PandaPickPlaceGoal-v0`` are the Panda tasks'
(:class:`~sim.panda_push.PandaPushGoalEnv`, :class:`~sim.panda_pick_place.PandaPickPlaceGoalEnv`;
their states lead with the sphere tasks' coordinates, so the achieved goal lies at the same place).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from sim.layout import OBJ_POS, check_task
from sim.panda_layout import PANDA_TASKS
from sim.task_env import TaskEnv

# Rows whose vectorised distance lies this close to the tolerance (m) are decided again with the
# env's own arithmetic (math.dist), so that compute_reward agrees with the env's reward exactly.
_BORDER_M = 1e-9


def sparse_goal_reward(achieved_goal: Any, desired_goal: Any, tolerance: float) -> np.ndarray:
    """The tasks' sparse reward of (..., 3) object centres ``achieved_goal`` for goals ``desired_goal``
    (broadcast): 1.0 where the 3-D distance is strictly below ``tolerance`` (m), else 0.0, float64 of
    shape ``(...)``; decided as the env decides it (``math.dist(...) < tolerance``) near the border."""
    a, g = np.broadcast_arrays(
        np.asarray(achieved_goal, dtype=np.float64), np.asarray(desired_goal, dtype=np.float64)
    )
    if a.shape[-1:] != (3,):
        raise ValueError(
            f"goals must be (..., 3) positions, got shapes {np.shape(achieved_goal)} and "
            f"{np.shape(desired_goal)}"
        )
    a2, g2 = a.reshape(-1, 3), g.reshape(-1, 3)
    diff = a2 - g2
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    success = d < tolerance
    for i in np.flatnonzero(np.abs(d - tolerance) < _BORDER_M):
        success[i] = math.dist(a2[i].tolist(), g2[i].tolist()) < tolerance
    return success.astype(np.float64).reshape(a.shape[:-1])


class GoalConditionedEnv(TaskEnv):
    """The goal-conditioned form of an fvrs task env: put it before the task env's class
    (``class PushGoalEnv(GoalConditionedEnv, PushEnv)``).

    Observation (``gymnasium.spaces.Dict``):

    - ``"observation"``: the task state, exactly the task env's observation (float32; 10-D
      for push, 11-D with the grasp flag for pick-and-place, see ``sim.layout``; the Panda tasks'
      add the 7 joint positions, ``sim.panda_layout``);
    - ``"achieved_goal"``: the object's centre, 3-D, world frame (float64; SAPIEN's poses are
      float32, so this is the physics' position exactly);
    - ``"desired_goal"``: the goal of the object's centre, 3-D, world frame (float64): the
      scene's goal (``scene.goal_position``), or the ``goal`` reset option for that episode.

    Reward: :meth:`compute_reward` of the two goals, the task's sparse reward: 1.0 when the
    object's centre lies strictly within ``scene.goal_tolerance`` of the desired goal (3-D),
    else 0.0. The success rule of both tasks (``TabletopEnv._info``) reads the object's centre
    only, so the achieved goal is the centre and nothing else. For pick-and-place that covers
    "put down": there is no release (the grasp flag stays 1), and the goal lies at the resting
    disk's centre height, so the centre's z records whether the disk is down, to within the
    tolerance (a held disk less than 0.1 above the goal counts, as the env counts it). With the
    scene's goal, the reward
    equals the task env's reward on every step, except on a step that the env truncates for
    non-finite physics: the env then repeats its last finite observation (reward 0), whose
    achieved goal may lie in the goal region.

    ``info`` is the task env's; with a ``goal`` option, its ``"distance"`` and
    ``"is_success"`` are recomputed for that goal. Reset options: ``{"goal": (x, y, z)}`` sets
    the episode's desired goal (world frame, m); without it the scene's goal is used. The
    option is refused for an env made with ``terminate_on_success``, which ends episodes at the
    scene's goal.
    """

    achieved_goal_columns = OBJ_POS  # where the achieved goal lies in ``"observation"``

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        scene = self.desc
        _check_goal_task(scene.task)
        self.goal_position = np.asarray(scene.goal_position, dtype=np.float64)
        self.goal_tolerance = float(scene.goal_tolerance)
        self._terminate_on_success = bool(getattr(self, "terminate_on_success", False))
        obs_space = self.observation_space
        assert isinstance(obs_space, gym.spaces.Box), "a task env observes a Box"
        self.state_space = obs_space  # the task state's space: the Dict's "observation"
        cols = self.achieved_goal_columns
        low, high = obs_space.low[cols].astype(np.float64), obs_space.high[cols].astype(np.float64)
        self._goal_space = gym.spaces.Box(low, high, dtype=np.float64)
        self.observation_space = gym.spaces.Dict(  # type: ignore[assignment]
            {
                "observation": obs_space,
                "achieved_goal": gym.spaces.Box(low, high, dtype=np.float64),
                "desired_goal": self._goal_space,
            }
        )
        self._desired = self.goal_position.copy()
        self._scene_goal = True

    def reset(  # type: ignore[override]
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict, dict]:
        """Reset the task env; ``options={"goal": (x, y, z)}`` sets this episode's desired goal."""
        rest = dict(options or {})
        goal = rest.pop("goal", None)
        if goal is None:
            self._desired = self.goal_position.copy()
            self._scene_goal = True
        else:
            self._desired = self._check_goal(goal)
            self._scene_goal = bool(np.array_equal(self._desired, self.goal_position))
        obs, info = super().reset(seed=seed, options=rest or None)
        out = self._observation(obs)
        if not self._scene_goal:
            self._relabel_info(out["achieved_goal"], info)
        return out, info

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:  # type: ignore[override]
        obs, _, terminated, truncated, info = super().step(action)
        out = self._observation(obs)
        reward = float(self.compute_reward(out["achieved_goal"], out["desired_goal"], info))
        if not self._scene_goal:
            self._relabel_info(out["achieved_goal"], info)
        return out, reward, terminated, truncated, info

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any = None) -> np.ndarray:
        """The sparse reward of reaching ``desired_goal`` with the object's centre at ``achieved_goal``.

        Both are (..., 3) arrays of world-frame positions (m), broadcast against each other;
        ``info`` (a dict, an array of dicts or None) is unused. Returns float64 of shape ``(...)``
        (0-d for one pair): 1.0 where the 3-D distance is strictly below the goal tolerance, else
        0.0, decided as the env decides it (``math.dist(...) < tolerance``).
        """
        del info  # the reward depends on the two goals only
        return sparse_goal_reward(achieved_goal, desired_goal, self.goal_tolerance)

    @property
    def desired_goal(self) -> np.ndarray:
        """This episode's desired goal (3-D, world frame, m)."""
        return self._desired.copy()

    def _observation(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {
            "observation": obs,
            "achieved_goal": obs[self.achieved_goal_columns].astype(np.float64),
            "desired_goal": self._desired.copy(),
        }

    def _relabel_info(self, achieved: np.ndarray, info: dict) -> None:
        info["distance"] = math.dist(achieved.tolist(), self._desired.tolist())
        info["is_success"] = bool(self.compute_reward(achieved, self._desired) == 1.0)

    def _check_goal(self, goal: Any) -> np.ndarray:
        if self._terminate_on_success:
            raise ValueError(
                "reset option 'goal': this env was made with terminate_on_success=True, which ends episodes "
                "at the scene's goal; make it without terminate_on_success to set other goals"
            )
        try:
            g = np.asarray(goal, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"reset option 'goal': expected 3 numbers (x, y, z in m), got {goal!r}"
            ) from None
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"reset option 'goal': expected 3 finite numbers (x, y, z in m), got {goal!r}")
        if not self._goal_space.contains(g):
            raise ValueError(
                f"reset option 'goal': {g.tolist()} lies outside the observation bounds "
                f"[{self._goal_space.low.tolist()}, {self._goal_space.high.tolist()}]"
            )
        return g


def _check_goal_task(task: str) -> str:
    """``task`` if it is a sphere or a Panda task (a ConfigError names the choices otherwise)."""
    return task if task in PANDA_TASKS else check_task(task)
