"""Plan replay (Learning to Execute, Schubert et al. 2021): a rollout also stored under other plans of the bank.

A universal plan-conditioned agent sees ``[state | plan encoding]`` (:mod:`shaping.plan_env`) and
is rewarded with FV-RS of the episode's plan. The reward of a transition under any other plan of
the bank is known without the simulator: FV-RS depends on the next state and the plan only. Plan
replay stores each transition of a rollout once as it happened and k more times, each time with
the plan encoding in both observations replaced by another plan's and the reward recomputed for
it by the batched shaper (:meth:`shaping.plan_set.PlanSet.fv_reward`), as HER relabels goals.
How the k plans are chosen, per transition:

- ``uniform``: k plans drawn uniformly from the bank;
- ``reward``: reward-biased: for each of the k copies, :data:`CANDIDATES` plans are drawn
  uniformly and one of them is kept with probability proportional to the reward the transition
  earns under it (plus :data:`REWARD_FLOOR`, so that a transition no plan rewards still gets one),
  so the copies favour plans that pass near what the agent did;
- ``none``: no relabelling (k = 0): L2E without plan replay.

TD targets of a relabelled row bootstrap from ``[s' | plan']`` with the real row's discount
(the training env never terminates on success). ``buffer_size`` and ``learning_starts`` count
real transitions, as for HER: the buffer holds 1 + k rows per real transition.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Final

import numpy as np

from learning.agents.ddpg import DDPG
from learning.agents.ddpg_config import DDPGConfig
from shaping.plan_set import PlanSet
from sim.errors import ConfigError

REPLAYS: Final = ("none", "uniform", "reward")
PLAN_REPLAY_K: Final = 4  # relabelled copies per transition (HER's k for "future")
CANDIDATES: Final = 4  # plans drawn per copy by the reward-biased choice
REWARD_FLOOR: Final = 1e-3  # added to every candidate's reward in the reward-biased choice


def choose_plans(
    plans: PlanSet, next_states: np.ndarray, k: int, replay: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The k relabelling plans of each transition and the rewards under them (the module docstring).

    ``next_states``: (T, D) states after each step. Returns ``(step, plan_ids)`` for the T k rows, in
    order (transition t's k rows together): the transition each row relabels and its plan.
    """
    if replay not in REPLAYS:
        raise ConfigError(f"plan replay: expected one of {', '.join(REPLAYS)}, got {replay!r}")
    steps = len(next_states)
    step = np.repeat(np.arange(steps), k)
    n = len(step)
    if replay == "uniform":
        return step, rng.integers(len(plans), size=n)
    cand = rng.integers(len(plans), size=(n, CANDIDATES))
    rewards = plans.fv_reward(cand.reshape(-1), np.repeat(next_states[step], CANDIDATES, axis=0))
    weight = rewards.reshape(n, CANDIDATES) + REWARD_FLOOR
    cum = np.cumsum(weight, axis=1)
    u = rng.random(n) * cum[:, -1]
    pick = np.minimum((cum < u[:, None]).sum(axis=1), CANDIDATES - 1)
    return step, cand[np.arange(n), pick]


def relabel_plans(
    rollout: dict[str, np.ndarray],
    plans: PlanSet,
    k: int,
    replay: str,
    state_dim: int,
    rng: np.random.Generator,
    gamma: float,
) -> dict[str, np.ndarray]:
    """A rollout's k relabelled rows per transition: :meth:`learning.agents.ddpg.DDPG.store`'s arguments
    (``obs``, ``actions``, ``rewards``, ``next_obs``, ``discount``) and ``step``, ``plan_ids``."""
    obs, next_obs = rollout["obs"], rollout["next_obs"]
    next_states = np.asarray(next_obs[:, :state_dim], dtype=np.float64)
    step, ids = choose_plans(plans, next_states, k, replay, rng)
    encoding = plans.encoding(ids)
    new_obs = obs[step].copy()
    new_obs[:, state_dim:] = encoding
    new_next = next_obs[step].copy()
    new_next[:, state_dim:] = encoding
    discount = np.where(np.asarray(rollout["terminated"], dtype=bool), 0.0, gamma).astype(np.float32)
    rewards = plans.fv_reward(ids, next_states[step]).astype(np.float32)
    return {
        "obs": new_obs,
        "actions": rollout["actions"][step],
        "rewards": rewards,
        "next_obs": new_next,
        "discount": discount[step],
        "step": step,
        "plan_ids": ids,
    }


class PlanReplayDDPG(DDPG):
    """fvrs's DDPG whose replay buffer also gets each rollout under k other plans of ``plans``.

    ``obs_dim`` is the width of ``[state | plan encoding]`` (``state_dim`` + ``plans.encoding_size``), or
    more with ``replay`` ``none``: further columns after the encoding (:class:`shaping.plan_env.TrackerResidual`'s
    tracker features), which relabelling under another plan could not recompute.
    ``replay`` ``none`` stores rollouts as they happened (k = 0). The plan draws come from ``rng``, the
    agent's generator, which its checkpoint saves. :attr:`relabel_s` sums the time spent relabelling.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_limit: float,
        plans: PlanSet,
        state_dim: int,
        replay: str = "uniform",
        k: int = PLAN_REPLAY_K,
        config: DDPGConfig | None = None,
        rng: np.random.Generator | None = None,
        buffer_path: str | Path | None = None,
    ) -> None:
        if replay not in REPLAYS:
            raise ConfigError(f"plan replay: expected one of {', '.join(REPLAYS)}, got {replay!r}")
        width = state_dim + plans.encoding_size
        # Without relabelling, columns after the encoding (TrackerResidual's) are kept as they are.
        if obs_dim != width and not (replay == "none" and obs_dim > width):
            raise ConfigError(
                f"plan replay: observations of {obs_dim} numbers, but a state of {state_dim} and a plan "
                f"encoding of {plans.encoding_size}"
                + ("" if replay == "none" else " (only replay none keeps further columns)")
            )
        c = config or DDPGConfig()
        self.plans, self.state_dim, self.replay = plans, int(state_dim), replay
        self.k = 0 if replay == "none" else int(k)
        self.rows_per_transition = 1 + self.k
        rows = dataclasses.replace(
            c,
            buffer_size=c.buffer_size * self.rows_per_transition,
            learning_starts=c.learning_starts * self.rows_per_transition,
        )
        self.relabel_s = 0.0
        super().__init__(obs_dim, act_dim, act_limit, rows, rng=rng, buffer_path=buffer_path)

    def observe_rollout(self, rollout: dict[str, Any]) -> None:
        """Store the rollout as it happened, then k copies of each step under other plans."""
        import time

        super().observe_rollout(rollout)
        if self.k == 0 or len(rollout["obs"]) == 0:
            return
        t = time.perf_counter()
        rel = relabel_plans(
            rollout, self.plans, self.k, self.replay, self.state_dim, self.rng, self.config.gamma
        )
        self.relabel_s += time.perf_counter() - t
        self.store(rel["obs"], rel["actions"], rel["rewards"], rel["next_obs"], rel["discount"])
