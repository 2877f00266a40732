"""``fvrs bench learn`` times fvrs's learners against SB3's DDPG at equal work per transition."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.parametrize("learner, steps", [("ddpg", 1), ("paper", 6)])
def test_bench_learn_times_both_libraries_at_the_same_steps_per_transition(learner, steps):
    pytest.importorskip("stable_baselines3")
    out = subprocess.run(
        [sys.executable, "-m", "pipelines.cli", "bench", "learn", "--learner", learner,
         "--transitions", "120", "--updates", "60"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["learner"] == learner and res["updates_per_transition"] == steps
    assert f"{steps} update(s) after every env step" in res["compared"]
    # An update is a real gradient step (bootstrap masks included): thousands per second at most here.
    assert 0 < res["fvrs_updates_per_s"] < 1e5 and res["sb3_transitions_per_s"] > 0
    assert res["ratio"] == res["fvrs_transitions_per_s"] / res["sb3_transitions_per_s"]
