"""fvrs.shaping: plan-based reward shaping (FV-RS and PB-RS), the paper's theory as checks, the toy example.

- :class:`RewardShaper`: sparse, PB-RS and FV-RS rewards and potentials from a plan,
  vectorised over batches (for relabelling replay buffers);
- :class:`PlanShapingWrapper`: a Gymnasium wrapper returning the shaped reward;
- :mod:`shaping.theory`: Theorem 4.1's conditions, the discount bounds, finite MDPs;
- :mod:`shaping.toy`: the discrete toy example of paper Sec. 5.1.
"""

from __future__ import annotations

from shaping.rewards import DEFAULT_GAMMA, DEFAULT_K, DEFAULT_SIGMA, RewardShaper, default_sigma
from shaping.wrapper import PlanShapingWrapper, check_plan_matches_env

__all__ = [
    "DEFAULT_GAMMA",
    "DEFAULT_K",
    "DEFAULT_SIGMA",
    "PlanShapingWrapper",
    "RewardShaper",
    "check_plan_matches_env",
    "default_sigma",
]
