"""DDPG's hyper-parameters, :class:`DDPGConfig`, and its presets.

``DDPGConfig()`` is standard DDPG with the paper's values (and our documented choices where the
paper gives none): one actor-critic, 2 x 64 networks. ``DDPGConfig.paper()`` is fvrs's default
learner, the learner study's choice (``docs/learner-study.md``; of the README's goals for
the paper's examples it misses only push ``paper``'s 3 of 8 consistently successful agents): three
heads with bootstrap masks (:mod:`learning.agents.heads`), two gradient steps per transition, goal replay,
a LayerNorm critic and the actor's pre-activation penalty. ``DDPGConfig.authors()`` holds the
values of the authors' code.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from learning.config.validation import (
    DISCOUNT,
    FRACTION,
    LAYER_SIZES,
    LEARNING_RATE,
    NON_NEGATIVE,
    at_least,
    check_fields,
    field_label,
)
from sim.errors import ConfigError
from sim.panda_layout import PANDA_TASKS

# Off for the sphere tasks (the paper's study ran without them), on for the Panda tasks: their
# observation mixes joint angles (rad) with positions at 1/4 of the sphere scene's scale, and
# their action bound is 0.025 m (without them FV-RS agents did not learn the straight push).
ARM_SCALE_SETTINGS = ("normalize_obs", "scale_critic_action")

AUTHORS_CRITIC = (100, 100, 100, 100, 100, 100, 50, 20, 10)
AUTHORS_ACTOR = (100, 100, 100, 100, 100, 100, 100, 100, 100, 50, 30, 20, 10)

# The learner study's options that did not help (docs/learner-study.md), off in every preset, and
# their off values: they left the main line after commit REMOVED_AFTER, which still runs them. A run's
# config.json that holds one at its off value reads as today's learner; at another value it is refused.
REMOVED_AFTER = "a37517e"
REMOVED_OPTIONS: dict[str, Any] = {
    "random_repeat": 0.0,
    "random_repeat_max": 20,
    "param_noise": 0.0,
    "n_step": 1,
    "prioritized_alpha": 0.0,
    "prioritized_beta": 0.4,
    "ucb": 0.0,
    "actor_ucb": 0.0,
    "prior_scale": 0.0,
    "self_imitation": 0.0,
    "reset_every": 0,
    "reset_updates": 10_000,
    "reset_shrink": 0.0,
    "novelty": 0.0,
    "novelty_heads": 1,
    "novelty_of": "object",
    "novelty_cell": 0.1,
    "novelty_updates_per_transition": None,
    "novelty_handoff": 0,
    "hindsight_goals": 0,
    "twin_critics": False,
    "target_noise": 0.0,
    "policy_delay": 1,
}


def drop_removed_options(ddpg: dict[str, Any], where: str, strict: bool = True) -> dict[str, Any]:
    """``ddpg`` (a config file's ``ddpg`` table) without the :data:`REMOVED_OPTIONS` it holds at their
    off values; another value is a one-line ConfigError naming the commit that still runs it. With
    ``strict`` False (a finished run's report, which builds no learner) every removed option is
    dropped; :func:`removed_settings` says which were on."""
    kept = {k: v for k, v in ddpg.items() if k not in REMOVED_OPTIONS}
    if strict:
        for name, value in ddpg.items():
            if name in REMOVED_OPTIONS and value != REMOVED_OPTIONS[name]:
                raise ConfigError(
                    f"{where}: ddpg.{name}: this option was removed from fvrs after commit {REMOVED_AFTER}; "
                    "rerun that commit to use it"
                )
    return kept


def removed_settings(ddpg: dict[str, Any]) -> dict[str, Any]:
    """The :data:`REMOVED_OPTIONS` that ``ddpg`` (a config file's table) holds at other than their off values."""
    return {k: v for k, v in ddpg.items() if k in REMOVED_OPTIONS and v != REMOVED_OPTIONS[k]}


@dataclass
class DDPGConfig:
    """DDPG hyper-parameters. Defaults: the paper where it says, else our choice (reason in the help)."""

    gamma: float = 0.9
    """discount factor (paper: 0.9)"""
    tau: float = 0.005
    """soft target update rate per target update (paper: not given; authors: 0.1 per pass)"""
    actor_hidden: tuple[int, ...] = (64, 64)
    """actor hidden layer sizes; 2x64 because the 10-D state needs no more and on a CPU the net is the cost
    (2x256 is ~10x slower per update); authors: 9x100,50,30,20,10; empty (''): a linear actor"""
    critic_hidden: tuple[int, ...] = (64, 64)
    """critic hidden layer sizes (authors: 6x100,50,20,10; empty (''): a linear critic)"""
    actor_lr: float = 1e-3
    """actor learning rate, in (0, 1] (authors: 0.01, Adadelta)"""
    critic_lr: float = 1e-3
    """critic learning rate, in (0, 1] (authors: 3e-3, Adam)"""
    actor_optimizer: Literal["adam", "adadelta"] = "adam"
    """actor optimiser (authors: adadelta)"""
    actor_output: Literal["tanh", "layernorm"] = "tanh"
    """actor output: tanh scaled to the action bound, or the authors' LayerNorm then clip (saturates the
    bound)"""
    preact_penalty: float = 0.0
    """weight of mean(z^2), z the tanh actor's pre-activation, in the actor's loss: keeps the tanh out of
    saturation, where the actor's gradient vanishes and its action can no longer change (SAC's code: 1e-3);
    0: off"""
    zero_actor_output: bool = False
    """zero the actor's last layer (weights and bias) when the agent is built, so that the fresh policy's
    action is 0 (tanh(0)) everywhere: a residual on a plan tracker starts as the tracker (Silver et al.
    2018, residual policy learning; needs actor_output tanh; off: the default initialisation)"""
    epsilon: float = 0.2
    """probability of a uniformly random action while exploring (paper: 0.2; authors: 0.8)"""
    random_action_scale: float = 1.0
    """random actions are uniform in this fraction of the action bounds (authors: 0.5)"""
    action_noise_std: float = 0.0
    """std of Gaussian noise added to the actor's exploring action, as a fraction of the bound"""
    buffer_size: int = 100_000
    """replay buffer capacity in transitions (~670 mean rollouts; authors: 30000)"""
    batch_size: int = 256
    """minibatch size (authors: 32)"""
    updates_per_transition: float = 1.0
    """gradient steps after each rollout per transition it collected (1 = standard DDPG's one update per env
    step, the ratio SB3 uses; ignored when buffer_epochs > 0)"""
    buffer_epochs: float = 0.0
    """if > 0: after each rollout, this many passes over the whole buffer in shuffled minibatches, one soft
    target update per pass (the authors' scheme: 10)"""
    learning_starts: int = 256
    """no gradient steps until the buffer holds this many transitions"""
    critic_warmup: int = 0
    """the agent's first this many gradient steps (each head's own) train the critic only: the actor's
    gradient is zeroed and its Adam state starts afresh after them, so that the actor first climbs a
    critic that has seen data (residual policy learning, Silver et al. 2018, first trains its critic
    alone; 0: off)"""
    heads: int = 1
    """actor-critic heads sharing one replay buffer (bootstrapped DDPG, after Osband et al. 2016): each
    rollout explores epsilon-greedily with respect to one head drawn at random, every head trains on all
    rollouts, tests use the head whose critic values its own action at the start state highest; costs heads
    x the updates (1 = standard DDPG; paper/authors: 1)"""
    bootstrap_p: float = 1.0
    """with heads > 1: each head trains on each stored transition with this probability, its own random mask
    fixed when the transition is stored (bootstrapped DQN's masks, which keep the heads diverse; 1 = every
    head trains on every transition)"""
    goal_replay: float = 0.0
    """this fraction of every minibatch is drawn from the stored transitions of training rollouts that reached
    the goal region (sparse reward at some step), once there are any, so that an agent learns more from its
    few goal visits (0 = off: uniform minibatches)"""
    critic_layernorm: bool = False
    """LayerNorm (no affine) after each hidden layer of the critic, before the ReLU: keeps the critic stable
    under many gradient steps per transition (paper/authors: off)"""
    scale_critic_action: bool | None = None
    """feed the critic actions divided by the action bound (in [-1, 1], as SB3 does) instead of in metres
    (+-0.1), so that its action inputs have the scale of its state inputs (default: the task's: off for the
    sphere tasks, as the paper/authors; on for the Panda tasks)"""
    normalize_obs: bool | None = None
    """normalise observations by running mean and std (default: the task's: off for the sphere tasks, as the
    paper/authors; on for the Panda tasks, whose observation mixes joint angles in rad with positions at
    1/4 scale)"""
    device: str = field(default="cpu", metadata={"cli": False})
    """torch device: cpu or cuda (fvrs train: --device)"""

    def for_task(self, task: str | None) -> DDPGConfig:
        """This config with the settings left to the task (``None``) set to ``task``'s
        (:data:`ARM_SCALE_SETTINGS` on for the Panda tasks, off otherwise and without a task)."""
        arm = task in PANDA_TASKS
        unset: dict[str, Any] = {k: arm for k in ARM_SCALE_SETTINGS if getattr(self, k) is None}
        return dataclasses.replace(self, **unset) if unset else self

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
                "actor_lr": LEARNING_RATE,
                "critic_lr": LEARNING_RATE,
                "epsilon": FRACTION,
                "random_action_scale": FRACTION,
                "action_noise_std": NON_NEGATIVE,
                "preact_penalty": NON_NEGATIVE,
                "buffer_size": at_least(1),
                "batch_size": at_least(1),
                "updates_per_transition": NON_NEGATIVE,
                "buffer_epochs": NON_NEGATIVE,
                "learning_starts": at_least(0),
                "critic_warmup": at_least(0),
                "heads": at_least(1),
                "bootstrap_p": DISCOUNT,
                "goal_replay": FRACTION,
            },
        )
        if self.preact_penalty > 0 and self.actor_output != "tanh":
            raise ConfigError(
                f"{field_label(type(self), section, 'preact_penalty')}: needs actor_output tanh, "
                f"not {self.actor_output!r}"
            )
        if self.zero_actor_output and self.actor_output != "tanh":
            raise ConfigError(
                f"{field_label(type(self), section, 'zero_actor_output')}: needs actor_output tanh, "
                f"not {self.actor_output!r} (a LayerNorm output rescales any non-zero output to unit "
                "variance, so the zero action would not outlast the first actor step)"
            )
        if self.bootstrap_p < 1 and self.heads == 1:
            raise ConfigError(
                f"{field_label(type(self), section, 'bootstrap_p')}: masks are per head; "
                f"bootstrap_p {self.bootstrap_p} needs heads > 1"
            )
        if self.goal_replay > 0 and self.buffer_epochs > 0:
            raise ConfigError(
                f"{field_label(type(self), section, 'goal_replay')}: mixes goal rows into uniform "
                f"minibatches; set buffer_epochs to 0 (or goal_replay to 0)"
            )

    @classmethod
    def paper(cls, **overrides: Any) -> DDPGConfig:
        """fvrs's default learner (``--preset paper``): the paper's protocol values with the learner
        study's choices: 3 heads on one buffer, each training on half the transitions (bootstrap
        masks) with two gradient steps per collected transition, a quarter of every minibatch from
        the rollouts that reached the goal region (goal replay), a LayerNorm critic and a
        pre-activation penalty of 1e-3 on the actor."""
        values: dict[str, Any] = dict(
            heads=3,
            bootstrap_p=0.5,
            updates_per_transition=2.0,
            goal_replay=0.25,
            critic_layernorm=True,
            preact_penalty=1e-3,
        )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def universal(cls, **overrides: Any) -> DDPGConfig:
        """The learner of universal plan-conditioned agents (``--preset universal``, a plan bank's run's
        default): one actor-critic of 2 x 128 (its input holds the plan's 16 points besides the state; 2 x 256
        was several times slower per update on a CPU),
        normalised observations, a LayerNorm critic, the default learner's pre-activation penalty of 1e-3 on
        the actor (without it the actor's tanh outputs saturated within 250 rollouts: every test episode drove
        the end effector at full speed up and off the table, the box never touched), goal replay of a quarter
        of every minibatch and a replay buffer of 200,000 transitions (with plan replay's 4 copies, a million
        rows of about 0.9 kB: 0.9 GB per agent)."""
        values: dict[str, Any] = dict(
            actor_hidden=(128, 128),
            critic_hidden=(128, 128),
            normalize_obs=True,
            critic_layernorm=True,
            preact_penalty=1e-3,
            goal_replay=0.25,
            buffer_size=200_000,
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
