"""Typed config objects <-> command-line options <-> config files.

A config is a ``@dataclass`` whose fields carry their help text in
``field(metadata={"help": "..."})``. This module

- adds one ``--option`` per field to an argparse parser (nested dataclasses get a
  dotted prefix, e.g. ``--ddpg.actor-lr``), grouped per dataclass;
- builds the dataclass back from the parsed options, layered over a base value
  (the defaults, or a config file), so only options the user typed override it;
- reads a TOML, YAML or JSON config file into the dataclass, naming the file and
  the field in every error;
- turns a config into a JSON-ready dictionary and back (``to_dict``/``from_dict``).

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
import json
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

from sim.errors import ConfigError

T = TypeVar("T")
_UNSET = "__fvrs_unset__"  # argparse default marking "not given on the command line"


def field_help(f: dataclasses.Field) -> str:
    """The help text of a dataclass field (empty if it has none)."""
    return str(f.metadata.get("help", ""))


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return args[0], True
    return tp, False


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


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
    hints = _hints(cls)
    group = parser if not prefix else parser.add_argument_group(f"{prefix.rstrip('.')} options", cls.__doc__)
    nested = []
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init or f.metadata.get("cli") is False:
            continue
        tp, optional = _strip_optional(hints[f.name])
        if _is_dataclass_type(tp):
            nested.append((f, tp))
            continue
        default = _field_default(f)
        help_text = field_help(f)
        shown = _format_value(default)
        kwargs: dict[str, Any] = {"dest": _dest(prefix, f.name), "default": _UNSET}
        if tp is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
            kwargs["help"] = f"{help_text} (default: {shown})"
        else:
            kwargs["help"] = f"{help_text} (default: {shown})"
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
    hints = _hints(cls)
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        tp, _ = _strip_optional(hints[f.name])
        if _is_dataclass_type(tp):
            changes[f.name] = dataclass_from_args(
                tp, args, getattr(base, f.name), prefix=f"{prefix}{f.name}."
            )
            continue
        raw = getattr(args, _dest(prefix, f.name), _UNSET)
        if isinstance(raw, str) and raw == _UNSET:
            continue
        changes[f.name] = _convert(hints[f.name], raw, _option(prefix, f.name))
    return dataclasses.replace(base, **changes)  # type: ignore[type-var]


def _convert(tp: Any, value: Any, where: str) -> Any:
    """Coerce ``value`` (a command-line string or a config-file value) to type ``tp``."""
    inner, optional = _strip_optional(tp)
    if value is None or (optional and isinstance(value, str) and value.lower() in ("none", "null", "")):
        if optional:
            return None
        raise ConfigError(f"{where}: a value is required, got none")
    origin = get_origin(inner)
    if origin is Literal:
        choices = get_args(inner)
        for c in choices:
            if value == c or str(value) == str(c):
                return c
        raise ConfigError(f"{where}: expected one of {', '.join(map(str, choices))}, got {value!r}")
    if origin in (tuple, list):
        item_tp = get_args(inner)[0]
        items = split_list(value) if isinstance(value, str) else list(value)
        vals = [_convert(item_tp, v, where) for v in items]
        return tuple(vals) if origin is tuple else vals
    if inner is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "yes", "1", "on"):
            return True
        if isinstance(value, str) and value.lower() in ("false", "no", "0", "off"):
            return False
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if inner is int:
        if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        try:
            return int(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: expected an integer, got {value!r}") from None
    if inner is float:
        if isinstance(value, bool):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: expected a number, got {value!r}") from None
    if inner is str:
        if not isinstance(value, str | int | float):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return str(value)
    if _is_dataclass_type(inner):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table of {inner.__name__} fields, got {value!r}")
        return from_dict(inner, value, where)
    return value


def split_list(text: str) -> list[str]:
    """Split 'a,b[x=1;y=2],c' on the commas outside brackets; blanks are dropped."""
    out, depth, cur = [], 0, []
    for ch in text:
        if ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        depth += ch == "["
        depth -= ch == "]"
        cur.append(ch)
    out.append("".join(cur).strip())
    return [x for x in out if x]


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dictionary of a (nested) config dataclass; tuples become lists."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def from_dict(cls: type[T], data: dict[str, Any], where: str = "config") -> T:
    """Build ``cls`` from a dictionary (a config file's content), rejecting unknown keys.

    Missing keys keep their defaults. Errors name ``where`` and the dotted field.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table of {cls.__name__} fields, got {type(data).__name__}")
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"{where}: unknown field(s) {', '.join(unknown)} for {cls.__name__} (known: {', '.join(sorted(names))})"
        )
    values = {name: _convert(hints[name], v, f"{where}: {name}") for name, v in data.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The content of a TOML (.toml), YAML (.yaml/.yml) or JSON (.json) config file as a dictionary."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    suffix = path.suffix.lower()
    text = path.read_text(encoding="utf-8")
    try:
        if suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text) or {}
        elif suffix == ".json":
            data = json.loads(text)
        else:
            raise ConfigError(
                f"{path}: unknown config format {suffix!r} (expected .toml, .yaml, .yml or .json)"
            )
    except ConfigError:
        raise
    except Exception as e:  # each parser has its own error class; all mean "malformed file"
        raise ConfigError(f"{path}: malformed {suffix[1:].upper()} ({type(e).__name__}: {e})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a table of fields, got {type(data).__name__}")
    return data


def load_config(cls: type[T], path: str | Path, section: str | None = None) -> T:
    """Read a config file into ``cls``; with ``section``, use that top-level table if present."""
    data = read_config_file(path)
    if section is not None and isinstance(data.get(section), dict):
        data = data[section]
    return from_dict(cls, data, where=str(path))
