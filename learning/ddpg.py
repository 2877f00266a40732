"""DDPG (Lillicrap et al. 2015) with the paper's training scheme as defaults.

The agent explores epsilon-greedily (paper Sec. 5.2: epsilon = 0.2; a uniformly
random action with probability epsilon, else the actor's action, optionally with
Gaussian noise), stores every transition in a preallocated replay buffer, and after
every rollout takes a configurable number of gradient steps: critic towards the
one-step TD target of the target networks, actor up the critic's gradient, soft
target updates with rate tau.

Its hyper-parameters are :class:`learning.ddpg_config.DDPGConfig`; its networks and the
hand-written gradient passes are in :mod:`learning.networks`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from learning.buffers import ReplayBuffer, RunningNormalizer
from learning.ddpg_config import DDPGConfig
from learning.networks import Actor, Critic, FlatAdam, MLPPass, flat_grads_, flatten_
from learning.novelty import VisitCounts
from learning.validation import DivergedError, learning_rate_hint
from sim.errors import ConfigError

logger = logging.getLogger(__name__)

PRIORITY_FLOOR = 1e-6  # added to |TD error| so that no stored transition's priority is 0
# Parameter noise: the first search's starting sigma (Plappert et al.'s initial 0.1), the range sigma is
# searched in, and the log-scale bisections after bracketing it within a factor of 2 (2^(1/64) after 6).
PARAM_NOISE_SIGMA0 = 0.1
PARAM_NOISE_SIGMA_RANGE = (1e-4, 10.0)
PARAM_NOISE_BISECTIONS = 6
# Self-imitation: a transition's Monte-Carlo return counts when its rollout terminated or went on for at
# least this many steps after it (the rewards left out then weigh gamma^50 = 0.005 at gamma 0.9), and its
# minibatch is this fraction of batch_size.
SIL_HORIZON = 50
SIL_BATCH_FRACTION = 0.25
SIL_SCORING_CHUNK = 8192  # rows per critic pass when scoring the buffer's returns
# Rewards beyond this blame a divergence on the reward scale: a TD error of 1e19 squares past float32.
HUGE_REWARD = 1e9


def n_step_targets(
    rewards: np.ndarray, next_obs: np.ndarray, terminated: np.ndarray, gamma: float, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n-step returns of one rollout: for each step t, ``sum_j<m gamma^j r_{t+j}``, the state s_{t+m} to
    bootstrap from and its discount ``gamma^m`` (0 if the episode terminated within the m steps).

    m = min(n, steps left in the rollout): the last transitions of a rollout that was cut short
    bootstrap sooner, as with n = 1. A terminal step ends the sum (later rows belong to no episode).
    """
    steps = len(rewards)
    rew = np.asarray(rewards, dtype=np.float64)
    term = np.asarray(terminated, dtype=bool)
    returns = np.zeros(steps)
    discount = np.ones(steps)
    last = np.arange(steps)  # index of the transition whose s' is bootstrapped from
    alive = np.ones(steps, dtype=bool)  # the sum for t has not hit a terminal step yet
    for j in range(n):
        t = np.arange(steps - j)  # the rows for which step t + j exists
        live = alive[t]
        returns[t[live]] += discount[t[live]] * rew[t[live] + j]
        discount[t[live]] *= gamma
        last[t[live]] = t[live] + j
        ended = live & term[t + j]
        alive[t[ended]] = False
        discount[t[ended]] = 0.0
    return returns.astype(np.float32), np.asarray(next_obs)[last], discount.astype(np.float32)


def monte_carlo_returns(
    rewards: np.ndarray, terminated: np.ndarray, gamma: float, horizon: int = SIL_HORIZON
) -> np.ndarray:
    """Each step's discounted return to the end of its rollout, or -inf where the rollout was cut
    (not terminated) fewer than ``horizon`` steps after it: there the return is not known."""
    rew = np.asarray(rewards, dtype=np.float64)
    steps = len(rew)
    out = np.empty(steps)
    acc = 0.0
    for t in range(steps - 1, -1, -1):
        if terminated[t]:
            acc = 0.0
        acc = rew[t] + gamma * acc
        out[t] = acc
    ends = np.flatnonzero(np.asarray(terminated, dtype=bool))
    # Known: up to the last terminal step, or at least ``horizon`` steps before the cut.
    out[max(steps - horizon, ends[-1] + 1 if len(ends) else 0) :] = -np.inf
    return out.astype(np.float32)


def zeta_run_lengths(exponent: float, longest: int) -> tuple[np.ndarray, float]:
    """ez-greedy's run lengths: the cumulative distribution of n in 1..``longest`` with P(n) proportional
    to n^-``exponent`` (a zeta distribution, truncated), and its mean."""
    n = np.arange(1, longest + 1, dtype=np.float64)
    p = n**-exponent
    p /= p.sum()
    cdf = np.cumsum(p)
    cdf[-1] = 1.0
    return cdf, float((n * p).sum())


def rollout_rows(
    rollout: dict[str, np.ndarray], gamma: float, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A finished rollout's replay rows as :meth:`DDPG.store` takes them: observations, actions and
    the n-step targets' parts (:func:`n_step_targets`)."""
    returns, next_obs, discount = n_step_targets(
        rollout["rewards"], rollout["next_obs"], rollout["terminated"], gamma, n
    )
    return rollout["obs"], rollout["actions"], returns, next_obs, discount


class DDPG:
    """A DDPG agent: networks, optimisers, replay buffer, exploration and updates.

    ``obs_dim``/``act_dim`` are the env's dimensions, ``act_limit`` the symmetric
    action bound (0.1 m per axis per step here). ``rng`` drives exploration and
    minibatch sampling; seed torch yourself for reproducible initial weights.
    ``buffer_path`` puts the replay buffer in a memory-mapped file (for cheap
    checkpoints). Actions are numpy float32 arrays.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_limit: float,
        config: DDPGConfig | None = None,
        rng: np.random.Generator | None = None,
        buffer_path: str | Path | None = None,
        buffer: ReplayBuffer | None = None,
    ) -> None:
        self.config = c = config or DDPGConfig()
        if c.heads != 1:
            raise ValueError(
                f"DDPG is one actor-critic; heads={c.heads} is learning.heads.HeadsDDPG "
                "(learning.algorithms.build_algorithm picks it)"
            )
        self.obs_dim, self.act_dim, self.act_limit = obs_dim, act_dim, float(act_limit)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.device = torch.device(c.device)
        # The critic's action input per metre of action (1 / bound when scaled to [-1, 1]).
        self.critic_action_scale = 1.0 / self.act_limit if c.scale_critic_action else 1.0
        self.critic_act_factor = self.act_limit * self.critic_action_scale  # critic input per tanh unit

        def new_actor() -> Actor:
            return Actor(obs_dim, act_dim, tuple(c.actor_hidden), self.act_limit, c.actor_output).to(
                self.device
            )

        def new_critic() -> Critic:
            return Critic(
                obs_dim,
                act_dim,
                tuple(c.critic_hidden),
                c.critic_layernorm,
                self.critic_action_scale,
                prior_scale=c.prior_scale,
                act_limit=self.act_limit,
            ).to(self.device)

        # Drawn in this order from torch's seed.
        self.actor, self.critic = new_actor(), new_critic()
        self.actor_target, self.critic_target = new_actor(), new_critic()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        # TD3's second critic and its target (twin_critics), built after the first so that a seed gives
        # the single-critic agent's first critic either way.
        self.critic2: Critic | None = None
        self.critic2_target: Critic | None = None
        if c.twin_critics:
            self.critic2, self.critic2_target = new_critic(), new_critic()
            self.critic2_target.load_state_dict(self.critic2.state_dict())
        critics = [self.critic] if self.critic2 is None else [self.critic, self.critic2]
        critic_targets = (
            [self.critic_target] if self.critic2_target is None else [self.critic_target, self.critic2_target]
        )
        critic_params = [p for net in critics for p in net.parameters()]
        for p in (*self.actor_target.parameters(), *(p for net in critic_targets for p in net.parameters())):
            p.requires_grad_(False)
        self._online = [*self.actor.parameters(), *critic_params]
        self._target = [
            *self.actor_target.parameters(),
            *(p for net in critic_targets for p in net.parameters()),
        ]
        # Online parameters, their gradients and the target parameters each in one flat tensor (the
        # parameters are views of it): the soft target update is one lerp, Adam one kernel call.
        self._params, self._grads = flatten_(self._online), flat_grads_(self._online)
        self._target_params = flatten_(self._target)
        fused = self.device.type in ("cpu", "cuda")
        if c.actor_optimizer == "adadelta" or c.td3:
            # Actor first, then the critics: TD3's update steps them separately.
            actor_opt: torch.optim.Optimizer = (
                torch.optim.Adadelta(self.actor.parameters(), lr=c.actor_lr)
                if c.actor_optimizer == "adadelta"
                else torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr, fused=fused)
            )
            self.optimizers: list[torch.optim.Optimizer] = [
                actor_opt,
                torch.optim.Adam(critic_params, lr=c.critic_lr, fused=fused),
            ]
        else:
            # One fused Adam over both nets (two learning rates): one optimiser call per gradient step.
            groups = [
                {"params": list(self.actor.parameters()), "lr": c.actor_lr},
                {"params": list(self.critic.parameters()), "lr": c.critic_lr},
            ]
            self.optimizers = [torch.optim.Adam(groups, fused=fused)]
        # What the hand-written update calls to step the optimisers (the autograd path: opt.step()).
        self._flat_adams: list[FlatAdam] = []
        self._optimizer_steps: list[Callable[[], Any]] = []
        for opt in self.optimizers:
            if isinstance(opt, torch.optim.Adam):
                self._flat_adams.append(FlatAdam(opt, self._params, self._grads))
                self._optimizer_steps.append(self._flat_adams[-1].step)
            else:
                self._optimizer_steps.append(opt.step)
        # ``buffer``: another agent's, shared (the heads of learning.heads.HeadsDDPG).
        self.buffer = (
            buffer if buffer is not None else ReplayBuffer(c.buffer_size, obs_dim, act_dim, path=buffer_path)
        )
        # Prioritised replay: each row's priority |TD error| + PRIORITY_FLOOR (new rows: the largest so
        # far), and the |TD error| of the last gradient step's minibatch, which the step writes.
        self.priorities = np.zeros(c.buffer_size) if c.prioritized_alpha > 0 else None
        self._max_priority = 1.0
        self._td_abs = torch.zeros(c.batch_size)
        # The rows this agent trains on (True), or None for all: a head's bootstrap mask, which
        # learning.heads.HeadsDDPG owns and writes as it stores transitions.
        self.sample_mask: np.ndarray | None = None
        # Self-imitation: each row's Monte-Carlo return (monte_carlo_returns; -inf: unknown, e.g. HER's
        # relabelled rows), shared by heads (learning.heads.HeadsDDPG sets one array for all).
        self.mc_returns = np.full(c.buffer_size, -np.inf, dtype=np.float32) if c.self_imitation > 0 else None
        # Goal replay: the rows of training rollouts that reached the goal region (shared by heads, as
        # mc_returns is).
        self.goal_rows = np.zeros(c.buffer_size, dtype=bool) if c.goal_replay > 0 else None
        # Count-based novelty: the visit counts of the stored next states and the weight of this agent's
        # bonus novelty_scale / sqrt(n) on the reward (0: none), which learning.heads.HeadsDDPG sets
        # for its exploring heads.
        self.novelty: VisitCounts | None = None
        self.novelty_scale = 0.0
        self.normalizer = RunningNormalizer(obs_dim) if c.normalize_obs else None
        self._obs_mean = torch.zeros(obs_dim, device=self.device)
        self._obs_inv_std = torch.ones(obs_dim, device=self.device)
        self.gradient_steps = 0
        self.updates = 0  # rollouts updated after (what reset_every counts)
        self._np_actor: list[tuple[np.ndarray, np.ndarray]] | None = None
        # Parameter noise: the perturbed actor of the coming rollout (drawn at its first exploring step
        # after an update) and the noise scale found for the last one (where the next search starts).
        self._np_explorer: list[tuple[np.ndarray, np.ndarray]] | None = None
        self.param_sigma = PARAM_NOISE_SIGMA0
        # ez-greedy (random_repeat): the random action being repeated, the steps left of its run, the
        # cumulative distribution of a run's length and the probability that a step starts a run.
        self._repeat_action = np.zeros(act_dim, dtype=np.float32)
        self._repeat_left = 0
        if c.random_repeat > 0:
            self._run_cdf, mean = zeta_run_lengths(c.random_repeat, c.random_repeat_max)
            self._run_start_p = c.epsilon / (mean * (1.0 - c.epsilon) + c.epsilon)
        # The hand-written update (tanh actor) works in tensors allocated here once; the authors'
        # LayerNorm actor, TD3, a prior critic and self-imitation go through autograd.
        fast = c.actor_output == "tanh" and not c.td3 and c.prior_scale == 0 and c.self_imitation == 0
        self._work = _UpdateBuffers(self) if fast else None
        # What the actor ascends, Q(s, a) of normalised observations and actions with gradients to
        # the actions only; None: its own critic. learning.heads sets it (actor_ucb), and the update
        # then goes through autograd.
        self.actor_value: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None
        self._actor_loss = torch.zeros((), device=self.device)  # the last actor step's (TD3 delays it)

    # -- acting -------------------------------------------------------------
    def _norm(self, obs: torch.Tensor) -> torch.Tensor:
        if self.normalizer is None:
            return obs
        return ((obs - self._obs_mean) * self._obs_inv_std).clamp(-10.0, 10.0)

    def _norm_into(self, obs: torch.Tensor, out: torch.Tensor) -> None:
        if self.normalizer is None:
            out.copy_(obs)
        else:
            torch.sub(obs, self._obs_mean, out=out).mul_(self._obs_inv_std).clamp_(-10.0, 10.0)

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy's action (test episodes)."""
        if self.config.actor_output == "tanh":
            return self._act_numpy(np.asarray(obs, dtype=np.float32))
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        return self.actor(self._norm(x)).cpu().numpy()

    def _act_numpy(self, obs: np.ndarray) -> np.ndarray:
        # One env step at a time, numpy is ~4x cheaper than a torch call; the weights are copied
        # once per update (the actor changes only in update()).
        return self._np_forward(self._numpy_actor(), obs)

    def _numpy_actor(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The actor's layers as numpy (W^T, b) pairs, copied once per update."""
        if self._np_actor is None:
            ws = [p.detach().cpu().numpy().copy() for p in self.actor.net.flat_params()]
            self._np_actor = [(ws[i].T.copy(), ws[i + 1]) for i in range(0, len(ws), 2)]
            self._np_norm = (self._obs_mean.cpu().numpy(), self._obs_inv_std.cpu().numpy())
        return self._np_actor

    def _np_forward(self, layers: list[tuple[np.ndarray, np.ndarray]], obs: np.ndarray) -> np.ndarray:
        """The tanh actor with weights ``layers`` at ``obs`` (one row or a batch), in numpy."""
        x = obs
        if self.normalizer is not None:
            mean, inv_std = self._np_norm
            x = np.clip((x - mean) * inv_std, -10.0, 10.0)
        last = len(layers) - 1
        for i, (w, b) in enumerate(layers):
            x = x @ w + b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return (np.tanh(x) * self.act_limit).astype(np.float32)

    def _perturbed_actor(self, obs: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """The coming rollout's perturbed actor (``param_noise``): the actor's weights plus sigma x one
        standard normal draw per weight, with sigma searched (bracketed by doubling or halving from the
        last rollout's, then bisected in log scale) so that the RMS distance of its actions from the
        actor's, as a fraction of the bound, is ``param_noise`` on a minibatch of stored states (``obs``
        alone before the buffer holds one). Plappert et al. adapt sigma by 1 % per check instead; a
        search per rollout holds the distance from the first rollout on, also where tanh saturates."""
        if self._np_explorer is not None:
            return self._np_explorer
        layers = self._numpy_actor()
        n = len(self.buffer)
        states = (
            self.buffer.split(
                self.buffer.sample_rows(self.rng.integers(0, n, size=min(n, self.config.batch_size)))
            )[0]
            if n > 0
            else np.asarray(obs, dtype=np.float32)[None]
        )
        noise = [(self.rng.standard_normal(w.shape), self.rng.standard_normal(b.shape)) for w, b in layers]
        base = self._np_forward(layers, states)
        target = self.config.param_noise

        def perturbed(sigma: float) -> list[tuple[np.ndarray, np.ndarray]]:
            return [
                ((w + sigma * nw).astype(np.float32), (b + sigma * nb).astype(np.float32))
                for (w, b), (nw, nb) in zip(layers, noise, strict=True)
            ]

        def too_far(sigma: float) -> bool:
            moved = self._np_forward(perturbed(sigma), states) - base
            return float(np.sqrt(np.mean(np.square(moved)))) / self.act_limit > target

        low, high = PARAM_NOISE_SIGMA_RANGE
        sigma = float(np.clip(self.param_sigma, low, high))
        if too_far(sigma):
            high = sigma
            while high > low and too_far(high / 2):
                high /= 2
            low = max(low, high / 2)
        else:
            low = sigma
            while low < high and not too_far(low * 2):
                low *= 2
            high = min(high, low * 2)
        for _ in range(PARAM_NOISE_BISECTIONS):
            mid = float(np.sqrt(low * high))
            low, high = (low, mid) if too_far(mid) else (mid, high)
        self.param_sigma = float(np.sqrt(low * high))
        self._np_explorer = perturbed(self.param_sigma)
        return self._np_explorer

    @torch.no_grad()
    def value(self, obs: np.ndarray) -> float:
        """The critic's Q(s, actor(s)) of one observation: what the agent expects from it."""
        x = self._norm(torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)[None])
        return float(self.critic(x, self.actor(x)))

    @torch.no_grad()
    def action_values(self, obs: np.ndarray, actions: np.ndarray) -> torch.Tensor:
        """The critic's Q(s, a) of one observation for each row of ``actions``."""
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32), device=self.device)
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)[None]
        return self.critic(self._norm(x).expand(len(a), -1), a)

    def explore(
        self, obs: np.ndarray, policy: Callable[[np.ndarray], np.ndarray] | None = None
    ) -> np.ndarray:
        """The exploring action: uniform random with probability epsilon, else the actor's (plus noise).

        With ``random_repeat``, random actions come in runs of one action (ez-greedy), still epsilon
        of the steps on average. ``policy`` replaces the actor in the second case (learning.heads'
        optimistic choice)."""
        c = self.config
        if c.random_repeat > 0:
            if self._repeat_left > 0:
                self._repeat_left -= 1
                return self._repeat_action.copy()
            if self.rng.random() < self._run_start_p:
                self._repeat_action = self._random_action()
                self._repeat_left = int(np.searchsorted(self._run_cdf, self.rng.random(), side="right"))
                return self._repeat_action.copy()
        elif self.rng.random() < c.epsilon:
            return self._random_action()
        if policy is not None:
            a = policy(obs)
        elif c.param_noise > 0:
            a = self._np_forward(self._perturbed_actor(obs), np.asarray(obs, dtype=np.float32))
        else:
            a = self.act(obs)
        if c.action_noise_std > 0:
            a = a + self.rng.normal(0.0, c.action_noise_std * self.act_limit, size=self.act_dim)
        return np.clip(a, -self.act_limit, self.act_limit).astype(np.float32)

    def _random_action(self) -> np.ndarray:
        bound = self.config.random_action_scale * self.act_limit
        return self.rng.uniform(-bound, bound, size=self.act_dim).astype(np.float32)

    def end_rollout(self) -> None:
        """The rollout being explored ended: a run of repeated random actions ends with it."""
        self._repeat_left = 0

    # -- learning -----------------------------------------------------------
    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store a finished rollout's transitions (arrays ``obs``, ``actions``, ``rewards``, ``next_obs``, ``terminated``)."""
        self.end_rollout()
        written = self.store(*rollout_rows(rollout, self.config.gamma, self.config.n_step))
        self.stored_returns(rollout, written)

    def stored_returns(self, rollout: dict[str, Any], written: np.ndarray) -> None:
        """What a finished rollout stored at rows ``written`` tells: self-imitation's Monte-Carlo returns
        of its steps, and goal replay's mark on its rows if it reached the goal region (a positive
        ``sparse_return``)."""
        if self.goal_rows is not None and float(rollout.get("sparse_return", 0.0)) > 0:
            self.goal_rows[written] = True
        if self.mc_returns is not None:
            mc = monte_carlo_returns(rollout["rewards"], rollout["terminated"], self.config.gamma)
            self.mc_returns[written] = mc[len(mc) - len(written) :]

    def store(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        returns: np.ndarray,
        next_obs: np.ndarray,
        discount: np.ndarray,
    ) -> np.ndarray:
        """Store transitions whose TD target parts are already computed (e.g. HER's relabelled ones):
        the return before bootstrapping, the state to bootstrap from and its discount. Returns the
        rows written."""
        written = self.buffer.add(obs, actions, returns, next_obs, discount)
        self.stored(obs, written)
        return written

    def stored(self, obs: np.ndarray, written: np.ndarray) -> None:
        """Take note of transitions with observations ``obs`` just written to the buffer at ``written``:
        their priority (prioritised replay), their returns unknown yet (self-imitation) and the
        observation normaliser."""
        if self.priorities is not None:
            self.priorities[written] = self._max_priority
        if self.mc_returns is not None:
            self.mc_returns[written] = -np.inf  # until stored_returns knows them
        if self.goal_rows is not None:
            self.goal_rows[written] = False  # a new row, until its rollout is known to reach the goal
        if self.normalizer is not None:
            self.normalizer.update(obs)
            self._sync_normalizer()
            self._np_actor = None

    def _sync_normalizer(self) -> None:
        assert self.normalizer is not None
        self._obs_mean = torch.as_tensor(self.normalizer.mean, dtype=torch.float32, device=self.device)
        self._obs_inv_std = torch.as_tensor(
            1.0 / self.normalizer.std, dtype=torch.float32, device=self.device
        )

    def update(self, new_transitions: int) -> dict[str, float]:
        """The gradient steps after a rollout that collected ``new_transitions``; returns mean losses.

        With ``reset_every`` > 0 (one actor-critic; :class:`learning.heads.HeadsDDPG` resets its heads
        itself), every ``reset_every``-th update ends with :meth:`reset` and ``reset_updates`` steps.
        """
        c = self.config
        self.updates += 1
        stats = self._train(
            None if c.buffer_epochs > 0 else int(round(c.updates_per_transition * new_transitions))
        )
        if c.reset_every > 0 and self.updates % c.reset_every == 0:
            self.reset()
            self.train_steps(c.reset_updates)
            if stats:
                stats["reset"] = 1.0
        return stats

    def train_steps(self, n: int) -> dict[str, float]:
        """``n`` gradient steps on minibatches of the buffer (as an update's), outside any rollout; e.g.
        to re-learn the buffer after :meth:`reset`. Returns the mean losses ({} with no data)."""
        return self._train(n)

    @torch.no_grad()
    def reset(self, shrink: float | None = None) -> None:
        """Fresh initial weights for the actor and critic(s), targets equal to them, and fresh optimiser
        state: a reset (Nikishin et al. 2022); with ``shrink`` (default: ``reset_shrink``) > 0 the new
        weights are ``shrink`` x the old + (1 - ``shrink``) x fresh ones (shrink and perturb). The
        buffer, its masks and returns, the observation normaliser and a prior critic's fixed network
        stay. The weights come from a seed drawn from the agent's generator, so one seed gives the same
        resets."""
        shrink = self.config.reset_shrink if shrink is None else shrink
        old = self._params.clone() if shrink > 0 else None
        seed = int(self.rng.integers(2**63))
        devices = [self.device] if self.device.type == "cuda" else []
        with torch.random.fork_rng(devices=devices):
            torch.manual_seed(seed)
            for net in (self.actor, self.critic, self.critic2):
                for module in net.modules() if net is not None else ():
                    if isinstance(module, (nn.Linear, nn.LayerNorm)):
                        module.reset_parameters()  # in place: the flat tensors' views stay
        if old is not None:
            self._params.lerp_(old, shrink)
        self._target_params.copy_(self._params)  # the soft update's flat layout, at tau = 1
        for opt in self.optimizers:
            opt.state.clear()
        for flat_adam in self._flat_adams:
            flat_adam.adopt_state()  # no state: the flat moments and steps start from zeros
        self._np_actor = self._np_explorer = None
        self.param_sigma = PARAM_NOISE_SIGMA0

    def _train(self, n: int | None) -> dict[str, float]:
        """``n`` minibatch steps, or None: ``buffer_epochs`` passes over the buffer; returns the mean
        losses."""
        c = self.config
        self._np_actor = self._np_explorer = None
        if len(self.buffer) < max(c.learning_starts, 1):
            return {}
        rows = None if self.sample_mask is None else np.flatnonzero(self.sample_mask[: len(self.buffer)])
        if rows is not None and len(rows) == 0:
            return {}
        critic_losses, actor_losses = [], []
        fast = self._work is not None and self.actor_value is None
        step = self._gradient_step if fast else self._gradient_step_autograd
        if c.td3:
            step = self._gradient_step_td3
        if n is None:
            passes_f = c.buffer_epochs
            passes = max(1, math.floor(passes_f))
            for _ in range(passes):
                perm = self.rng.permutation(len(self.buffer) if rows is None else rows)
                for start in range(0, len(perm), c.batch_size):
                    cl, al = step(perm[start : start + c.batch_size], soft_update=False)
                    critic_losses.append(cl)
                    actor_losses.append(al)
                self._soft_update()
        else:
            if n <= 0:
                return {}
            if self.priorities is not None:
                self._prioritized_steps(step, n, critic_losses, actor_losses)
            else:
                # One call for all indices: cheaper than drawing per step.
                if rows is None:
                    all_idx = self.rng.integers(0, len(self.buffer), size=(n, c.batch_size))
                else:
                    all_idx = rows[self.rng.integers(0, len(rows), size=(n, c.batch_size))]
                if self.goal_rows is not None:
                    self._mix_goal_rows(all_idx)
                sil_idx = self._self_imitation_rows(rows, n) if c.self_imitation > 0 else None
                for k, idx in enumerate(all_idx):
                    if sil_idx is not None:
                        cl, al = self._gradient_step_autograd(idx, soft_update=True, sil=sil_idx[k])
                    else:
                        cl, al = step(idx, soft_update=True)
                    critic_losses.append(cl)
                    actor_losses.append(al)
        stats = {
            "critic_loss": float(torch.stack(critic_losses).mean()),
            "actor_loss": float(torch.stack(actor_losses).mean()),
        }
        self._check_finite(stats, len(critic_losses))
        return stats

    def _check_finite(self, stats: dict[str, float], steps: int) -> None:
        """Raise DivergedError if an update's mean losses ``stats`` (over its ``steps`` gradient steps) or
        the weights it left are not finite. Once per update, not per step: the mean of the losses is
        non-finite if any step's is, the stats are on the CPU already, and the sum of the flat weights
        (non-finite if any weight is, or if they are past 1e38 together: diverged too) catches a last
        step that diverged after its loss was taken (a sum: ~10x cheaper than isfinite().all())."""
        critic, actor = stats["critic_loss"], stats["actor_loss"]
        if math.isfinite(critic) and math.isfinite(actor) and math.isfinite(float(self._params.sum())):
            return
        if not math.isfinite(critic):
            what = f"the critic loss became {critic}"
        elif not math.isfinite(actor):
            what = f"the actor loss became {actor}"
        else:
            actor_sum = float(sum(p.detach().double().sum() for p in self.actor.parameters()))
            net = "actor" if not math.isfinite(actor_sum) or abs(actor_sum) > 1e38 else "critic"
            what = f"the {net}'s weights became non-finite"
        first = self.gradient_steps - steps + 1
        raise DivergedError(
            f"{what} at rollout {self.updates} (gradient steps {first}-{self.gradient_steps}); "
            f"{self._divergence_hint()}"
        )

    def _divergence_hint(self) -> str:
        """What to change: the reward scale when the stored rewards are huge (their squares overflow the
        critic's float32 loss), else the learning rates."""
        size = len(self.buffer)
        if size:
            rewards = self.buffer.split(self.buffer.data[:size])[2]
            peak = float(np.max(np.abs(rewards)))
            if not peak <= HUGE_REWARD:
                return (
                    f"the stored rewards reach {peak:.3g}: lower the strategy's reward scale (e.g. pb's K) "
                    "in a new run"
                )
        return learning_rate_hint(self.config)

    def _mix_goal_rows(self, all_idx: np.ndarray) -> None:
        """Goal replay: the first ``goal_replay`` x batch_size rows of every minibatch in ``all_idx``
        (steps x batch) become rows of goal rollouts (of this agent's mask), drawn uniformly; no
        change (and no draw) while there are none."""
        assert self.goal_rows is not None  # update() calls it only with goal replay on
        size = len(self.buffer)
        goal = self.goal_rows[:size]
        if self.sample_mask is not None:
            goal = goal & self.sample_mask[:size]
        candidates = np.flatnonzero(goal)
        if len(candidates) == 0:
            return
        k = max(1, int(round(self.config.goal_replay * all_idx.shape[1])))
        all_idx[:, :k] = candidates[self.rng.integers(0, len(candidates), size=(all_idx.shape[0], k))]

    @torch.no_grad()
    def _self_imitation_rows(self, rows: np.ndarray | None, n: int) -> np.ndarray | None:
        """``n`` self-imitation minibatches: rows (of this agent's, ``rows``; None: all) with a known
        return R above the critic's Q(s, a), drawn in proportion to R - Q(s, a), as SIL's prioritised
        buffer does; None when no row beats the critic."""
        assert self.mc_returns is not None
        candidates = np.arange(len(self.buffer)) if rows is None else rows
        candidates = candidates[np.isfinite(self.mc_returns[candidates])]
        if len(candidates) == 0:
            return None
        advantage = np.empty(len(candidates), dtype=np.float32)
        for start in range(0, len(candidates), SIL_SCORING_CHUNK):
            chunk = candidates[start : start + SIL_SCORING_CHUNK]
            obs, act, *_ = self.buffer.split(torch.from_numpy(self.buffer.sample_rows(chunk)).to(self.device))
            q = self.critic(self._norm(obs), act).cpu().numpy()
            advantage[start : start + len(chunk)] = self.mc_returns[chunk] - q
        better = advantage > 0
        if not better.any():
            return None
        p = advantage[better].astype(np.float64)
        size = (n, max(1, int(round(SIL_BATCH_FRACTION * self.config.batch_size))))
        return candidates[better][self.rng.choice(int(better.sum()), size=size, p=p / p.sum())]

    def _prioritized_steps(
        self,
        step: Callable[..., tuple[torch.Tensor, torch.Tensor]],
        n: int,
        critic_losses: list[torch.Tensor],
        actor_losses: list[torch.Tensor],
    ) -> None:
        """``n`` gradient steps on minibatches drawn by priority. The sampling distribution is the one
        at the start of the update (one cumulative sum per rollout, not a sum tree per step); each step
        writes its minibatch's new priorities, which the next rollout's update draws from."""
        assert self.priorities is not None
        c = self.config
        size = len(self.buffer)
        p = self.priorities[:size] ** c.prioritized_alpha
        if self.sample_mask is not None:  # rows outside the mask are never drawn
            p = np.where(self.sample_mask[:size], p, 0.0)
        cdf = np.cumsum(p)
        u = self.rng.random((n, c.batch_size)) * cdf[-1]
        all_idx = np.minimum(np.searchsorted(cdf, u, side="right"), size - 1)
        # Importance weights (min P / P(i))^beta: 1 for the least likely row, smaller for the others.
        p_min = p[p > 0].min()
        all_w = torch.from_numpy(((p_min / p[all_idx]) ** c.prioritized_beta).astype(np.float32))
        for idx, w in zip(all_idx, all_w, strict=True):
            cl, al = step(idx, soft_update=True, weights=w.to(self.device))
            td = self._td_abs[: len(idx)].numpy().astype(np.float64) + PRIORITY_FLOOR
            self.priorities[idx] = td
            self._max_priority = max(self._max_priority, float(td.max()))
            critic_losses.append(cl)
            actor_losses.append(al)

    def _novelty_bonus(self, idx: np.ndarray) -> torch.Tensor | None:
        """The rows' novelty bonus novelty_scale / sqrt(visits of the next state's cell), or None when
        this agent has none."""
        if self.novelty is None or self.novelty_scale == 0:
            return None
        bonus = torch.from_numpy(self.novelty.bonus(idx)).to(self.device, non_blocking=True)
        return bonus.mul_(self.novelty_scale)

    def _record_td(self, td_error: torch.Tensor) -> None:
        """Keep a minibatch's |TD error| for its new priorities (prioritised replay only)."""
        if self.priorities is not None:  # copy_: the errors may be on the GPU, the priorities never are
            self._td_abs[: td_error.numel()].copy_(td_error.detach().reshape(-1).abs())

    @torch.no_grad()
    def _gradient_step(
        self, idx: np.ndarray, soft_update: bool, weights: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One DDPG step with a hand-written backward pass: the maths of :meth:`_gradient_step_autograd`."""
        assert self._work is not None
        v = self._work.views(len(idx))
        # Actions enter the critic as k tanh(z), k = bound * the critic's action scale; scalars as
        # tensors: a Python float costs a conversion per op.
        k = v.critic_act_factor
        self.buffer.sample_into(torch.from_numpy(idx), v.sampled)
        if v.rows is not v.sampled:
            v.rows.copy_(v.sampled, non_blocking=True)
        bonus = self._novelty_bonus(idx)
        if bonus is not None:
            v.rew.add_(bonus)

        # TD target of the target networks on [s' | actor_target(s')].
        self._norm_into(v.next_obs, v.next_obs_in)
        torch.mul(torch.tanh_(v.actor_target.forward()), k, out=v.next_act_in)
        v.critic_target.forward()
        torch.addcmul(v.rew, v.discount, v.q_next, out=v.target)

        # One critic pass over 2n rows with the same weights: [s | a] for the critic's TD loss, then
        # [s | actor(s)] for the actor's loss -Q.
        if self.normalizer is None:
            v.td_in.copy_(v.obs_act)  # s and a are adjacent in a buffer row
            if self.critic_action_scale != 1.0:
                v.td_act_in.mul_(self.critic_action_scale)
        else:
            self._norm_into(v.obs, v.td_obs_in)
            torch.mul(v.act, self.critic_action_scale, out=v.td_act_in)
        v.pi_obs_in.copy_(v.td_obs_in)
        z = v.actor.forward()
        if v.pre is not None:
            v.pre.copy_(z)
        pi = torch.tanh_(z)
        torch.mul(pi, k, out=v.pi_act_in)
        v.critic.forward()
        td_error = torch.sub(v.q_td, v.target, out=v.dq_td)
        if weights is None:
            critic_loss = torch.dot(td_error, td_error).mul_(v.inv_n)
        else:  # prioritised replay: mean(w delta^2), whose gradient is 2 w delta / n
            self._record_td(td_error)
            critic_loss = torch.dot(td_error.mul(weights), td_error).mul_(v.inv_n)
            td_error.mul_(weights)
        actor_loss = torch.dot(v.q_pi, v.dq_pi)  # dq_pi = -1 / n: -mean(Q(s, actor(s)))
        if v.pre is not None:  # + penalty * mean(z^2)
            actor_loss += torch.dot(v.pre.view(-1), v.pre.view(-1)).mul_(v.pre_loss_factor)

        # Backward. dLoss/dq: 2 (q - target) / n for the TD rows (MSE), -1 / n for the actor's rows.
        td_error.mul_(v.two_inv_n)
        # The critic's weight gradients come from the TD rows only: the actor ascends Q through fixed
        # critic weights, from before this step's critic update (as in _gradient_step_autograd).
        v.critic.backward()
        # The actor's rows: dLoss/d(critic action input) through the critic's first layer, then
        # through k tanh(z).
        # Computed transposed: MKL is ~20% faster at W^T g^T than at g W for a 3-column result.
        torch.mm(v.critic_w_act_t, v.critic_grad_pi_t, out=v.d_act_t)
        torch.addcmul(k, pi, pi, value=-self.critic_act_factor, out=v.d_pre_tanh).mul_(v.d_act)
        if v.pre is not None:
            v.d_pre_tanh.addcmul_(v.pre, v.pre_grad_factor)  # d(penalty mean(z^2))/dz = 2 penalty z / size
        v.actor.backward()
        for step in self._optimizer_steps:
            step()
        if soft_update:
            self._soft_update()
        self.gradient_steps += 1
        return critic_loss, actor_loss

    def _gradient_step_autograd(
        self,
        idx: np.ndarray,
        soft_update: bool,
        weights: torch.Tensor | None = None,
        sil: np.ndarray | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One DDPG step through autograd (any actor output; the reference for :meth:`_gradient_step`),
        with self-imitation's losses on the rows ``sil`` if given."""
        rows = torch.from_numpy(self.buffer.sample_rows(idx)).to(self.device, non_blocking=True)
        obs, act, rew, next_obs, discount = self.buffer.split(rows)
        bonus = self._novelty_bonus(idx)
        if bonus is not None:
            rew = rew + bonus
        obs, next_obs = self._norm(obs), self._norm(next_obs)
        with torch.no_grad():
            q_next = self.critic_target(next_obs, self.actor_target(next_obs))
            target = rew + discount * q_next
        critic_loss = self._critic_loss(self.critic(obs, act), target, weights)
        # The actor ascends Q through detached critic weights, so one backward pass gives the critic's
        # gradient from its TD loss and the actor's from -Q alone (the critic's weight gradients for the
        # actor's loss are never computed). The actor thus uses the critic from before this step's
        # critic update: the simultaneous variant of DDPG's update.
        actor_loss = self._actor_loss_autograd(obs)
        if sil is not None:
            sil_critic, sil_actor = self._self_imitation_losses(sil)
            critic_loss, actor_loss = critic_loss + sil_critic, actor_loss + sil_actor
        self._grads.zero_()  # backward() adds into the parameters' .grad, views of this tensor
        (critic_loss + actor_loss).backward()
        for opt in self.optimizers:
            opt.step()
        if soft_update:
            self._soft_update()
        self.gradient_steps += 1
        return critic_loss.detach(), actor_loss.detach()

    def _self_imitation_losses(self, sil: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Self-imitation's critic and actor losses on rows ``sil`` (weighted by ``self_imitation``): the
        critic's Q(s, a) is pulled up to the observed return R where below it, and the actor towards the
        stored action where R beats Q(s, actor(s))."""
        assert self.mc_returns is not None
        rows = torch.from_numpy(self.buffer.sample_rows(sil)).to(self.device)
        obs, act, *_ = self.buffer.split(rows)
        obs = self._norm(obs)
        ret = torch.from_numpy(self.mc_returns[sil]).to(self.device)
        w = self.config.self_imitation
        critic_loss = w * (ret - self.critic(obs, act)).clamp_min(0.0).square().mean()
        pi = self.actor(obs)
        with torch.no_grad():
            better = (ret > self.critic(obs, pi)).float()
        distance = ((pi - act) / self.act_limit).square().sum(-1)
        return critic_loss, w * (better * distance).mean()

    def _critic_loss(
        self, q: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None, record: bool = True
    ) -> torch.Tensor:
        """The mean squared TD error, weighted by prioritised replay's importance weights if given (and
        then, with ``record``, its |TD error| kept for the new priorities)."""
        if weights is None:
            return nn.functional.mse_loss(q, target)
        td_error = q - target
        if record:
            self._record_td(td_error)
        return (weights * td_error.square()).mean()

    def _actor_loss_autograd(self, obs: torch.Tensor) -> torch.Tensor:
        """-mean Q(s, actor(s)) through detached critic weights (or of :attr:`actor_value`), plus the
        pre-activation penalty."""
        z = self.actor.net(obs)
        pi = self.actor.squash(z)
        if self.actor_value is not None:
            loss = -self.actor_value(obs, pi).mean()
        else:
            loss = -self.critic(obs, pi, self.critic.net.frozen_params()).mean()
        if self.config.preact_penalty > 0:
            loss = loss + self.config.preact_penalty * z.square().mean()
        return loss

    def _gradient_step_td3(
        self, idx: np.ndarray, soft_update: bool, weights: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One TD3 step (Fujimoto et al. 2018), each part switched by its option: TD targets from the
        smaller of two target critics (``twin_critics``) at a smoothed target action (``target_noise``),
        then, every ``policy_delay`` steps, an actor step up the just-updated first critic and the
        soft target update. Standard (sequential) order: the actor sees this step's critic."""
        c = self.config
        rows = torch.from_numpy(self.buffer.sample_rows(idx)).to(self.device, non_blocking=True)
        obs, act, rew, next_obs, discount = self.buffer.split(rows)
        bonus = self._novelty_bonus(idx)
        if bonus is not None:
            rew = rew + bonus
        obs, next_obs = self._norm(obs), self._norm(next_obs)
        with torch.no_grad():
            next_act = self.actor_target(next_obs)
            if c.target_noise > 0:
                std = c.target_noise * self.act_limit
                # From the agent's generator, so that one seed gives the same updates.
                noise = torch.as_tensor(
                    self.rng.standard_normal(next_act.shape, dtype=np.float32), device=self.device
                )
                next_act = (next_act + (noise * std).clamp_(-2.5 * std, 2.5 * std)).clamp_(
                    -self.act_limit, self.act_limit
                )
            q_next = self.critic_target(next_obs, next_act)
            if self.critic2_target is not None:
                q_next = torch.minimum(q_next, self.critic2_target(next_obs, next_act))
            target = rew + discount * q_next
        critic_loss = self._critic_loss(self.critic(obs, act), target, weights)
        if self.critic2 is not None:  # the priorities come from the first critic's TD errors
            critic_loss = critic_loss + self._critic_loss(self.critic2(obs, act), target, weights, False)
        actor_opt, critic_opt = self.optimizers
        self._grads.zero_()
        critic_loss.backward()
        critic_opt.step()
        self.gradient_steps += 1
        if self.gradient_steps % c.policy_delay == 0:
            actor_loss = self._actor_loss_autograd(obs)
            self._grads.zero_()
            actor_loss.backward()
            actor_opt.step()
            self._actor_loss = actor_loss.detach()
            if soft_update:
                self._soft_update()
        return critic_loss.detach(), self._actor_loss

    @torch.no_grad()
    def _soft_update(self) -> None:
        self._target_params.lerp_(self._params, self.config.tau)

    # -- checkpoints ----------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training (the buffer's rows only if it is not file-backed)."""
        self.buffer.flush()
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            **(
                {"critic2": self.critic2.state_dict(), "critic2_target": self.critic2_target.state_dict()}
                if self.critic2 is not None and self.critic2_target is not None
                else {}
            ),
            "optimizers": [opt.state_dict() for opt in self.optimizers],
            "buffer": self.buffer.state(),
            "normalizer": self.normalizer.state() if self.normalizer is not None else None,
            "rng": self.rng.bit_generator.state,
            "gradient_steps": self.gradient_steps,
            "updates": self.updates,
            "param_sigma": self.param_sigma,
            **({"mc_returns": self.mc_returns.copy()} if self.mc_returns is not None else {}),
            **({"goal_rows": self.goal_rows.copy()} if self.goal_rows is not None else {}),
            **(
                {"priorities": self.priorities.copy(), "max_priority": self._max_priority}
                if self.priorities is not None
                else {}
            ),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.actor.load_state_dict(st["actor"])
        self.critic.load_state_dict(st["critic"])
        self.actor_target.load_state_dict(st["actor_target"])
        self.critic_target.load_state_dict(st["critic_target"])
        if self.critic2 is not None and self.critic2_target is not None:
            self.critic2.load_state_dict(st["critic2"])
            self.critic2_target.load_state_dict(st["critic2_target"])
        for opt, opt_state in zip(self.optimizers, st["optimizers"], strict=True):
            opt.load_state_dict(opt_state)
        for flat_adam in self._flat_adams:
            flat_adam.adopt_state()
        self.buffer.load_state(st["buffer"])
        if self.normalizer is not None and st.get("normalizer") is not None:
            self.normalizer.load_state(st["normalizer"])
            self._sync_normalizer()
        self.rng.bit_generator.state = st["rng"]
        self.gradient_steps = int(st["gradient_steps"])
        self.updates = int(st.get("updates", 0))  # checkpoints before resets existed: resets were off
        self.param_sigma = float(st.get("param_sigma", PARAM_NOISE_SIGMA0))
        if self.mc_returns is not None:
            if "mc_returns" not in st:
                raise ConfigError("this checkpoint was saved without self-imitation; resume it without")
            self.mc_returns[:] = st["mc_returns"]
        if self.goal_rows is not None:
            if "goal_rows" not in st:
                raise ConfigError("this checkpoint was saved without goal replay; resume it without")
            self.goal_rows[:] = st["goal_rows"]
        if self.priorities is not None:
            if "priorities" not in st:
                raise ConfigError("this checkpoint was saved without prioritised replay; resume it without")
            self.priorities[:] = st["priorities"]
            self._max_priority = float(st["max_priority"])
        self._np_actor = self._np_explorer = None


class _UpdateBuffers:
    """Everything :meth:`DDPG._gradient_step` writes, allocated once for minibatches of up to batch_size."""

    def __init__(self, agent: DDPG) -> None:
        b, width, dev = agent.config.batch_size, agent.buffer.width, agent.device
        self.obs_dim, self.act_dim, self.split = agent.obs_dim, agent.act_dim, agent.buffer.split
        self.sampled = torch.empty(b, width)  # the sampled minibatch (CPU, where the replay buffer is)
        self.rows = self.sampled if dev.type == "cpu" else torch.empty(b, width, device=dev)
        self.x_next = torch.empty(b, agent.obs_dim + agent.act_dim, device=dev)
        self.x = torch.empty(2 * b, agent.obs_dim + agent.act_dim, device=dev)
        self.target = torch.empty(b, device=dev)
        self.d_act_t = torch.empty(agent.act_dim, b, device=dev)
        self.d_pre_tanh = torch.empty(b, agent.act_dim, device=dev)
        self.preact_penalty = agent.config.preact_penalty
        # The actor's pre-activation, kept for the penalty's gradient (tanh is taken in place).
        self.pre = torch.empty(b, agent.act_dim, device=dev) if self.preact_penalty > 0 else None
        self.critic_act_factor = torch.tensor(agent.critic_act_factor, device=dev)
        self.actor = MLPPass(agent.actor.net, b)
        self.critic = MLPPass(agent.critic.net, 2 * b)
        # The target passes end (in the TD target) before the online ones begin: they share tensors.
        self.actor_target = MLPPass(agent.actor_target.net, b, like=self.actor)
        self.critic_target = MLPPass(agent.critic_target.net, b, like=self.critic)
        self._full: _StepViews | None = None
        self._last: _StepViews | None = None  # of the last smaller minibatch (a buffer pass's end)

    def views(self, n: int) -> _StepViews:
        """The views of these tensors for a minibatch of ``n`` rows (made once per size)."""
        if n == len(self.sampled):
            if self._full is None:
                self._full = _StepViews(self, n)
            return self._full
        if self._last is None or self._last.n != n:
            self._last = _StepViews(self, n)
        return self._last


class _StepViews:
    """The views of :class:`_UpdateBuffers` one minibatch size uses, named for what they hold."""

    def __init__(self, w: _UpdateBuffers, n: int) -> None:
        o = w.obs_dim
        self.n = n
        self.sampled, self.rows = w.sampled[:n], w.rows[:n]
        self.obs, self.act, self.rew, self.next_obs, self.discount = w.split(self.rows)
        self.obs_act = self.rows[:, : o + w.act_dim]
        x_next, x = w.x_next[:n], w.x[: 2 * n]
        self.next_obs_in, self.next_act_in = x_next[:, :o], x_next[:, o:]
        self.td_in, self.td_obs_in, self.td_act_in = x[:n], x[:n, :o], x[:n, o:]
        self.pi_obs_in, self.pi_act_in = x[n:, :o], x[n:, o:]
        self.target, self.d_pre_tanh = w.target[:n], w.d_pre_tanh[:n]
        self.pre = None if w.pre is None else w.pre[:n]
        self.pre_loss_factor = x.new_tensor(w.preact_penalty / (n * w.act_dim))
        self.pre_grad_factor = x.new_tensor(2.0 * w.preact_penalty / (n * w.act_dim))
        self.d_act_t = w.d_act_t[:, :n]
        self.d_act = self.d_act_t.t()
        self.critic_act_factor = w.critic_act_factor
        # dLoss/dq; its actor rows are a constant (-1 / n), so each size has its own.
        self.dq = torch.full((2 * n, 1), -1.0 / n, device=x.device)
        self.dq_td, self.dq_pi = self.dq[:n, 0], self.dq[n:, 0]
        self.inv_n, self.two_inv_n = x.new_tensor(1.0 / n), x.new_tensor(2.0 / n)
        self.actor_target = w.actor_target.bind(self.next_obs_in)
        self.critic_target = w.critic_target.bind(x_next)
        self.actor = w.actor.bind(self.td_obs_in, self.d_pre_tanh, n)
        self.critic = w.critic.bind(x, self.dq, n)
        self.q_next = self.critic_target.out[:, 0]
        self.q_td, self.q_pi = self.critic.out[:n, 0], self.critic.out[n:, 0]
        self.critic_grad_pi_t = self.critic.first_grad[n:].t()
        self.critic_w_act_t = w.critic.weights[0][:, o:].t()
