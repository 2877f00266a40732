"""A Gymnasium wrapper that replaces an fvrs env's sparse reward by a plan-based shaped reward."""

from __future__ import annotations

import logging
from typing import Any

import gymnasium as gym
import numpy as np

from planning.plan import Plan, PlanError
from shaping.rewards import DEFAULT_GAMMA, IndexConvention, Mode, PotentialKind, RewardShaper

logger = logging.getLogger(__name__)


class PlanShapingWrapper(gym.Wrapper):
    """Return the FV-RS, PB-RS or sparse reward of a plan instead of the env's reward.

    ``step`` returns the shaped reward as a Python float and adds to ``info``:

    - ``"sparse_reward"``: R(s, a, s'), 1.0 if the new state lies in the goal region;
    - ``"potential"``: the potential the mode uses at s' (K Phi for ``"pb"``, Phi for
      ``"fv"`` and ``"none"``, where it is only informative).

    Rewards are computed from the observations the env returns (float32, cast to
    float64), exactly as :meth:`RewardShaper.reward` computes them on a replay batch
    of those observations, so relabelled and collected rewards agree bit for bit; one state
    at a time, through :meth:`RewardShaper.sparse_and_potential` (a few microseconds a step,
    see ``fvrs bench env``).
    For PB-RS the wrapper keeps Phi_PB of the previous observation (from ``reset``).
    The formula is applied as written on every step, terminal ones included (the
    paper's envs never terminate; with ``terminate_on_success`` a learner that cuts
    bootstrapping at the goal sees 1 + gamma~ Phi_PB(s') - Phi_PB(s) there).

    The constructor raises :class:`planning.plan.PlanError` unless the plan was made
    for this env: same task and state layout, start, goal and goal tolerance.
    See :class:`shaping.rewards.RewardShaper` for the parameters.
    """

    def __init__(
        self,
        env: gym.Env,
        plan: Plan,
        mode: Mode = "fv",
        potential: PotentialKind = "gauss",
        sigma: float | None = None,
        K: float | None = None,
        gamma: float = DEFAULT_GAMMA,
        index_convention: IndexConvention = "paper",
    ) -> None:
        super().__init__(env)
        check_plan_matches_env(plan, env)
        self.shaper = RewardShaper(
            plan,
            mode=mode,
            potential=potential,
            sigma=sigma,
            K=K,
            gamma=gamma,
            index_convention=index_convention,
        )
        self._mode, self._gamma = self.shaper.mode, self.shaper.gamma
        self._last_potential: float | None = None

    @property
    def plan(self) -> Plan:
        return self.shaper.plan

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._last_potential = self.shaper.sparse_and_potential(obs)[1]
        info["potential"] = self._last_potential
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._last_potential is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        obs, _, terminated, truncated, info = self.env.step(action)
        # One state at a time: RewardShaper's single-state path, the same floats as its batched one.
        sparse, phi_next = self.shaper.sparse_and_potential(obs)
        mode = self._mode
        if mode == "none":
            reward = sparse
        elif mode == "fv":
            reward = 1.0 if sparse == 1.0 else phi_next
        else:
            # Same operations in the same order as RewardShaper.reward, so the floats agree exactly.
            reward = sparse + self._gamma * phi_next - self._last_potential
        self._last_potential = phi_next
        info["sparse_reward"] = sparse
        info["potential"] = phi_next
        return obs, reward, terminated, truncated, info


def check_plan_matches_env(plan: Plan, env: gym.Env, where: str = "plan") -> None:
    """Raise :class:`PlanError` unless ``plan`` was made for ``env``'s task, layout, start and goal."""
    base = env.unwrapped
    scene = getattr(base, "desc", None)
    if scene is None:
        raise PlanError(
            f"{where}: env {type(base).__name__} is not an fvrs tabletop env (it has no scene 'desc')"
        )
    plan.check_matches(scene, where)
    names = tuple(getattr(base, "state_names", ()))
    if names and names != tuple(plan.layout):
        raise PlanError(
            f"{where}: plan's state layout {list(plan.layout)} differs from the env's {list(names)}"
        )
    shape = getattr(env.observation_space, "shape", None)
    if shape != (len(plan.layout),):
        raise PlanError(
            f"{where}: plan states have {len(plan.layout)} coordinates but the env's observations have shape {shape}"
        )
    goal_p, goal_e = np.asarray(plan.scene.goal_position), np.asarray(scene.goal_position)
    if (
        not np.allclose(goal_p, goal_e, atol=1e-6)
        or abs(plan.scene.goal_tolerance - scene.goal_tolerance) > 1e-12
    ):
        raise PlanError(
            f"{where}: plan's goal region (centre {tuple(goal_p.tolist())}, tolerance {plan.scene.goal_tolerance}) differs "
            f"from the env's (centre {tuple(goal_e.tolist())}, tolerance {scene.goal_tolerance})"
        )
