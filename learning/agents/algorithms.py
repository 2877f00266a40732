"""The algorithm factory: the configured DDPG or PPO agent for an environment's spaces (and strategy)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from learning.runs.experiment_config import ExperimentConfig
    from learning.runs.strategies import Strategy


def build_algorithm(
    cfg: ExperimentConfig,
    env: Any,
    rng: np.random.Generator,
    buffer_path: Path | None = None,
    strategy: Strategy | None = None,
) -> Any:
    """The configured DDPG or PPO agent for ``env``'s observation and action spaces, on ``cfg.device``.

    ``buffer_path``: where DDPG memory-maps its replay buffer (default: in memory).
    ``strategy`` ``her``: DDPG with HER relabelling (:class:`learning.agents.her.HindsightDDPG`; ``env`` is
    a :class:`learning.agents.her.GoalInObservation`).
    """
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    act_limit = float(env.action_space.high[0])
    her = strategy is not None and strategy.mode == "her"
    if cfg.algo == "ddpg":
        from learning.agents.ddpg import DDPG

        ddpg = dataclasses.replace(cfg.ddpg, device=cfg.device)
        if ddpg.heads > 1:
            from learning.agents.heads import HeadsDDPG

            goals = None
            if her:
                assert strategy is not None
                goals = (env.get_wrapper_attr("columns"), strategy.her_k)
            return HeadsDDPG(obs_dim, act_dim, act_limit, ddpg, rng=rng, buffer_path=buffer_path, her=goals)
        if her:
            from learning.agents.her import HindsightDDPG

            assert strategy is not None
            columns = env.get_wrapper_attr("columns")
            return HindsightDDPG(
                obs_dim, act_dim, act_limit, columns, strategy.her_k, ddpg, rng=rng, buffer_path=buffer_path
            )
        return DDPG(obs_dim, act_dim, act_limit, ddpg, rng=rng, buffer_path=buffer_path)
    if her:  # ExperimentConfig refuses it; a direct caller gets the same reason
        from sim.errors import ConfigError

        raise ConfigError("strategy her relabels DDPG's replay buffer: it needs --algo ddpg, not ppo")
    from learning.agents.ppo import PPO

    return PPO(obs_dim, act_dim, act_limit, dataclasses.replace(cfg.ppo, device=cfg.device), rng=rng)
