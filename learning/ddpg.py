"""DDPG (Lillicrap et al. 2015) with the paper's training scheme as defaults.

The agent explores epsilon-greedily (paper Sec. 5.2: epsilon = 0.2; a uniformly
random action with probability epsilon, else the actor's action, optionally with
Gaussian noise), stores every transition in a preallocated replay buffer, and after
every rollout takes a configurable number of gradient steps: critic towards the
one-step TD target of the target networks, actor up the critic's gradient, soft
target updates with rate tau.

``DDPGConfig()`` holds the paper's values (and our documented choices where the
paper gives none); ``DDPGConfig.authors()`` the values of the authors' code.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from learning.buffers import ReplayBuffer, RunningNormalizer
from learning.validation import (
    DISCOUNT,
    FRACTION,
    LAYER_SIZES,
    NON_NEGATIVE,
    POSITIVE,
    at_least,
    check_fields,
)

logger = logging.getLogger(__name__)

AUTHORS_CRITIC = (100, 100, 100, 100, 100, 100, 50, 20, 10)
AUTHORS_ACTOR = (100, 100, 100, 100, 100, 100, 100, 100, 100, 50, 30, 20, 10)
LAYERNORM_EPS = 1e-5


@dataclass
class DDPGConfig:
    """DDPG hyper-parameters. Defaults: the paper where it says, else our choice (reason in the help)."""

    gamma: float = field(default=0.9, metadata={"help": "discount factor (paper: 0.9)"})
    tau: float = field(
        default=0.005,
        metadata={
            "help": "soft target update rate per target update (paper: not given; authors: 0.1 per pass)"
        },
    )
    actor_hidden: tuple[int, ...] = field(
        default=(64, 64),
        metadata={
            "help": "actor hidden layer sizes; 2x64 because the 10-D state needs no more and on a CPU the net "
            "is the cost (2x256 is ~10x slower per update); authors: 9x100,50,30,20,10"
        },
    )
    critic_hidden: tuple[int, ...] = field(
        default=(64, 64), metadata={"help": "critic hidden layer sizes (authors: 6x100,50,20,10)"}
    )
    actor_lr: float = field(default=1e-3, metadata={"help": "actor learning rate (authors: 0.01, Adadelta)"})
    critic_lr: float = field(default=1e-3, metadata={"help": "critic learning rate (authors: 3e-3, Adam)"})
    actor_optimizer: Literal["adam", "adadelta"] = field(
        default="adam", metadata={"help": "actor optimiser (authors: adadelta)"}
    )
    actor_output: Literal["tanh", "layernorm"] = field(
        default="tanh",
        metadata={
            "help": "actor output: tanh scaled to the action bound, or the authors' LayerNorm then clip "
            "(saturates the bound)"
        },
    )
    epsilon: float = field(
        default=0.2,
        metadata={
            "help": "probability of a uniformly random action while exploring (paper: 0.2; authors: 0.8)"
        },
    )
    random_action_scale: float = field(
        default=1.0,
        metadata={"help": "random actions are uniform in this fraction of the action bounds (authors: 0.5)"},
    )
    action_noise_std: float = field(
        default=0.0,
        metadata={
            "help": "std of Gaussian noise added to the actor's exploring action, as a fraction of the bound"
        },
    )
    buffer_size: int = field(
        default=100_000,
        metadata={"help": "replay buffer capacity in transitions (~670 mean rollouts; authors: 30000)"},
    )
    batch_size: int = field(default=256, metadata={"help": "minibatch size (authors: 32)"})
    updates_per_transition: float = field(
        default=1.0,
        metadata={
            "help": "gradient steps after each rollout per transition it collected (1 = standard DDPG's "
            "one update per env step, the ratio SB3 uses; ignored when buffer_epochs > 0)"
        },
    )
    buffer_epochs: float = field(
        default=0.0,
        metadata={
            "help": "if > 0: after each rollout, this many passes over the whole buffer in shuffled "
            "minibatches, one soft target update per pass (the authors' scheme: 10)"
        },
    )
    learning_starts: int = field(
        default=256, metadata={"help": "no gradient steps until the buffer holds this many transitions"}
    )
    n_step: int = field(
        default=1,
        metadata={
            "help": "n-step TD targets: sum of n discounted rewards within the rollout, then bootstrap "
            "(1 = standard DDPG; paper/authors: 1)"
        },
    )
    critic_layernorm: bool = field(
        default=False,
        metadata={
            "help": "LayerNorm (no affine) after each hidden layer of the critic, before the ReLU: keeps the "
            "critic stable under many gradient steps per transition (paper/authors: off)"
        },
    )
    normalize_obs: bool = field(
        default=False,
        metadata={"help": "normalise observations by running mean and std (paper/authors: off)"},
    )
    device: str = field(
        default="cpu", metadata={"help": "torch device: cpu or cuda (fvrs train: --device)", "cli": False}
    )

    def validate(self, section: str = "ddpg") -> None:
        """Raise a ConfigError naming the first field outside its range (one rule per numeric field)."""
        check_fields(
            self,
            section,
            {
                "gamma": DISCOUNT,
                "tau": DISCOUNT,
                "actor_hidden": LAYER_SIZES,
                "critic_hidden": LAYER_SIZES,
                "actor_lr": POSITIVE,
                "critic_lr": POSITIVE,
                "epsilon": FRACTION,
                "random_action_scale": FRACTION,
                "action_noise_std": NON_NEGATIVE,
                "buffer_size": at_least(1),
                "batch_size": at_least(1),
                "updates_per_transition": NON_NEGATIVE,
                "buffer_epochs": NON_NEGATIVE,
                "learning_starts": at_least(0),
                "n_step": at_least(1),
            },
        )

    @classmethod
    def authors(cls, **overrides: Any) -> DDPGConfig:
        """The authors' code's values (deep narrow nets, epsilon 0.8, 10 buffer passes per rollout)."""
        values: dict[str, Any] = dict(
            tau=0.1,
            actor_hidden=AUTHORS_ACTOR,
            critic_hidden=AUTHORS_CRITIC,
            actor_lr=0.01,
            critic_lr=3e-3,
            actor_optimizer="adadelta",
            actor_output="layernorm",
            epsilon=0.8,
            random_action_scale=0.5,
            buffer_size=30_000,
            batch_size=32,
            buffer_epochs=10.0,
            learning_starts=32,
        )
        values.update(overrides)
        return cls(**values)


class MLP(nn.Module):
    """Linear layers with ReLU between them (optionally LayerNorm before each ReLU), callable with its own
    or with other (e.g. detached) weights."""

    def __init__(self, sizes: tuple[int, ...] | list[int], layernorm: bool = False) -> None:
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(sizes[i], sizes[i + 1]) for i in range(len(sizes) - 1))
        self.layernorm = layernorm

    def flat_params(self) -> list[torch.Tensor]:
        return [p for layer in self.layers for p in (layer.weight, layer.bias)]

    def forward(self, x: torch.Tensor, params: list[torch.Tensor] | None = None) -> torch.Tensor:
        ps = params if params is not None else self.flat_params()
        n = len(ps) // 2
        for i in range(n):
            x = nn.functional.linear(x, ps[2 * i], ps[2 * i + 1])
            if i < n - 1:
                if self.layernorm:
                    x = nn.functional.layer_norm(x, x.shape[-1:], eps=LAYERNORM_EPS)
                x = torch.relu_(x)  # in place: linear's backward needs its input, not its output
        return x


def _relu_backward_(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """grad where the ReLU's output is > 0, else 0, in place: autograd's ReluBackward kernel, without
    the mask that grad * (out > 0) would allocate (~5x slower)."""
    return torch.ops.aten.threshold_backward.grad_input(grad, out, 0.0, grad_input=grad)


class _MLPPass:
    """An :class:`MLP`'s forward and hand-written backward pass on up to ``rows`` rows, in tensors
    allocated once.

    Why not autograd: it allocates every activation and gradient anew at each step (a fresh 256x256
    float tensor costs page faults, ~1 ms per DDPG step at 256x256) and its per-op bookkeeping is
    most of the step at 64x64. DDPG's graph never changes, so we write it out. The gradients are
    autograd's up to floating-point reassociation (tests/test_ddpg.py checks against autograd).
    """

    def __init__(self, mlp: MLP, rows: int) -> None:
        params = mlp.flat_params()
        self.weights, self.biases = params[0::2], params[1::2]
        for p in params:
            if p.requires_grad and p.grad is None:
                p.grad = torch.zeros_like(p)  # written in place by backward(), read by the optimiser
        self.outs = [p.new_empty(rows, p.shape[0]) for p in self.weights]  # layer outputs (after ReLU)
        self.grads = [p.new_empty(rows, p.shape[0]) for p in self.weights[:-1]]  # dLoss/d pre-ReLU
        self.x = self.outs[0]
        self.layernorm = mlp.layernorm
        # With LayerNorm: each hidden layer's linear output (LayerNorm's input) and its row statistics.
        self.pre = [p.new_empty(rows, p.shape[0]) for p in self.weights[:-1]] if mlp.layernorm else []
        self.stats: list[tuple[torch.Tensor, torch.Tensor]] = []

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The MLP on the rows of ``x`` (as :meth:`MLP.forward`), keeping the activations for backward."""
        n, last = len(x), len(self.weights) - 1
        self.x = x
        self.stats = []
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if i < last and self.layernorm:
                z = torch.addmm(b, x, w.t(), out=self.pre[i][:n])
                y, mean, rstd = torch.native_layer_norm(z, z.shape[-1:], None, None, LAYERNORM_EPS)
                self.stats.append((mean, rstd))
                x = torch.relu_(self.outs[i][:n].copy_(y))
                continue
            x = torch.addmm(b, x, w.t(), out=self.outs[i][:n])  # = nn.functional.linear(x, w, b)
            if i < last:
                torch.relu_(x)
        return x

    def backward(self, grad: torch.Tensor, weight_rows: int) -> torch.Tensor:
        """Backpropagate ``grad`` (dLoss/d output of the last forward's rows) to every layer.

        Writes the parameters' ``.grad`` from the first ``weight_rows`` rows only (the other rows
        pass through with the weights held fixed); returns dLoss/d the first layer's output (all
        rows), from which the caller takes the gradient w.r.t. the input it needs.
        """
        n = len(grad)
        inputs = [self.x, *(out[:n] for out in self.outs[:-1])]
        for i in reversed(range(len(self.weights))):
            w, b, h = self.weights[i], self.biases[i], inputs[i]
            torch.mm(grad[:weight_rows].t(), h[:weight_rows], out=w.grad)
            torch.sum(grad[:weight_rows], 0, out=b.grad)
            if i > 0:
                grad = _relu_backward_(torch.mm(grad, w, out=self.grads[i - 1][:n]), h)
                if self.layernorm:
                    mean, rstd = self.stats[i - 1]
                    z = self.pre[i - 1][:n]
                    grad = torch.ops.aten.native_layer_norm_backward(
                        grad, z, z.shape[-1:], mean, rstd, None, None, [True, False, False]
                    )[0]
        return grad


class Actor(nn.Module):
    """Deterministic policy s -> a in [-act_limit, act_limit]^act_dim."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], act_limit: float, output: str
    ) -> None:
        super().__init__()
        self.act_limit = act_limit
        self.output = output
        self.net = MLP([obs_dim, *hidden, act_dim])
        self.norm = nn.LayerNorm(act_dim) if output == "layernorm" else None

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.norm is not None:
            # The authors' actor: LayerNorm outputs of ~+-1 clipped to the bound, i.e. mostly saturated.
            return self.norm(self.net(obs)).clamp(-self.act_limit, self.act_limit)
        return torch.tanh(self.net(obs)) * self.act_limit


class Critic(nn.Module):
    """Action value (s, a) -> Q; ``params`` evaluates it with other weights (the actor's loss uses detached ones)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], layernorm: bool = False) -> None:
        super().__init__()
        self.net = MLP([obs_dim + act_dim, *hidden, 1], layernorm=layernorm)

    def forward(
        self, obs: torch.Tensor, act: torch.Tensor, params: list[torch.Tensor] | None = None
    ) -> torch.Tensor:
        return self.net(torch.cat([obs, act], dim=-1), params).squeeze(-1)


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
    ) -> None:
        self.config = c = config or DDPGConfig()
        self.obs_dim, self.act_dim, self.act_limit = obs_dim, act_dim, float(act_limit)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.device = torch.device(c.device)
        self.actor = Actor(obs_dim, act_dim, tuple(c.actor_hidden), self.act_limit, c.actor_output).to(
            self.device
        )
        self.critic = Critic(obs_dim, act_dim, tuple(c.critic_hidden), c.critic_layernorm).to(self.device)
        self.actor_target = Actor(obs_dim, act_dim, tuple(c.actor_hidden), self.act_limit, c.actor_output).to(
            self.device
        )
        self.critic_target = Critic(obs_dim, act_dim, tuple(c.critic_hidden), c.critic_layernorm).to(
            self.device
        )
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for p in (*self.actor_target.parameters(), *self.critic_target.parameters()):
            p.requires_grad_(False)
        fused = self.device.type in ("cpu", "cuda")
        if c.actor_optimizer == "adadelta":
            self.optimizers: list[torch.optim.Optimizer] = [
                torch.optim.Adadelta(self.actor.parameters(), lr=c.actor_lr),
                torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr, fused=fused),
            ]
        else:
            # One fused Adam over both nets (two learning rates): one optimiser call per gradient step.
            groups = [
                {"params": list(self.actor.parameters()), "lr": c.actor_lr},
                {"params": list(self.critic.parameters()), "lr": c.critic_lr},
            ]
            self.optimizers = [torch.optim.Adam(groups, fused=fused)]
        self.buffer = ReplayBuffer(c.buffer_size, obs_dim, act_dim, path=buffer_path)
        self.normalizer = RunningNormalizer(obs_dim) if c.normalize_obs else None
        self._obs_mean = torch.zeros(obs_dim, device=self.device)
        self._obs_inv_std = torch.ones(obs_dim, device=self.device)
        self._online = [*self.actor.parameters(), *self.critic.parameters()]
        self._target = [*self.actor_target.parameters(), *self.critic_target.parameters()]
        self.gradient_steps = 0
        self._np_actor: list[tuple[np.ndarray, np.ndarray]] | None = None
        # The hand-written update (tanh actor) works in tensors allocated here once; the authors'
        # LayerNorm actor goes through autograd.
        self._work = _UpdateBuffers(self) if c.actor_output == "tanh" else None

    # -- acting -------------------------------------------------------------
    def _norm(self, obs: torch.Tensor) -> torch.Tensor:
        if self.normalizer is None:
            return obs
        return ((obs - self._obs_mean) * self._obs_inv_std).clamp(-10.0, 10.0)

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
        if self._np_actor is None:
            ws = [p.detach().cpu().numpy().copy() for p in self.actor.net.flat_params()]
            self._np_actor = [(ws[i].T.copy(), ws[i + 1]) for i in range(0, len(ws), 2)]
            self._np_norm = (self._obs_mean.cpu().numpy(), self._obs_inv_std.cpu().numpy())
        x = obs
        if self.normalizer is not None:
            mean, inv_std = self._np_norm
            x = np.clip((x - mean) * inv_std, -10.0, 10.0)
        last = len(self._np_actor) - 1
        for i, (w, b) in enumerate(self._np_actor):
            x = x @ w + b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return (np.tanh(x) * self.act_limit).astype(np.float32)

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """The exploring action: uniform random with probability epsilon, else the actor's (plus noise)."""
        c = self.config
        if self.rng.random() < c.epsilon:
            bound = c.random_action_scale * self.act_limit
            return self.rng.uniform(-bound, bound, size=self.act_dim).astype(np.float32)
        a = self.act(obs)
        if c.action_noise_std > 0:
            a = a + self.rng.normal(0.0, c.action_noise_std * self.act_limit, size=self.act_dim)
        return np.clip(a, -self.act_limit, self.act_limit).astype(np.float32)

    # -- learning -----------------------------------------------------------
    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store a finished rollout's transitions (arrays ``obs``, ``actions``, ``rewards``, ``next_obs``, ``terminated``)."""
        returns, next_obs, discount = n_step_targets(
            rollout["rewards"], rollout["next_obs"], rollout["terminated"], self.config.gamma, self.config.n_step
        )
        self.buffer.add(rollout["obs"], rollout["actions"], returns, next_obs, discount)
        if self.normalizer is not None:
            self.normalizer.update(rollout["obs"])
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
        self._np_actor = None
        if len(self.buffer) < max(c.learning_starts, 1):
            return {}
        critic_losses, actor_losses = [], []
        step = self._gradient_step if self._work is not None else self._gradient_step_autograd
        if c.buffer_epochs > 0:
            passes_f = c.buffer_epochs
            passes = max(1, math.floor(passes_f))
            for _ in range(passes):
                perm = self.rng.permutation(len(self.buffer))
                for start in range(0, len(perm), c.batch_size):
                    cl, al = step(perm[start : start + c.batch_size], soft_update=False)
                    critic_losses.append(cl)
                    actor_losses.append(al)
                self._soft_update()
        else:
            n = int(round(c.updates_per_transition * new_transitions))
            if n <= 0:
                return {}
            # One call for all indices: cheaper than drawing per step.
            all_idx = self.rng.integers(0, len(self.buffer), size=(n, c.batch_size))
            for idx in all_idx:
                cl, al = step(idx, soft_update=True)
                critic_losses.append(cl)
                actor_losses.append(al)
        return {
            "critic_loss": float(torch.stack(critic_losses).mean()),
            "actor_loss": float(torch.stack(actor_losses).mean()),
        }

    @torch.no_grad()
    def _gradient_step(self, idx: np.ndarray, soft_update: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """One DDPG step with a hand-written backward pass: the maths of :meth:`_gradient_step_autograd`."""
        w, o = self._work, self.obs_dim
        assert w is not None
        n = len(idx)
        rows = self.buffer.sample_into(torch.from_numpy(idx), w.rows[:n]).to(self.device, non_blocking=True)
        obs, act, rew, next_obs, discount = self.buffer.split(rows)

        # TD target of the target networks.
        x_next = w.x_next[:n]  # [s' | actor_target(s')]
        x_next[:, :o] = self._norm(next_obs)
        x_next[:, o:] = torch.tanh(w.actor_target.forward(x_next[:, :o])) * self.act_limit
        q_next = w.critic_target.forward(x_next).squeeze(-1)
        target = rew + discount * q_next

        # One critic pass over 2n rows with the same weights: [s | a] for the critic's TD loss, then
        # [s | actor(s)] for the actor's loss -Q.
        x = w.x[: 2 * n]
        x[:n, :o] = self._norm(obs)
        x[n:, :o] = x[:n, :o]
        x[:n, o:] = act
        pi = torch.tanh(w.actor.forward(x[n:, :o]))
        x[n:, o:] = pi * self.act_limit
        q = w.critic.forward(x).squeeze(-1)
        critic_loss = (q[:n] - target).square().mean()
        actor_loss = -q[n:].mean()

        # Backward. dLoss/dq: 2 (q - target) / n for the TD rows (MSE), -1 / n for the actor's rows.
        dq = w.dq[: 2 * n]
        torch.mul(q[:n] - target, 2.0 / n, out=dq[:n])
        dq[n:] = -1.0 / n
        # The critic's weight gradients come from the TD rows only: the actor ascends Q through fixed
        # critic weights, from before this step's critic update (as in _gradient_step_autograd).
        g = w.critic.backward(dq.unsqueeze(1), weight_rows=n)
        # The actor's rows: dLoss/da through the critic's first layer, then through a = limit * tanh(z).
        d_act = g[n:] @ w.critic.weights[0][:, o:]
        w.actor.backward(d_act * self.act_limit * (1.0 - pi * pi), weight_rows=n)
        for opt in self.optimizers:
            opt.step()
        if soft_update:
            self._soft_update()
        self.gradient_steps += 1
        return critic_loss, actor_loss

    def _gradient_step_autograd(
        self, idx: np.ndarray, soft_update: bool
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One DDPG step through autograd (any actor output; the reference for :meth:`_gradient_step`)."""
        rows = torch.from_numpy(self.buffer.sample_rows(idx)).to(self.device, non_blocking=True)
        obs, act, rew, next_obs, discount = self.buffer.split(rows)
        obs, next_obs = self._norm(obs), self._norm(next_obs)
        with torch.no_grad():
            q_next = self.critic_target(next_obs, self.actor_target(next_obs))
            target = rew + discount * q_next
        critic_loss = nn.functional.mse_loss(self.critic(obs, act), target)
        # The actor ascends Q through detached critic weights, so one backward pass gives the critic's
        # gradient from its TD loss and the actor's from -Q alone (the critic's weight gradients for the
        # actor's loss are never computed). The actor thus uses the critic from before this step's
        # critic update: the simultaneous variant of DDPG's update.
        frozen = [p.detach() for p in self.critic.net.flat_params()]
        actor_loss = -self.critic(obs, self.actor(obs), frozen).mean()
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=True)
        (critic_loss + actor_loss).backward()
        for opt in self.optimizers:
            opt.step()
        if soft_update:
            self._soft_update()
        self.gradient_steps += 1
        return critic_loss.detach(), actor_loss.detach()

    @torch.no_grad()
    def _soft_update(self) -> None:
        torch._foreach_lerp_(self._target, self._online, self.config.tau)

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
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.actor.load_state_dict(st["actor"])
        self.critic.load_state_dict(st["critic"])
        self.actor_target.load_state_dict(st["actor_target"])
        self.critic_target.load_state_dict(st["critic_target"])
        for opt, opt_state in zip(self.optimizers, st["optimizers"], strict=True):
            opt.load_state_dict(opt_state)
        self.buffer.load_state(st["buffer"])
        if self.normalizer is not None and st.get("normalizer") is not None:
            self.normalizer.load_state(st["normalizer"])
            self._sync_normalizer()
        self.rng.bit_generator.state = st["rng"]
        self.gradient_steps = int(st["gradient_steps"])
        self._np_actor = None


class _UpdateBuffers:
    """Everything :meth:`DDPG._gradient_step` writes, allocated once for minibatches of up to batch_size."""

    def __init__(self, agent: DDPG) -> None:
        b, width = agent.config.batch_size, agent.buffer.width
        self.rows = torch.empty(b, width)  # the sampled minibatch (CPU, where the replay buffer is)
        self.x_next = torch.empty(b, agent.obs_dim + agent.act_dim, device=agent.device)
        self.x = torch.empty(2 * b, agent.obs_dim + agent.act_dim, device=agent.device)
        self.dq = torch.empty(2 * b, device=agent.device)
        self.actor = _MLPPass(agent.actor.net, b)
        self.critic = _MLPPass(agent.critic.net, 2 * b)
        self.actor_target = _MLPPass(agent.actor_target.net, b)
        self.critic_target = _MLPPass(agent.critic_target.net, b)
