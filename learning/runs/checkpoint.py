"""Agent checkpoints: tensors and plain values only, loaded with ``weights_only=True``, checked with their replay buffer.

A run directory is something people share, so loading a checkpoint must never run
code the file carries. :func:`save` stores numpy arrays (a normaliser's statistics,
a buffer that is not file-backed, PPO's pending rollouts) as tagged tensors, so
that the whole checkpoint is tensors, numbers, strings, lists and dictionaries;
:func:`load` reads it with ``torch.load(weights_only=True)`` and refuses anything
else with a :class:`CheckpointError`.

A DDPG agent's replay buffer lives beside its checkpoint in ``replay.npy``
(memory-mapped, written between checkpoints). The checkpoint records the buffer's
shape, write position, size and a CRC-32 of every block of rows it holds
(:func:`replay_record`); :func:`check_replay` holds the file to that record, so a
missing, truncated, resized or overwritten buffer is an error instead of a silently
corrupted agent. The rows that the rollouts after a checkpoint may overwrite before
a kill (the next ``slack_rows`` ring positions from the write position) are exempt:
a resumed agent rewrites them with the same transitions.
"""

from __future__ import annotations

import pickle
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from learning.runs import rundir
from sim.errors import FvrsError

BLOCK_ROWS = 1024  # rows per checksum block (100 KB at the default row width)
_NUMPY = "__numpy__"  # the tag of an encoded numpy array


class CheckpointError(FvrsError, ValueError):
    """A checkpoint that cannot be trusted or does not match its replay buffer; names the agent."""


def save(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` atomically as a checkpoint that :func:`load` reads with ``weights_only=True``."""
    return rundir.atomic_torch_save(path, _encode(state))


def load(path: str | Path, map_location: Any = "cpu", agent: str = "") -> dict[str, Any]:
    """Read a checkpoint written by :func:`save`; a file that needs more than tensors and plain values is refused.

    ``agent`` names the agent in error messages (default: the checkpoint's directory).
    """
    import torch

    path = Path(path)
    who = agent or f"agent {path.parent}"
    try:
        raw = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise CheckpointError(
            f"{who}: {path} holds more than tensors and plain values (pickled objects or code); "
            "refused to load it"
        ) from None
    except Exception as e:  # a truncated or foreign file: torch raises RuntimeError, zipfile, EOF, ...
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise CheckpointError(f"{who}: {path} is unreadable ({type(e).__name__}: {first})") from None
    if not isinstance(raw, dict) or not {"algo", "loop"} <= set(raw):
        raise CheckpointError(f"{who}: {path} is not an fvrs agent checkpoint (needs 'algo' and 'loop')")
    return _decode(raw)


def _encode(obj: Any) -> Any:
    """``obj`` with every numpy array replaced by ``{__numpy__: tensor}`` and numpy scalars by Python's.

    Containers without numpy values are returned as they are (a module's state dict keeps its type
    and metadata).
    """
    import torch

    if isinstance(obj, np.ndarray):
        try:
            return {_NUMPY: torch.from_numpy(np.array(obj, copy=True))}  # a copy: never a view of a memmap
        except TypeError:  # a dtype torch lacks
            return {_NUMPY: obj.tolist(), "dtype": obj.dtype.str}
    if isinstance(obj, np.generic):
        return obj.item()
    return _map_children(obj, _encode)


def _decode(obj: Any) -> Any:
    """The inverse of :func:`_encode`."""
    if isinstance(obj, dict):
        if _NUMPY in obj and set(obj) <= {_NUMPY, "dtype"}:
            value = obj[_NUMPY]
            if "dtype" in obj:
                return np.array(value, dtype=np.dtype(obj["dtype"]))
            return value.cpu().numpy()
    return _map_children(obj, _decode)


def _map_children(obj: Any, fn: Callable[[Any], Any]) -> Any:
    """``obj`` with ``fn`` applied to the values of a dict or the items of a list or tuple (the same
    object when ``fn`` changed none of them); any other value as it is."""
    if isinstance(obj, dict):
        items = {k: fn(v) for k, v in obj.items()}
        return obj if all(items[k] is v for k, v in obj.items()) else items
    if isinstance(obj, list | tuple):
        values = [fn(v) for v in obj]
        if all(a is b for a, b in zip(values, obj, strict=True)):
            return obj
        return values if isinstance(obj, list) else tuple(values)
    return obj


# -- the replay buffer file ----------------------------------------------------------------------------
def block_checksums(rows: np.ndarray, size: int) -> list[int]:
    """CRC-32 of each block of :data:`BLOCK_ROWS` rows among the first ``size`` rows."""
    return [
        zlib.crc32(np.ascontiguousarray(rows[i : min(i + BLOCK_ROWS, size)]).data)
        for i in range(0, size, BLOCK_ROWS)
    ]


def replay_record(buffer: Any) -> dict[str, Any] | None:
    """What a checkpoint records of a file-backed replay buffer (``None`` for any other)."""
    if getattr(buffer, "path", None) is None:
        return None
    return {
        "shape": [buffer.capacity, buffer.width],
        "pos": buffer.pos,
        "size": buffer.size,
        "block_rows": BLOCK_ROWS,
        "checksums": block_checksums(buffer.data, buffer.size),
    }


def check_replay(path: str | Path, record: dict[str, Any], slack_rows: int) -> None:
    """Raise a CheckpointError (without the agent's name) unless ``path`` holds the rows ``record`` vouches for.

    ``slack_rows``: how many ring positions after the recorded write position the rollouts
    after the checkpoint may have overwritten (``checkpoint_every * max_rollout_steps``).
    """
    path = Path(path)
    size, pos = int(record["size"]), int(record["pos"])
    capacity, width = (int(x) for x in record["shape"])
    if size == 0:
        return
    if not path.is_file():
        raise CheckpointError(f"{path} is missing, but the checkpoint records {size} transitions in it")
    try:
        data = np.load(path, mmap_mode="r", allow_pickle=False)  # "r": a short file is an error, not extended
    except (OSError, ValueError, EOFError) as e:
        raise CheckpointError(f"{path} is unreadable or truncated ({type(e).__name__}: {e})") from None
    if data.shape != (capacity, width) or data.dtype != np.float32:
        raise CheckpointError(
            f"{path} holds a {data.dtype} array of shape {data.shape}, the checkpoint expects float32 "
            f"of shape {(capacity, width)}"
        )
    block = int(record["block_rows"])
    expected = [int(c) for c in record["checksums"]]
    exempt = _rows_maybe_overwritten(pos, slack_rows, capacity)
    for b, crc in enumerate(expected):
        lo, hi = b * block, min((b + 1) * block, size)
        if exempt(lo, hi):
            continue
        if zlib.crc32(np.ascontiguousarray(data[lo:hi]).data) != crc:
            raise CheckpointError(
                f"{path}: transitions {lo}..{hi - 1} differ from those the checkpoint recorded (checksum); "
                "the file was overwritten or damaged"
            )


def _rows_maybe_overwritten(pos: int, slack_rows: int, capacity: int) -> Any:
    """A test ``(lo, hi) -> bool``: whether rows lo..hi-1 meet the ring interval [pos, pos + slack_rows)."""
    if slack_rows >= capacity:
        return lambda lo, hi: True
    end = pos + slack_rows
    spans = [(pos, min(end, capacity))] + ([(0, end - capacity)] if end > capacity else [])
    return lambda lo, hi: any(lo < b and a < hi for a, b in spans)


def _loop_problem(loop: Any) -> str:
    """What is wrong with a checkpoint's training-loop state ("" if nothing): the values resume trusts."""
    if not isinstance(loop, dict):
        return f"expected a dictionary, found {type(loop).__name__}"
    for key in ("rollouts", "transitions", "metrics_bytes"):
        v = loop.get(key)
        if not rundir.is_count(v):
            return f"{key}: expected a count, found {v!r}"
    for key in ("rollouts_to_success", "transitions_to_success"):
        v = loop.get(key)
        if v is not None and (
            not rundir.is_count(v) or v > loop["rollouts" if key[0] == "r" else "transitions"]
        ):
            return f"{key}: expected a count up to {key.split('_')[0]} or null, found {v!r}"
    if not isinstance(loop.get("history"), list):
        return f"history: expected a list, found {type(loop.get('history')).__name__}"
    if not rundir.is_number(loop.get("wall_s")):
        return f"wall_s: expected a number, found {loop.get('wall_s')!r}"
    return ""


def check_agent(
    adir: str | Path,
    slack_rows: int,
    agent: str = "",
    map_location: Any = "cpu",
    identity: dict[str, Any] | None = None,
) -> dict[str, Any] | None:
    """Load agent ``adir``'s checkpoint and check its replay buffer; ``None`` if it has no checkpoint yet.

    Raises a :class:`CheckpointError` naming ``agent`` (default: the directory) when the
    checkpoint is refused or unreadable, records another agent than ``identity``
    (:func:`learning.runs.rundir.check_identity`), or its buffer file does not match it.
    """
    adir = Path(adir)
    who = agent or f"agent {adir}"
    path = adir / rundir.CHECKPOINT
    if not path.exists():
        return None
    ck = load(path, map_location, who)
    problem = _loop_problem(ck["loop"])
    if problem:
        raise CheckpointError(f"{who}: {path} has a malformed training-loop state ({problem})")
    rundir.check_identity(ck["loop"].get("agent"), identity, path, who)
    record = ck.get("replay")
    if record is not None:
        try:
            check_replay(adir / rundir.REPLAY, record, slack_rows)
        except CheckpointError as e:
            raise CheckpointError(f"{who}: {e}") from None
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(
                f"{who}: {path} has a malformed replay record ({type(e).__name__}: {e})"
            ) from None
    return ck
