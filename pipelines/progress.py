"""Progress of ``fvrs train`` / ``fvrs run`` / ``fvrs bench repro|peers`` on screen: a live table on a terminal, periodic lines elsewhere.

On a terminal (stderr) a rich table per strategy shows agents done, consistently
successful, rollouts against the run's budget and the best d_a, with the elapsed time and
an ETA. When stdout is not a terminal (``| tee log``, a cluster job's log file) a
progress line is printed to stdout every ``every_s`` seconds, so a long run is never
silent. The ETA is an upper bound: it assumes every unfinished agent trains its whole
budget, while a consistently successful agent halts early.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from learning.runs.budget import clock

PROGRESS_EVERY_S = 60.0


class ProgressClock:
    """Elapsed time and the ETA from the rollout rate since this invocation started."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.first: int | None = None  # rollouts done when the first snapshot came

    def elapsed_s(self) -> float:
        return time.monotonic() - self.t0

    def started(self, snapshot: dict[str, Any]) -> bool:
        """Whether any agent trained a rollout in this invocation yet (workers have started)."""
        done = sum(p.rollouts for p in snapshot.values())
        if self.first is None:
            self.first = done
        return done > self.first

    def eta_s(self, snapshot: dict[str, Any]) -> float | None:
        """Seconds left at most at the rate so far (None before the first rollout of this invocation)."""
        done = sum(p.rollouts for p in snapshot.values())
        left = sum(p.left for p in snapshot.values())
        if self.first is None or done <= self.first:
            return None
        if left == 0:
            return 0.0
        return left * self.elapsed_s() / (done - self.first)

    def status(self, snapshot: dict[str, Any], workers: int) -> str:
        """``elapsed 0:01:02, ETA at most 0:20:00`` (or that the workers are still starting)."""
        text = f"elapsed {clock(self.elapsed_s())}"
        if not self.started(snapshot) and any(p.left for p in snapshot.values()):
            return f"{text}; starting {workers} worker(s): loading torch and SAPIEN"
        eta = self.eta_s(snapshot)
        return f"{text}, ETA at most {clock(eta)}" if eta is not None else text


def progress_table(snapshot: dict[str, Any], status: str = "", title: str = "fvrs train") -> Any:
    """A rich table of :func:`learning.runs.progress.read_progress`'s snapshot, ``status`` as its caption."""
    from rich.table import Table

    t = Table(title=title, caption=status or None)
    for col in ("strategy", "done", "successful", "rollouts", "best d_a"):
        t.add_column(col, justify="right" if col != "strategy" else "left")
    for name, p in snapshot.items():
        best = "-" if p.best_d_a is None else f"{p.best_d_a:.3f}"
        t.add_row(name, f"{p.done}/{p.agents}", str(p.successful), f"{p.rollouts}/{p.total_rollouts}", best)
    return t


def progress_line(snapshot: dict[str, Any], status: str) -> str:
    """One line of the snapshot, for logs: ``[elapsed ..., ETA ...] fv: 1/4 done, ...; pb: ...``."""
    parts = []
    for name, p in snapshot.items():
        best = "-" if p.best_d_a is None else f"{p.best_d_a:.3f}"
        parts.append(
            f"{name}: {p.done}/{p.agents} done, {p.successful} successful, "
            f"{p.rollouts}/{p.total_rollouts} rollouts, best d_a {best}"
        )
    return f"[{status}] " + "; ".join(parts)


def add_progress_arguments(p: argparse.ArgumentParser) -> None:
    """``--no-progress`` and ``--progress-every S`` (:func:`run_with_progress`'s ``show`` and ``every_s``)."""
    from pipelines.options import positive_seconds

    p.add_argument("--no-progress", action="store_true", help="no live table and no progress lines")
    p.add_argument(
        "--progress-every",
        type=positive_seconds,
        default=PROGRESS_EVERY_S,
        metavar="S",
        help="when stdout is not a terminal (a log file, a pipe), print a progress line every S seconds",
    )


def run_with_progress(
    cfg: Any, show: bool = True, every_s: float = PROGRESS_EVERY_S, title: str = "fvrs train"
) -> Path:
    """Run the experiment ``cfg`` with progress on screen (unless not ``show``); returns the run directory.
    ``title``: the live table's."""
    import os

    from learning.runs.experiment import run_experiment

    workers = cfg.workers or os.cpu_count() or 1
    clock = ProgressClock()
    lines = show and not sys.stdout.isatty()
    last_line = [-float("inf")]

    def print_line(snapshot: dict[str, Any], force: bool = False) -> None:
        if lines and (force or time.monotonic() - last_line[0] >= every_s):
            last_line[0] = time.monotonic()
            print(progress_line(snapshot, clock.status(snapshot, workers)), flush=True)

    if not (show and sys.stderr.isatty()):
        return run_experiment(cfg, progress=print_line if lines else None)

    from rich.console import Console
    from rich.live import Live

    console = Console(stderr=True)
    with Live(console=console, refresh_per_second=2, transient=False) as live:
        live.update(f"{title}: preparing {cfg.out or 'the run directory'} ...")

        def update(snapshot: dict[str, Any]) -> None:
            live.update(progress_table(snapshot, clock.status(snapshot, workers), title))
            print_line(snapshot)

        return run_experiment(cfg, progress=update)
