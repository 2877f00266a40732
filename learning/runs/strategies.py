"""Strategies: the shaping defaults and the ``fv``, ``pb[K=50]``, ``her`` strings that pick a strategy.

A strategy string is a mode (``fv``, ``pb`` or ``none``, paper Sec. 4, or ``her``)
optionally followed by ``[key=value;...]`` overriding its parameters: for the three
shaping modes :class:`ShapingConfig`'s, e.g. ``pb[potential=dist;K=50]`` or
``fv[sigma=0.4]``; for ``her`` (the sparse reward with Hindsight Experience Replay,
:mod:`learning.agents.her`, not in the paper) the number of relabelled goals per transition,
``her[k=8]``; for ``l2e`` (a universal plan-conditioned agent trained on a plan bank, FV-RS of each
episode's plan, :mod:`learning.agents.plan_replay`; runs with ``--plans`` only) the plan replay and
its copies per transition, ``l2e[replay=reward;k=8]`` (the replay's default is ``--plan-replay``), and
``l2e[replay=none;residual=tracker]``: the policy's action added to the closed-loop plan tracker's
(``residual=lift``, push tasks: to the tracker that lifts the end effector clear of the box after the
plan's end, ``planning.execution.LiftingTracker``; ``residual=replan``, push and pick-place: to the tracker
that plans again when the object strays, ``planning.execution.ReplanningTracker``; with ``reward=goal`` the
residual agent earns the sparse reward alone instead of FV-RS of the plan), and
``l2e[demos=0.25]``: a quarter of the training rollouts driven by the plan tracker (demonstrations).
:func:`parse_strategy` turns one into a :class:`Strategy`, for the shaping modes the keyword
arguments of :class:`shaping.PlanShapingWrapper`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from learning.config.validation import Rule, check_fields
from shaping.plan_env import RESIDUAL_REWARDS
from shaping.rewards import SIGMA_MAX, SIGMA_MIN, default_sigma
from sim.errors import ConfigError

MODES = ("fv", "pb", "none", "her", "l2e")
PLAN_MODES = ("l2e",)  # the modes of runs on a plan bank (--plans)
_STRATEGY_KEYS = ("potential", "sigma", "K", "gamma", "index_convention")
_HER_KEYS = ("k",)
_L2E_KEYS = ("replay", "k", "sigma", "residual", "reward", "demos")
# l2e's residual: the policy's action alone, or added to the plan tracker's (closed loop), to the tracker that
# lifts the end effector after the plan's end (push tasks), or to the replanning tracker (push, pick-place);
# the tracker's planning.execution mode of each
RESIDUALS = ("none", "tracker", "lift", "replan")
RESIDUAL_TRACKERS = {"tracker": "closed", "lift": "lift", "replan": "replan"}
HER_K = 4  # HER's relabelled goals per transition (Andrychowicz et al. 2017: k = 4 worked best for "future")
HER_K_MAX = 64  # the replay buffer holds (1 + k) rows per transition: bound its size


@dataclass
class ShapingConfig:
    """Default shaping parameters of every strategy (a strategy string can override them)."""

    potential: Literal["gauss", "dist"] = "gauss"
    """potential Phi: the Gaussian plan potential or minus the object's distance"""
    sigma: float | None = None
    """width of the Gaussian potential, m (default: the task's, 0.2 for the sphere tasks as the paper, 0.05
    for the Panda tasks at their 1/4 scale; authors: 0.1)"""
    K: float | None = None
    """PB-RS scale K (default: 50 for push, 30 for pick-and-place, as the paper; the Panda tasks take their
    sphere task's)"""
    gamma: float | None = None
    """PB-RS discount gamma~ (default: the algorithm's gamma; paper: 0.9 = gamma)"""
    index_convention: Literal["paper", "authors"] = "paper"
    """plan index weight (k+1)/L (paper) or k/L (authors' code)"""

    def validate(self, section: str = "shaping") -> None:
        """Raise a ConfigError naming the first field outside its range."""
        check_fields(self, section, SHAPING_RULES)

    def for_task(self, task: str) -> ShapingConfig:
        """This config with the settings left to the task (``sigma`` ``None``) set to ``task``'s."""
        if self.sigma is not None:
            return self
        return dataclasses.replace(self, sigma=default_sigma(task))


# Also applied to each strategy's own parameters (parse_strategy).
SHAPING_RULES = {
    "sigma": Rule(low=SIGMA_MIN, high=SIGMA_MAX, optional=True),
    "K": Rule(optional=True),
    "gamma": Rule(low=0.0, high=1.0, low_open=True, optional=True),
}


@dataclass(frozen=True)
class Strategy:
    """One strategy: a label (as given), the mode, the wrapper's parameters and HER's k."""

    label: str
    mode: str
    potential: str
    sigma: float | None  # None: the task's (shaping.rewards.default_sigma)
    K: float | None
    gamma: float | None
    index_convention: str
    her_k: int = 0  # modes her and l2e: relabelled copies stored of each transition (goals, plans)
    plan_replay: str = ""  # mode l2e: none, uniform or reward (learning.agents.plan_replay)
    # mode l2e: "tracker", "lift", "replan": the policy's action corrects that tracker's (RESIDUAL_TRACKERS;
    # shaping.plan_env.TrackerResidual)
    residual: str = "none"
    # mode l2e with a residual: "fv" (FV-RS of the plan) or "goal" (the sparse reward alone; shaping.plan_env)
    reward: str = "fv"
    # mode l2e: the share of training rollouts the plan tracker drives (shaping.plan_env.TrackerDemonstrations)
    demos: float = 0.0

    @property
    def shaped(self) -> bool:
        """Whether the agent trains through the plan's shaping wrapper (fv, pb, none); her and l2e do not."""
        return self.mode not in ("her", "l2e")

    def wrapper_kwargs(self, default_gamma: float) -> dict[str, Any]:
        """Keyword arguments of :class:`shaping.PlanShapingWrapper`; ``default_gamma`` when gamma is unset."""
        return {
            "mode": self.mode,
            "potential": self.potential,
            "sigma": self.sigma,
            "K": self.K,
            "gamma": self.gamma if self.gamma is not None else default_gamma,
            "index_convention": self.index_convention,
        }


def parse_strategy(
    text: str, defaults: ShapingConfig | None = None, plan_replay: str = "uniform"
) -> Strategy:
    """Parse ``fv``, ``pb[potential=dist;K=50]``, ``her[k=8]``, ``l2e[replay=none]`` etc. into a
    :class:`Strategy`; ``plan_replay`` is l2e's replay when the string does not set it."""
    defaults = defaults or ShapingConfig()
    text = text.strip()
    name, _, rest = text.partition("[")
    name = name.strip()
    if name not in MODES:
        raise ConfigError(
            f"strategy {text!r}: expected fv, pb or none (shaping), her (HER) or l2e (a universal "
            "plan-conditioned agent, with --plans), optionally with [key=value;...]"
        )
    values: dict[str, Any] = dataclasses.asdict(defaults)
    keys = {"her": _HER_KEYS, "l2e": _L2E_KEYS}.get(name, _STRATEGY_KEYS)
    if name in ("her", "l2e"):
        values["her_k"] = HER_K
    if name == "l2e":
        values["plan_replay"] = plan_replay
    if rest:
        if not rest.endswith("]"):
            raise ConfigError(f"strategy {text!r}: parameters must end with ']'")
        values.update(_strategy_parameters(text, name, rest[:-1], keys))
    if values["potential"] not in ("gauss", "dist"):
        raise ConfigError(f"strategy {text!r}: potential must be gauss or dist, got {values['potential']!r}")
    if values["index_convention"] not in ("paper", "authors"):
        raise ConfigError(f"strategy {text!r}: index_convention must be paper or authors")
    if name == "l2e":
        _check_l2e(text, values)
    strategy = Strategy(label=text, mode=name, **values)
    _check_strategy_rules(text, strategy)
    return strategy


def _check_l2e(text: str, values: dict[str, Any]) -> None:
    """Raise a ConfigError naming the first of l2e strategy ``text``'s parameters ``values`` that do not go
    together: the replay, residual and reward named, a residual with plan replay or demonstrations, a goal
    reward without a residual."""
    residual, reward = values.get("residual", "none"), values.get("reward", "fv")
    if values["plan_replay"] not in ("none", "uniform", "reward"):
        raise ConfigError(
            f"strategy {text!r}: replay must be none, uniform or reward, got {values['plan_replay']!r}"
        )
    if residual not in RESIDUALS:
        raise ConfigError(
            f"strategy {text!r}: residual must be one of {', '.join(RESIDUALS)}, got {residual!r}"
        )
    if residual != "none" and values["plan_replay"] != "none":
        raise ConfigError(
            f"strategy {text!r}: a residual agent's stored action corrects its own plan's tracker, so it cannot "
            "be relabelled with other plans: give replay=none"
        )
    if reward not in RESIDUAL_REWARDS:
        raise ConfigError(
            f"strategy {text!r}: reward must be one of {', '.join(RESIDUAL_REWARDS)}, got {reward!r}"
        )
    if reward != "fv" and residual == "none":
        raise ConfigError(
            f"strategy {text!r}: reward=goal rewards a residual agent's corrections of a tracker that follows "
            "the plan; without a residual the plan is the agent's only guide: give residual=tracker, lift or replan"
        )
    if residual != "none" and values.get("demos", 0.0) > 0:
        raise ConfigError(
            f"strategy {text!r}: a residual agent's actions correct the tracker's; demos need residual=none"
        )


def _strategy_parameters(text: str, name: str, params: str, keys: tuple[str, ...]) -> dict[str, Any]:
    """The ``key=value;...`` parameters ``params`` of strategy ``text`` (mode ``name``) as Strategy fields."""
    values: dict[str, Any] = {}
    for item in filter(None, (p.strip() for p in params.split(";"))):
        key, eq, val = item.partition("=")
        key = key.strip()
        if not eq or key not in keys:
            raise ConfigError(
                f"strategy {text!r}: unknown parameter {item!r} (known for {name}: {', '.join(keys)})"
            )
        if key == "k":
            values["her_k"] = _her_k(text, val.strip())
        elif key == "replay":
            values["plan_replay"] = val.strip()
        elif key in ("residual", "reward"):
            values[key] = val.strip()
        elif key == "demos":
            values["demos"] = _share(text, val.strip())
        elif key in ("potential", "index_convention"):
            values[key] = val.strip()
        else:
            try:
                values[key] = float(val)
            except ValueError:
                raise ConfigError(f"strategy {text!r}: {key} must be a number, got {val!r}") from None
    return values


def _check_strategy_rules(text: str, strategy: Strategy) -> None:
    """Raise a ConfigError naming strategy ``text``'s first parameter outside :data:`SHAPING_RULES`."""
    for key, rule in SHAPING_RULES.items():
        if not rule.accepts(getattr(strategy, key)):
            raise ConfigError(
                f"strategy {text!r}: {key}: expected {rule.describe()}, got {getattr(strategy, key)!r}"
            )


def _share(text: str, val: str) -> float:
    try:
        share = float(val)
    except ValueError:
        share = -1.0
    if not 0.0 <= share <= 1.0:
        raise ConfigError(
            f"strategy {text!r}: demos (a share of the training rollouts) must lie in [0, 1], got {val!r}"
        )
    return share


def _her_k(text: str, val: str) -> int:
    try:
        k = int(val)
    except ValueError:
        k = -1
    if not 0 <= k <= HER_K_MAX:
        raise ConfigError(
            f"strategy {text!r}: k (relabelled goals per transition) must be a whole number from 0 to "
            f"{HER_K_MAX}, got {val!r}"
        )
    return k
