"""``fvrs plan-bank``: plan many random configurations of a task on a process pool into one bank file."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pipelines.options import count_value, output_file, positive_seconds, seed_value, writing_file
from pipelines.progress import PROGRESS_EVERY_S
from sim.errors import ConfigError
from sim.task_family import FAMILIES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan-bank",
        help="plan many random start/goal configurations of a task and write them to one plan bank file",
        description="Draws --configs random configurations (object start, goal, end-effector start) of the "
        "task's family with --seed, plans each as `fvrs plan` does (configuration i with a seed derived from "
        "--seed and i) on --workers processes, and writes every plan to one bank file (.npz). A configuration "
        "the planner cannot solve is recorded with its reason and the others go on. Prints progress, then the "
        "counts, the commonest failure reasons, the total and median planning times and the file written; "
        "`fvrs plan-check BANK.npz` summarises a bank again.",
    )
    p.add_argument("task", choices=list(FAMILIES), help="the manipulation task")
    p.add_argument("--configs", type=count_value, required=True, help="how many configurations to plan")
    p.add_argument(
        "--seed", type=seed_value, default=0, help="seed of the configurations and of their plans (default 0)"
    )
    p.add_argument("-o", "--output", required=True, help="bank file to write (.npz)")
    p.add_argument(
        "--noise",
        type=float,
        default=None,
        metavar="FLOAT",
        help="probability of a random step in every configuration's scene (default: the task's, 0.1)",
    )
    p.add_argument(
        "--workers",
        type=count_value,
        default=None,
        help="planning processes (default: one per core; 1 plans in this process)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar and no progress lines")
    p.add_argument(
        "--progress-every",
        type=positive_seconds,
        default=PROGRESS_EVERY_S,
        metavar="S",
        help="when stderr is not a terminal, print a progress line to stdout every S seconds",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from planning.bank import make_bank
    from planning.errors import PlanningError

    output = output_file(args.output, "-o")
    _check_writable(output)
    with _progress(args, args.configs) as progress:
        bank = make_bank(
            args.task,
            args.configs,
            seed=args.seed,
            workers=args.workers,
            progress=progress,
            noise_p=args.noise,
        )
    lines = bank.summary_lines()
    if not bank.plans:
        raise PlanningError(f"no configuration could be planned, nothing written ({'; '.join(lines[1:])})")
    with writing_file(output, "-o"):
        bank.save(output)
    for line in lines:
        print(line)
    print(f"wrote {output}")
    return 0


def _check_writable(output: Path) -> None:
    """A ConfigError before any planning when ``output``'s folder cannot take the file."""
    folder = next((p for p in output.absolute().parents if p.exists()), None)
    if folder is None:
        return
    if not folder.is_dir():
        raise ConfigError(f"-o {output}: cannot write it ({folder} is not a directory)")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"-o {output}: cannot write it (Permission denied: {folder})")


ProgressFn = Callable[[int, int, Any], None]


@contextmanager
def _progress(args: argparse.Namespace, total: int) -> Iterator[ProgressFn | None]:
    """A progress callback for ``make_bank``: a rich bar on a terminal (stderr), else a line on stdout every
    ``--progress-every`` seconds; none with ``--no-progress``."""
    if args.no_progress:
        yield None
        return
    if sys.stderr.isatty():
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[failed]} failed"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
            job = bar.add_task(f"fvrs plan-bank {args.task}", total=total, failed=0)
            failed = [0]

            def advance(done: int, of: int, entry: Any) -> None:
                failed[0] += not entry.ok
                bar.update(job, completed=done, failed=failed[0])

            yield advance
        return
    yield _progress_lines(args.task, args.progress_every)


def _progress_lines(task: str, every_s: float) -> ProgressFn:
    """A callback printing ``[elapsed 0:01:00] plan-bank push: 120/500 configurations, 2 failed`` at most
    every ``every_s`` seconds."""
    from learning.runs.budget import clock

    t0 = time.monotonic()
    last = [t0]
    failed = [0]

    def line(done: int, of: int, entry: Any) -> None:
        failed[0] += not entry.ok
        now = time.monotonic()
        if now - last[0] >= every_s:
            last[0] = now
            print(
                f"[elapsed {clock(now - t0)}] plan-bank {task}: {done}/{of} configurations, {failed[0]} failed",
                flush=True,
            )

    return line
