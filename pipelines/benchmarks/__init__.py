"""Benchmarks run by ``fvrs bench NAME``.

Each module here defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> dict``: ``run`` logs or prints its human-readable figures and returns
the machine-readable result, which ``fvrs bench`` prints as the final JSON line.
"""

from __future__ import annotations

from typing import Any

# The experiment options that ``fvrs bench repro`` and ``fvrs bench peers`` share, with a new run's values.
RUN_OPTION_DEFAULTS: dict[str, Any] = {
    "task": "push",
    "example": "paper",
    "agents": 4,
    "rollouts": 300,
    "eval_every": 20,
    "test_episodes": 30,
    "seed": 0,
}


def run_options(cfg: Any) -> dict[str, Any]:
    """An ExperimentConfig's values of those options, and its strategies (a list)."""
    return {
        "task": cfg.task,
        "example": cfg.example,
        "agents": cfg.agents,
        "rollouts": cfg.train.rollouts,
        "eval_every": cfg.eval.every,
        "test_episodes": cfg.eval.episodes,
        "seed": cfg.seed,
        "strategies": list(cfg.strategies),
    }
