"""What ran an experiment: the machine and library versions of each training invocation, in ``invocations.json``.

A run may be trained by several invocations of ``fvrs train``/``fvrs run`` (``--resume`` after a
kill, on another machine); each appends one record when it starts and completes it when it ends::

    {"started": "2026-12-14T17:00:00", "started_unix": 1797268800.0, "ended": "...", "wall_s": 812.4,
     "interrupted": false,
     "machine": {"system": "Linux", "arch": "x86_64", "cpu": "AMD EPYC", "cores": 2, "python": "3.11.9"},
     "versions": {"fvrs": "0.1.0", "torch": "2.13.0+cpu", "sapien": "3.0.3", ...}}

While it trains an invocation records ``seen_unix`` (after 1, 2, 4, ... s, then every :data:`HEARTBEAT_S` s)
(:func:`heartbeat`), so that a killed invocation, which keeps ``ended: null`` and ``wall_s:
null``, still counts its time up to then. The report names each distinct machine and
the versions, and sums the invocations' wall time. Runs recorded before the file had this name
keep their records in ``sessions.json``: they are read from it, and the next invocation carries
them over into ``invocations.json``.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import logging
import os
import platform
import threading
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

from learning.runs import rundir

logger = logging.getLogger(__name__)

INVOCATIONS = "invocations.json"  # one record per training invocation
SESSIONS = "sessions.json"  # the file's earlier name: read while a run has no invocations.json
HEARTBEAT_S = 30.0  # how often a training invocation records that it is alive
# The libraries whose versions change what an experiment computes (the plan file records the planners').
VERSIONED = ("fvrs", "torch", "sapien", "ompl", "toppra", "numpy", "gymnasium")


def library_versions() -> dict[str, str]:
    """Installed versions of :data:`VERSIONED` ("not installed" for a missing one)."""
    out = {}
    for name in VERSIONED:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def machine(device: str = "cpu") -> dict[str, Any]:
    """This machine: OS, architecture, CPU model, cores, Python and, for a CUDA device, the GPU."""
    info: dict[str, Any] = {
        "system": platform.system(),
        "arch": platform.machine(),
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
    }
    if device.startswith("cuda"):
        import torch

        info["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return info


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def invocations_path(run_dir: str | Path) -> Path:
    """The run's invocation records: ``invocations.json``, or for a run recorded before that name
    and not trained since, its ``sessions.json`` (``invocations.json`` when it has neither)."""
    run = Path(run_dir)
    legacy = run / SESSIONS
    return legacy if not (run / INVOCATIONS).exists() and legacy.exists() else run / INVOCATIONS


def has_invocation_records(run_dir: str | Path) -> bool:
    """Whether the run keeps invocation records (``invocations.json`` or the older ``sessions.json``)."""
    return invocations_path(run_dir).is_file()


def read_invocations(run_dir: str | Path) -> list[dict[str, Any]]:
    """The invocation records of a run that are well formed (empty for runs made before fvrs kept them)."""
    return _read_records(invocations_path(run_dir))[0]


def _read_records(path: Path) -> tuple[list[dict[str, Any]], bool]:
    """The well-formed records of ``path``, and whether the file holds anything else (so that rewriting
    it would lose something); a missing file is no records and nothing else."""
    try:
        data = rundir.read_json(path)
    except FileNotFoundError:
        return [], False
    except (OSError, ValueError):
        return [], True
    if not isinstance(data, list):
        return [], True
    records = [s for s in data if _well_formed(s)]
    return records, len(records) < len(data)


def _well_formed(record: Any) -> bool:
    """Whether an invocation record has the types the report reads (times as numbers or null)."""
    if not isinstance(record, dict):
        return False
    times = (record.get(k) for k in ("wall_s", "started_unix", "seen_unix"))
    number = all(t is None or rundir.is_number(t) for t in times)
    texts = all(isinstance(record.get(k, {}), dict) for k in ("machine", "versions"))
    return number and texts


def start_invocation(run_dir: str | Path, device: str = "cpu") -> int:
    """Append the record of this training invocation to the run's ``invocations.json``; returns its index.

    A run recorded in ``sessions.json`` (the file's earlier name) goes on in ``invocations.json``:
    its records are carried over and ``sessions.json`` is removed once they are written. A file
    that is not a list of well-formed records is kept, renamed to ``<name>.unreadable-<time>.json``
    (with a warning naming it), and the readable records go on in a new ``invocations.json``: no
    earlier record is dropped silently.
    """
    run = Path(run_dir)
    path = invocations_path(run)
    records, unreadable = _read_records(path)
    if unreadable:
        kept = path.with_name(f"{path.stem}.unreadable-{datetime.now():%Y%m%d-%H%M%S-%f}.json")
        path.rename(kept)
        logger.warning(
            "%s: not a list of well-formed invocation records; kept as %s, the %d readable ones go on",
            path,
            kept.name,
            len(records),
        )
    records.append(
        {
            "started": datetime.now().isoformat(timespec="seconds"),
            "ended": None,
            "wall_s": None,
            "interrupted": False,
            "machine": machine(device),
            "versions": library_versions(),
            "started_unix": round(time.time(), 3),
        }
    )
    rundir.atomic_write_json(run / INVOCATIONS, records)
    if path.name == SESSIONS and path.exists():
        path.unlink()
        logger.info("%s: its %d invocation record(s) go on in %s", path, len(records) - 1, INVOCATIONS)
    return len(records) - 1


def end_invocation(run_dir: str | Path, index: int, interrupted: bool = False) -> None:
    """Complete invocation ``index``'s record: when it ended, its wall time, whether Ctrl-C stopped it."""
    records = read_invocations(run_dir)
    if not 0 <= index < len(records):
        return
    s = records[index]
    s["ended"] = datetime.now().isoformat(timespec="seconds")
    s["wall_s"] = round(time.time() - float(s.get("started_unix", time.time())), 1)
    s["interrupted"] = interrupted
    rundir.atomic_write_json(Path(run_dir) / INVOCATIONS, records)


def heartbeat(run_dir: str | Path, index: int) -> None:
    """Record that invocation ``index`` is still running (its wall time if it is killed before it ends)."""
    records = read_invocations(run_dir)
    if 0 <= index < len(records):
        records[index]["seen_unix"] = round(time.time(), 3)
        rundir.atomic_write_json(Path(run_dir) / INVOCATIONS, records)


def invocation_wall_s(record: dict[str, Any]) -> float:
    """An invocation's wall time: to its end, or for a killed one to its last :func:`heartbeat` (0 without)."""
    if record.get("wall_s") is not None:
        return float(record["wall_s"])
    seen, started = record.get("seen_unix"), record.get("started_unix")
    return max(0.0, float(seen) - float(started)) if seen is not None and started is not None else 0.0


def wall_time_s(records: list[dict[str, Any]]) -> float:
    """The summed wall time of the invocations (a killed one's up to its last heartbeat)."""
    return float(sum(invocation_wall_s(s) for s in records))


def invocations_note(records: list[dict[str, Any]]) -> str:
    """How the invocations' wall time was counted, e.g.
    ``over 3 invocation(s) (1 killed, counted to its last heartbeat)``."""
    killed = [s for s in records if s.get("wall_s") is None]
    unknown = sum(1 for s in killed if s.get("seen_unix") is None)
    note = f"over {len(records)} invocation(s)"
    if killed:
        note += f" ({len(killed)} killed, counted to its last heartbeat" + (
            f"; {unknown} without one, its time unknown)" if unknown else ")"
        )
    return note


@contextlib.contextmanager
def recorded_invocation(run_dir: str | Path, device: str = "cpu") -> Iterator[int]:
    """Record the enclosed work as one invocation of ``run_dir``: started now, ended on exit however the
    work ends (as interrupted after Ctrl-C, as ended after an error), and meanwhile a :func:`heartbeat`
    from a background thread after 1, 2, 4, ... seconds, then every :data:`HEARTBEAT_S` seconds, so
    that an invocation killed early still has a heartbeat near its end and a long one writes rarely."""
    index = start_invocation(run_dir, device)
    stop = threading.Event()

    def beat() -> None:
        delay = min(1.0, HEARTBEAT_S)
        while not stop.wait(delay):
            heartbeat(run_dir, index)
            delay = min(2 * delay, HEARTBEAT_S)

    thread = threading.Thread(target=beat, name="fvrs-heartbeat", daemon=True)
    thread.start()
    interrupted = False
    try:
        yield index
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        stop.set()
        thread.join()
        end_invocation(run_dir, index, interrupted=interrupted)
