"""PPO's hyper-parameters, :class:`PPOConfig` (paper App. A.3 where it says), apart from :mod:`learning.agents.ppo`.

Apart so that reading a configuration (the CLI's options, ``config.json``) needs no torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from learning.config.validation import (
    DISCOUNT,
    FRACTION,
    LAYER_SIZES,
    LEARNING_RATE,
    NON_NEGATIVE,
    POSITIVE,
    at_least,
    check_fields,
)


@dataclass
class PPOConfig:
    """PPO hyper-parameters (paper App. A.3 where it says; else our choice, reason in the help)."""

    gamma: float = field(default=0.9, metadata={"help": "discount factor (paper: 0.9)"})
    gae_lambda: float = field(
        default=0.95, metadata={"help": "GAE lambda (paper: not given; the usual 0.95)"}
    )
    clip: float = field(
        default=0.1, metadata={"help": "clip epsilon of the surrogate objective (paper: 0.1)"}
    )
    action_std: float = field(
        default=0.015, metadata={"help": "fixed std of the Gaussian policy (paper: 0.015)"}
    )
    hidden: tuple[int, ...] = field(
        default=(64, 64),
        metadata={"help": "policy and value hidden layer sizes (empty (''): linear networks)"},
    )
    actor_lr: float = field(
        default=3e-4, metadata={"help": "policy learning rate, in (0, 1] (Barhate's PPO: 3e-4)"}
    )
    critic_lr: float = field(
        default=1e-3, metadata={"help": "value learning rate, in (0, 1] (Barhate's PPO: 1e-3)"}
    )
    steps_per_update: int = field(
        default=2048,
        metadata={"help": "collect at least this many transitions between updates (Barhate: 4000)"},
    )
    epochs: int = field(default=10, metadata={"help": "passes over the collected transitions per update"})
    minibatch_size: int = field(default=256, metadata={"help": "minibatch size of the update"})
    value_coef: float = field(default=0.5, metadata={"help": "weight of the value loss"})
    max_grad_norm: float = field(default=0.5, metadata={"help": "gradient-norm clip"})
    normalize_advantages: bool = field(
        default=True, metadata={"help": "standardise advantages per minibatch"}
    )
    device: str = field(
        default="cpu", metadata={"help": "torch device: cpu or cuda (fvrs train: --device)", "cli": False}
    )

    def validate(self, section: str = "ppo") -> None:
        """Raise a ConfigError naming the first field outside its range."""
        check_fields(
            self,
            section,
            {
                "gamma": DISCOUNT,
                "gae_lambda": FRACTION,
                "clip": DISCOUNT,
                "action_std": POSITIVE,
                "hidden": LAYER_SIZES,
                "actor_lr": LEARNING_RATE,
                "critic_lr": LEARNING_RATE,
                "steps_per_update": at_least(1),
                "epochs": at_least(1),
                "minibatch_size": at_least(1),
                "value_coef": NON_NEGATIVE,
                "max_grad_norm": POSITIVE,
            },
        )
