"""``fvrs bench env`` times the env bare and through PlanShapingWrapper; ``fvrs bench shaping`` the single-state path."""

from __future__ import annotations

import pytest

from pipelines.benchmarks import env as bench_env
from pipelines.benchmarks import shaping as bench_shaping


@pytest.mark.parametrize("env_id", ["fvrs/Push-v0", "fvrs/PickPlace-v0"])
def test_bench_env_reports_bare_and_wrapped_steps_per_second_and_their_ratio(env_id):
    r = bench_env.measure(env_id, steps=100, repeats=1, shaping="pb")
    assert r["env_steps_per_s"] > 0 and r["wrapped_steps_per_s"] > 0
    assert r["wrapped_ratio"] > 0  # the median of the paired ratios; its size is the benchmark's to report
    assert r["shaping"] == "pb" and r["plan_length"] > 1


def test_bench_shaping_reports_the_single_state_cost():
    (row,) = bench_shaping.measure([8], batch=2000, loop_states=50, repeats=1, seed=0, single_states=200)[
        "rows"
    ]
    assert row["single_state_us"] > 0 and row["batched_api_single_state_us"] > 0
    assert row["single_state_speedup"] == row["batched_api_single_state_us"] / row["single_state_us"]
