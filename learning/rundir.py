"""Run directories: atomic file writes and where each file of a run lives.

Layout of ``RUN_DIR``::

    config.json                 everything needed to rerun (the resolved ExperimentConfig)
    run.lock                    locked (flock) by the process running the experiment; holds its pid
    plan.npz                    a copy of the plan the agents were shaped with
    sessions.json               machine, library versions and wall time of each session (learning.provenance)
    agents/<strategy>/<i>/
        metrics.jsonl           one JSON object per line: evaluations and training rollouts
        checkpoint.pt           networks, optimisers, RNG states, loop state, the replay buffer's
                                size and checksums (tensors and plain values: learning.checkpoint)
        replay.npy              the replay buffer, memory-mapped (DDPG)
        status.json             latest rollouts / d_a, for the live progress display
        tb/                     TensorBoard event files
        done.json               written last, once the agent has finished (its result)

Every file that is replaced is written to a temporary file in the same directory,
flushed to disk and renamed over the old one, so a reader (or a resumed run after
``kill -9``) sees the old or the new version, never half of one.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sim.atomic_file import atomic_open
from sim.errors import ConfigError, FvrsError

CONFIG = "config.json"
LOCK = "run.lock"
PLAN = "plan.npz"
AGENTS = "agents"
METRICS = "metrics.jsonl"
CHECKPOINT = "checkpoint.pt"
REPLAY = "replay.npy"
STATUS = "status.json"
DONE = "done.json"
TENSORBOARD = "tb"


def agent_dir(run_dir: str | Path, strategy: str, index: int) -> Path:
    """The directory of agent ``index`` (0-based) of ``strategy``."""
    return Path(run_dir) / AGENTS / strategy_slug(strategy) / f"{index:03d}"


def strategy_slug(strategy: str) -> str:
    """A directory name for a strategy label such as ``fv:sigma=0.4``."""
    return "".join(ch if ch.isalnum() or ch in "-_.=" else "_" for ch in strategy)


def atomic_write(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` via a temporary file, fsync and rename."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return atomic_write(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def atomic_torch_save(path: str | Path, obj: Any) -> Path:
    """``torch.save`` to a temporary file, fsync, then rename over ``path``."""
    import torch

    with atomic_open(path, "wb") as f:
        torch.save(obj, f)
    return Path(path)


class RunLockedError(FvrsError):
    """Another process is running the experiment in this run directory."""


@contextlib.contextmanager
def locked(run_dir: str | Path) -> Iterator[Path]:
    """Hold an exclusive OS lock on ``run_dir``'s ``run.lock`` for the block (released when the process dies).

    Raises :class:`RunLockedError` naming the holder's pid if another process holds it.
    The lock is the process's own: the pool workers it starts die with it
    (:mod:`learning.executors`), so they never train on after the lock is released.
    """
    path = Path(run_dir) / LOCK
    f = open(path, "a+", encoding="utf-8")  # noqa: SIM115 - closed below, which releases the lock
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "unknown"
            raise RunLockedError(
                f"{run_dir}: in use by another fvrs process (pid {holder}); wait for it to finish or stop it"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        yield path
    finally:
        f.close()


@contextlib.contextmanager
def writing(run_dir: str | Path) -> Iterator[None]:
    """Turn an OSError while setting up ``run_dir`` (read-only, not a directory, disk full) into a ConfigError."""
    try:
        yield
    except OSError as e:
        what = e.strerror or type(e).__name__
        raise ConfigError(
            f"{run_dir}: cannot write the run directory ({what}: {e.filename or run_dir})"
        ) from None


# What a directory may already hold when a run starts in it: `fvrs run` saves the plan first, and an
# attempt that failed before writing config.json leaves its lock file.
_BEFORE_A_RUN = (PLAN, LOCK)


def check_new_run_dir(run_dir: str | Path) -> None:
    """Raise a ConfigError unless ``run_dir`` can hold a new run: absent, empty, or holding only a plan.

    A file, or a directory of other files, is refused rather than written into; a directory
    that holds a run already is the caller's to refuse or resume.
    """
    run = Path(run_dir)
    if run.exists() and not run.is_dir():
        raise ConfigError(f"--out {run}: is a file, not a run directory; give a new or empty directory")
    if run.is_dir() and not (run / CONFIG).exists():
        other = sorted(p.name for p in run.iterdir() if p.name not in _BEFORE_A_RUN)
        if other:
            shown = ", ".join(other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
            raise ConfigError(
                f"--out {run}: holds other files ({shown}) but no run ({CONFIG}); give a new or empty directory"
            )


def read_json(path: str | Path) -> Any:
    return json.loads(Path(path).read_text(encoding="utf-8"))


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """The complete lines of a JSON-lines file (a torn last line is ignored)."""
    out: list[dict[str, Any]] = []
    p = Path(path)
    if not p.exists():
        return out
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out
