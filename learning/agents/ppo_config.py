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

    gamma: float = 0.9
    """discount factor (paper: 0.9)"""
    gae_lambda: float = 0.95
    """GAE lambda (paper: not given; the usual 0.95)"""
    clip: float = 0.1
    """clip epsilon of the surrogate objective (paper: 0.1)"""
    action_std: float = 0.015
    """fixed std of the Gaussian policy (paper: 0.015)"""
    hidden: tuple[int, ...] = (64, 64)
    """policy and value hidden layer sizes (empty (''): linear networks)"""
    actor_lr: float = 3e-4
    """policy learning rate, in (0, 1] (Barhate's PPO: 3e-4)"""
    critic_lr: float = 1e-3
    """value learning rate, in (0, 1] (Barhate's PPO: 1e-3)"""
    steps_per_update: int = 2048
    """collect at least this many transitions between updates (Barhate: 4000)"""
    epochs: int = 10
    """passes over the collected transitions per update"""
    minibatch_size: int = 256
    """minibatch size of the update"""
    value_coef: float = 0.5
    """weight of the value loss"""
    max_grad_norm: float = 0.5
    """gradient-norm clip"""
    normalize_advantages: bool = True
    """standardise advantages per minibatch"""
    device: str = field(default="cpu", metadata={"cli": False})
    """torch device: cpu or cuda (fvrs train: --device)"""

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
