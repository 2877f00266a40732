"""Writing files atomically: readers see the old file or the whole new one, never half of it."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

# A temporary is named ``.<stem>.<random>.tmp<suffix>`` beside its target: hidden, marked as a
# temporary, and ending in the target's suffix. TEMPORARY_GLOB matches them (and no file
# fvrs writes: none is hidden).
TEMPORARY_MARK = ".tmp"
TEMPORARY_GLOB = f".*{TEMPORARY_MARK}*"


def temporary_files(folder: str | os.PathLike, recursive: bool = False) -> list[Path]:
    """The temporaries of atomic writes left in ``folder`` (none unless a writer was killed mid-write)."""
    folder = Path(folder)
    return sorted(folder.rglob(TEMPORARY_GLOB) if recursive else folder.glob(TEMPORARY_GLOB))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``, on error removed.

    The temporary name keeps ``path``'s suffix, so writers that pick a format by suffix work, and
    matches :data:`TEMPORARY_GLOB` (see :func:`temporary_files`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.stem}.", suffix=TEMPORARY_MARK + path.suffix, dir=path.parent
        )
    except OSError as e:  # name the file being written, not a temporary name it never got
        raise type(e)(e.errno, e.strerror, str(path)) from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):  # the first failure is the one to report
            Path(tmp).unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike, mode: str = "w", fsync: bool = True, **kwargs: Any
) -> Iterator[IO[Any]]:
    """Open a temporary file for writing that replaces ``path`` once closed without error.

    With ``fsync`` the data reaches the disk before the rename, so even a power cut
    leaves the old or the new file.
    """
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as f:
            yield f
            if fsync:
                f.flush()
                os.fsync(f.fileno())
