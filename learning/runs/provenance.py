"""What ran an experiment: the machine and library versions of each session, in ``sessions.json``.

A run may be trained over several sessions (``--resume`` after a kill, on another
machine); each appends one record when it starts and completes it when it ends::

    {"started": "2026-12-14T17:00:00", "started_unix": 1797268800.0, "ended": "...", "wall_s": 812.4,
     "interrupted": false,
     "machine": {"system": "Linux", "arch": "x86_64", "cpu": "AMD EPYC", "cores": 2, "python": "3.11.9"},
     "versions": {"fvrs": "0.1.0", "torch": "2.13.0+cpu", "sapien": "3.0.3", ...}}

While it trains a session records ``seen_unix`` (after 1, 2, 4, ... s, then every :data:`HEARTBEAT_S` s)
(:func:`heartbeat`), so that a killed session, which keeps ``ended: null`` and ``wall_s:
null``, still counts its time up to then. The report names each distinct machine and
the versions, and sums the sessions' wall time.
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

SESSIONS = "sessions.json"
HEARTBEAT_S = 30.0  # how often a training session records that it is alive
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


def read_sessions(run_dir: str | Path) -> list[dict[str, Any]]:
    """The session records of a run that are well formed (empty for runs made before fvrs kept them)."""
    return _read_sessions(Path(run_dir) / SESSIONS)[0]


def _read_sessions(path: Path) -> tuple[list[dict[str, Any]], bool]:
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
    sessions = [s for s in data if _well_formed(s)]
    return sessions, len(sessions) < len(data)


def _well_formed(session: Any) -> bool:
    """Whether a session record has the types the report reads (times as numbers or null)."""
    if not isinstance(session, dict):
        return False
    times = (session.get(k) for k in ("wall_s", "started_unix", "seen_unix"))
    number = all(t is None or rundir.is_number(t) for t in times)
    texts = all(isinstance(session.get(k, {}), dict) for k in ("machine", "versions"))
    return number and texts


def start_session(run_dir: str | Path, device: str = "cpu") -> int:
    """Append the record of this training invocation to the run's ``sessions.json``; returns its index.

    A ``sessions.json`` that is not a list of well-formed records is kept, renamed to
    ``sessions.unreadable-<time>.json`` (with a warning naming it), and the readable records
    go on in a new one: no earlier record is dropped silently.
    """
    path = Path(run_dir) / SESSIONS
    sessions, unreadable = _read_sessions(path)
    if unreadable:
        kept = path.with_name(f"sessions.unreadable-{datetime.now():%Y%m%d-%H%M%S-%f}.json")
        path.rename(kept)
        logger.warning(
            "%s: not a list of well-formed session records; kept as %s, the %d readable ones go on",
            path,
            kept.name,
            len(sessions),
        )
    sessions.append(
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
    rundir.atomic_write_json(Path(run_dir) / SESSIONS, sessions)
    return len(sessions) - 1


def end_session(run_dir: str | Path, index: int, interrupted: bool = False) -> None:
    """Complete session ``index``'s record: when it ended, its wall time, whether Ctrl-C stopped it."""
    sessions = read_sessions(run_dir)
    if not 0 <= index < len(sessions):
        return
    s = sessions[index]
    s["ended"] = datetime.now().isoformat(timespec="seconds")
    s["wall_s"] = round(time.time() - float(s.get("started_unix", time.time())), 1)
    s["interrupted"] = interrupted
    rundir.atomic_write_json(Path(run_dir) / SESSIONS, sessions)


def heartbeat(run_dir: str | Path, index: int) -> None:
    """Record that session ``index`` is still running (its wall time if it is killed before it ends)."""
    sessions = read_sessions(run_dir)
    if 0 <= index < len(sessions):
        sessions[index]["seen_unix"] = round(time.time(), 3)
        rundir.atomic_write_json(Path(run_dir) / SESSIONS, sessions)


def session_wall_s(session: dict[str, Any]) -> float:
    """A session's wall time: to its end, or for a killed one to its last :func:`heartbeat` (0 without)."""
    if session.get("wall_s") is not None:
        return float(session["wall_s"])
    seen, started = session.get("seen_unix"), session.get("started_unix")
    return max(0.0, float(seen) - float(started)) if seen is not None and started is not None else 0.0


def wall_time_s(sessions: list[dict[str, Any]]) -> float:
    """The summed wall time of the sessions (a killed one's up to its last heartbeat)."""
    return float(sum(session_wall_s(s) for s in sessions))


def sessions_note(sessions: list[dict[str, Any]]) -> str:
    """How the sessions' wall time was counted, e.g. ``over 3 session(s) (1 killed, counted to its last heartbeat)``."""
    killed = [s for s in sessions if s.get("wall_s") is None]
    unknown = sum(1 for s in killed if s.get("seen_unix") is None)
    note = f"over {len(sessions)} session(s)"
    if killed:
        note += f" ({len(killed)} killed, counted to its last heartbeat" + (
            f"; {unknown} without one, its time unknown)" if unknown else ")"
        )
    return note


@contextlib.contextmanager
def recorded_session(run_dir: str | Path, device: str = "cpu") -> Iterator[int]:
    """Record the enclosed work as one session of ``run_dir``: started now, ended on exit however the
    work ends (as interrupted after Ctrl-C, as ended after an error), and meanwhile a :func:`heartbeat`
    from a background thread after 1, 2, 4, ... seconds, then every :data:`HEARTBEAT_S` seconds, so
    that a session killed early still has a heartbeat near its end and a long one writes rarely."""
    index = start_session(run_dir, device)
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
        end_session(run_dir, index, interrupted=interrupted)
