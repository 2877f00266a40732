"""Experiments: A agents per shaping strategy trained on one plan, on a process pool or Ray (paper Sec. 5.2).

:func:`run_experiment` only orchestrates: it prepares the run directory
(:mod:`learning.runs.run_setup`), hands every agent that has no ``done.json`` yet to an
executor (:mod:`learning.runs.executors`; each agent is one task,
:mod:`learning.runs.agent_task`; killed agents continue from their checkpoints), polls
:func:`learning.runs.progress.read_progress` for the caller and returns the run directory.
The configuration is :class:`~learning.runs.experiment_config.ExperimentConfig`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path

from learning.runs import rundir
from learning.runs.agent_task import ERROR_FILE
from learning.runs.experiment_config import ExperimentConfig
from learning.runs.progress import StrategyProgress, needs_more_training, read_progress
from learning.runs.run_setup import check_checkpoints, prepare_run
from sim.errors import FvrsError

__all__ = [
    "AgentFailedError",
    "ExperimentConfig",
    "ExperimentInterrupted",
    "ProgressFn",
    "run_experiment",
]

logger = logging.getLogger(__name__)

ProgressFn = Callable[[dict[str, StrategyProgress]], None]


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped an experiment; its message says how to continue it."""


class AgentFailedError(FvrsError, RuntimeError):
    """Some agents of an experiment raised an error or their workers kept dying.

    ``failures`` says which and why; the message adds ``hint``, the command that continues.
    """

    def __init__(self, failures: str, hint: str) -> None:
        super().__init__(f"{failures}; {hint}")
        self.failures = failures


def run_experiment(config: ExperimentConfig, progress: ProgressFn | None = None, poll_s: float = 1.0) -> Path:
    """Run (or resume) an experiment and return its run directory.

    ``progress`` is called about every ``poll_s`` seconds with
    :func:`~learning.runs.progress.read_progress`'s snapshot. Raises :class:`FvrsError`
    subclasses for bad configs, broken checkpoints (before anything is trained) and when
    agents fail (after the others have finished). The run directory is locked for the
    whole call: a second process running the same directory gets
    :class:`~learning.runs.rundir.RunLockedError`.
    """
    from learning.runs import provenance

    with contextlib.ExitStack() as held:
        run, cfg = prepare_run(config, held)
        pending = [(s, i) for s in cfg.strategies for i in range(cfg.agents) if _pending(run, cfg, s, i)]
        if cfg.resume:
            _say_fresh_agents(run, pending)
            check_checkpoints(run, cfg, pending)
        try:
            with provenance.recorded_invocation(run, cfg.device):
                _train(run, cfg, pending, progress, poll_s)
        except KeyboardInterrupt:
            raise ExperimentInterrupted(
                f"every agent stopped at its last checkpoint; --resume --out {run} continues the run"
            ) from None
    return run


def _say_fresh_agents(run: Path, pending: list[tuple[str, int]]) -> None:
    """On resume, name in one line the agents that have no directory: they train from scratch."""
    fresh = [f"{s} #{i}" for s, i in pending if not rundir.agent_dir(run, s, i).exists()]
    if fresh:
        shown = ", ".join(fresh[:6]) + (f" and {len(fresh) - 6} more" if len(fresh) > 6 else "")
        logger.warning(
            "%s: %d agent(s) have no directory (never started, or removed): %s; they train from scratch",
            run,
            len(fresh),
            shown,
        )


def _pending(run: Path, cfg: ExperimentConfig, strategy: str, index: int) -> bool:
    adir = rundir.agent_dir(run, strategy, index)
    if not (adir / rundir.DONE).exists():
        return True
    identity = rundir.agent_identity(strategy, index, cfg.seed)
    return needs_more_training(rundir.read_done(adir, identity, who=f"agent {strategy} #{index}"), cfg)


def _train(
    run: Path,
    cfg: ExperimentConfig,
    pending: list[tuple[str, int]],
    progress: ProgressFn | None,
    poll_s: float,
) -> None:
    """Train the ``pending`` agents on the configured executor; raise AgentFailedError if any failed."""
    workers = cfg.workers or os.cpu_count() or 1
    logger.info("%s: %d agents to train on %d workers (%s)", run, len(pending), workers, cfg.executor)

    def poll() -> None:
        if progress is not None:
            progress(read_progress(run))

    t0 = time.perf_counter()
    if pending:
        from learning.runs import executors

        if cfg.executor == "ray":
            failures = executors.run_ray(
                str(run), pending, workers, cfg.address, cfg.max_retries, poll, poll_s
            )
        else:
            failures = executors.run_local(str(run), pending, workers, cfg.max_retries, poll, poll_s)
    else:
        failures = {}
    poll()
    logger.info("%s: finished in %.1f s", run, time.perf_counter() - t0)
    if failures:
        (s, i), msg = next(iter(failures.items()))
        error_file = rundir.agent_dir(run, s, i) / ERROR_FILE
        see = f" (see {error_file})" if error_file.is_file() else ""
        diverged = any(m.startswith("DivergedError: ") for m in failures.values())
        hint = f"rerun with --resume --out {run}" + (
            " (the diverged agents would diverge again: start a new run for them)" if diverged else ""
        )
        raise AgentFailedError(f"{len(failures)} agent(s) failed, e.g. {s} #{i}: {msg}{see}", hint)
