"""The rollouts-to-success quartiles of a strategy: agents that never succeeded count as never, so the
median is undefined (None) unless more than half of the agents succeeded."""

from __future__ import annotations

import pytest

from learning.reports.report import outcome_line
from learning.reports.results import AgentResult, success_table


def _agents(*hits: int | None) -> list[AgentResult]:
    return [AgentResult("fv", i, rollouts=100, rollouts_to_success=h) for i, h in enumerate(hits)]


@pytest.mark.parametrize(
    ("hits", "quartiles"),
    [
        ((30, None), (30, None, None)),  # half succeeded: the median lies between 30 and never
        ((30, 50), (30, 30, 50)),  # the lower of the two middle agents'
        ((30, 40, None, None), (30, None, None)),
        ((30, 40, 60, None), (30, 40, 60)),  # three quarters succeeded: q75 is the third agent's
        ((30, 50, None), (30, 50, None)),  # two of three: the middle agent succeeded
        ((30, None, None), (30, None, None)),
        ((None, None), (None, None, None)),
        ((), (None, None, None)),
    ],
)
def test_the_median_is_undefined_unless_more_than_half_succeeded(hits, quartiles):
    t = success_table(_agents(*hits))
    assert (t["q25"], t["median"], t["q75"]) == quartiles
    assert t["successful"] == sum(h is not None for h in hits)


def test_the_terminal_line_shows_an_undefined_median_as_a_dash():
    assert "median rollouts to success -," in outcome_line("fv", success_table(_agents(30, None)))
