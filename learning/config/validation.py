"""Range checks of config fields, so that a bad value is one clear error when the config is built.

Each config dataclass has a ``validate()`` that lists its fields' :class:`Rule` s and
calls :func:`check_fields`; the first field a rule refuses raises a
:class:`~sim.errors.ConfigError` naming the dotted field (as in a config file), its
command-line option, what was expected and what was found, e.g.
``ddpg.gamma (--ddpg.gamma): expected a number in (0, 1], got 1.5``. ``Literal``
fields are checked against their choices without a rule.

:class:`DivergedError` is the run-time side of the same contract: a loss, weight or action
that training made non-finite stops the agent with one line saying what and where.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Literal, get_args, get_origin

from learning.config.files import option_name
from sim.errors import ConfigError, FvrsError


class DivergedError(FvrsError, FloatingPointError):
    """Training made a loss, a weight, an action or a reward non-finite (nan or inf).

    Deterministic: the same config and seeds diverge the same way again, so executors do not
    retry the agent and the message suggests a new run with other settings, not ``--resume``.
    """


@dataclass(frozen=True)
class Rule:
    """What a field must hold: a number (or an integer) in [low, high], ends optionally open.

    ``optional`` lets ``None`` pass; ``each`` applies the rule to every item of a
    tuple or list (e.g. hidden layer sizes), of which there may be at most ``max_items``;
    ``empty`` says what an empty list means (shown in the message).
    """

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    optional: bool = False
    each: bool = False
    max_items: int | None = None
    empty: str = ""

    def accepts(self, value: Any) -> bool:
        if value is None:
            return self.optional
        if self.each:
            if not isinstance(value, tuple | list):
                return False
            if self.max_items is not None and len(value) > self.max_items:
                return False
            return all(dataclasses.replace(self, each=False, optional=False).accepts(v) for v in value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if self.integer and not isinstance(value, int):
            return False
        if not math.isfinite(value):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a number"
        if self.low > -math.inf and self.high < math.inf:
            span = f"in {'(' if self.low_open else '['}{_num(self.low)}, {_num(self.high)}{')' if self.high_open else ']'}"
        elif self.low > -math.inf:
            span = f"{'>' if self.low_open else '>='} {_num(self.low)}"
        elif self.high < math.inf:
            span = f"{'<' if self.high_open else '<='} {_num(self.high)}"
        else:
            span = "(finite)"
        text = f"{kind} {span}"
        if self.each:
            kinds = "integers" if self.integer else "numbers"
            if self.low > -math.inf and self.high < math.inf:  # ">= 1, each <= N": reads as a list's rule
                span = (
                    f"{'>' if self.low_open else '>='} {_num(self.low)}, each "
                    f"{'<' if self.high_open else '<='} {_num(self.high)}"
                )
            text = f"a list of {kinds} {span}"
            if self.max_items is not None:
                text += f", at most {self.max_items} of them"
            if self.empty:
                text += f" (empty: {self.empty})"
        return text + (" or none" if self.optional else "")


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


POSITIVE = Rule(low=0.0, low_open=True)
NON_NEGATIVE = Rule(low=0.0)
FRACTION = Rule(low=0.0, high=1.0)
DISCOUNT = Rule(low=0.0, high=1.0, low_open=True)  # a discount factor or rate in (0, 1]
FINITE = Rule()
# Learning rates: finite and in (0, 1]. Above 1 an Adam step moves every weight by up to lr, so the
# nets diverge within a few steps (Adadelta's customary lr is 1.0, the top of the range).
LEARNING_RATE = Rule(low=0.0, high=1.0, low_open=True)
# Hidden layer sizes, the one rule of every network's (DDPG's actor and critic, PPO's policy and
# value): each a width in 1..MAX_LAYER_WIDTH, at most MAX_HIDDEN_LAYERS of them. Empty is allowed: a
# linear network (observation straight to the output), a legitimate baseline (linear policies solve
# many control tasks, Mania et al. 2018); a width of 0 is not a network. The bounds refuse typos (a
# million units is ~1e12 weights per layer pair); what fits the machine is learning.runs.resources' check.
MAX_LAYER_WIDTH = 1_000_000
MAX_HIDDEN_LAYERS = 100
LAYER_SIZES = Rule(
    low=1,
    high=MAX_LAYER_WIDTH,
    integer=True,
    each=True,
    max_items=MAX_HIDDEN_LAYERS,
    empty="a linear network",
)


def at_least(n: int) -> Rule:
    """An integer >= n."""
    return Rule(low=n, integer=True)


def field_label(cls: type, section: str, name: str) -> str:
    """``section.name (--option)``: the field as a config file and as the command line name it."""
    dotted = f"{section}.{name}" if section else name
    option = option_name(cls, section, name)
    return f"{dotted} ({option})" if option else dotted


def check_fields(config: Any, section: str, rules: dict[str, Rule]) -> None:
    """Raise a ConfigError for the first field of dataclass ``config`` that its rule or choices refuse.

    ``section`` is the config's place in an ``ExperimentConfig`` (``"ddpg"``, ``""`` at the top).
    """
    cls = type(config)
    for name, choices in _literal_fields(cls).items():
        value = getattr(config, name)
        if value not in choices:
            raise ConfigError(
                f"{field_label(cls, section, name)}: expected one of {', '.join(map(str, choices))}, "
                f"got {value!r}"
            )
    for name, rule in rules.items():
        value = getattr(config, name)
        if not rule.accepts(value):
            raise ConfigError(f"{field_label(cls, section, name)}: expected {rule.describe()}, got {value!r}")


_LITERALS: dict[type, dict[str, tuple[Any, ...]]] = {}


def _literal_fields(cls: type) -> dict[str, tuple[Any, ...]]:
    if cls in _LITERALS:
        return _LITERALS[cls]
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if get_origin(tp) is Literal:
            out[f.name] = get_args(tp)
    _LITERALS[cls] = out
    return out


def learning_rate_hint(config: Any) -> str:
    """What a learner whose weights diverged calls for: ``lower --ddpg.critic-lr / --ddpg.actor-lr``
    (``--ppo.*`` for a PPO config), in a new run: a resumed one would diverge again."""
    section = "ppo" if type(config).__name__ == "PPOConfig" else "ddpg"
    if config is None or not dataclasses.is_dataclass(config):
        return "lower the learning rates in a new run"
    names = [option_name(type(config), section, n) or f"{section}.{n}" for n in ("critic_lr", "actor_lr")]
    return f"lower {' / '.join(names)} in a new run"
