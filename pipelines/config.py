"""Config dataclasses as command-line options: one ``--option`` per field, help from the field's docstring.

A config is a ``@dataclass`` whose fields carry their help text as a docstring, the string
literal on the line under the field (:func:`field_docs` reads them from the source, the
convention tyro and Sphinx read too). :func:`add_dataclass_arguments` adds one option
per field to an argparse parser (nested dataclasses get a dotted prefix, e.g.
``--ddpg.actor-lr``, and a group of their own); :func:`dataclass_from_args` applies
the options the user typed to a base value (the defaults, or a config file), so the
command line layers over a config file. Values are converted by
:func:`learning.config.files.convert`, the converter of config files, so an option and
a config-file field accept the same values; ranges are checked once, by the config's
``validate()`` when it is built (:mod:`learning.config.validation`).

A field with ``metadata={"cli": False}`` gets no option (config files still set it).
A field's ``metadata={"flag": "--rollouts"}`` gives it a short option name as
well (for nested fields) or instead (top-level): see
:func:`learning.config.files.option_name`.

Rarely used options can be left out of ``--help`` (``more``): they are still accepted,
and ``--help-all`` (:func:`add_help_all_argument`) lists them with the others.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import textwrap
from collections.abc import Collection, Sequence
from typing import Any, Literal, TypeVar, get_args, get_origin

from learning.config.files import convert, field_types, is_dataclass_type, option_name, strip_optional
from sim.errors import ConfigError

T = TypeVar("T")
_DEST = "cfg__"  # prefix of the argparse destinations of dataclass fields: cfg__ddpg__actor_lr
_FULL_HELP = "_fvrs_full_help"  # where an option left out of --help keeps its help, for --help-all
_FULL_DESCRIPTION = "_fvrs_full_description"  # the same for a group's description


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstring of each field of dataclass ``cls`` (the string literal under it), by field name.

    Read from the class's source with :mod:`ast` (nothing is imported or run); whitespace is
    collapsed to single spaces, since argparse reflows the help anyway. Fields of dataclass
    base classes are included; a field without a docstring is absent.
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):  # no source (a class made at run time): no docstrings
            continue
        body = next(n for n in tree.body if isinstance(n, ast.ClassDef)).body
        for stmt, after in zip(body, body[1:]):
            if (
                isinstance(stmt, ast.AnnAssign)
                and isinstance(stmt.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[stmt.target.id] = " ".join(after.value.value.split())
    return docs


def field_help(cls: type, name: str) -> str:
    """The help of field ``name`` of dataclass ``cls``: its docstring ("" without one)."""
    return field_docs(cls).get(name, "")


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
    more: Collection[str] = (),
) -> None:
    """Add one option per field of dataclass ``cls`` (recursively for nested dataclasses).

    The help shows the default: the field's in ``defaults`` (an instance of ``cls``, by default
    ``cls()`` where it takes no arguments), so that a nested dataclass shows its parent's
    default_factory's values; an option the user does not give is absent from the parsed
    namespace, so :func:`dataclass_from_args` leaves that field as its base has it.

    ``more``: dotted field names (``"executor"``, ``"ddpg.tau"``) and sections (``"ddpg"``) whose
    options ``--help`` leaves out (``--help-all`` lists them, :func:`add_help_all_argument`);
    a field of such a section with a short option of its own (``--rollouts``) stays in ``--help``.
    """
    if defaults is None:
        defaults = _default_instance(cls)
    hints = field_types(cls)
    section = prefix.rstrip(".")
    group: argparse.ArgumentParser | argparse._ArgumentGroup = parser
    if prefix:
        group = parser.add_argument_group(f"{section} options", cls.__doc__)
    nested = []
    added = hidden = 0
    for f in dataclasses.fields(cls):
        if f.name in skip or not f.init or f.metadata.get("cli") is False:
            continue
        tp, _ = strip_optional(hints[f.name])
        if is_dataclass_type(tp):
            nested.append((f, tp))
            continue
        text = help_with_default(field_help(cls, f.name), _field_default(f, defaults))
        kwargs: dict[str, Any] = {
            "dest": _DEST + (prefix + f.name).replace(".", "__"),
            "default": argparse.SUPPRESS,
            "help": text,
            **_value_arguments(tp, hints[f.name], f.metadata.get("metavar") or f.name.upper()),
        }
        dotted = "--" + (prefix + f.name).replace("_", "-")
        flag = option_name(cls, section, f.name) or dotted
        rare = prefix + f.name in more or (section in more and not f.metadata.get("flag"))
        if rare:
            kwargs["help"] = argparse.SUPPRESS
            hidden += 1
        action = group.add_argument(*dict.fromkeys([flag] if not prefix else [flag, dotted]), **kwargs)
        added += 1
        if rare:
            setattr(action, _FULL_HELP, text)
    if prefix and hidden and hidden == added:  # the whole group: its description too
        setattr(group, _FULL_DESCRIPTION, group.description)
        group.description = None
    for f, tp in nested:
        sub = getattr(defaults, f.name) if defaults is not None else None
        add_dataclass_arguments(parser, tp, prefix=f"{prefix}{f.name}.", defaults=sub, more=more)


def _default_instance(cls: type) -> Any:
    """``cls()``, the instance whose values ``--help`` shows; None for a dataclass with required fields."""
    try:
        return cls()
    except TypeError:  # a dataclass with required fields: the fields' own defaults
        return None


def _field_default(f: dataclasses.Field[Any], defaults: Any) -> Any:
    """The default that field ``f``'s help shows: its value in ``defaults``, else the field's own default."""
    if defaults is not None:
        return getattr(defaults, f.name)
    return f.default_factory() if callable(f.default_factory) else f.default


def _value_arguments(tp: Any, hint: Any, name: str) -> dict[str, Any]:
    """The argparse keyword arguments that read the value of a field of type ``tp`` (``hint``, before
    :func:`~learning.config.files.strip_optional`): a ``--x/--no-x`` pair for a bool, the choices of a
    Literal, else a converter and a metavar (a number's type, ``INT``/``FLOAT``; a text's meaning,
    ``name``: the field's ``metadata["metavar"]`` or its name)."""
    if tp is bool:
        return {"action": argparse.BooleanOptionalAction}
    if get_origin(tp) is Literal:
        return {"choices": list(get_args(tp))}
    return {"type": _converter(hint), "metavar": name if tp is str else _metavar(tp)}


class _HelpAllAction(argparse.Action):
    """``--help-all``: the help with the options that ``--help`` leaves out, then exit."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        for action in parser._actions:
            if hasattr(action, _FULL_HELP):
                action.help = getattr(action, _FULL_HELP)
        for group in parser._action_groups:
            if hasattr(group, _FULL_DESCRIPTION):
                group.description = getattr(group, _FULL_DESCRIPTION)
        parser.epilog = None  # the pointer to --help-all
        parser.print_help()
        parser.exit()


def rare_options(parser: argparse.ArgumentParser) -> list[str]:
    """The options of ``parser`` that ``--help`` leaves out (the first name of each)."""
    return [a.option_strings[0] for a in parser._actions if hasattr(a, _FULL_HELP)]


def add_help_all_argument(parser: argparse.ArgumentParser) -> None:
    """``--help-all``, and a pointer to it at the end of ``--help`` naming the options it adds.

    Call it after the options are added. A section that ``--help`` leaves out entirely is
    named as one (``--ddpg.* (23)``), a part of one by its count (``4 more --train.*``).
    """
    rare = rare_options(parser)
    if not rare:
        return

    def section(option: str) -> str:
        return option.rsplit(".", 1)[0] + ".*" if "." in option else option

    named: dict[str, int] = {}
    for option in rare:
        named[section(option)] = named.get(section(option), 0) + 1
    parts = []
    for key, n in named.items():
        if not key.endswith(".*") or n == 1:
            parts += [o for o in rare if section(o) == key]
        elif n == sum(any(section(o) == key for o in a.option_strings) for a in parser._actions):
            parts.append(f"{key} ({n})")
        else:
            parts.append(f"{n} more {key}")
    parser.add_argument(
        "--help-all",
        action=_HelpAllAction,
        help=f"show this help with the {len(rare)} rarely used options too, and exit",
    )
    parser.epilog = f"{parser.prog} --help-all lists {len(rare)} more options: {', '.join(parts)}."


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
