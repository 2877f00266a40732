"""The discrete toy example (paper Sec. 5.1, Fig. 1): PB-RS cancels, FV-RS propagates, both keep the final volume."""

from __future__ import annotations

import numpy as np
import pytest

from shaping.theory import check_compatible, optimal_final_volume, value_iteration
from shaping.toy import GRAB, LEFT, RIGHT, ToyConfig, reward_tables, rollouts, toy_mdp, toy_tables

CFG = ToyConfig()
START = CFG.start_cell


def test_toy_layout_starts_in_the_middle_and_the_right_rollout_steps_onto_and_past_the_flag():
    assert (CFG.n_states, START, CFG.finish_cell) == (7, 3, 5)
    right = [s2 for s, a, s2 in rollouts(CFG) if a == RIGHT]
    left = [s2 for s, a, s2 in rollouts(CFG) if a == LEFT]
    assert right == [4, 5, 6, 6] and left == [2, 1, 0, 0]


def test_toy_rewards_follow_the_paper_definitions():
    r = reward_tables(CFG)
    f = CFG.finish_cell
    assert r["none"].sum() == 1.0 and r["none"][f, GRAB] == 1.0
    assert r["pb"][f - 1, RIGHT] == pytest.approx(0.7 * 0.5)  # gamma Phi(finish) - 0
    assert r["pb"][f, RIGHT] == pytest.approx(-0.5)  # 0 - Phi(finish)
    assert r["pb"][f, GRAB] == pytest.approx(1.0 + 0.7 * 0.5 - 0.5)
    assert r["fv"][f - 1, RIGHT] == 0.5 and r["fv"][f + 1, LEFT] == 0.5 and r["fv"][f, GRAB] == 1.0
    assert r["fv"][f, RIGHT] == 0.0


def test_without_shaping_the_q_table_carries_no_information():
    _, q = toy_tables(CFG)
    assert np.array_equal(q["none"], np.zeros_like(q["none"]))


def test_pb_shaping_cancels_on_the_toy_example_so_q_at_start_prefers_no_direction():
    _, q = toy_tables(CFG)
    assert q["pb"][START, RIGHT] == pytest.approx(q["pb"][START, LEFT], abs=1e-12)
    # The shaping did reach the data: the reward for stepping onto finish is cancelled by leaving it.
    assert q["pb"][CFG.finish_cell, RIGHT] == pytest.approx(-0.5)


def test_fv_shaping_propagates_to_the_start_so_q_prefers_right():
    _, q = toy_tables(CFG)
    assert q["fv"][START, RIGHT] > q["fv"][START, LEFT]
    assert q["fv"][START, RIGHT] == pytest.approx(0.7 * 0.5)


def test_fv_reward_is_final_volume_preserving_at_gamma_0_7():
    sparse = toy_mdp(CFG, "none")
    assert optimal_final_volume(sparse) == {CFG.finish_cell}
    for shaping in ("fv", "pb"):
        c = check_compatible(sparse, toy_mdp(CFG, shaping))
        assert c.compatible and c.shaped_volume == {CFG.finish_cell}
    vi = value_iteration(toy_mdp(CFG, "fv"))
    assert vi.policy[START] == RIGHT and vi.policy[CFG.finish_cell] == GRAB


def test_too_short_rollouts_let_pb_prefer_right_as_well():
    # Ending the right rollout on the flag's cell keeps PB-RS from cancelling: why the default steps past it.
    _, q = toy_tables(ToyConfig(episode_steps=2))
    assert q["pb"][START, RIGHT] > q["pb"][START, LEFT]


def test_bad_toy_configurations_raise():
    for bad in (ToyConfig(n_states=2), ToyConfig(finish=3), ToyConfig(episode_steps=0), ToyConfig(finish=9)):
        with pytest.raises(ValueError):
            bad.validate()
