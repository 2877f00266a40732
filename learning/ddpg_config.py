"""DDPG's hyper-parameters, :class:`DDPGConfig`, and its presets.

``DDPGConfig()`` is standard DDPG with the paper's values (and our documented choices where the
paper gives none): one actor-critic, 2 x 64 networks. ``DDPGConfig.paper()`` is fvrs's default
learner, the learner study's choice (``docs/results/learner-study.md``; of the README's goals for
the paper's examples it misses only push ``paper``'s 3 of 8 consistently successful agents): three
heads with bootstrap masks (:mod:`learning.heads`), two gradient steps per transition, goal replay,
a LayerNorm critic and the actor's pre-activation penalty. ``DDPGConfig.authors()`` holds the
values of the authors' code.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from learning.validation import (
    DISCOUNT,
    FRACTION,
    LAYER_SIZES,
    LEARNING_RATE,
    NON_NEGATIVE,
    POSITIVE,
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
            "is the cost (2x256 is ~10x slower per update); authors: 9x100,50,30,20,10; empty (''): "
            "a linear actor"
        },
    )
    critic_hidden: tuple[int, ...] = field(
        default=(64, 64),
        metadata={"help": "critic hidden layer sizes (authors: 6x100,50,20,10; empty (''): a linear critic)"},
    )
    actor_lr: float = field(
        default=1e-3, metadata={"help": "actor learning rate, in (0, 1] (authors: 0.01, Adadelta)"}
    )
    critic_lr: float = field(
        default=1e-3, metadata={"help": "critic learning rate, in (0, 1] (authors: 3e-3, Adam)"}
    )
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
    random_repeat: float = field(
        default=0.0,
        metadata={
            "help": "temporally-extended epsilon-greedy (Dabney et al. 2021's ez-greedy): a random action, "
            "once drawn, is repeated for n steps, n from a zeta distribution with this exponent truncated "
            "to 1..random_repeat_max, and such runs start so that epsilon stays the expected fraction of "
            "random steps: fewer, longer random runs (0 = off: each random step drawn on its own; else > 1)"
        },
    )
    random_repeat_max: int = field(
        default=20,
        metadata={"help": "the longest run of one repeated random action (random_repeat > 0)"},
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
    hindsight_goals: int = field(
        default=0,
        metadata={
            "help": "with heads > 1: the last head is goal-conditioned (after Andrychowicz et al. 2017's HER): "
            "its networks see [state | goal], it trains on the task's sparse reward on its own buffer, where "
            "every transition is also stored with this many goals the object reached later in its rollout, "
            "and it explores with the task's goal; so that it learns to push the object where the other "
            "heads' rollouts took it, and perhaps beyond; it only explores, the tests use the other heads "
            "(0 = off)"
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
                "actor_lr": LEARNING_RATE,
                "critic_lr": LEARNING_RATE,
                "epsilon": FRACTION,
                "random_action_scale": FRACTION,
                "random_repeat": NON_NEGATIVE,
                "random_repeat_max": at_least(1),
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
                "hindsight_goals": at_least(0),
                "target_noise": NON_NEGATIVE,
                "policy_delay": at_least(1),
            },
        )
        if 0 < self.random_repeat <= 1:
            raise ConfigError(
                f"{field_label(type(self), section, 'random_repeat')}: a zeta exponent must be > 1 "
                f"(or 0: off), got {self.random_repeat}"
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
                f"minibatches; set buffer_epochs and prioritized_alpha to 0 (or goal_replay to 0)"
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
        if self.hindsight_goals > 0:
            others = 1 + (self.novelty_heads if self.novelty > 0 else 0)
            if self.heads <= others:
                raise ConfigError(
                    f"{field_label(type(self), section, 'hindsight_goals')}: the goal-conditioned head "
                    f"only explores and the tests need another head; heads must be > {others}, got {self.heads}"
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
