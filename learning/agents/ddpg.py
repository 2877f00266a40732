"""DDPG (Lillicrap et al. 2015) with the paper's training scheme as defaults.

The agent explores epsilon-greedily (paper Sec. 5.2: epsilon = 0.2; a uniformly
random action with probability epsilon, else the actor's action, optionally with
Gaussian noise), stores every transition in a preallocated replay buffer, and after
every rollout takes a configurable number of gradient steps: critic towards the
one-step TD target of the target networks, actor up the critic's gradient, soft
target updates with rate tau. For residual learning on a plan tracker (Silver et al. 2018) the
actor's output layer can start at zero (``zero_actor_output``) and the first gradient steps can
train the critic only (``critic_warmup``).

Its hyper-parameters are :class:`learning.agents.ddpg_config.DDPGConfig`; its networks and the
hand-written gradient passes are in :mod:`learning.agents.networks`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from learning.agents.buffers import ReplayBuffer, RunningNormalizer
from learning.agents.ddpg_config import DDPGConfig
from learning.agents.networks import Actor, Critic, FlatAdam, MLPPass, flat_grads_, flatten_
from learning.config.validation import ConfigError, DivergedError, learning_rate_hint

logger = logging.getLogger(__name__)

# Rewards beyond this blame a divergence on the reward scale: a TD error of 1e19 squares past float32.
HUGE_REWARD = 1e9


def rollout_rows(
    rollout: dict[str, np.ndarray], gamma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A finished rollout's replay rows as :meth:`DDPG.store` takes them: observations, actions,
    rewards, next observations and the discount of the one-step TD target (0 after a terminal step)."""
    # 0.0 + r: a stored reward of -0.0 is +0.0, as it was when the rows were sums of rewards.
    rewards = (0.0 + np.asarray(rollout["rewards"], dtype=np.float64)).astype(np.float32)
    discount = np.where(np.asarray(rollout["terminated"], dtype=bool), 0.0, gamma).astype(np.float32)
    return rollout["obs"], rollout["actions"], rewards, np.asarray(rollout["next_obs"]), discount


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
                f"DDPG is one actor-critic; heads={c.heads} is learning.agents.heads.HeadsDDPG "
                "(learning.agents.algorithms.build_algorithm picks it)"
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
                obs_dim, act_dim, tuple(c.critic_hidden), c.critic_layernorm, self.critic_action_scale
            ).to(self.device)

        # Drawn in this order from torch's seed.
        self.actor, self.critic = new_actor(), new_critic()
        self.actor_target, self.critic_target = new_actor(), new_critic()
        if c.zero_actor_output:  # the fresh action is tanh(0) = 0; the target copies it below
            with torch.no_grad():
                for p in self.actor.net.flat_params()[-2:]:  # the last layer's weight and bias
                    p.zero_()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        self._online = [*self.actor.parameters(), *self.critic.parameters()]
        self._target = [*self.actor_target.parameters(), *self.critic_target.parameters()]
        # Online parameters, their gradients and the target parameters each in one flat tensor (the
        # parameters are views of it): the soft target update is one lerp, Adam one kernel call.
        self._params, self._grads = flatten_(self._online), flat_grads_(self._online)
        self._target_params = flatten_(self._target)
        self.optimizers, self._flat_adams, self._optimizer_steps = self._optimizers()
        # Critic warm-up: the first ``critic_warmup`` gradient steps zero the actor's gradients (the first
        # ``_actor_size`` of the flat ones) and restart the actor's Adam state, if Adam it is (Adadelta has
        # no step count; with zero gradients from the start its state stays zero).
        self.critic_warmup = c.critic_warmup
        self._actor_size = sum(p.numel() for p in self.actor.parameters())
        self._actor_adam = self._flat_adams[0] if c.actor_optimizer == "adam" else None
        # ``buffer``: another agent's, shared (the heads of learning.agents.heads.HeadsDDPG).
        self.buffer = (
            buffer if buffer is not None else ReplayBuffer(c.buffer_size, obs_dim, act_dim, path=buffer_path)
        )
        # The rows this agent trains on (True), or None for all: a head's bootstrap mask, which
        # learning.agents.heads.HeadsDDPG owns and writes as it stores transitions.
        self.sample_mask: np.ndarray | None = None
        # Goal replay: the rows of training rollouts that reached the goal region (one array that
        # learning.agents.heads.HeadsDDPG's heads share).
        self.goal_rows = np.zeros(c.buffer_size, dtype=bool) if c.goal_replay > 0 else None
        self.normalizer = RunningNormalizer(obs_dim) if c.normalize_obs else None
        self._obs_mean = torch.zeros(obs_dim, device=self.device)
        self._obs_inv_std = torch.ones(obs_dim, device=self.device)
        self.gradient_steps = 0
        self.updates = 0  # rollouts updated after
        self._np_actor: list[tuple[np.ndarray, np.ndarray]] | None = None
        # The hand-written gradient step works in tensors allocated here once.
        self._work = _UpdateBuffers(self)

    def _optimizers(
        self,
    ) -> tuple[list[torch.optim.Optimizer], list[FlatAdam], list[Callable[[], Any]]]:
        """The optimisers of the actor and critic, their :class:`FlatAdam` s and the steps to call."""
        c = self.config
        fused = self.device.type in ("cpu", "cuda")
        if c.actor_optimizer == "adadelta":
            optimizers: list[torch.optim.Optimizer] = [
                torch.optim.Adadelta(self.actor.parameters(), lr=c.actor_lr),
                torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr, fused=fused),
            ]
        else:
            # One fused Adam over both nets (two learning rates): one optimiser call per gradient step.
            groups = [
                {"params": list(self.actor.parameters()), "lr": c.actor_lr},
                {"params": list(self.critic.parameters()), "lr": c.critic_lr},
            ]
            optimizers = [torch.optim.Adam(groups, fused=fused)]
        # What the gradient step calls to step them: Adam as one kernel on the flat tensors.
        flat_adams: list[FlatAdam] = []
        steps: list[Callable[[], Any]] = []
        for opt in optimizers:
            if isinstance(opt, torch.optim.Adam):
                flat_adams.append(FlatAdam(opt, self._params, self._grads))
                steps.append(flat_adams[-1].step)
            else:
                steps.append(opt.step)
        return optimizers, flat_adams, steps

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

    @torch.no_grad()
    def value(self, obs: np.ndarray) -> float:
        """The critic's Q(s, actor(s)) of one observation: what the agent expects from it."""
        x = self._norm(torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)[None])
        return float(self.critic(x, self.actor(x)))

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """The exploring action: uniform random with probability epsilon, else the actor's (plus noise)."""
        c = self.config
        if self.rng.random() < c.epsilon:
            return self._random_action()
        a = self.act(obs)
        if c.action_noise_std > 0:
            a = a + self.rng.normal(0.0, c.action_noise_std * self.act_limit, size=self.act_dim)
        return np.clip(a, -self.act_limit, self.act_limit).astype(np.float32)

    def _random_action(self) -> np.ndarray:
        bound = self.config.random_action_scale * self.act_limit
        return self.rng.uniform(-bound, bound, size=self.act_dim).astype(np.float32)

    # -- learning -----------------------------------------------------------
    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store a finished rollout's transitions (arrays ``obs``, ``actions``, ``rewards``, ``next_obs``, ``terminated``)."""
        written = self.store(*rollout_rows(rollout, self.config.gamma))
        self.mark_goal_rollout(rollout, written)

    def mark_goal_rollout(self, rollout: dict[str, Any], written: np.ndarray) -> None:
        """Goal replay: mark a finished rollout's rows ``written`` if it reached the goal region (a
        positive ``sparse_return``)."""
        if self.goal_rows is not None and float(rollout.get("sparse_return", 0.0)) > 0:
            self.goal_rows[written] = True

    def store(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        discount: np.ndarray,
    ) -> np.ndarray:
        """Store transitions whose TD target parts are already computed (e.g. HER's relabelled ones):
        the reward, the next state and its discount. Returns the rows written."""
        written = self.buffer.add(obs, actions, rewards, next_obs, discount)
        self.stored(obs, written)
        return written

    def stored(self, obs: np.ndarray, written: np.ndarray) -> None:
        """Take note of transitions with observations ``obs`` just written to the buffer at ``written``:
        not (yet) of a goal rollout (goal replay), and in the observation normaliser."""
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
        """The gradient steps after a rollout that collected ``new_transitions``; returns mean losses."""
        c = self.config
        self.updates += 1
        return self._train(
            None if c.buffer_epochs > 0 else int(round(c.updates_per_transition * new_transitions))
        )

    def _train(self, n: int | None) -> dict[str, float]:
        """``n`` minibatch steps, or None: ``buffer_epochs`` passes over the buffer; returns the mean
        losses."""
        c = self.config
        self._np_actor = None
        if len(self.buffer) < max(c.learning_starts, 1):
            return {}
        rows = None if self.sample_mask is None else np.flatnonzero(self.sample_mask[: len(self.buffer)])
        if rows is not None and len(rows) == 0:
            return {}
        losses: list[tuple[torch.Tensor, torch.Tensor]] = []
        if n is None:
            for _ in range(max(1, math.floor(c.buffer_epochs))):
                perm = self.rng.permutation(len(self.buffer) if rows is None else rows)
                for start in range(0, len(perm), c.batch_size):
                    losses.append(self._gradient_step(perm[start : start + c.batch_size], soft_update=False))
                self._soft_update()
        else:
            if n <= 0:
                return {}
            # One call for all indices: cheaper than drawing per step.
            if rows is None:
                all_idx = self.rng.integers(0, len(self.buffer), size=(n, c.batch_size))
            else:
                all_idx = rows[self.rng.integers(0, len(rows), size=(n, c.batch_size))]
            if self.goal_rows is not None:
                self._mix_goal_rows(all_idx)
            losses = [self._gradient_step(idx, soft_update=True) for idx in all_idx]
        critic_losses, actor_losses = zip(*losses, strict=True)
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
    def _gradient_step(self, idx: np.ndarray, soft_update: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """One DDPG step on the rows ``idx`` with a hand-written backward pass (tests/learning_helpers.py's
        ``autograd_gradient_step`` is the same maths through autograd): the critic towards the TD target
        of the target networks, the actor up the critic's value through the critic's weights from before
        this step (the simultaneous variant of DDPG's update), then the optimisers and, with
        ``soft_update``, the target networks."""
        v = self._work.views(len(idx))
        # Actions enter the critic as k tanh(z), k = bound * the critic's action scale; scalars as
        # tensors: a Python float costs a conversion per op.
        k = v.critic_act_factor
        self.buffer.sample_into(torch.from_numpy(idx), v.sampled)
        if v.rows is not v.sampled:
            v.rows.copy_(v.sampled, non_blocking=True)

        # TD target of the target networks on [s' | actor_target(s')].
        self._norm_into(v.next_obs, v.next_obs_in)
        self._critic_action_into(v.actor_target.forward(), self.actor_target, v.next_act_in)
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
        norm = self._critic_action_into(z, self.actor, v.pi_act_in)  # tanh: z becomes tanh(z)
        v.critic.forward()
        td_error = torch.sub(v.q_td, v.target, out=v.dq_td)
        critic_loss = torch.dot(td_error, td_error).mul_(v.inv_n)
        actor_loss = torch.dot(v.q_pi, v.dq_pi)  # dq_pi = -1 / n: -mean(Q(s, actor(s)))
        if v.pre is not None:  # + penalty * mean(z^2)
            actor_loss += torch.dot(v.pre.view(-1), v.pre.view(-1)).mul_(v.pre_loss_factor)

        # Backward. dLoss/dq: 2 (q - target) / n for the TD rows (MSE), -1 / n for the actor's rows.
        td_error.mul_(v.two_inv_n)
        # The critic's weight gradients come from the TD rows only: the actor ascends Q through fixed
        # critic weights.
        v.critic.backward()
        # The actor's rows: dLoss/d(critic action input) through the critic's first layer, then
        # through the actor's output.
        # Computed transposed: MKL is ~20% faster at W^T g^T than at g W for a 3-column result.
        torch.mm(v.critic_w_act_t, v.critic_grad_pi_t, out=v.d_act_t)
        if norm is None:  # through k tanh(z): k (1 - tanh^2)
            torch.addcmul(k, z, z, value=-self.critic_act_factor, out=v.d_pre_tanh).mul_(v.d_act)
        else:
            self._layernorm_backward(v, norm)
        if v.pre is not None:
            v.d_pre_tanh.addcmul_(v.pre, v.pre_grad_factor)  # d(penalty mean(z^2))/dz = 2 penalty z / size
        v.actor.backward()
        if self.gradient_steps < self.critic_warmup:
            self._critic_only_step()
        else:
            for step in self._optimizer_steps:
                step()
        if soft_update:
            self._soft_update()
        self.gradient_steps += 1
        return critic_loss, actor_loss

    def _critic_only_step(self) -> None:
        """A critic warm-up step's optimiser steps: the actor's gradients zeroed first, so that it keeps its
        weights (Adam's and Adadelta's moments stay zero under zero gradients from the start), and the
        actor's Adam state restarted after, so that its first real step is a fresh Adam's (no step count
        run on through the warm-up)."""
        self._grads[: self._actor_size].zero_()
        for step in self._optimizer_steps:
            step()
        if self._actor_adam is not None:
            self._actor_adam.restart_group(0)

    def _critic_action_into(
        self, z: torch.Tensor, actor: Actor, out: torch.Tensor
    ) -> tuple[torch.Tensor, ...] | None:
        """Write the critic's action input for ``actor``'s pre-activations ``z`` into ``out``: k tanh(z)
        (tanh taken in place; returns None), or the authors' clip(LayerNorm(z)) x the critic's action
        scale (returns what its backward pass needs: z, LayerNorm's output, mean and 1/std)."""
        if actor.norm is None:
            torch.mul(torch.tanh_(z), self._work.critic_act_factor, out=out)
            return None
        ln = actor.norm
        y, mean, rstd = torch.native_layer_norm(z, ln.normalized_shape, ln.weight, ln.bias, ln.eps)
        torch.mul(y.clamp(-self.act_limit, self.act_limit), self.critic_action_scale, out=out)
        return z, y, mean, rstd

    def _layernorm_backward(self, v: _StepViews, norm: tuple[torch.Tensor, ...]) -> None:
        """The authors' actor output's backward pass, autograd's kernels: d(critic action input) into
        dLoss/dz (``v.d_pre_tanh``) and the LayerNorm's weight and bias gradients."""
        z, y, mean, rstd = norm
        ln = self.actor.norm
        assert ln is not None and ln.weight.grad is not None and ln.bias.grad is not None
        d_y = v.d_act * self.critic_action_scale
        d_y = torch.where((y >= -self.act_limit).logical_and_(y <= self.act_limit), d_y, 0.0)
        d_z, d_w, d_b = torch.ops.aten.native_layer_norm_backward(
            d_y, z, ln.normalized_shape, mean, rstd, ln.weight, ln.bias, [True, True, True]
        )
        v.d_pre_tanh.copy_(d_z)
        ln.weight.grad.copy_(d_w)
        ln.bias.grad.copy_(d_b)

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
            "optimizers": [opt.state_dict() for opt in self.optimizers],
            "buffer": self.buffer.state(),
            "normalizer": self.normalizer.state() if self.normalizer is not None else None,
            "rng": self.rng.bit_generator.state,
            "gradient_steps": self.gradient_steps,
            "updates": self.updates,
            **({"goal_rows": self.goal_rows.copy()} if self.goal_rows is not None else {}),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.actor.load_state_dict(st["actor"])
        self.critic.load_state_dict(st["critic"])
        self.actor_target.load_state_dict(st["actor_target"])
        self.critic_target.load_state_dict(st["critic_target"])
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
        self.updates = int(st.get("updates", 0))
        if self.goal_rows is not None:
            if "goal_rows" not in st:
                raise ConfigError("this checkpoint was saved without goal replay; resume it without")
            self.goal_rows[:] = st["goal_rows"]
        self._np_actor = None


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
