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
epsilon-greedy exploration around one actor (``docs/results/learner-study.md``). Heads are the
deep-exploration remedy that keeps the paper's exploration rule per rollout.

The heads share the agent's generator (exploration, minibatches, the head draws), so one seed
gives the same heads, rollouts and updates; head 0 is built first and so has the initial weights
a single-head agent of the same seed has. ``--ddpg.bootstrap-p p`` < 1 gives each head bootstrapped
DQN's mask: a head trains on a stored transition with probability p, drawn once when it is stored,
so that the heads see different data and stay diverse. ``--ddpg.ucb c`` > 0 explores optimistically
(after SUNRISE, Lee et al. 2021): the rollout's non-random actions are, of the K actors' actions, the
one with the highest mean + c x standard deviation of the K critics' values, so that the rollouts go
where the heads disagree; the random actions (probability epsilon) stay (the learner study's run AH:
no better than one head per rollout). ``--ddpg.actor-ucb c`` > 0 makes the actors optimistic
instead (after OAC, Ciosek et al. 2019): each head's actor ascends mean + c x standard deviation of
all heads' critics at its action, so that every policy, tested ones included, leans towards where
the heads disagree (its update goes through autograd, and each actor step evaluates K critics).
With ``--ddpg.param-noise`` the exploring head perturbs its own actor for the rollout; with
``--ddpg.self-imitation`` the heads share one table of the stored rows' returns, and each head draws
its self-imitation rows from its own (masked) rows; with ``--ddpg.reset-every N`` one head at a time,
never the tested one, is reset every N rollouts and re-learns the buffer (:meth:`HeadsDDPG.reset_next`);
with ``--ddpg.novelty b`` the last ``--ddpg.novelty-heads`` heads train on the reward plus a count-based
bonus for new states and only explore, the tests choose among the others (:mod:`learning.novelty`);
``--ddpg.novelty-updates-per-transition u`` gives them their own gradient steps per transition, and
``--ddpg.novelty-handoff N`` makes a novelty head's rollout return before it explores: the rollout
follows the tested head for a uniform random 0..N steps first (the tested head's epsilon-greedy
actions), then the novelty head's, so that it explores from where the trained policy gets (on push
``paper``: past the first push) instead of from the start, Go-Explore's return-then-explore with a
learnt policy as the return. ``--ddpg.hindsight-goals k`` makes the last head goal-conditioned
(:class:`HindsightHead`): it sees ``[state | goal]``, learns the task's sparse reward from every
rollout stored with the task's goal and k goals the object reached later in it (HER's relabelling,
on a buffer of its own), explores towards the task's goal and is never tested. Cost: K times the gradient steps of one head (and with ucb, K actors
and K x K critic values per exploring step). With the strategy ``her`` the agent stores each rollout relabelled as
:class:`learning.her.HindsightDDPG` does.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from learning.buffers import ReplayBuffer
from learning.ddpg import DDPG, rollout_rows
from learning.ddpg_config import DDPGConfig
from learning.novelty import VisitCounts
from learning.validation import DivergedError
from sim.errors import ConfigError
from sim.goal_env import sparse_goal_reward
from sim.layout import OBJ_POS, POSITIONS

# The state columns that --ddpg.novelty-of counts visits of (None: the whole observation).
NOVELTY_COLUMNS: dict[str, slice | None] = {
    "object": OBJ_POS,
    "positions": POSITIONS,
    "state": None,
}

if TYPE_CHECKING:
    from learning.her import GoalColumns


# The per-row tables of the shared buffer that every head uses as one array when its option is on (None
# when off): self-imitation's Monte-Carlo returns and goal replay's mark of goal rollouts' rows.
SHARED_TABLES = ("mc_returns", "goal_rows")
# What a head's DDPG.state_dict() holds that every head shares (one buffer, one generator and those
# tables): a heads checkpoint keeps each once.
SHARED_STATE = ("buffer", "rng", *SHARED_TABLES)


class HeadsDDPG:
    """K DDPG heads on one replay buffer, with DDPG's interface (``explore``, ``act``, ``update``, ...).

    With ``her`` (the goal columns and k of :class:`learning.her.HindsightDDPG`) each rollout is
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
        goal: tuple[np.ndarray, float] | None = None,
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
        # Each head is one DDPG; the heads' resets (reset_every) are this class's, one head at a time.
        one = dataclasses.replace(
            config,
            heads=1,
            bootstrap_p=1.0,
            ucb=0.0,
            actor_ucb=0.0,
            reset_every=0,
            novelty=0.0,
            novelty_updates_per_transition=None,
            novelty_handoff=0,
            hindsight_goals=0,
        )
        # Heads 0..exploiting-1 are tested; then the novelty heads; the goal-conditioned head comes last.
        hindsight = 1 if config.hindsight_goals > 0 else 0
        self.exploiting = config.heads - (config.novelty_heads if config.novelty > 0 else 0) - hindsight
        # The novelty heads may take their own gradient steps per transition.
        novel = one
        if config.novelty > 0 and config.novelty_updates_per_transition is not None:
            novel = dataclasses.replace(one, updates_per_transition=config.novelty_updates_per_transition)
        self.heads = [
            DDPG(
                obs_dim,
                act_dim,
                act_limit,
                one if k < self.exploiting else novel,
                rng=self.rng,
                buffer=self.buffer,
            )
            for k in range(config.heads - hindsight)
        ]
        if config.bootstrap_p < 1:  # each head's bootstrap mask over the buffer's rows
            for h in self.heads:
                h.sample_mask = np.zeros(config.buffer_size, dtype=bool)
        for name in SHARED_TABLES:  # one table per option for the shared buffer
            table = getattr(self.heads[0], name)
            if table is not None:
                for h in self.heads[1:]:
                    setattr(h, name, table)
        if config.actor_ucb > 0:
            for h in self.heads:
                h.actor_value = self.optimistic_value
        # Count-based novelty: one table of visit counts; the last novelty_heads heads earn the bonus.
        self.novelty: VisitCounts | None = None
        if config.novelty > 0:
            columns = NOVELTY_COLUMNS[config.novelty_of]
            if columns is not None and obs_dim < columns.stop:
                raise ConfigError(
                    f"ddpg.novelty_of {config.novelty_of} counts columns {columns.start}-{columns.stop - 1} "
                    f"of fvrs's state layout; this observation has {obs_dim} columns (use novelty_of state)"
                )
            self.novelty = VisitCounts(config.buffer_size, config.novelty_cell, columns)
        for h in self.heads[self.exploiting :]:
            h.novelty, h.novelty_scale = self.novelty, config.novelty
        self.hindsight: HindsightHead | None = None
        if hindsight:
            if goal is None:
                raise ConfigError(
                    "ddpg.hindsight_goals: the goal-conditioned head needs the task's goal; this agent was "
                    "built without one"
                )
            if her is not None:
                raise ConfigError(
                    "ddpg.hindsight_goals: strategy her is goal-conditioned already; set hindsight_goals 0"
                )
            if obs_dim < OBJ_POS.stop:
                raise ConfigError(
                    f"ddpg.hindsight_goals: the object's position is columns {OBJ_POS.start}-{OBJ_POS.stop - 1} "
                    f"of fvrs's state layout; this observation has {obs_dim} columns"
                )
            self.hindsight = HindsightHead(
                obs_dim, act_dim, act_limit, one, config.hindsight_goals, goal, self.rng
            )
        self.device = self.heads[0].device
        self.explorer = 0  # the head the next rollout explores with
        self.tested = 0  # the head act() (the tests) uses
        # novelty_handoff: the step of the next rollout at which its novelty head takes over from the
        # tested head (None: the explorer explores from the start), and the steps explored so far.
        self.handoff: int | None = None
        self._step = 0
        self._start_obs: np.ndarray | None = None

    @property
    def updates(self) -> int:
        """Rollouts updated after (what reset_every counts): each head's update runs once per rollout."""
        return self.heads[0].updates

    @property
    def gradient_steps(self) -> int:
        own = self.hindsight.agent.gradient_steps if self.hindsight is not None else 0
        return own + sum(h.gradient_steps for h in self.heads)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The tested head's deterministic action."""
        return self.heads[self.tested].act(obs)

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """The exploring head's epsilon-greedy action (with ``ucb`` > 0, around the optimistic action);
        with ``novelty_handoff``, the tested head's before the rollout's handoff step."""
        returning = self.handoff is not None and self._step < self.handoff
        self._step += 1
        if self.hindsight is not None and self.explorer == len(self.heads):
            return self.hindsight.explore(obs)
        head = self.heads[self.tested if returning else self.explorer]
        return head.explore(obs, self.optimistic_action if self.config.ucb > 0 else None)

    def optimistic_action(self, obs: np.ndarray) -> np.ndarray:
        """Of the heads' actors' actions at ``obs``, the one whose value under the heads' critics has the
        highest mean + ``ucb`` x standard deviation (SUNRISE's UCB exploration)."""
        actions = np.stack([h.act(obs) for h in self.heads])
        q = torch.stack([h.action_values(obs, actions) for h in self.heads])  # critic x action
        return actions[int(torch.argmax(_mean_plus_spread(q, self.config.ucb)))]

    def optimistic_value(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Mean + ``actor_ucb`` x standard deviation of the heads' critics at (obs, act), through
        detached critic weights: what each head's actor ascends with ``actor_ucb`` > 0. (The heads'
        observation normalisers agree: every head sees every stored observation.)"""
        q = torch.stack([h.critic(obs, act, h.critic.net.frozen_params()) for h in self.heads])
        return _mean_plus_spread(q, self.config.actor_ucb)

    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store a finished rollout once, for all heads (see :meth:`DDPG.observe_rollout`)."""
        if self._start_obs is None and len(rollout["obs"]):
            self._start_obs = np.array(rollout["obs"][0], dtype=np.float32)
        self._step = 0  # the next explore() starts the next rollout
        for h in self.heads:
            h.end_rollout()
        if self.hindsight is not None:
            self.hindsight.observe_rollout(rollout)
        written = self.store(*rollout_rows(rollout, self.config.gamma, self.config.n_step))
        self.heads[0].stored_returns(rollout, written)  # the heads share the returns' and goals' tables
        if self.her is not None:
            from learning.her import store_relabelled

            columns, k = self.her
            store_relabelled(self.store, rollout, k, columns, self.rng, self.config)

    def store(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        returns: np.ndarray,
        next_obs: np.ndarray,
        discount: np.ndarray,
    ) -> np.ndarray:
        written = self.buffer.add(obs, actions, returns, next_obs, discount)
        if self.config.bootstrap_p < 1:
            keep = self.rng.random((len(self.heads), len(written))) < self.config.bootstrap_p
            for h, k in zip(self.heads, keep, strict=True):
                assert h.sample_mask is not None
                h.sample_mask[written] = k
        if self.novelty is not None:
            self.novelty.add(next_obs, written)
        for h in self.heads:
            h.stored(obs, written)
        return written

    def update(self, new_transitions: int) -> dict[str, float]:
        """Every head's gradient steps (and every ``reset_every``-th time a reset of one head, see
        :meth:`reset_next`); then the next rollout's head (uniform) and the tested head.

        Returns the heads' mean losses, ``explorer`` (the head the rollout just stored explored
        with), ``head`` (the head the tests use from now on), after a reset ``reset`` (the head),
        with novelty ``novelty_cells`` (the cells visited so far) and with ``novelty_handoff``
        ``handoff`` (the step the novelty head took over at in that rollout; -1: a rollout that did
        not start with a return).
        """
        stats = [_head_update(k, h, new_transitions) for k, h in enumerate(self.heads)]
        own = (
            _head_update(len(self.heads), self.hindsight.agent, new_transitions)
            if self.hindsight is not None
            else {}
        )
        reset = None
        if self.config.reset_every > 0 and self.updates % self.config.reset_every == 0:
            reset = self.reset_next()
        explored, handoff = self.explorer, self.handoff
        self.explorer = int(self.rng.integers(self.config.heads))
        if self._start_obs is not None and all(stats):
            # Of the heads that train on the reward alone (novelty's heads only explore).
            values = [h.value(self._start_obs) for h in self.heads[: self.exploiting]]
            self.tested = int(np.argmax(values))
        self.handoff = None
        if self.config.novelty_handoff > 0 and self.exploiting <= self.explorer < len(self.heads):
            self.handoff = int(self.rng.integers(self.config.novelty_handoff + 1))
        out = {k: float(np.mean([s[k] for s in stats])) for k in stats[0]} if all(stats) else {}
        if not out:
            return {}
        out.update(explorer=float(explored), head=float(self.tested))
        if self.novelty is not None:
            out["novelty_cells"] = float(len(self.novelty))
        out.update({f"hindsight_{k}": v for k, v in own.items()})
        if self.config.novelty_handoff > 0:
            out["handoff"] = float(-1 if handoff is None else handoff)
        if reset is not None:
            out["reset"] = float(reset)
        return out

    def reset_next(self) -> int:
        """Reset one head (:meth:`DDPG.reset`) and let it take ``reset_updates`` gradient steps on its
        rows; returns its index. The heads take turns (the k-th reset takes head k mod K), skipping the
        tested head, whose policy the tests use: so the heads keep re-learning the buffer from fresh
        weights, each differently, while the best-valued one is kept (Kim et al. 2023's reset
        ensembles, which keep acting through the members not just reset)."""
        k = len(self.heads)
        turn = (self.updates // self.config.reset_every - 1) % k
        head = turn if turn != self.tested else (turn + 1) % k
        self.heads[head].reset()
        try:
            self.heads[head].train_steps(self.config.reset_updates)
        except DivergedError as e:
            raise DivergedError(f"head {head}, re-learning after its reset: {e}") from None
        return head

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
            "handoff": self.handoff,
            "start_obs": self._start_obs,
            "masks": [h.sample_mask.copy() for h in self.heads if h.sample_mask is not None] or None,
            **({"novelty": self.novelty.state()} if self.novelty is not None else {}),
            **({"hindsight": self.hindsight.state_dict()} if self.hindsight is not None else {}),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        if (self.hindsight is not None) != ("hindsight" in st):
            raise ConfigError(
                f"this checkpoint was saved {'without' if self.hindsight is not None else 'with'} a "
                "goal-conditioned head (ddpg.hindsight_goals); resume it with the run's setting"
            )
        if len(st["heads"]) != len(self.heads):
            raise ConfigError(f"checkpoint has {len(st['heads'])} heads, this agent {len(self.heads)}")
        for h, hs in zip(self.heads, st["heads"], strict=True):
            h.load_state_dict({**hs, **{k: st[k] for k in SHARED_STATE if k in st}})
        self.explorer, self.tested = int(st["explorer"]), int(st["tested"])
        handoff = st.get("handoff")  # checkpoints from before novelty_handoff have none
        self.handoff = None if handoff is None else int(handoff)
        self._step = 0
        masks = st.get("masks")
        if (masks is None) != (self.config.bootstrap_p == 1):
            raise ConfigError(
                f"checkpoint {'has no' if masks is None else 'has'} bootstrap masks, this agent's "
                f"bootstrap_p is {self.config.bootstrap_p}"
            )
        for h, m in zip(self.heads, masks or [], strict=False):  # no masks: nothing to load
            assert h.sample_mask is not None
            h.sample_mask[:] = m
        if self.novelty is not None:
            if "novelty" not in st:
                raise ConfigError("this checkpoint was saved without novelty; resume it without")
            self.novelty.load_state(st["novelty"])
        if self.hindsight is not None:
            self.hindsight.load_state_dict(st["hindsight"], st["rng"])
        start = st["start_obs"]
        self._start_obs = None if start is None else np.asarray(start, dtype=np.float32)


class HindsightHead:
    """``--ddpg.hindsight-goals k``: a goal-conditioned DDPG head beside the heads, on its own buffer.

    Its networks see ``[state | goal]`` (the goal: an object position, 3 numbers); it explores with the
    task's goal and learns from every rollout (any head's) the task's sparse reward: each transition
    is stored as it happened, with the task's goal, and k more times with goals the object reached
    later in the same rollout (HER's "future" relabelling, :func:`learning.her.relabel_future`), so
    that the rollouts that took the object somewhere teach it how to take the object there. Its buffer
    holds ``1 + k`` rows per transition (``buffer_size`` and ``learning_starts`` count transitions, as
    the strategy ``her`` counts them), in memory: the agent's checkpoint holds its rows.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_limit: float,
        one: DDPGConfig,
        k: int,
        goal: tuple[np.ndarray, float],
        rng: np.random.Generator,
    ) -> None:
        from learning.her import GoalColumns

        self.k = int(k)
        position, tolerance = goal
        self.goal = np.asarray(position, dtype=np.float32).reshape(3)
        self.columns = GoalColumns(
            achieved=OBJ_POS,
            desired=slice(obs_dim, obs_dim + 3),
            compute_reward=lambda achieved, desired: sparse_goal_reward(achieved, desired, tolerance),
        )
        rows = 1 + self.k
        config = dataclasses.replace(
            one,
            buffer_size=one.buffer_size * rows,
            learning_starts=one.learning_starts * rows,
            goal_replay=0.0,
            self_imitation=0.0,
        )
        self.agent = DDPG(obs_dim + 3, act_dim, act_limit, config, rng=rng)
        self.config = config

    def with_goal(self, obs: np.ndarray) -> np.ndarray:
        """``[obs | the task's goal]`` for one observation or a batch of them."""
        obs = np.asarray(obs, dtype=np.float32)
        goal = np.broadcast_to(self.goal, (*obs.shape[:-1], 3))
        return np.concatenate([obs, goal], axis=-1)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The head's deterministic action towards the task's goal."""
        return self.agent.act(self.with_goal(obs))

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """The head's epsilon-greedy action towards the task's goal."""
        return self.agent.explore(self.with_goal(obs))

    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store a finished rollout under the task's goal (its sparse rewards) and k future goals."""
        from learning.her import store_relabelled

        self.agent.end_rollout()
        if len(rollout["obs"]) == 0:
            return
        next_obs = self.with_goal(rollout["next_obs"])
        sparse = self.columns.compute_reward(next_obs[:, OBJ_POS], next_obs[:, self.columns.desired])
        goal_rollout = {
            **rollout,
            "obs": self.with_goal(rollout["obs"]),
            "next_obs": next_obs,
            "rewards": sparse.astype(np.float32),
        }
        c = self.config
        self.agent.store(*rollout_rows(goal_rollout, c.gamma, c.n_step))
        store_relabelled(self.agent.store, goal_rollout, self.k, self.columns, self.agent.rng, c)

    def state_dict(self) -> dict[str, Any]:
        """The head's DDPG state without the generator, which it shares with the heads."""
        st = self.agent.state_dict()
        st.pop("rng")
        return st

    def load_state_dict(self, st: dict[str, Any], rng_state: dict[str, Any]) -> None:
        self.agent.load_state_dict({**st, "rng": rng_state})


def _head_update(k: int, head: DDPG, new_transitions: int) -> dict[str, float]:
    """Head ``k``'s :meth:`DDPG.update`; a divergence names the head."""
    try:
        return head.update(new_transitions)
    except DivergedError as e:
        raise DivergedError(f"head {k}: {e}") from None


def _mean_plus_spread(q: torch.Tensor, c: float) -> torch.Tensor:
    """Mean + ``c`` x (population) standard deviation over the heads' values ``q`` (heads first), the
    optimism of ``ucb`` and ``actor_ucb``; sqrt(var + 1e-12) so that the gradient of a zero spread
    (identical critics) stays finite."""
    return q.mean(0) + c * (q.var(0, correction=0) + 1e-12).sqrt()
