"""The atomic writer (sim.atomic_file): its temporaries are the names the leftover checks look for."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from matplotlib.figure import Figure

from shaping.figures import save_png
from sim.atomic_file import atomic_open, atomic_path, temporary_files

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["report.md", "plan.npz", "metrics.jsonl", "checkpoint"])
def test_the_writers_temporary_is_found_by_temporary_files_and_keeps_the_suffix(tmp_path, name):
    with atomic_path(tmp_path / name) as tmp:
        assert temporary_files(tmp_path) == [tmp]
        assert tmp.name.startswith(".") and tmp.name.endswith(Path(name).suffix)
        tmp.write_text("x")
    assert temporary_files(tmp_path) == [] and (tmp_path / name).read_text() == "x"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "sub" / "summary.json"
    target.parent.mkdir()
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(target) as f:
        f.write("half")
        raise RuntimeError("disk full")
    assert target.read_text() == "old"
    assert temporary_files(tmp_path, recursive=True) == []


def test_a_writer_killed_mid_write_leaves_a_temporary_that_temporary_files_finds(tmp_path):
    # What the leftover checks of the report and pipeline tests would see if a write were cut short.
    code = (
        "import os, sys; from sim.atomic_file import atomic_open\n"
        "with atomic_open(sys.argv[1]) as f:\n"
        "    f.write('half'); f.flush(); os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "run" / "report.md")], cwd=ROOT, check=True)
    (left,) = temporary_files(tmp_path, recursive=True)
    assert left.parent == tmp_path / "run" and not (tmp_path / "run" / "report.md").exists()


def test_save_png_uses_the_atomic_writer_and_honours_the_umask(tmp_path):
    fig = Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1])
    mask = os.umask(0o022)
    try:
        path = save_png(fig, tmp_path / "figs" / "phi.png")
    finally:
        os.umask(mask)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644  # not mkstemp's 0o600
    assert temporary_files(tmp_path, recursive=True) == []
