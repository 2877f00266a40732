"""The last lines of fvrs train and fvrs run say in words what the outcome shows."""

from __future__ import annotations

from learning.reports.report import reading_lines


def _tables(**successful: int) -> dict[str, dict]:
    return {s: {"successful": n, "agents": 2} for s, n in successful.items()}


def test_a_leading_strategy_is_named_with_the_others_counts():
    lines = reading_lines(_tables(fv=1, pb=0, none=0), 30, 0.1)
    assert lines[0] == (
        "fv leads: 1 of 2 agents consistently successful within 30 training rollouts per agent, "
        "against pb 0 of 2, none 0 of 2."
    )
    assert "below 0.1 is a success" in lines[1]
    assert "fvrs bench repro push --example paper --agents 8 --rollouts 300" in lines[2]


def test_no_success_and_ties_are_said_as_such():
    assert reading_lines(_tables(fv=0, pb=0), 30, 0.1)[0].startswith("No strategy made an agent")
    assert reading_lines(_tables(fv=2, pb=2), 30, 0.1)[0].startswith("fv, pb tie at 2")
    two = reading_lines(_tables(fv=1, pb=1, none=0), 30, 0.025)
    assert two[0].startswith("fv and pb lead: 1 of 2") and "against none 0 of 2" in two[0]
    assert "below 0.025" in two[1]
