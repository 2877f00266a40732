"""``fvrs toy`` and ``fvrs plot-shaping`` through the real command line (subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planning.handmade import straight_plan
from sim.atomic_file import temporary_files
from sim.scene import make_scene

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _fvrs(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipelines.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )


def test_fvrs_toy_json_has_rewards_and_q_by_shaping_state_and_action_and_shows_the_paper_claims():
    out = _fvrs("toy", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    for key in ("rewards", "q"):
        assert set(res[key]) == {"none", "pb", "fv"}
        assert set(res[key]["fv"]) == {str(s) for s in range(7)}
        assert set(res[key]["fv"]["3"]) == {"left", "right", "grab"}
    q = res["q"]
    assert q["fv"]["3"]["right"] > q["fv"]["3"]["left"]
    assert abs(q["pb"]["3"]["right"] - q["pb"]["3"]["left"]) < 1e-12
    assert all(v == 0.0 for row in q["none"].values() for v in row.values())
    assert res["final_volume"]["fv"] == {"volume": [5], "compatible_with_sparse": True}


def test_fvrs_toy_prints_tables_and_writes_a_png(tmp_path):
    png = tmp_path / "toy.png"
    out = _fvrs("toy", "--plot", str(png), "--states", "9")
    assert out.returncode == 0, out.stderr
    assert "Q(s, a) of pi(s) = right" in out.stdout and "fv" in out.stdout
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert temporary_files(tmp_path) == [], "the temporary file of the atomic write was left behind"


def test_fvrs_toy_rejects_a_bad_configuration_in_one_line():
    out = _fvrs("toy", "--finish", "3")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "start and finish" in out.stderr


@pytest.mark.slow
def test_fvrs_plot_shaping_writes_phi_slices(tmp_path):
    plan = tmp_path / "plan.npz"
    straight_plan(make_scene("push", "paper")).save(plan)
    for vary in ("ee", "object"):
        png = tmp_path / f"phi_{vary}.png"
        out = _fvrs("plot-shaping", str(plan), "-o", str(png), "--vary", vary, "--resolution", "41")
        assert out.returncode == 0, out.stderr
        assert png.read_bytes()[:8] == PNG_MAGIC
        assert "sigma 0.2," in out.stdout and (vary == "object" or "end effector at z 0.14)" in out.stdout)


@pytest.mark.slow
def test_fvrs_plot_shaping_reports_a_bad_plan_file_in_one_line(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, something=np.zeros(3))
    out = _fvrs("plot-shaping", str(bad), "-o", str(tmp_path / "x.png"))
    assert out.returncode != 0
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a plan file" in lines[0] and "Traceback" not in out.stderr
    assert not (tmp_path / "x.png").exists()
    missing = _fvrs("plot-shaping", str(tmp_path / "nope.npz"), "-o", str(tmp_path / "x.png"))
    assert missing.returncode != 0 and "no such plan file" in missing.stderr
