"""The ``fvrs`` command line.

Each subcommand lives in its own module under ``pipelines/commands/`` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with the
parsed arguments; it returns the exit code). Expected errors (:class:`FvrsError`)
become one line on stderr and exit code 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import sys

import pipelines.commands
from sim.errors import FvrsError


class FvrsArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line (the full usage is in ``--help``)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand found in ``pipelines.commands``."""
    parser = FvrsArgumentParser(
        prog="fvrs",
        description="Plan-based Final-Volume-Preserving Reward Shaping: plans, shaped rewards, agents, reports.",
    )
    parser.add_argument("--debug", action="store_true", help="show full tracebacks of errors")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details (INFO level)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(pipelines.commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"pipelines.commands.{info.name}")
        module.register(sub)
    return parser


# Options whose values are comma-separated numbers that may start with a minus sign.
VECTOR_OPTIONS = ("--ee-start", "--object-start", "--goal")


def _join_negative_vectors(argv: list[str]) -> list[str]:
    """Turn ``--goal -0.9,0.8`` into ``--goal=-0.9,0.8``: argparse would take ``-0.9,0.8`` for an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if tok in VECTOR_OPTIONS and len(nxt) > 1 and nxt[0] == "-" and (nxt[1].isdigit() or nxt[1] == "."):
            out.append(f"{tok}={nxt}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fvrs`` console script."""
    parser = build_parser()
    args = parser.parse_args(_join_negative_vectors(list(sys.argv[1:] if argv is None else argv)))
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except FvrsError as e:
        if args.debug:
            raise
        print(f"fvrs {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`, which closed it: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"fvrs {args.command}: interrupted", file=sys.stderr)
        return 130


def parse_vec(text: str, n: int, name: str) -> tuple[float, ...]:
    """Parse 'X,Y[,Z]' into n floats or raise a ConfigError naming the option."""
    from sim.errors import ConfigError

    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise ConfigError(f"{name} must be {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n:
        raise ConfigError(f"{name} must be {n} comma-separated numbers, got {text!r}")
    return vals


if __name__ == "__main__":
    sys.exit(main())
