"""Config dataclasses as command-line options: one ``--option`` per field, help from the field.

A config is a ``@dataclass`` whose fields carry their help text in
``field(metadata={"help": "..."})``. :func:`add_dataclass_arguments` adds one option
per field to an argparse parser (nested dataclasses get a dotted prefix, e.g.
``--ddpg.actor-lr``, and a group of their own); :func:`dataclass_from_args` applies
the options the user typed to a base value (the defaults, or a config file), so the
command line layers over a config file. Values are converted and checked by
:func:`learning.config.files.convert`, the converter of config files, so an option and
a config-file field accept the same values.

A field with ``metadata={"cli": False}`` gets no option (config files still set it).
A field's ``metadata={"flag": "--rollouts"}`` gives it a short option name as
well (for nested fields) or instead (top-level): see
:func:`learning.config.files.option_name`.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any, Literal, TypeVar, get_args, get_origin

from learning.config.files import convert, field_types, is_dataclass_type, option_name, strip_optional
from sim.errors import ConfigError

T = TypeVar("T")
_DEST = "cfg__"  # prefix of the argparse destinations of dataclass fields: cfg__ddpg__actor_lr


def help_with_default(text: str, default: Any) -> str:
    """``text`` with ``(default: X)`` appended once: not when it already says its default, or has none."""
    if "default" in text or default is None or default == "":
        return text
    if isinstance(default, tuple | list):
        shown = ",".join(map(str, default)) if default else "(empty)"
    else:
        shown = str(default)
    return f"{text} (default: {shown})"


def add_dataclass_arguments(
    parser: argparse.ArgumentParser,
    cls: type,
    prefix: str = "",
    skip: tuple[str, ...] = (),
    defaults: Any = None,
) -> None:
    """Add one option per field of dataclass ``cls`` (recursively for nested dataclasses).

    The help shows the default: the field's in ``defaults`` (an instance of ``cls``, by default
    ``cls()`` where it takes no arguments), so that a nested dataclass shows its parent's
    default_factory's values; an option the user does not give is absent from the parsed
    namespace, so :func:`dataclass_from_args` leaves that field as its base has it.
    """
    if defaults is None:
        try:
            defaults = cls()
        except TypeError:  # a dataclass with required fields: the fields' own defaults
            defaults = None
    hints = field_types(cls)
    group = parser if not prefix else parser.add_argument_group(f"{prefix.rstrip('.')} options", cls.__doc__)
    nested = []
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init or f.metadata.get("cli") is False:
            continue
        tp, _ = strip_optional(hints[f.name])
        if is_dataclass_type(tp):
            nested.append((f, tp))
            continue
        if defaults is not None:
            default = getattr(defaults, f.name)
        else:
            default = f.default_factory() if callable(f.default_factory) else f.default
        kwargs: dict[str, Any] = {
            "dest": _DEST + (prefix + f.name).replace(".", "__"),
            "default": argparse.SUPPRESS,
            "help": help_with_default(str(f.metadata.get("help", "")), default),
        }
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif get_origin(tp) is Literal:
            kwargs["choices"] = list(get_args(tp))
        else:
            kwargs["type"] = _converter(hints[f.name])
            kwargs["metavar"] = _metavar(tp)
        dotted = "--" + (prefix + f.name).replace("_", "-")
        flag = option_name(cls, prefix.rstrip("."), f.name) or dotted
        group.add_argument(*dict.fromkeys([flag] if not prefix else [flag, dotted]), **kwargs)
    for f, tp in nested:
        sub = getattr(defaults, f.name) if defaults is not None else None
        add_dataclass_arguments(parser, tp, prefix=f"{prefix}{f.name}.", defaults=sub)


def _converter(tp: Any) -> Any:
    """An argparse ``type``: the config-file converter, its error as argparse's one-line usage error."""

    def convert_option(text: str) -> Any:
        try:
            return convert(tp, text, "")
        except ConfigError as e:
            raise argparse.ArgumentTypeError(str(e).removeprefix(": ")) from None

    return convert_option


def _metavar(tp: Any) -> str:
    if get_origin(tp) in (tuple, list):
        return f"{getattr(get_args(tp)[0], '__name__', 'X').upper()},..."
    return getattr(tp, "__name__", "VALUE").upper()


def option_given(args: argparse.Namespace, field_name: str, prefix: str = "") -> bool:
    """Whether the option of dataclass field ``prefix + field_name`` was typed on the command line."""
    return hasattr(args, _DEST + (prefix + field_name).replace(".", "__"))


def dataclass_from_args(cls: type[T], args: argparse.Namespace, base: T | None = None) -> T:
    """``base`` (default: ``cls()``) with every option given on the command line applied."""
    given: dict[str, Any] = {}
    for dest, value in vars(args).items():
        if dest.startswith(_DEST):
            *sections, name = dest.removeprefix(_DEST).split("__")
            node = given
            for section in sections:
                node = node.setdefault(section, {})
            node[name] = value
    return _replaced(base if base is not None else cls(), given)


def _replaced(config: Any, given: dict[str, Any]) -> Any:
    changes = {k: _replaced(getattr(config, k), v) if isinstance(v, dict) else v for k, v in given.items()}
    return dataclasses.replace(config, **changes)
