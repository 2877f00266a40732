"""The paper's theory as checks: Theorem 4.1's conditions, Corollary 4.1.1's discount bound, finite MDPs."""

from __future__ import annotations

import numpy as np
import pytest

from planning.handmade import straight_plan
from shaping import RewardShaper
from shaping.theory import (
    FiniteMDP,
    check_compatible,
    check_fv_conditions,
    discount_lower_bound,
    final_volume,
    fv_plan_summary,
    optimal_final_volume,
    stepwise_discount_lower_bound,
)
from sim.scene import make_scene


def _distractor_chain(delta: float, gamma: float, n: int = 10) -> tuple[FiniteMDP, FiniteMDP]:
    """Chain 0..n-1 from 0, actions left/right; goal B = {n-1}; M~ pays delta for entering cell 1 (a local maximum)."""
    T = np.zeros((n, 2, n))
    for s in range(n):
        T[s, 0, max(s - 1, 0)] = 1.0
        T[s, 1, min(s + 1, n - 1)] = 1.0
    R = np.zeros((n, 2, n))
    R[:, :, n - 1] = 1.0
    shaped = R.copy()
    shaped[:, :, 1] = delta
    start = np.eye(n)[0]
    return FiniteMDP(T, R, gamma, start), FiniteMDP(T, shaped, gamma, start)


def test_fv_conditions_hold_for_plan_based_fv_rewards_and_delta_is_the_largest_reward_outside_b():
    plan = straight_plan(make_scene("push", "paper"))
    rng = np.random.default_rng(0)
    s = plan.states[rng.integers(0, len(plan), 3000)] + rng.normal(scale=0.05, size=(3000, 10))
    sh = RewardShaper(plan, mode="fv")
    res = check_fv_conditions(sh.reward(None, None, s), sh.in_goal(s))
    assert res.holds and res.n_inside > 0 and res.n_outside > 0
    assert res.min_inside == res.max_inside == 1.0
    summary = fv_plan_summary(plan)
    assert 0 < res.delta <= summary["delta"] <= 0.5


def test_fv_conditions_fail_for_pb_rewards_and_for_a_reward_of_one_outside_b():
    plan = straight_plan(make_scene("push", "paper"))
    sh = RewardShaper(plan, mode="pb")
    s = plan.states
    assert not check_fv_conditions(sh.reward(s[:-1], None, s[1:]), sh.in_goal(s[1:])).holds
    assert not check_fv_conditions(np.array([1.0, 1.0]), np.array([True, False])).holds
    assert not check_fv_conditions(np.array([0.9, 0.2]), np.array([True, False])).holds


def test_fv_plan_summary_delta_is_attained_at_the_last_plan_state_outside_the_goal():
    plan = straight_plan(make_scene("push", "paper"))
    L = len(plan)
    summary = fv_plan_summary(plan)
    k = summary["last_index_outside_goal"]
    assert summary["first_index_inside_goal"] == k + 1
    assert summary["delta_at_plan_states"] == pytest.approx(0.5 * (k + 1) / L)
    assert float(RewardShaper(plan).reward(None, None, plan.states[k])) == pytest.approx(
        summary["delta_at_plan_states"]
    )
    assert summary["delta"] >= summary["delta_at_plan_states"]
    assert summary["gamma_lower_bound"] == pytest.approx(summary["delta"] ** (1 / (L - 1)))
    authors = fv_plan_summary(plan, index_convention="authors")
    assert authors["delta"] < summary["delta"]


def test_discount_bounds_follow_corollary_4_1_1_and_the_step_wise_relaxation():
    assert discount_lower_bound(0.5, 8) == pytest.approx(0.5 ** (1 / 7))
    assert stepwise_discount_lower_bound(0.5, 1) == 0.0  # w = 1: any gamma > 0 suffices
    assert stepwise_discount_lower_bound(0.5, 3) < discount_lower_bound(0.5, 30)  # w < t0 relaxes the bound
    with pytest.raises(ValueError):
        discount_lower_bound(1.0, 5)


@pytest.mark.parametrize("delta", [0.3, 0.5, 0.8])
def test_a_discount_above_the_corollary_bound_makes_the_shaped_mdp_compatible(delta):
    t0 = 9  # steps from cell 0 to the goal cell 9
    gamma = discount_lower_bound(delta, t0) + 1e-3
    mdp, shaped = _distractor_chain(delta, gamma)
    c = check_compatible(mdp, shaped)
    assert c.compatible and c.volume == {9} and c.shaped_volume == {9}


def test_a_small_discount_lets_a_local_maximum_outside_b_capture_the_shaped_optimum():
    mdp, shaped = _distractor_chain(0.5, 0.5)
    c = check_compatible(mdp, shaped)
    assert not c.compatible
    assert c.volume == {9} and c.shaped_volume <= {0, 1}


def test_final_volume_is_the_recurrent_set_reached_from_the_start():
    mdp, _ = _distractor_chain(0.5, 0.9, n=5)
    assert final_volume(mdp, np.ones(5, dtype=int)) == {4}  # always right: absorbed at the wall
    assert final_volume(mdp, np.zeros(5, dtype=int)) == {0}
    uniform = np.full((5, 2), 0.5)
    assert final_volume(mdp, uniform) == {0, 1, 2, 3, 4}  # a random walk keeps visiting every cell
    assert optimal_final_volume(mdp) == {4}


def test_the_plan_commands_say_in_plain_words_whether_the_agents_discount_has_the_guarantee():
    from shaping.theory import fv_bound_line

    plan = straight_plan(make_scene("push", "paper"))
    bound = fv_plan_summary(plan)["gamma_lower_bound"]
    below, above = fv_bound_line(plan, gamma=bound - 0.01), fv_bound_line(plan, gamma=min(1.0, bound + 1e-3))
    assert f"agents of gamma {bound - 0.01} (the presets' and the paper's) lie below it" in below
    assert "does not cover them" in below and "step-wise bound" in below
    assert above.endswith("have that guarantee") and "guarantees that FV-RS keeps the task's goal" in above
    assert "agents of gamma" not in fv_bound_line(plan)
