"""fvrs report renders PNGs and a Markdown table from a tiny real run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from learning_helpers import short_push_plan, tiny_config

from learning.runs.experiment import run_experiment
from sim.atomic_file import temporary_files

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_report_renders_figures_and_table_from_a_tiny_real_run(tmp_path):
    plan = short_push_plan().save(tmp_path / "plan.npz")
    run = run_experiment(
        tiny_config(plan, tmp_path / "run", strategies=("fv", "pb", "none"), agents=1, workers=2)
    )
    r = subprocess.run(
        [sys.executable, "-m", "pipelines.cli", "report", str(run)], cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    for name in ("success_fraction.png", "top_quartile.png"):
        data = (run / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    md = (run / "report.md").read_text()
    for s in ("fv", "pb", "none"):
        assert f"| {s} | 1 |" in md
    assert "median" in md and "![success fraction](success_fraction.png)" in md
    assert "over 1 invocation(s)" in md and "session" not in md.lower()
    (record,) = json.loads((run / "invocations.json").read_text())  # the run's one training invocation
    assert record["wall_s"] > 0 and not (run / "sessions.json").exists()
    assert temporary_files(run, recursive=True) == []  # atomic writes leave no temporaries
    summary = json.loads((run / "summary.json").read_text())
    for s, entry in summary["strategies"].items():
        agent = json.loads((run / "agents" / s / "000" / "done.json").read_text())
        assert entry["rollouts_to_success"] == [agent["rollouts_to_success"]]
        evals = [h["rollouts"] for h in agent["history"]]
        assert [x for x, _ in entry["success_curve"]] == evals  # one point per evaluation
        assert all(
            f == (agent["rollouts_to_success"] is not None and x >= agent["rollouts_to_success"])
            for x, f in entry["success_curve"]
        )
        assert [d for _, d in entry["top_quartile_d_a"]] == [round(h["d_a"], 4) for h in agent["history"]]


def test_report_of_a_non_run_directory_is_a_one_line_error(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "pipelines.cli", "report", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "not a run directory" in r.stderr
