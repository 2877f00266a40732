"""The algorithm factory: the configured DDPG or PPO agent for an environment's spaces."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from learning.experiment_config import ExperimentConfig


def build_algorithm(
    cfg: ExperimentConfig, env: Any, rng: np.random.Generator, buffer_path: Path | None = None
) -> Any:
    """The configured DDPG or PPO agent for ``env``'s observation and action spaces, on ``cfg.device``.

    ``buffer_path``: where DDPG memory-maps its replay buffer (default: in memory).
    """
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    act_limit = float(env.action_space.high[0])
    if cfg.algo == "ddpg":
        from learning.ddpg import DDPG

        ddpg = dataclasses.replace(cfg.ddpg, device=cfg.device)
        return DDPG(obs_dim, act_dim, act_limit, ddpg, rng=rng, buffer_path=buffer_path)
    from learning.ppo import PPO

    return PPO(obs_dim, act_dim, act_limit, dataclasses.replace(cfg.ppo, device=cfg.device), rng=rng)
