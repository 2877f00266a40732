"""Executors: run agents (one task each) on a local process pool or on Ray, retrying dead workers.

Both take the run directory and the (strategy, index) pairs to train and return
the failures as ``{(strategy, index): message}``. A task that raises a Python
error fails at once (a deterministic bug would only fail again); a worker that
dies (killed, out of memory, segfault) is restarted up to ``max_retries`` times,
and the restarted agent continues from its last checkpoint. An agent whose training
diverged (:class:`~learning.config.validation.DivergedError`: a non-finite loss, weight,
action or reward) is never retried either, and when divergences are the only
failures the executor raises a DivergedError naming the agent once the others have
finished: resuming would replay the same seeds into the same divergence, so the
caller must not suggest ``--resume``.

Stopping: pool workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process
group) and die with the process that started them (``PR_SET_PDEATHSIG`` on Linux, and
a watchdog thread everywhere), so a ``kill -9`` of the experiment leaves no agent
training behind the run directory's lock. On Ctrl-C the executor asks every worker to
stop after its current rollout (each checkpoints first), waits
:data:`STOP_GRACE_S` seconds and kills the workers still running, then re-raises
``KeyboardInterrupt``; the agents continue from their checkpoints on ``--resume``.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing as mp
import os
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from learning.runs import rundir
from learning.runs.agent_task import run_agent_task
from learning.config.validation import DivergedError
from sim.errors import FvrsError, MissingDependencyError

logger = logging.getLogger(__name__)

Key = tuple[str, int]


class ClusterConnectionError(FvrsError, ConnectionError):
    """The driver could not join the Ray cluster at ``--address`` (e.g. it lacks the cluster's token)."""


STOP_GRACE_S = 10.0  # after Ctrl-C, how long workers get to finish their rollout before they are killed
_stop: Any = None  # in a pool worker: the executor's stop event


def _init_worker(stop: Any = None, parent_pid: int | None = None) -> None:
    global _stop
    _stop = stop
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides how to stop
    if parent_pid is not None:
        _die_with_parent(parent_pid)
    # One agent per core: intra-op threads would only contend with the other workers.
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _die_with_parent(parent_pid: int) -> None:
    """Exit when ``parent_pid`` dies: at once by the kernel on Linux, else within a second."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="fvrs-parent-watchdog", daemon=True).start()


_PR_SET_PDEATHSIG = 1


def _stop_requested() -> bool:
    return _stop is not None and _stop.is_set()


def _local_task(run_dir: str, strategy: str, index: int) -> dict[str, Any]:
    return run_agent_task(run_dir, strategy, index, _stop_requested)


def run_local(
    run_dir: str,
    keys: list[Key],
    workers: int,
    max_retries: int,
    poll: Callable[[], None],
    poll_s: float = 1.0,
) -> dict[Key, str]:
    """Train the agents ``keys`` on a spawn-context process pool of ``workers`` processes."""
    ctx = mp.get_context("spawn")  # fork would copy SAPIEN and torch state; spawn starts clean
    stop = ctx.Event()
    remaining = list(keys)
    deaths: dict[Key, int] = {}
    failures: dict[Key, str] = {}
    diverged: dict[Key, str] = {}
    while remaining:
        broken: list[Key] = []
        pool = ProcessPoolExecutor(
            max_workers=max(1, min(workers, len(remaining))),
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(stop, os.getpid()),
        )
        futures: dict[Future, Key] = {}
        running: set[Key] = set()
        try:
            for s, i in remaining:
                futures[pool.submit(_local_task, run_dir, s, i)] = (s, i)
            while futures:
                done, _ = wait(list(futures), timeout=poll_s, return_when=FIRST_COMPLETED)
                for fut, key in futures.items():
                    if fut.running():
                        running.add(key)
                for fut in done:
                    key = futures.pop(fut)
                    try:
                        fut.result()
                    except BrokenProcessPool:
                        broken.append(key)
                    except DivergedError as e:  # deterministic: reported once all have finished
                        diverged[key] = str(e)
                        logger.info("agent %s #%d diverged: %s", key[0], key[1], e)
                    except Exception as e:  # the agent's own error, recorded in its error.txt
                        failures[key] = f"{type(e).__name__}: {e}"
                        logger.error("agent %s #%d failed: %s", key[0], key[1], e)
                poll()
        except KeyboardInterrupt:
            _stop_pool(pool, stop, list(futures))
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        remaining = []
        for key in broken:
            if (rundir.agent_dir(run_dir, *key) / rundir.DONE).exists():
                continue
            # Only agents that were running when the pool broke can have killed it.
            if key in running:
                deaths[key] = deaths.get(key, 0) + 1
            if deaths.get(key, 0) > max_retries:
                failures[key] = f"its worker died {deaths[key]} times"
            else:
                remaining.append(key)
        if remaining:
            logger.warning(
                "a worker died; restarting %d unfinished agent(s) from their checkpoints", len(remaining)
            )
    return _with_divergences(failures, diverged)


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
    """Ask the workers to stop after their rollout, wait up to :data:`STOP_GRACE_S`, then end them all."""
    stop.set()
    logger.info("stopping: each agent checkpoints after its current rollout")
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


def run_ray(
    run_dir: str,
    keys: list[Key],
    workers: int,
    address: str,
    max_retries: int,
    poll: Callable[[], None],
    poll_s: float = 1.0,
) -> dict[Key, str]:
    """Train the agents ``keys`` as Ray tasks (local Ray, or the cluster at ``address``).

    On a cluster every node must have fvrs installed and see ``run_dir`` (a shared
    filesystem); the driver also writes each returned result into the run directory.
    """
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("--executor ray needs Ray: pip install 'fvrs[ray]'") from None

    started = False
    if not ray.is_initialized():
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
                    f"--address {address}: could not join the Ray cluster: {e} Nothing was trained; "
                    f"--resume --out {run_dir} trains the run once the cluster takes this machine"
                ) from None
        else:
            # A short private temp dir: Ray's socket paths must stay under ~107 characters.
            tmp = tempfile.mkdtemp(prefix="fvrs-ray-")
            ray.init(num_cpus=workers, _temp_dir=tmp, **quiet)
        started = True
    try:
        # max_retries restarts dead workers only: Ray does not retry a task's exceptions (retry_exceptions).
        remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(_ray_task)
        refs = {remote.remote(str(Path(run_dir).resolve()), s, i): (s, i) for s, i in keys}
        failures: dict[Key, str] = {}
        diverged: dict[Key, str] = {}
        while refs:
            try:
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=poll_s)
            except KeyboardInterrupt:
                for ref in refs:  # the agents continue from their checkpoints on --resume
                    ray.cancel(ref, force=True)
                raise
            for ref in ready:
                key = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    if isinstance(e.cause, DivergedError):
                        diverged[key] = str(e.cause)
                        continue
                    failures[key] = f"{type(e.cause).__name__}: {e.cause}" if e.cause else str(e)
                    continue
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayError) as e:
                    failures[key] = f"its worker died more than {max_retries} times ({type(e).__name__})"
                    continue
                done = rundir.agent_dir(run_dir, *key) / rundir.DONE
                if not done.exists():  # a node without the shared run directory
                    rundir.atomic_write_json(done, result)
            poll()
        return _with_divergences(failures, diverged)
    finally:
        if started:
            ray.shutdown()


def _ray_task(run_dir: str, strategy: str, index: int) -> dict[str, Any]:
    _init_worker()
    return run_agent_task(run_dir, strategy, index)
