"""Executors: run jobs (an fvrs agent or an SB3 peer each) on a local process pool or on Ray, retrying dead workers.

A job (:class:`Job`) is plain data: the name of its task (:data:`JOB_KINDS`: ``agent``,
:func:`learning.runs.agent_task.run_agent_task`; ``peer``, :func:`learning.runs.peers.run_peer_task`),
its keyword arguments (strings, numbers, lists and tables of them), the file it writes when it
has finished and the (name, index) it is reported under. Only the task's name and arguments
reach a worker process or a Ray node. :func:`run_jobs` runs them and returns the failures as
``{key: message}``; :func:`run_local` and :func:`run_ray` run the agents of a run directory.

A task that raises a Python error fails at once (a deterministic bug would only fail again); a
worker that dies (killed, out of memory, segfault) is restarted up to ``max_retries`` times, and
the restarted job continues from its last checkpoint. A job whose training
diverged (:class:`~learning.config.validation.DivergedError`: a non-finite loss, weight,
action or reward) is never retried either, and when divergences are the only
failures the executor raises a DivergedError naming the agent once the others have
finished: resuming would replay the same seeds into the same divergence, so the
caller must not suggest ``--resume``.

Stopping: pool workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process
group) and die with the process that started them (``PR_SET_PDEATHSIG`` on Linux, and
a watchdog thread everywhere), so a ``kill -9`` of the experiment leaves no agent
training behind the run directory's lock. On Ctrl-C the executor asks every worker to
stop (each task checkpoints or keeps its last checkpoint, then raises), waits
:data:`STOP_GRACE_S` seconds and kills the workers still running, then re-raises
``KeyboardInterrupt``; the jobs continue from their checkpoints on ``--resume``.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import multiprocessing as mp
import os
import signal
import tempfile
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from learning.config.validation import DivergedError
from learning.runs import rundir
from sim.errors import FvrsError, MissingDependencyError
from sim.processes import die_with_parent

logger = logging.getLogger(__name__)

Key = tuple[str, int]
PollFn = Callable[[], None]
ResultFn = Callable[[Key, dict[str, Any]], None]

# A job's kind -> the module and function of its task. The task takes the job's arguments and, on a
# process pool, ``should_stop`` (a callable: whether the executor asks it to stop); it returns the
# finished job's record (JSON-ready), which it has written to the job's ``done`` file.
JOB_KINDS: dict[str, tuple[str, str]] = {
    "agent": ("learning.runs.agent_task", "run_agent_task"),
    "peer": ("learning.runs.peers", "run_peer_task"),
}


class ClusterConnectionError(FvrsError, ConnectionError):
    """The driver could not join the Ray cluster at ``--address`` (e.g. it lacks the cluster's token)."""


@dataclass(frozen=True)
class Job:
    """One job of an executor, all plain data.

    ``key``: the (name, index) its failures and log lines name (an agent's strategy, a peer's method);
    ``kind``: its task (:data:`JOB_KINDS`); ``args``: the task's keyword arguments, strings, numbers,
    booleans, None and lists and string-keyed tables of them (a ValueError otherwise), which is all a
    worker is sent; ``done``: the file the task writes once the job has finished (a job whose worker
    died after writing it is not restarted, and on Ray the driver writes the returned record there
    when the node that ran it does not share the directory).
    """

    key: Key
    kind: str
    args: dict[str, Any] = field(hash=False)
    done: str

    def __post_init__(self) -> None:
        if self.kind not in JOB_KINDS:
            raise ValueError(
                f"job {self.key}: unknown kind {self.kind!r}; expected one of {', '.join(JOB_KINDS)}"
            )
        _check_plain(self.args, f"job {self.key[0]} #{self.key[1]}: args")


def _check_plain(value: Any, where: str) -> None:
    """A ValueError naming ``where`` unless ``value`` is plain data (what a job may send to a worker)."""
    if value is None or type(value) in (str, int, float, bool):
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: expected string keys, found {k!r}")
            _check_plain(v, f"{where}.{k}")
        return
    raise ValueError(
        f"{where}: expected plain data (strings, numbers, lists, tables), found {type(value).__name__}"
    )


def agent_jobs(run_dir: str, keys: Sequence[Key]) -> list[Job]:
    """The jobs that train (or continue) the agents ``keys`` ((strategy, index) pairs) of ``run_dir``."""
    return [
        Job(
            (s, i),
            "agent",
            {"run_dir": run_dir, "strategy": s, "index": i},
            str(rundir.agent_dir(run_dir, s, i) / rundir.DONE),
        )
        for s, i in keys
    ]


def _task(kind: str) -> Callable[..., dict[str, Any]]:
    module, name = JOB_KINDS[kind]
    return getattr(importlib.import_module(module), name)


STOP_GRACE_S = 10.0  # after Ctrl-C, how long workers get to finish their rollout before they are killed
_stop: Any = None  # in a pool worker: the executor's stop event


def _init_worker(stop: Any = None, parent_pid: int | None = None) -> None:
    global _stop
    _stop = stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides how to stop
    if parent_pid is not None:
        die_with_parent(parent_pid)
    # One agent per core: intra-op threads would only contend with the other workers.
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _stop_requested() -> bool:
    return _stop is not None and _stop.is_set()


def _local_job(kind: str, args: dict[str, Any]) -> dict[str, Any]:
    return _task(kind)(**args, should_stop=_stop_requested)


def run_jobs(
    jobs: Sequence[Job],
    executor: str,
    workers: int,
    max_retries: int,
    poll: PollFn,
    *,
    address: str = "",
    poll_s: float = 1.0,
    on_result: ResultFn | None = None,
    resume_hint: str = "rerun once the cluster takes this machine",
) -> dict[Key, str]:
    """Run ``jobs`` on ``executor`` (``local``: :func:`run_jobs_local`; ``ray``, on the cluster at ``address``
    or a local Ray: :func:`run_jobs_ray`, ``resume_hint`` its)."""
    if executor == "ray":
        return run_jobs_ray(jobs, workers, address, max_retries, poll, poll_s, on_result, resume_hint)
    if executor != "local":
        raise ValueError(f"executor: expected local or ray, got {executor!r}")
    return run_jobs_local(jobs, workers, max_retries, poll, poll_s, on_result)


def run_local(
    run_dir: str,
    keys: list[Key],
    workers: int,
    max_retries: int,
    poll: PollFn,
    poll_s: float = 1.0,
) -> dict[Key, str]:
    """Train the agents ``keys`` of ``run_dir`` on a local process pool (:func:`run_jobs_local`)."""
    return run_jobs_local(agent_jobs(run_dir, keys), workers, max_retries, poll, poll_s)


class _Outcomes:
    """What the finished jobs came to: their failures and divergences, each result handed on."""

    def __init__(self, on_result: ResultFn | None) -> None:
        self.on_result = on_result
        self.failures: dict[Key, str] = {}
        self.diverged: dict[Key, str] = {}

    def finished(self, key: Key, result: dict[str, Any]) -> None:
        if self.on_result is not None:
            self.on_result(key, result)

    def finished_earlier(self, job: Job) -> None:
        """``job`` finished (its ``done`` file is there) but its record never came back."""
        if self.on_result is not None:
            self.on_result(job.key, rundir.read_json(job.done))

    def failed(self, key: Key, error: BaseException | None, message: str = "") -> None:
        """Record ``key``'s error (a divergence apart: reported once all have finished) or ``message``."""
        if isinstance(error, DivergedError):
            self.diverged[key] = str(error)
            logger.info("agent %s #%d diverged: %s", key[0], key[1], error)
            return
        self.failures[key] = message or f"{type(error).__name__}: {error}"
        logger.error("agent %s #%d failed: %s", key[0], key[1], self.failures[key])

    def result(self) -> dict[Key, str]:
        return _with_divergences(self.failures, self.diverged)


def run_jobs_local(
    jobs: Sequence[Job],
    workers: int,
    max_retries: int,
    poll: PollFn,
    poll_s: float = 1.0,
    on_result: ResultFn | None = None,
) -> dict[Key, str]:
    """Run ``jobs`` on a spawn-context process pool of ``workers`` processes, restarting dead workers.

    ``poll`` is called about every ``poll_s`` seconds; ``on_result(key, record)`` with each finished
    job's record (read from its ``done`` file when its worker died after writing it).
    """
    ctx = mp.get_context("spawn")  # fork would copy SAPIEN and torch state; spawn starts clean
    stop = ctx.Event()
    outcomes = _Outcomes(on_result)
    deaths: dict[Key, int] = {}
    remaining = list(jobs)
    while remaining:
        broken, running = _pool_round(ctx, stop, remaining, workers, outcomes, poll, poll_s)
        remaining = _to_restart(broken, running, deaths, max_retries, outcomes)
        if remaining:
            logger.warning(
                "a worker died; restarting %d unfinished job(s) from their checkpoints", len(remaining)
            )
    return outcomes.result()


def _pool_round(
    ctx: Any,
    stop: Any,
    jobs: list[Job],
    workers: int,
    outcomes: _Outcomes,
    poll: PollFn,
    poll_s: float,
) -> tuple[list[Job], set[Key]]:
    """Run ``jobs`` on one pool until each has finished or the pool broke; the jobs it broke under and
    the keys of the jobs that were running (one of them killed it)."""
    pool = ProcessPoolExecutor(
        max_workers=max(1, min(workers, len(jobs))),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(stop, os.getpid()),
    )
    futures: dict[Future, Job] = {}
    broken: list[Job] = []
    running: set[Key] = set()
    try:
        for job in jobs:
            futures[pool.submit(_local_job, job.kind, job.args)] = job
        while futures:
            done, _ = wait(list(futures), timeout=poll_s, return_when=FIRST_COMPLETED)
            running.update(job.key for fut, job in futures.items() if fut.running())
            for fut in done:
                job = futures.pop(fut)
                if _collect(fut, job, outcomes):
                    broken.append(job)
            poll()
    except KeyboardInterrupt:
        _stop_pool(pool, stop, list(futures))
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return broken, running


def _collect(fut: Future, job: Job, outcomes: _Outcomes) -> bool:
    """Record the finished future of ``job``; whether its pool broke (the job to run again)."""
    try:
        result = fut.result()
    except BrokenProcessPool:
        return True
    except Exception as e:  # the job's own error (an agent's is also in its error.txt)
        outcomes.failed(job.key, e)
    else:
        outcomes.finished(job.key, result)
    return False


def _to_restart(
    broken: list[Job], running: set[Key], deaths: dict[Key, int], max_retries: int, outcomes: _Outcomes
) -> list[Job]:
    """The jobs of a broken pool to run again: unfinished ones whose worker died at most ``max_retries`` times."""
    again = []
    for job in broken:
        if Path(job.done).exists():  # it finished before its result came back
            outcomes.finished_earlier(job)
            continue
        # Only jobs that were running when the pool broke can have killed it.
        if job.key in running:
            deaths[job.key] = deaths.get(job.key, 0) + 1
        if deaths.get(job.key, 0) > max_retries:
            outcomes.failed(job.key, None, f"its worker died {deaths[job.key]} times")
        else:
            again.append(job)
    return again


def _with_divergences(failures: dict[Key, str], diverged: dict[Key, str]) -> dict[Key, str]:
    """The failures to return, divergences among them; raise DivergedError when they are all divergences.

    Alone, divergences are one line naming the first agent (not the caller's "--resume" hint: the
    same seeds diverge again); beside other failures they are listed with them.
    """
    if diverged and not failures:
        (s, i), msg = next(iter(diverged.items()))
        more = f" (and {len(diverged) - 1} more agent(s) diverged)" if len(diverged) > 1 else ""
        raise DivergedError(f"agent {s} #{i}: {msg}{more}")
    return {**failures, **{key: f"{DivergedError.__name__}: {msg}" for key, msg in diverged.items()}}


def _stop_pool(pool: ProcessPoolExecutor, stop: Any, futures: list[Future]) -> None:
    """Ask the workers to stop, wait up to :data:`STOP_GRACE_S`, then end them all."""
    stop.set()
    logger.info("stopping: each job checkpoints (or keeps its last checkpoint) and stops")
    for fut in futures:
        fut.cancel()  # those not handed to a worker yet
    try:
        wait(futures, timeout=STOP_GRACE_S)
    except KeyboardInterrupt:  # a second Ctrl-C: do not wait
        pass
    # The workers are idle now or did not stop in time. ProcessPoolExecutor has no public way
    # to end them (Python 3.14 adds terminate_workers).
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for proc in processes:
        if proc.is_alive():
            proc.kill()
    for proc in processes:
        proc.join(timeout=5.0)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("--executor ray needs Ray: pip install 'fvrs[ray]'") from None
    return ray


@contextlib.contextmanager
def ray_connection(address: str, workers: int, resume_hint: str) -> Iterator[Any]:
    """Ray, joined to the cluster at ``address`` (or a local Ray of ``workers`` CPUs) for the ``with`` block.

    An already initialised Ray is used as it is (and left running). A cluster that cannot be joined
    is a :class:`ClusterConnectionError` ending with ``resume_hint`` (how to continue once it can).
    """
    ray = _import_ray()
    if ray.is_initialized():
        yield ray
        return
    # Ray's own log lines (its "Connecting to ..." among them) only at the level fvrs logs at.
    quiet: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": logger.getEffectiveLevel(),
    }
    if address:
        try:
            ray.init(address=address, **quiet)
        except ConnectionError as e:  # Ray's AuthenticationError among them
            raise ClusterConnectionError(
                f"--address {address}: could not join the Ray cluster: {e} Nothing was trained; {resume_hint}"
            ) from None
    else:
        # A short private temp dir: Ray's socket paths must stay under ~107 characters.
        ray.init(num_cpus=workers, _temp_dir=tempfile.mkdtemp(prefix="fvrs-ray-"), **quiet)
    try:
        yield ray
    finally:
        ray.shutdown()


def run_ray(
    run_dir: str,
    keys: list[Key],
    workers: int,
    address: str,
    max_retries: int,
    poll: PollFn,
    poll_s: float = 1.0,
) -> dict[Key, str]:
    """Train the agents ``keys`` of ``run_dir`` as Ray tasks (:func:`run_jobs_ray`).

    On a cluster every node must have fvrs installed and see ``run_dir`` (a shared
    filesystem); the driver also writes each returned result into the run directory.
    """
    run = str(Path(run_dir).resolve())
    hint = f"--resume --out {run_dir} trains the run once the cluster takes this machine"
    with ray_connection(address, workers, hint):
        return run_jobs_ray(agent_jobs(run, keys), workers, address, max_retries, poll, poll_s)


def run_jobs_ray(
    jobs: Sequence[Job],
    workers: int,
    address: str,
    max_retries: int,
    poll: PollFn,
    poll_s: float = 1.0,
    on_result: ResultFn | None = None,
    resume_hint: str = "rerun once the cluster takes this machine",
) -> dict[Key, str]:
    """Run ``jobs`` as Ray tasks of one CPU each (local Ray, or the cluster at ``address``); Ray restarts
    a task whose worker died up to ``max_retries`` times. ``poll``, ``on_result``: as :func:`run_jobs_local`'s;
    ``resume_hint``: :func:`ray_connection`'s.

    Every node must see the jobs' files (a shared filesystem); the driver writes a returned record to its
    job's ``done`` file when that file is not there.
    """
    with ray_connection(address, workers, resume_hint) as ray:
        # max_retries restarts dead workers only: Ray does not retry a task's exceptions (retry_exceptions).
        remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(_ray_job)
        refs = {remote.remote(job.kind, job.args): job for job in jobs}
        outcomes = _Outcomes(on_result)
        while refs:
            try:
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=poll_s)
            except KeyboardInterrupt:
                for ref in refs:  # the jobs continue from their checkpoints on --resume
                    ray.cancel(ref, force=True)
                raise
            for ref in ready:
                _collect_ray(ray, ref, refs.pop(ref), max_retries, outcomes)
            poll()
        return outcomes.result()


def _collect_ray(ray: Any, ref: Any, job: Job, max_retries: int, outcomes: _Outcomes) -> None:
    """Record the finished Ray task ``ref`` of ``job``."""
    try:
        result = ray.get(ref)
    except ray.exceptions.RayTaskError as e:
        cause = e.cause
        outcomes.failed(job.key, cause, "" if cause is not None else str(e))
        return
    except ray.exceptions.RayError as e:  # WorkerCrashedError among them
        outcomes.failed(job.key, None, f"its worker died more than {max_retries} times ({type(e).__name__})")
        return
    done = Path(job.done)
    if not done.exists():  # a node without the shared directory
        rundir.atomic_write_json(done, result)
    outcomes.finished(job.key, result)


def _ray_job(kind: str, args: dict[str, Any]) -> dict[str, Any]:
    _init_worker()
    return _task(kind)(**args)
