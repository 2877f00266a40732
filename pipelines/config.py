"""Typed config objects <-> command-line options <-> config files.

A config is a ``@dataclass`` whose fields carry their help text in
``field(metadata={"help": "..."})``. This module

- adds one ``--option`` per field to an argparse parser (nested dataclasses get a
  dotted prefix, e.g. ``--ddpg.actor-lr``), grouped per dataclass;
- builds the dataclass back from the parsed options, layered over a base value
  (the defaults, or a config file), so only options the user typed override it;
- re-exports :mod:`learning.config_file`, which reads TOML, YAML or JSON config files
  into the dataclass and turns a config into a JSON-ready dictionary and back.

A field with ``metadata={"cli": False}`` gets no option (config files still set it).
A field's ``metadata={"flag": "--rollouts"}`` gives it a short option name as
well (for nested fields) or instead (top-level).

Supported field types: ``bool``, ``int``, ``float``, ``str``, ``Literal[...]``,
``X | None``, ``tuple[T, ...]`` / ``list[T]`` of scalars (comma-separated on the
command line) and nested dataclasses.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any, Literal, TypeVar, get_args, get_origin

from learning.config_file import (
    convert,
    field_types,
    from_dict,
    is_dataclass_type,
    load_config,
    read_config_file,
    strip_optional,
    to_dict,
)

__all__ = [
    "add_dataclass_arguments",
    "dataclass_from_args",
    "field_help",
    "from_dict",
    "load_config",
    "option_given",
    "read_config_file",
    "to_dict",
]

T = TypeVar("T")
_UNSET = "__fvrs_unset__"  # argparse default marking "not given on the command line"


def field_help(f: dataclasses.Field) -> str:
    """The help text of a dataclass field (empty if it has none)."""
    return str(f.metadata.get("help", ""))


def _option(prefix: str, name: str) -> str:
    return "--" + prefix + name.replace("_", "-")


def _dest(prefix: str, name: str) -> str:
    return "cfg__" + (prefix + name).replace(".", "__")


def add_dataclass_arguments(
    parser: argparse.ArgumentParser, cls: type, prefix: str = "", skip: tuple[str, ...] = ()
) -> None:
    """Add one option per field of dataclass ``cls`` (recursively for nested dataclasses).

    Defaults shown in ``--help`` are the dataclass defaults; an option the user
    does not give is left unset, so :func:`dataclass_from_args` can layer the
    command line over a config file.
    """
    hints = field_types(cls)
    group = parser if not prefix else parser.add_argument_group(f"{prefix.rstrip('.')} options", cls.__doc__)
    nested = []
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init or f.metadata.get("cli") is False:
            continue
        tp, optional = strip_optional(hints[f.name])
        if is_dataclass_type(tp):
            nested.append((f, tp))
            continue
        kwargs: dict[str, Any] = {"dest": _dest(prefix, f.name), "default": _UNSET, "help": _help(f)}
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            kwargs["metavar"] = _metavar(tp)
            if get_origin(tp) is Literal:
                kwargs["choices"] = [str(c) for c in get_args(tp)]
                kwargs.pop("metavar")
        flags = [_option(prefix, f.name)]
        if "flag" in f.metadata:  # a short top-level alias, e.g. --rollouts for --train.rollouts
            flags.insert(0, f.metadata["flag"])
            if not prefix:
                flags = flags[:1]
        group.add_argument(*flags, **kwargs)
    for f, tp in nested:
        add_dataclass_arguments(parser, tp, prefix=f"{prefix}{f.name}.")


def _help(f: dataclasses.Field) -> str:
    """The field's help with its default, once: a help text that explains its default keeps it."""
    text = field_help(f)
    default = _field_default(f)
    if "default" in text or default is None or default == "":
        return text
    return f"{text} (default: {_format_value(default)})"


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _format_value(v: Any) -> str:
    if v is None or v == "":
        return "none"
    if isinstance(v, tuple | list):
        return ",".join(str(x) for x in v) if v else "(empty)"
    return str(v)


def _metavar(tp: Any) -> str:
    origin = get_origin(tp)
    if origin in (tuple, list):
        inner = get_args(tp)[0]
        return f"{getattr(inner, '__name__', 'X').upper()},..."
    return getattr(tp, "__name__", "VALUE").upper()


def option_given(args: argparse.Namespace, field_name: str, prefix: str = "") -> bool:
    """Whether the option of dataclass field ``prefix + field_name`` was typed on the command line."""
    raw = getattr(args, _dest(prefix, field_name), _UNSET)
    return not (isinstance(raw, str) and raw == _UNSET)


def dataclass_from_args(cls: type[T], args: argparse.Namespace, base: T | None = None, prefix: str = "") -> T:
    """Build ``cls`` from parsed options: ``base`` (or the defaults) with every given option applied."""
    base = base if base is not None else cls()
    hints = field_types(cls)
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp, _ = strip_optional(hints[f.name])
        if is_dataclass_type(tp):
            changes[f.name] = dataclass_from_args(
                tp, args, getattr(base, f.name), prefix=f"{prefix}{f.name}."
            )
            continue
        raw = getattr(args, _dest(prefix, f.name), _UNSET)
        if isinstance(raw, str) and raw == _UNSET:
            continue
        changes[f.name] = convert(hints[f.name], raw, _option(prefix, f.name))
    return dataclasses.replace(base, **changes)  # type: ignore[type-var]
