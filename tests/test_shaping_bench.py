"""``fvrs bench shaping`` runs, checks the batched reward against the loop it times, and ends with a JSON line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bench_shaping_reports_both_rates_and_their_ratio():
    out = subprocess.run(
        [sys.executable, "-m", "pipelines.cli", "bench", "shaping", "--plan-length", "16",
         "--batch", "4000", "--loop-states", "300", "--repeats", "1"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["benchmark"] == "shaping" and "1" in res["threads"]
    (row,) = res["rows"]
    assert row["L"] == 16 and row["loop_states_per_s"] > 0
    assert row["ratio"] == row["batched_states_per_s"] / row["loop_states_per_s"]
    assert row["batched_states_per_s"] > 0  # how much faster is the benchmark's to say, not a test's
