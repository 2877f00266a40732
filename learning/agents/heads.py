"""Bootstrapped DDPG: several actor-critic heads on one replay buffer, exploring one head per rollout.

``--ddpg.heads K`` (K > 1) makes the agent :class:`HeadsDDPG`, after Osband et al.'s bootstrapped
DQN (2016): K independently initialised DDPG actor-critics (each with the configured networks,
optimisers and update) that share one replay buffer. Each training rollout explores
epsilon-greedily with respect to one head drawn uniformly at random, so that a rollout differs
from the others by a whole policy rather than by one random step in 1/epsilon; after every
rollout each head takes the configured gradient steps on the shared buffer, so every head learns
from every rollout. The tested (deterministic) policy is the head whose own critic values its
action at the start state highest, chosen after each update from training data only.

Why: on push ``paper`` the learner study found that an agent succeeds only when its training
rollouts push the box into the goal region, and that few agents' rollouts ever do under
epsilon-greedy exploration around one actor (``docs/learner-study.md``). Heads are the
deep-exploration remedy that keeps the paper's exploration rule per rollout.

The heads share the agent's generator (exploration, minibatches, the head draws), so one seed
gives the same heads, rollouts and updates; head 0 is built first and so has the initial weights
a single-head agent of the same seed has. ``--ddpg.bootstrap-p p`` < 1 gives each head bootstrapped
DQN's mask: a head trains on a stored transition with probability p, drawn once when it is stored,
so that the heads see different data and stay diverse. With goal replay the heads share one table
of the goal rollouts' rows. Cost: K times the gradient steps of one head. With the strategy ``her``
the agent stores each rollout relabelled as :class:`learning.agents.her.HindsightDDPG` does.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from learning.agents.buffers import ReplayBuffer
from learning.agents.ddpg import DDPG, rollout_rows
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.her import GoalColumns, store_relabelled
from learning.config.validation import ConfigError, DivergedError

# The per-row tables of the shared buffer that every head uses as one array when its option is on (None
# when off): goal replay's mark of goal rollouts' rows.
SHARED_TABLES = ("goal_rows",)
# What a head's DDPG.state_dict() holds that every head shares (one buffer, one generator and those
# tables): a heads checkpoint keeps each once.
SHARED_STATE = ("buffer", "rng", *SHARED_TABLES)


class HeadsDDPG:
    """K DDPG heads on one replay buffer, with DDPG's interface (``explore``, ``act``, ``update``, ...).

    With ``her`` (the goal columns and k of :class:`learning.agents.her.HindsightDDPG`) each rollout is
    also stored relabelled with k future goals, as the strategy ``her`` does; the buffer and
    ``learning_starts`` then count real transitions, as there.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_limit: float,
        config: DDPGConfig,
        rng: np.random.Generator | None = None,
        buffer_path: str | Path | None = None,
        her: tuple[GoalColumns, int] | None = None,
    ) -> None:
        if config.heads < 2:
            raise ValueError(f"HeadsDDPG needs heads >= 2, got {config.heads} (use DDPG)")
        self.her = her
        self.rows_per_transition = 1 + (her[1] if her is not None else 0)
        if self.rows_per_transition > 1:
            config = dataclasses.replace(
                config,
                buffer_size=config.buffer_size * self.rows_per_transition,
                learning_starts=config.learning_starts * self.rows_per_transition,
            )
        self.config = config
        self.rng = rng if rng is not None else np.random.default_rng()
        self.buffer = ReplayBuffer(config.buffer_size, obs_dim, act_dim, path=buffer_path)
        one = dataclasses.replace(config, heads=1, bootstrap_p=1.0)
        self.heads = [
            DDPG(obs_dim, act_dim, act_limit, one, rng=self.rng, buffer=self.buffer)
            for _ in range(config.heads)
        ]
        if config.bootstrap_p < 1:  # each head's bootstrap mask over the buffer's rows
            for h in self.heads:
                h.sample_mask = np.zeros(config.buffer_size, dtype=bool)
        for name in SHARED_TABLES:  # one table per option for the shared buffer
            table = getattr(self.heads[0], name)
            if table is not None:
                for h in self.heads[1:]:
                    setattr(h, name, table)
        self.device = self.heads[0].device
        self.explorer = 0  # the head the next rollout explores with
        self.tested = 0  # the head act() (the tests) uses
        self._start_obs: np.ndarray | None = None

    @property
    def updates(self) -> int:
        """Rollouts updated after: each head's update runs once per rollout."""
        return self.heads[0].updates

    @property
    def gradient_steps(self) -> int:
        return sum(h.gradient_steps for h in self.heads)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The tested head's deterministic action."""
        return self.heads[self.tested].act(obs)

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """The exploring head's epsilon-greedy action."""
        return self.heads[self.explorer].explore(obs)

    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store a finished rollout once, for all heads (see :meth:`DDPG.observe_rollout`)."""
        if self._start_obs is None and len(rollout["obs"]):
            self._start_obs = np.array(rollout["obs"][0], dtype=np.float32)
        written = self.store(*rollout_rows(rollout, self.config.gamma))
        self.heads[0].mark_goal_rollout(rollout, written)  # the heads share the goal rows' table
        if self.her is not None:
            columns, k = self.her
            store_relabelled(self.store, rollout, k, columns, self.rng, self.config.gamma)

    def store(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        discount: np.ndarray,
    ) -> np.ndarray:
        """:meth:`DDPG.store` for all heads, each row kept for a head with probability ``bootstrap_p``."""
        written = self.buffer.add(obs, actions, rewards, next_obs, discount)
        if self.config.bootstrap_p < 1:
            keep = self.rng.random((len(self.heads), len(written))) < self.config.bootstrap_p
            for h, k in zip(self.heads, keep, strict=True):
                assert h.sample_mask is not None
                h.sample_mask[written] = k
        for h in self.heads:
            h.stored(obs, written)
        return written

    def update(self, new_transitions: int) -> dict[str, float]:
        """Every head's gradient steps; then the next rollout's head (uniform) and the tested head.

        Returns the heads' mean losses, ``explorer`` (the head the rollout just stored explored
        with) and ``head`` (the head the tests use from now on).
        """
        stats = [_head_update(k, h, new_transitions) for k, h in enumerate(self.heads)]
        explored = self.explorer
        self.explorer = int(self.rng.integers(self.config.heads))
        if self._start_obs is not None and all(stats):
            self.tested = int(np.argmax([h.value(self._start_obs) for h in self.heads]))
        if not all(stats):
            return {}
        out = {k: float(np.mean([s[k] for s in stats])) for k in stats[0]}
        out.update(explorer=float(explored), head=float(self.tested))
        return out

    def state_dict(self) -> dict[str, Any]:
        """Each head's state (without what the heads share, kept once: the buffer, the generator and
        the SHARED_TABLES), the head choices and the start state."""
        heads = []
        for h in self.heads:
            st = h.state_dict()
            for shared in SHARED_STATE:
                st.pop(shared, None)
            heads.append(st)
        tables = {name: getattr(self.heads[0], name) for name in SHARED_TABLES}
        return {
            "heads": heads,
            **{name: table.copy() for name, table in tables.items() if table is not None},
            "buffer": self.buffer.state(),
            "rng": self.rng.bit_generator.state,
            "explorer": self.explorer,
            "tested": self.tested,
            "start_obs": self._start_obs,
            "masks": [h.sample_mask.copy() for h in self.heads if h.sample_mask is not None] or None,
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        if len(st["heads"]) != len(self.heads):
            raise ConfigError(f"checkpoint has {len(st['heads'])} heads, this agent {len(self.heads)}")
        for h, hs in zip(self.heads, st["heads"], strict=True):
            h.load_state_dict({**hs, **{k: st[k] for k in SHARED_STATE if k in st}})
        self.explorer, self.tested = int(st["explorer"]), int(st["tested"])
        masks = st.get("masks")
        if (masks is None) != (self.config.bootstrap_p == 1):
            raise ConfigError(
                f"checkpoint {'has no' if masks is None else 'has'} bootstrap masks, this agent's "
                f"bootstrap_p is {self.config.bootstrap_p}"
            )
        for h, m in zip(self.heads, masks or [], strict=False):  # no masks: nothing to load
            assert h.sample_mask is not None
            h.sample_mask[:] = m
        start = st["start_obs"]
        self._start_obs = None if start is None else np.asarray(start, dtype=np.float32)


def _head_update(k: int, head: DDPG, new_transitions: int) -> dict[str, float]:
    """Head ``k``'s :meth:`DDPG.update`; a divergence names the head."""
    try:
        return head.update(new_transitions)
    except DivergedError as e:
        raise DivergedError(f"head {k}: {e}") from None
