"""Ranking agents and the top quartile (paper Sec. 5.2), on synthetic histories."""

from __future__ import annotations

import numpy as np

from learning.reports.results import AgentResult, rank_agents, success_fraction, success_table, top_quartile
from learning.runs.evaluation import EvalRecord


def agent(i, d_as, to_success=None, every=10):
    hist = [EvalRecord(k * every, k * every * 150, d, 0.0) for k, d in enumerate(d_as)]
    return AgentResult("fv", i, hist, rollouts=len(d_as) * every, rollouts_to_success=to_success)


AGENTS = [
    agent(0, [0.9, 0.5, 0.3]),  # never: best 0.3
    agent(1, [0.9, 0.2, 0.05], to_success=20),
    agent(2, [0.9, 0.08], to_success=10),
    agent(3, [0.9, 0.15, 0.4]),  # never: best 0.15
    agent(4, [0.9, 0.5, 0.2, 0.09], to_success=30),
    agent(5, [0.9, 0.15, 0.15]),  # never: best 0.15, final 0.15 (better final than agent 3)
    agent(6, [0.9, 0.7, 0.6]),
    agent(7, [0.9, 0.6, 0.12]),
]


def test_successful_agents_rank_first_by_rollouts_then_others_by_best_then_final_d_a():
    assert [a.index for a in rank_agents(AGENTS)] == [2, 1, 4, 7, 5, 3, 0, 6]


def test_top_quartile_is_the_best_quarter():
    assert [a.index for a in top_quartile(AGENTS)] == [2, 1]
    assert [a.index for a in top_quartile(AGENTS[:3])] == [2]  # ceil(3/4) = 1
    assert top_quartile([]) == []


def test_success_fraction_counts_agents_successful_by_each_rollout_count():
    frac = success_fraction(AGENTS, np.array([0, 10, 20, 30, 100]))
    np.testing.assert_allclose(frac, [0, 1 / 8, 2 / 8, 3 / 8, 3 / 8])


def test_success_table_reports_fraction_and_quartiles_with_never_as_infinite():
    t = success_table(AGENTS)
    assert (t["agents"], t["successful"]) == (8, 3)
    assert t["fraction_successful"] == 3 / 8
    assert t["q25"] == 20 and t["median"] is None and t["q75"] is None
    t = success_table([agent(i, [0.9, 0.05], to_success=10 * (i + 1)) for i in range(4)])
    assert (t["q25"], t["median"], t["q75"]) == (10, 20, 30)


def test_a_halted_agent_keeps_its_last_d_a_on_the_curve():
    a = AGENTS[2]
    np.testing.assert_allclose(a.d_a_at(np.array([0, 5, 10, 50])), [0.9, 0.9, 0.08, 0.08])
