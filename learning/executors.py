"""Executors: run agents (one task each) on a local process pool or on Ray, retrying dead workers.

Both take the run directory and the (strategy, index) pairs to train and return
the failures as ``{(strategy, index): message}``. A task that raises a Python
error fails at once (a deterministic bug would only fail again); a worker that
dies (killed, out of memory, segfault) is restarted up to ``max_retries`` times,
and the restarted agent continues from its last checkpoint.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import tempfile
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from learning import rundir
from sim.errors import MissingDependencyError

logger = logging.getLogger(__name__)

Key = tuple[str, int]


def _init_worker() -> None:
    # One agent per core: intra-op threads would only contend with the other workers.
    import torch

    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _local_task(run_dir: str, strategy: str, index: int) -> dict[str, Any]:
    from learning.experiment import _task

    return _task(run_dir, strategy, index)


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
    remaining = list(keys)
    deaths: dict[Key, int] = {}
    failures: dict[Key, str] = {}
    while remaining:
        broken: list[Key] = []
        pool = ProcessPoolExecutor(
            max_workers=max(1, min(workers, len(remaining))), mp_context=ctx, initializer=_init_worker
        )
        try:
            futures: dict[Future, Key] = {
                pool.submit(_local_task, run_dir, s, i): (s, i) for s, i in remaining
            }
            running: set[Key] = set()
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
                    except Exception as e:  # the agent's own error, recorded in its error.txt
                        failures[key] = f"{type(e).__name__}: {e}"
                        logger.error("agent %s #%d failed: %s", key[0], key[1], e)
                poll()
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
    return failures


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
        if address:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        else:
            # A short private temp dir: Ray's socket paths must stay under ~107 characters.
            tmp = tempfile.mkdtemp(prefix="fvrs-ray-")
            ray.init(num_cpus=workers, include_dashboard=False, _temp_dir=tmp, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=max_retries)(_ray_task)
        refs = {remote.remote(str(Path(run_dir).resolve()), s, i): (s, i) for s, i in keys}
        failures: dict[Key, str] = {}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=poll_s)
            for ref in ready:
                key = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    failures[key] = f"{type(e.cause).__name__}: {e.cause}" if e.cause else str(e)
                    continue
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayError) as e:
                    failures[key] = f"its worker died more than {max_retries} times ({type(e).__name__})"
                    continue
                done = rundir.agent_dir(run_dir, *key) / rundir.DONE
                if not done.exists():  # a node without the shared run directory
                    rundir.atomic_write_json(done, result)
            poll()
        return failures
    finally:
        if started:
            ray.shutdown()


def _ray_task(run_dir: str, strategy: str, index: int) -> dict[str, Any]:
    _init_worker()
    from learning.experiment import _task

    return _task(run_dir, strategy, index)
