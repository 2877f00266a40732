"""DDPG (Lillicrap et al. 2015) with the paper's training scheme as defaults.

The agent explores epsilon-greedily (paper Sec. 5.2: epsilon = 0.2; a uniformly
random action with probability epsilon, else the actor's action, optionally with
Gaussian noise), stores every transition in a preallocated replay buffer, and after
every rollout takes a configurable number of gradient steps: critic towards the
one-step TD target of the target networks, actor up the critic's gradient, soft
target updates with rate tau.

``DDPGConfig()`` is standard DDPG with the paper's values (and our documented choices where the
paper gives none): one actor-critic, 2 x 64 networks. ``DDPGConfig.paper()`` is fvrs's default
learner, the one the learner study (``docs/results/learner-study.md``) found to make the paper's
claim hold: three heads with bootstrap masks (:mod:`learning.heads`), a LayerNorm critic and the
actor's pre-activation penalty. ``DDPGConfig.authors()`` holds the values of the authors' code.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import torch
from torch import nn

from learning.buffers import ReplayBuffer, RunningNormalizer
from learning.novelty import VisitCounts
from learning.validation import (
    DISCOUNT,
    FRACTION,
    LAYER_SIZES,
    NON_NEGATIVE,
    POSITIVE,
    at_least,
    check_fields,
    field_label,
)
from sim.errors import ConfigError
from sim.panda_layout import PANDA_TASKS

logger = logging.getLogger(__name__)

# Off for the sphere tasks (the paper's study ran without them), on for the Panda tasks: their
# observation mixes joint angles (rad) with positions at 1/4 of the sphere scene's scale, and
# their action bound is 0.025 m (without them FV-RS agents did not learn the straight push).
ARM_SCALE_SETTINGS = ("normalize_obs", "scale_critic_action")

AUTHORS_CRITIC = (100, 100, 100, 100, 100, 100, 50, 20, 10)
AUTHORS_ACTOR = (100, 100, 100, 100, 100, 100, 100, 100, 100, 50, 30, 20, 10)
LAYERNORM_EPS = 1e-5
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
    preact_penalty: float = field(
        default=0.0,
        metadata={
            "help": "weight of mean(z^2), z the tanh actor's pre-activation, in the actor's loss: keeps the "
            "tanh out of saturation, where the actor's gradient vanishes and its action can no longer change "
            "(SAC's code: 1e-3); 0: off"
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
    param_noise: float = field(
        default=0.0,
        metadata={
            "help": "parameter-space noise (Plappert et al. 2018): each rollout's non-random actions come from "
            "the actor with Gaussian noise on every weight, drawn once per rollout and scaled so that its "
            "actions differ from the actor's by this RMS fraction of the bound on replayed states; the "
            "rollout then follows one consistent perturbed policy (0 = off; paper/authors: off)"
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
    prioritized_alpha: float = field(
        default=0.0,
        metadata={
            "help": "prioritised replay (Schaul et al. 2016): minibatches drawn with probability "
            "proportional to |TD error|^alpha, new transitions at the largest priority so far (Schaul: 0.6; "
            "0 = uniform sampling, standard DDPG; paper/authors: uniform)"
        },
    )
    prioritized_beta: float = field(
        default=0.4,
        metadata={
            "help": "prioritised replay's importance-sampling exponent: the critic's squared TD errors are "
            "weighted by (min P / P(i))^beta (Schaul: 0.4 annealed to 1; here fixed)"
        },
    )
    heads: int = field(
        default=1,
        metadata={
            "help": "actor-critic heads sharing one replay buffer (bootstrapped DDPG, after Osband et al. "
            "2016): each rollout explores epsilon-greedily with respect to one head drawn at random, every "
            "head trains on all rollouts, tests use the head whose critic values its own action at the start "
            "state highest; costs heads x the updates (1 = standard DDPG; paper/authors: 1)"
        },
    )
    bootstrap_p: float = field(
        default=1.0,
        metadata={
            "help": "with heads > 1: each head trains on each stored transition with this probability, its "
            "own random mask fixed when the transition is stored (bootstrapped DQN's masks, which keep the "
            "heads diverse; 1 = every head trains on every transition)"
        },
    )
    ucb: float = field(
        default=0.0,
        metadata={
            "help": "with heads > 1: optimistic exploration (after SUNRISE, Lee et al. 2021): a rollout's "
            "non-random action is the one of the heads' actors' actions with the highest mean + ucb x "
            "standard deviation of the heads' critics, rather than the exploring head's own (0 = off)"
        },
    )
    actor_ucb: float = field(
        default=0.0,
        metadata={
            "help": "with heads > 1: an optimistic actor (after OAC, Ciosek et al. 2019, and SUNRISE): each "
            "head's actor ascends the mean + actor_ucb x standard deviation of all heads' critics at its "
            "action rather than its own critic's value, so the actors go where the heads disagree; costs "
            "the autograd update and K critic passes per actor step (0 = off)"
        },
    )
    prior_scale: float = field(
        default=0.0,
        metadata={
            "help": "randomized prior functions (Osband et al. 2018): each critic is its trained network plus "
            "prior_scale x a fixed randomly initialised one, so that heads disagree, and explore apart, "
            "where there is no data; costs the autograd update (0 = off)"
        },
    )
    self_imitation: float = field(
        default=0.0,
        metadata={
            "help": "self-imitation (after Oh et al. 2018's SIL): each gradient step adds a second minibatch "
            "of stored transitions whose observed discounted return R beat the critic (drawn in proportion "
            "to R - Q(s, a)), with this weight x mean((R - Q)+^2) in the critic's loss and x the squared "
            "distance of the actor's action from the stored one where R > Q(s, actor(s)) in the actor's, so "
            "that the few rollouts that reached far are learnt from; costs the autograd update (0 = off)"
        },
    )
    goal_replay: float = field(
        default=0.0,
        metadata={
            "help": "this fraction of every minibatch is drawn from the stored transitions of training "
            "rollouts that reached the goal region (sparse reward at some step), once there are any, so "
            "that an agent learns more from its few goal visits (0 = off: uniform minibatches)"
        },
    )
    reset_every: int = field(
        default=0,
        metadata={
            "help": "resets (after Nikishin et al. 2022; with heads > 1, one head at a time as Kim et al. "
            "2023's reset ensembles): every this many rollouts the actor-critic gets fresh initial weights "
            "and optimiser state and takes reset_updates gradient steps on the kept buffer; with heads, one "
            "head in turn, never the tested one, so that the heads keep re-learning the data afresh "
            "(0 = off)"
        },
    )
    reset_updates: int = field(
        default=10_000,
        metadata={
            "help": "with reset_every > 0: the gradient steps a reset actor-critic takes at once (on push "
            "paper a fresh head re-learns the first push from a 45,000-row buffer in about 12,000)"
        },
    )
    reset_shrink: float = field(
        default=0.0,
        metadata={
            "help": "with reset_every > 0: shrink and perturb (Ash and Adams 2020) instead of a full reset: "
            "the new weights are reset_shrink x the old plus (1 - reset_shrink) x fresh initial ones "
            "(0 = a full reset)"
        },
    )
    novelty: float = field(
        default=0.0,
        metadata={
            "help": "with heads > 1: count-based exploration (after Tang et al. 2017 and Badia et al. 2020): "
            "the last novelty_heads heads train on the reward plus novelty / sqrt(n), n the stored "
            "transitions whose next state lies in the same novelty_cell grid cell, so that they go where "
            "the buffer has few states; they only explore, the tests use the other heads (0 = off)"
        },
    )
    novelty_heads: int = field(
        default=1,
        metadata={"help": "with novelty > 0: how many heads (the last ones) train on the novelty bonus"},
    )
    novelty_of: Literal["object", "positions", "state"] = field(
        default="object",
        metadata={
            "help": "with novelty > 0: the coordinates novelty counts cells of: the object's position (where "
            "every task's goal lies, as the Go-Explore and count-based manipulation work do), the end "
            "effector's and the object's positions (so that new places of the finger round an unmoved "
            "object count too), or the whole observation"
        },
    )
    novelty_cell: float = field(
        default=0.1,
        metadata={
            "help": "with novelty > 0: side of the grid cells over the observation that novelty counts "
            "visits in (0.1: the goal region's radius on the sphere tasks)"
        },
    )
    novelty_updates_per_transition: float | None = field(
        default=None,
        metadata={
            "help": "with novelty > 0: the novelty heads' gradient steps per collected transition, so that "
            "they can learn more slowly than the heads they explore for (default: updates_per_transition)"
        },
    )
    novelty_handoff: int = field(
        default=0,
        metadata={
            "help": "with novelty > 0: return, then explore (Go-Explore's order, Ecoffet et al. 2021, with the "
            "tested head as the return policy, as jump-start RL's guide, Uchendu et al. 2023): a novelty "
            "head's rollout first follows the tested head's epsilon-greedy actions for a uniform random "
            "0..novelty_handoff steps, so that the novelty head explores from where the trained policy "
            "gets rather than from the start (0 = off)"
        },
    )
    critic_layernorm: bool = field(
        default=False,
        metadata={
            "help": "LayerNorm (no affine) after each hidden layer of the critic, before the ReLU: keeps the "
            "critic stable under many gradient steps per transition (paper/authors: off)"
        },
    )
    scale_critic_action: bool | None = field(
        default=None,
        metadata={
            "help": "feed the critic actions divided by the action bound (in [-1, 1], as SB3 does) instead "
            "of in metres (+-0.1), so that its action inputs have the scale of its state inputs (default: "
            "the task's: off for the sphere tasks, as the paper/authors; on for the Panda tasks)"
        },
    )
    normalize_obs: bool | None = field(
        default=None,
        metadata={
            "help": "normalise observations by running mean and std (default: the task's: off for the sphere "
            "tasks, as the paper/authors; on for the Panda tasks, whose observation mixes joint angles in "
            "rad with positions at 1/4 scale)"
        },
    )
    twin_critics: bool = field(
        default=False,
        metadata={
            "help": "TD3's clipped double Q: two critics, TD targets from the smaller target value "
            "(Fujimoto et al. 2018; paper/authors: one critic)"
        },
    )
    target_noise: float = field(
        default=0.0,
        metadata={
            "help": "TD3's target policy smoothing: std of Gaussian noise on the target actor's action, as a "
            "fraction of the bound, clipped to +-2.5 std (TD3: 0.2; paper/authors: 0)"
        },
    )
    policy_delay: int = field(
        default=1,
        metadata={
            "help": "one actor step and target update per this many critic steps (TD3: 2; paper/authors: 1)"
        },
    )
    device: str = field(
        default="cpu", metadata={"help": "torch device: cpu or cuda (fvrs train: --device)", "cli": False}
    )

    def for_task(self, task: str | None) -> DDPGConfig:
        """This config with the settings left to the task (``None``) set to ``task``'s
        (:data:`ARM_SCALE_SETTINGS` on for the Panda tasks, off otherwise and without a task)."""
        arm = task in PANDA_TASKS
        unset: dict[str, Any] = {k: arm for k in ARM_SCALE_SETTINGS if getattr(self, k) is None}
        return dataclasses.replace(self, **unset) if unset else self

    @property
    def td3(self) -> bool:
        """Whether any of TD3's three changes is on (they take the sequential autograd update)."""
        return self.twin_critics or self.target_noise > 0 or self.policy_delay > 1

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
                "param_noise": NON_NEGATIVE,
                "preact_penalty": NON_NEGATIVE,
                "buffer_size": at_least(1),
                "batch_size": at_least(1),
                "updates_per_transition": NON_NEGATIVE,
                "buffer_epochs": NON_NEGATIVE,
                "learning_starts": at_least(0),
                "n_step": at_least(1),
                "prioritized_alpha": NON_NEGATIVE,
                "prioritized_beta": FRACTION,
                "heads": at_least(1),
                "bootstrap_p": DISCOUNT,
                "ucb": NON_NEGATIVE,
                "actor_ucb": NON_NEGATIVE,
                "prior_scale": NON_NEGATIVE,
                "self_imitation": NON_NEGATIVE,
                "goal_replay": FRACTION,
                "reset_every": at_least(0),
                "reset_updates": at_least(0),
                "reset_shrink": FRACTION,
                "novelty": NON_NEGATIVE,
                "novelty_heads": at_least(1),
                "novelty_cell": POSITIVE,
                "novelty_updates_per_transition": dataclasses.replace(NON_NEGATIVE, optional=True),
                "novelty_handoff": at_least(0),
                "target_noise": NON_NEGATIVE,
                "policy_delay": at_least(1),
            },
        )
        if self.preact_penalty > 0 and self.actor_output != "tanh":
            raise ConfigError(
                f"{field_label(type(self), section, 'preact_penalty')}: needs actor_output tanh, "
                f"not {self.actor_output!r}"
            )
        if self.param_noise > 0 and self.actor_output != "tanh":
            raise ConfigError(
                f"{field_label(type(self), section, 'param_noise')}: needs actor_output tanh, "
                f"not {self.actor_output!r}"
            )
        if self.bootstrap_p < 1 and self.heads == 1:
            raise ConfigError(
                f"{field_label(type(self), section, 'bootstrap_p')}: masks are per head; "
                f"bootstrap_p {self.bootstrap_p} needs heads > 1"
            )
        if self.ucb > 0 and self.heads == 1:
            raise ConfigError(
                f"{field_label(type(self), section, 'ucb')}: optimism is over the heads' critics; "
                f"ucb {self.ucb} needs heads > 1"
            )
        if self.actor_ucb > 0 and self.heads == 1:
            raise ConfigError(
                f"{field_label(type(self), section, 'actor_ucb')}: optimism is over the heads' critics; "
                f"actor_ucb {self.actor_ucb} needs heads > 1"
            )
        if self.self_imitation > 0 and (self.buffer_epochs > 0 or self.prioritized_alpha > 0 or self.td3):
            raise ConfigError(
                f"{field_label(type(self), section, 'self_imitation')}: works with uniform minibatches "
                f"of DDPG's update; set buffer_epochs, prioritized_alpha and TD3's options off"
            )
        if self.goal_replay > 0 and (self.buffer_epochs > 0 or self.prioritized_alpha > 0):
            raise ConfigError(
                f"{field_label(type(self), section, 'goal_replay')}: mixes goal rows into uniform "
                f"minibatches; set buffer_epochs and prioritized_alpha to 0"
            )
        if self.reset_every > 0 and self.buffer_epochs > 0:
            raise ConfigError(
                f"{field_label(type(self), section, 'reset_every')}: a reset's gradient steps are minibatch "
                f"steps; set buffer_epochs 0"
            )
        if self.novelty > 0 and self.novelty_heads >= self.heads:
            raise ConfigError(
                f"{field_label(type(self), section, 'novelty')}: the novelty heads only explore and the "
                f"tests need another head; novelty_heads {self.novelty_heads} needs heads > "
                f"{self.novelty_heads}, got {self.heads}"
            )
        for name in ("novelty_updates_per_transition", "novelty_handoff"):
            if getattr(self, name) not in (None, 0) and self.novelty == 0:
                raise ConfigError(
                    f"{field_label(type(self), section, name)}: sets the novelty heads; "
                    f"{name} {getattr(self, name)} needs novelty > 0"
                )
        if self.prioritized_alpha > 0 and self.buffer_epochs > 0:
            raise ConfigError(
                f"{field_label(type(self), section, 'prioritized_alpha')}: prioritised replay draws "
                f"minibatches, buffer_epochs passes over the whole buffer; set one of them to 0"
            )

    @classmethod
    def paper(cls, **overrides: Any) -> DDPGConfig:
        """fvrs's default learner (``--preset paper``): the paper's protocol values with the learner
        study's choices: 3 heads on one buffer, each training on half the transitions (bootstrap
        masks) with two gradient steps per collected transition, a LayerNorm critic and a
        pre-activation penalty of 1e-3 on the actor."""
        values: dict[str, Any] = dict(
            heads=3, bootstrap_p=0.5, updates_per_transition=2.0, critic_layernorm=True, preact_penalty=1e-3
        )
        values.update(overrides)
        return cls(**values)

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
        linears = [cast(nn.Linear, layer) for layer in self.layers]
        return [p for layer in linears for p in (layer.weight, layer.bias)]

    def frozen_params(self) -> list[torch.Tensor]:
        """The weights detached: the net as a function whose gradients reach only its input."""
        return [p.detach() for p in self.flat_params()]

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


def _flatten_(params: list[nn.Parameter]) -> torch.Tensor:
    """Move ``params`` into one new flat tensor, each parameter becoming a view of it (values kept),
    and return it.

    Why: an optimiser step or a soft target update on one tensor is one kernel call, not one per
    parameter; the parameters stay the same Python objects (modules and optimisers hold them).
    """
    flat = params[0].new_empty(sum(p.numel() for p in params))
    offset = 0
    for p in params:
        view = flat[offset : offset + p.numel()].view_as(p)
        view.copy_(p.detach())
        p.data = view
        offset += p.numel()
    return flat


def _flat_grads_(params: list[nn.Parameter]) -> torch.Tensor:
    """Give each of ``params`` a zero ``.grad`` that is a view of one new flat tensor, and return it."""
    flat = params[0].new_zeros(sum(p.numel() for p in params))
    offset = 0
    for p in params:
        p.grad = flat[offset : offset + p.numel()].view_as(p)
        offset += p.numel()
    return flat


# A stretch of the flat tensors as torch._fused_adam_ takes it: params, grads, exp_avgs, exp_avg_sqs, steps.
_Span = tuple[
    list[torch.Tensor], list[torch.Tensor], list[torch.Tensor], list[torch.Tensor], list[torch.Tensor]
]


class _FlatAdam:
    """Steps a fused :class:`torch.optim.Adam` whose parameters are consecutive views of one flat
    tensor (see :func:`_flatten_`) with one ``torch._fused_adam_`` call per parameter group, or one in
    all when the groups' hyper-parameters agree: the kernel ``Adam.step()`` runs, on flat tensors.

    Why: ``Adam.step()`` spends ~0.3 ms of Python per call (grouping and checking a dozen small
    tensors) around a ~20 us kernel, a sixth of a 64x64 DDPG gradient step. The optimiser keeps its
    per-parameter state, as views of the flat moments, so its ``state_dict`` is torch's usual one
    (checkpoints of either layout load into the other) and ``opt.step()`` (the autograd path) works
    on the same numbers. Call :meth:`adopt_state` after ``opt.load_state_dict``. Where the kernel does
    not apply (Adam not fused, e.g. on MPS), :meth:`step` is ``opt.step()``.
    """

    def __init__(self, opt: torch.optim.Adam, flat: torch.Tensor, grad: torch.Tensor) -> None:
        self.opt = opt
        self._kernel = getattr(torch, "_fused_adam_", None)
        groups = opt.param_groups
        self.fast = self._kernel is not None and all(
            g["fused"]
            and not (g["amsgrad"] or g["differentiable"] or g["capturable"])
            and not g.get("decoupled_weight_decay", False)
            for g in groups
        )
        self._params = [p for g in groups for p in g["params"]]
        self._offsets: list[int] = []
        self._exp_avg, self._exp_avg_sq = torch.zeros_like(flat), torch.zeros_like(flat)
        self._steps = torch.zeros(len(self._params), dtype=torch.float32, device=flat.device)
        self._one = self._steps.new_tensor(1.0)  # a tensor: adding a Python 1 costs a conversion

        def span(start: int, end: int, k: int) -> _Span:
            m, v = self._exp_avg, self._exp_avg_sq
            return [flat[start:end]], [grad[start:end]], [m[start:end]], [v[start:end]], [self._steps[k]]

        self._spans: list[_Span] = []
        bounds = []
        for g in groups:
            k, start = len(self._offsets), self._offset(g["params"][0], flat)
            end = start
            for p in g["params"]:
                if self._offset(p, flat) != end:
                    raise ValueError(
                        "_FlatAdam: the optimiser's parameters must tile the flat tensor in order"
                    )
                self._offsets.append(end)
                end += p.numel()
            self._spans.append(span(start, end, k))
            bounds.append((start, end))
        # All groups as one stretch, for when their hyper-parameters agree (their steps always do).
        adjacent = all(a[1] == b[0] for a, b in zip(bounds, bounds[1:], strict=False))
        self._all = span(bounds[0][0], bounds[-1][1], 0) if adjacent else None
        self.adopt_state()

    @staticmethod
    def _offset(p: torch.Tensor, flat: torch.Tensor) -> int:
        if p.untyped_storage().data_ptr() != flat.untyped_storage().data_ptr():
            return -1
        return int(p.storage_offset() - flat.storage_offset())

    def adopt_state(self) -> None:
        """Move the optimiser's per-parameter state (e.g. just loaded) into the flat moments and make it
        views of them again; a parameter without state starts from zeros, as ``Adam`` would."""
        if not self.fast:
            return
        for k, (p, start) in enumerate(zip(self._params, self._offsets, strict=True)):
            m = self._exp_avg[start : start + p.numel()].view_as(p)
            v = self._exp_avg_sq[start : start + p.numel()].view_as(p)
            st = self.opt.state.get(p) or {}
            if "exp_avg" in st:
                m.copy_(st["exp_avg"])
                v.copy_(st["exp_avg_sq"])
                self._steps[k].fill_(st["step"])
            else:
                m.zero_()
                v.zero_()
                self._steps[k].zero_()
            self.opt.state[p] = {"step": self._steps[k], "exp_avg": m, "exp_avg_sq": v}

    def step(self) -> None:
        """One Adam step of every parameter from its ``.grad`` (the flat gradient tensor)."""
        if not self.fast:
            self.opt.step()
            return
        self._steps.add_(self._one)
        hyper = [
            (g["lr"], g["betas"], g["eps"], g["weight_decay"], g["maximize"]) for g in self.opt.param_groups
        ]
        runs = zip(self._spans, hyper)
        if self._all is not None and hyper.count(hyper[0]) == len(hyper):
            runs = zip([self._all], hyper)
        for (params, grads, exp_avgs, exp_avg_sqs, steps), (lr, (beta1, beta2), eps, decay, maximize) in runs:
            self._kernel(  # type: ignore[misc]
                params,
                grads,
                exp_avgs,
                exp_avg_sqs,
                [],
                steps,
                lr=lr,
                beta1=beta1,
                beta2=beta2,
                weight_decay=decay,
                eps=eps,
                amsgrad=False,
                maximize=maximize,
                grad_scale=None,
                found_inf=None,
            )


class _MLPPass:
    """An :class:`MLP`'s forward and hand-written backward pass on up to ``rows`` rows, in tensors
    allocated once; :meth:`bind` fixes the input and output-gradient tensors of a minibatch size.

    Why not autograd: it allocates every activation and gradient anew at each step (a fresh 256x256
    float tensor costs page faults, ~1 ms per DDPG step at 256x256) and its per-op bookkeeping is
    most of the step at 64x64. DDPG's graph never changes, so we write it out. The gradients are
    autograd's up to floating-point reassociation (tests/test_ddpg.py checks against autograd).
    The parameters' ``.grad`` (written in place) must exist unless the pass is forward only. With
    ``like``, the pass works in that pass's tensors (for a target network, whose pass is over before
    its online twin's begins).
    """

    def __init__(self, mlp: MLP, rows: int, like: _MLPPass | None = None) -> None:
        params = mlp.flat_params()
        self.weights, self.biases = params[0::2], params[1::2]
        self.layernorm = mlp.layernorm
        # Constants as tensors of the parameters' dtype: a Python float costs a conversion per op.
        self.eps = self.weights[0].new_tensor(LAYERNORM_EPS)
        self.outs: list[torch.Tensor]  # layer outputs (after ReLU)
        self.grads: list[torch.Tensor]  # dLoss/d each hidden layer's linear output
        self.normed: list[torch.Tensor]
        self.row_stats: list[torch.Tensor]
        self.row_mean: list[torch.Tensor]
        self.scratch: list[torch.Tensor]
        if like is not None:
            self.outs, self.grads, self.normed = like.outs, like.grads, like.normed
            self.row_stats, self.row_mean, self.scratch = like.row_stats, like.row_mean, like.scratch
            return
        self.outs = [w.new_empty(rows, w.shape[0]) for w in self.weights]
        self.grads = [w.new_empty(rows, w.shape[0]) for w in self.weights[:-1]]
        hidden = self.weights[:-1] if mlp.layernorm else []
        # LayerNorm from matrix products (row means) and in-place ops into these tensors: nothing is
        # allocated or copied per step, and over a whole step it is as fast as native_layer_norm and
        # its backward or faster. Per hidden layer: the linear output, normalised in place (kept for
        # the backward pass), and row statistics; one scratch per width.
        self.normed = [w.new_empty(rows, w.shape[0]) for w in hidden]
        self.row_stats = [w.new_empty(rows, 3) for w in hidden]  # mean, 1/std, a second mean
        self.row_mean = [w.new_full((w.shape[0], 1), 1.0 / w.shape[0]) for w in hidden]
        scratch = {w.shape[0]: w.new_empty(rows, w.shape[0]) for w in hidden}
        self.scratch = [scratch[w.shape[0]] for w in hidden]

    def bind(self, x: torch.Tensor, grad_out: torch.Tensor | None = None, weight_rows: int = 0) -> _BoundPass:
        """The pass on input ``x`` (all its rows); ``grad_out``: where the caller writes dLoss/d output
        before :meth:`_BoundPass.backward`, which takes the weight gradients from the first
        ``weight_rows`` rows (``None``: forward only)."""
        return _BoundPass(self, x, grad_out, weight_rows)


class _BoundPass:
    """An :class:`_MLPPass` on fixed tensors, every view it uses taken once: slicing the buffers at
    each step was ~70 small ops per DDPG step."""

    def __init__(
        self, net: _MLPPass, x: torch.Tensor, grad_out: torch.Tensor | None, weight_rows: int
    ) -> None:
        n, r, last = len(x), weight_rows, len(net.weights) - 1
        outs = [o[:n] for o in net.outs]
        inputs = [x, *outs[:-1]]
        self.out = outs[-1]
        self.layernorm = net.layernorm
        self._eps = net.eps
        self._forward = [
            (b, w.t(), h, out) for w, b, h, out in zip(net.weights, net.biases, inputs, outs, strict=True)
        ]
        self._norm = [
            (y[:n], s[:n], st[:n, 0:1], st[:n, 1:2], st[:n, 2:3], avg)
            for y, s, st, avg in zip(net.normed, net.scratch, net.row_stats, net.row_mean, strict=True)
        ]
        self._backward: list[tuple[torch.Tensor, ...]] = []
        if grad_out is None:
            return
        grads = [*(g[:n] for g in net.grads), grad_out]  # dLoss/d each layer's linear output
        for i in reversed(range(last + 1)):
            w, b, g, h = net.weights[i], net.biases[i], grads[i], inputs[i]
            assert w.grad is not None and b.grad is not None
            below = (grads[i - 1], inputs[i]) if i > 0 else (g, h)  # (unused for the first layer)
            self._backward.append((g[:r].t(), h[:r], w.grad, g[:r], b.grad, g, w, *below))
        self.first_grad = grads[0]

    def forward(self) -> torch.Tensor:
        """The MLP on the bound input (as :meth:`MLP.forward`), keeping the activations for backward."""
        last = len(self._forward) - 1
        for i, (b, wt, h, out) in enumerate(self._forward):
            if i == last:
                return torch.addmm(b, h, wt, out=out)  # = nn.functional.linear(h, w, b)
            if not self.layernorm:
                torch.relu_(torch.addmm(b, h, wt, out=out))
                continue
            y, sq, mean, rstd, _, avg = self._norm[i]
            torch.addmm(b, h, wt, out=y)
            y.sub_(torch.mm(y, avg, out=mean))
            # mean((z - mean)^2 + eps): the biased variance plus eps, as layer_norm's.
            torch.mm(torch.addcmul(self._eps, y, y, out=sq), avg, out=rstd)
            torch.clamp_min(y.mul_(rstd.rsqrt_()), 0.0, out=out)  # ReLU(LayerNorm(z))
        return self.out

    def backward(self) -> torch.Tensor:
        """Backpropagate the bound output gradient to every layer, writing the parameters' ``.grad``;
        returns dLoss/d the first layer's linear output (all rows), from which the caller takes the
        gradient w.r.t. the input it needs."""
        last = len(self._backward) - 1
        for i, (g_t, h, w_grad, g_rows, b_grad, g, w, g_below, out_below) in enumerate(self._backward):
            torch.mm(g_t, h, out=w_grad)
            torch.sum(g_rows, 0, out=b_grad)
            if i == last:
                break
            _relu_backward_(torch.mm(g, w, out=g_below), out_below)
            if self.layernorm:
                # LayerNorm's backward without affine: (g - mean(g) - y mean(g y)) / std, in place.
                y, sq, mean, rstd, mean_gy, avg = self._norm[last - 1 - i]
                torch.mm(g_below, avg, out=mean)
                torch.mm(torch.mul(g_below, y, out=sq), avg, out=mean_gy)
                g_below.sub_(mean).addcmul_(y, mean_gy, value=-1.0).mul_(rstd)
        return self.first_grad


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
        return self.squash(self.net(obs))

    def squash(self, z: torch.Tensor) -> torch.Tensor:
        """The action of pre-activation ``z`` (the network's output)."""
        if self.norm is not None:
            # The authors' actor: LayerNorm outputs of ~+-1 clipped to the bound, i.e. mostly saturated.
            return self.norm(z).clamp(-self.act_limit, self.act_limit)
        return torch.tanh(z) * self.act_limit


class Critic(nn.Module):
    """Action value (s, a) -> Q; ``params`` evaluates it with other weights (the actor's loss uses detached ones).

    With ``prior_scale`` > 0, Q is the trained network plus ``prior_scale`` x a fixed network of the
    same shape with random initial weights (Osband et al. 2018's randomized prior function), which
    sees the action divided by ``act_limit`` so that it varies with the action as much as with the
    state. The prior's weights are buffers: in ``state_dict()``, not in ``parameters()``, so no
    optimiser or target update touches them (a target critic loads its online critic's)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        layernorm: bool = False,
        action_scale: float = 1.0,
        prior_scale: float = 0.0,
        act_limit: float = 1.0,
    ) -> None:
        super().__init__()
        self.net = MLP([obs_dim + act_dim, *hidden, 1], layernorm=layernorm)
        self.action_scale = action_scale  # the network sees action * action_scale
        self.prior_scale = prior_scale
        self.prior_action_scale = 1.0 / act_limit
        self._prior_names: list[str] = []
        if prior_scale > 0:  # built after the trained net: a seed gives the same trained net either way
            for k, w in enumerate(MLP([obs_dim + act_dim, *hidden, 1], layernorm=layernorm).frozen_params()):
                self.register_buffer(f"prior_{k}", w.clone())
                self._prior_names.append(f"prior_{k}")

    def forward(
        self, obs: torch.Tensor, act: torch.Tensor, params: list[torch.Tensor] | None = None
    ) -> torch.Tensor:
        q = self.net(torch.cat([obs, act * self.action_scale], dim=-1), params).squeeze(-1)
        if self._prior_names:
            prior = [getattr(self, n) for n in self._prior_names]
            x = torch.cat([obs, act * self.prior_action_scale], dim=-1)
            q = q + self.prior_scale * self.net(x, prior).squeeze(-1)
        return q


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
        self.actor = Actor(obs_dim, act_dim, tuple(c.actor_hidden), self.act_limit, c.actor_output).to(
            self.device
        )
        # The critic's action input per metre of action (1 / bound when scaled to [-1, 1]).
        self.critic_action_scale = 1.0 / self.act_limit if c.scale_critic_action else 1.0
        self.critic_act_factor = self.act_limit * self.critic_action_scale  # critic input per tanh unit
        prior = {"prior_scale": c.prior_scale, "act_limit": self.act_limit}
        self.critic = Critic(
            obs_dim, act_dim, tuple(c.critic_hidden), c.critic_layernorm, self.critic_action_scale, **prior
        ).to(self.device)
        self.actor_target = Actor(obs_dim, act_dim, tuple(c.actor_hidden), self.act_limit, c.actor_output).to(
            self.device
        )
        self.critic_target = Critic(
            obs_dim, act_dim, tuple(c.critic_hidden), c.critic_layernorm, self.critic_action_scale, **prior
        ).to(self.device)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        # TD3's second critic and its target (twin_critics), built after the first so that a seed gives
        # the single-critic agent's first critic either way.
        self.critic2: Critic | None = None
        self.critic2_target: Critic | None = None
        if c.twin_critics:
            self.critic2, self.critic2_target = (
                Critic(
                    obs_dim,
                    act_dim,
                    tuple(c.critic_hidden),
                    c.critic_layernorm,
                    self.critic_action_scale,
                    **prior,
                ).to(self.device)
                for _ in range(2)
            )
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
        self._params, self._grads = _flatten_(self._online), _flat_grads_(self._online)
        self._target_params = _flatten_(self._target)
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
        self._flat_adams: list[_FlatAdam] = []
        self._optimizer_steps: list[Callable[[], Any]] = []
        for opt in self.optimizers:
            if isinstance(opt, torch.optim.Adam):
                self._flat_adams.append(_FlatAdam(opt, self._params, self._grads))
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

        ``policy`` replaces the actor in the second case (learning.heads' optimistic choice)."""
        c = self.config
        if self.rng.random() < c.epsilon:
            bound = c.random_action_scale * self.act_limit
            return self.rng.uniform(-bound, bound, size=self.act_dim).astype(np.float32)
        if policy is not None:
            a = policy(obs)
        elif c.param_noise > 0:
            a = self._np_forward(self._perturbed_actor(obs), np.asarray(obs, dtype=np.float32))
        else:
            a = self.act(obs)
        if c.action_noise_std > 0:
            a = a + self.rng.normal(0.0, c.action_noise_std * self.act_limit, size=self.act_dim)
        return np.clip(a, -self.act_limit, self.act_limit).astype(np.float32)

    # -- learning -----------------------------------------------------------
    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        """Store a finished rollout's transitions (arrays ``obs``, ``actions``, ``rewards``, ``next_obs``, ``terminated``)."""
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
        return {
            "critic_loss": float(torch.stack(critic_losses).mean()),
            "actor_loss": float(torch.stack(actor_losses).mean()),
        }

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
        self.actor = _MLPPass(agent.actor.net, b)
        self.critic = _MLPPass(agent.critic.net, 2 * b)
        # The target passes end (in the TD target) before the online ones begin: they share tensors.
        self.actor_target = _MLPPass(agent.actor_target.net, b, like=self.actor)
        self.critic_target = _MLPPass(agent.critic_target.net, b, like=self.critic)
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
