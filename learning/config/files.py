"""Typed config dataclasses <-> dictionaries and config files (TOML, YAML, JSON).

A run's ``config.json`` is an ``ExperimentConfig`` written with :func:`to_dict` and
read back with :func:`from_dict`; ``pipelines.config`` turns the same dataclasses
into command-line options, converted with :func:`convert` and named by
:func:`option_name`. Every error names the file and the dotted field.

Supported field types: ``bool``, ``int``, ``float``, ``str``, ``Literal[...]``,
``X | None``, ``tuple[T, ...]`` / ``list[T]`` of scalars (comma-separated in strings)
and nested dataclasses.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

from sim.errors import ConfigError

T = TypeVar("T")


def field_types(cls: type) -> dict[str, Any]:
    """The resolved type hints of dataclass ``cls``'s fields."""
    return typing.get_type_hints(cls)


def strip_optional(tp: Any) -> tuple[Any, bool]:
    """(T, True) for ``T | None``, else (tp, False)."""
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return args[0], True
    return tp, False


def option_name(cls: type, section: str, name: str) -> str | None:
    """The command-line option of field ``name`` of dataclass ``cls`` (at ``section`` of the config).

    Its ``metadata["flag"]`` if it has one (``--rollouts`` for ``train.rollouts``), else
    the dotted field name (``--ddpg.actor-lr``); None for a field with ``metadata["cli"] = False``.
    """
    meta: Mapping[str, Any] = next((f.metadata for f in dataclasses.fields(cls) if f.name == name), {})
    if meta.get("cli") is False:
        return None
    dotted = f"{section}.{name}" if section else name
    return str(meta.get("flag") or "--" + dotted.replace("_", "-"))


def is_dataclass_type(tp: Any) -> bool:
    """Whether ``tp`` is a dataclass type (not an instance)."""
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def convert(tp: Any, value: Any, where: str) -> Any:
    """Coerce ``value`` (a command-line string or a config-file value) to type ``tp``."""
    inner, optional = strip_optional(tp)
    if value is None or (optional and isinstance(value, str) and value.lower() in ("none", "null", "")):
        if optional:
            return None
        raise ConfigError(f"{where}: a value is required, got none")
    origin = get_origin(inner)
    if origin is Literal:
        return _convert_literal(inner, value, where)
    if origin in (tuple, list):
        return _convert_sequence(inner, value, where)
    scalar = _SCALAR_CONVERTERS.get(inner) if isinstance(inner, type) else None
    if scalar is not None:
        return scalar(value, where)
    if is_dataclass_type(inner):
        return _convert_dataclass(inner, value, where)
    return value


def _convert_literal(tp: Any, value: Any, where: str) -> Any:
    """The choice of ``Literal[...]`` type ``tp`` that ``value`` is or spells."""
    choices = get_args(tp)
    for c in choices:
        if value == c or str(value) == str(c):
            return c
    raise ConfigError(f"{where}: expected one of {', '.join(map(str, choices))}, got {value!r}")


def _convert_sequence(tp: Any, value: Any, where: str) -> tuple[Any, ...] | list[Any]:
    """``value`` (a list, or a comma-separated string) as ``tuple[T, ...]`` or ``list[T]`` type ``tp``."""
    item_tp = get_args(tp)[0]
    if not isinstance(value, str | list | tuple):
        raise ConfigError(f"{where}: expected a list (or comma-separated string), got {value!r}")
    items = split_list(value) if isinstance(value, str) else list(value)
    vals = [convert(item_tp, v, where) for v in items]
    return tuple(vals) if get_origin(tp) is tuple else vals


def _convert_bool(value: Any, where: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "yes", "1", "on"):
        return True
    if isinstance(value, str) and value.lower() in ("false", "no", "0", "off"):
        return False
    raise ConfigError(f"{where}: expected true or false, got {value!r}")


def _convert_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
        raise ConfigError(f"{where}: expected an integer, got {value!r}")
    try:
        return int(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected an integer, got {value!r}") from None


def _convert_float(value: Any, where: str) -> float:
    if isinstance(value, bool):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a number, got {value!r}") from None


def _convert_str(value: Any, where: str) -> str:
    if not isinstance(value, str | int | float):
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    return str(value)


def _convert_dataclass(cls: type, value: Any, where: str) -> Any:
    """A nested dataclass ``cls`` from a table (a dictionary) of its fields."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a table of {cls.__name__} fields, got {value!r}")
    return from_dict(cls, value, where)


# The converters of the scalar field types, by type (:func:`convert`).
_SCALAR_CONVERTERS: dict[type, Callable[[Any, str], Any]] = {
    bool: _convert_bool,
    int: _convert_int,
    float: _convert_float,
    str: _convert_str,
}


def split_list(text: str) -> list[str]:
    """Split 'a,b[x=1;y=2],c' on the commas outside brackets; blanks are dropped."""
    out: list[str] = []
    cur: list[str] = []
    depth = 0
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


def from_dict(cls: type[T], data: dict[str, Any], where: str = "config", base: T | None = None) -> T:
    """Build ``cls`` from a dictionary (a config file's content), rejecting unknown keys.

    Missing keys keep their values in ``base`` (nested tables too), or the defaults without
    one. Errors name ``where`` and the dotted field.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table of {cls.__name__} fields, got {type(data).__name__}")
    hints = field_types(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(
            f"{where}: unknown field(s) {', '.join(unknown)} for {cls.__name__} (known: {', '.join(sorted(names))})"
        )
    values: dict[str, Any] = {}
    for name, v in data.items():
        inner, _ = strip_optional(hints[name])
        if base is not None and is_dataclass_type(inner) and isinstance(v, dict):
            values[name] = from_dict(inner, v, f"{where}: {name}", base=getattr(base, name))
        else:
            values[name] = convert(hints[name], v, f"{where}: {name}")
    try:
        return dataclasses.replace(base, **values) if base is not None else cls(**values)  # type: ignore[type-var]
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
