"""Plan-based shaped rewards (paper Sec. 5.2, App. A.1): each formula against a direct per-state version."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning.handmade import straight_plan
from planning.plan import Plan
from shaping import DEFAULT_K, RewardShaper
from shaping.nearest import nearest_plan_point
from sim.errors import ConfigError
from sim.layout import GRASP, OBJ_POS, OBJ_QUAT
from sim.scene import make_scene

CASES = [("push", "paper"), ("push", "hard"), ("pick-place", "paper")]


def _plan(task: str, example: str) -> Plan:
    return straight_plan(make_scene(task, example))


def _random_states(plan: Plan, n: int, seed: int = 0) -> np.ndarray:
    """States near and far from the plan: plan points plus noise of several scales, and some in the goal."""
    rng = np.random.default_rng(seed)
    base = plan.states[rng.integers(0, len(plan), n)]
    scale = rng.choice([0.01, 0.1, 0.5, 2.0], size=(n, 1))
    s = base + scale * rng.normal(size=base.shape)
    if plan.task == "pick-place":
        s[:, GRASP] = rng.integers(0, 2, n)
    goal = np.asarray(plan.scene.goal_position)
    s[: n // 8, OBJ_POS] = goal + rng.uniform(-0.05, 0.05, size=(n // 8, 3))
    return s


# -- direct per-state versions, written from the paper's formulas --------------
def _direct_k_d(plan: Plan, s: np.ndarray) -> tuple[int, float]:
    idx = list(plan.compared_indices)
    best_k, best_d = 0, math.inf
    for i, p in enumerate(plan.states):
        d = math.sqrt(sum((float(s[j]) - float(p[j])) ** 2 for j in idx))
        if d < best_d:
            best_k, best_d = i, d
    return best_k, best_d


def _direct_phi_fv(plan: Plan, s: np.ndarray, sigma: float, offset: int) -> float:
    k, d = _direct_k_d(plan, s)
    return 0.5 * (k + offset) / len(plan) * math.exp(-(d**2) / (2 * sigma**2))


def _direct_phi_dist(plan: Plan, s: np.ndarray) -> float:
    return -math.dist(s[OBJ_POS], plan.states[-1, OBJ_POS])


def _direct_in_goal(plan: Plan, s: np.ndarray) -> bool:
    return math.dist(s[OBJ_POS], plan.scene.goal_position) < plan.scene.goal_tolerance


@pytest.mark.parametrize("task,example", CASES)
def test_nearest_plan_index_is_the_argmin_of_the_compared_distance(task, example):
    plan = _plan(task, example)
    s = _random_states(plan, 400)
    sh = RewardShaper(plan)
    k = sh.nearest_index(s)
    assert k.dtype.kind == "i" and k.shape == (400,)
    assert k.tolist() == [_direct_k_d(plan, x)[0] for x in s]
    kb, d2b = nearest_plan_point(
        s[:, plan.compared_indices], plan.states[:, plan.compared_indices], "broadcast"
    )
    assert kb.tolist() == k.tolist()


def test_orientation_is_ignored_and_the_grasp_flag_counts_in_the_distance():
    push = _plan("push", "paper")
    s = push.states[5].copy()
    s[OBJ_QUAT] = [0.0, 0.0, 0.0, 1.0]  # a box turned upside down has the same potential
    sh = RewardShaper(push)
    assert sh.potential(s) == pytest.approx(sh.potential(push.states[5]), abs=0)
    pick = _plan("pick-place", "paper")
    i = len(pick) - 1
    s = pick.states[i].copy()
    s[GRASP] = 0.0  # a grasp mismatch adds 1 to d^2
    sh = RewardShaper(pick)
    k, d = _direct_k_d(pick, s)
    assert d == pytest.approx(
        min(np.sqrt(((pick.states[:, pick.compared_indices] - s[pick.compared_indices]) ** 2).sum(1)))
    )
    assert sh.potential(s) < sh.potential(pick.states[i])


@pytest.mark.parametrize("task,example", CASES)
@pytest.mark.parametrize("sigma,convention", [(0.2, "paper"), (0.1, "authors"), (0.4, "paper")])
def test_gaussian_potential_matches_the_paper_formula(task, example, sigma, convention):
    plan = _plan(task, example)
    s = _random_states(plan, 300, seed=1)
    sh = RewardShaper(plan, sigma=sigma, index_convention=convention)
    offset = 1 if convention == "paper" else 0
    want = [_direct_phi_fv(plan, x, sigma, offset) for x in s]
    np.testing.assert_allclose(sh.potential(s), want, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("task,example", CASES)
def test_distance_potential_is_minus_the_object_distance_to_the_planned_end(task, example):
    plan = _plan(task, example)
    s = _random_states(plan, 200, seed=2)
    sh = RewardShaper(plan, potential="dist")
    np.testing.assert_allclose(sh.potential(s), [_direct_phi_dist(plan, x) for x in s], rtol=1e-12)
    assert (sh.potential(s) <= 0).all()


@pytest.mark.parametrize("task,example", CASES)
@pytest.mark.parametrize("potential", ["gauss", "dist"])
def test_fv_reward_is_one_in_the_goal_region_and_below_one_outside(task, example, potential):
    plan = _plan(task, example)
    s_next = _random_states(plan, 500, seed=3)
    sh = RewardShaper(plan, mode="fv", potential=potential)
    r = sh.reward(None, None, s_next)
    inside = np.array([_direct_in_goal(plan, x) for x in s_next])
    assert inside.any() and (~inside).any()
    assert (sh.in_goal(s_next) == inside).all()
    assert (r[inside] == 1.0).all()
    assert (r[~inside] < 1.0).all()
    if potential == "gauss":
        # Theorem 5.1's form with Delta = 1/2: outside B, R~ <= 0.5 (k+1)/L <= 0.5.
        assert (r[~inside] <= 0.5).all() and (r[~inside] >= 0).all()
    phi = {"gauss": lambda x: _direct_phi_fv(plan, x, 0.2, 1), "dist": lambda x: _direct_phi_dist(plan, x)}[
        potential
    ]
    np.testing.assert_allclose(r, [1.0 if g else phi(x) for g, x in zip(inside, s_next)], rtol=1e-12)


@pytest.mark.parametrize("task,example", CASES)
@pytest.mark.parametrize("potential", ["gauss", "dist"])
def test_pb_reward_equals_sparse_plus_discounted_potential_difference_exactly(task, example, potential):
    plan = _plan(task, example)
    s = _random_states(plan, 300, seed=4)
    s_next = _random_states(plan, 300, seed=5)
    sh = RewardShaper(plan, mode="pb", potential=potential, gamma=0.9)
    assert sh.K == DEFAULT_K[task]
    phi, phi_next, R = sh.potential(s), sh.potential(s_next), sh.sparse(s_next)
    r = sh.reward(s, None, s_next)
    # Exactly K (gamma Phi' - Phi) + R, not the old bug gamma K (Phi' - Phi).
    assert np.array_equal(r, R + 0.9 * (sh.K * phi_next) - sh.K * phi)
    assert not np.allclose(r, R + 0.9 * sh.K * (phi_next - phi))
    direct = []
    for x, xn in zip(s, s_next):
        f = {"gauss": lambda y: _direct_phi_fv(plan, y, 0.2, 1), "dist": lambda y: _direct_phi_dist(plan, y)}[
            potential
        ]
        direct.append(float(_direct_in_goal(plan, xn)) + 0.9 * sh.K * f(xn) - sh.K * f(x))
    np.testing.assert_allclose(r, direct, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("task,example", CASES)
def test_no_shaping_gives_the_sparse_reward(task, example):
    plan = _plan(task, example)
    s_next = _random_states(plan, 200, seed=6)
    sh = RewardShaper(plan, mode="none")
    r = sh.reward(None, None, s_next)
    assert set(np.unique(r).tolist()) == {0.0, 1.0}
    assert np.array_equal(r, [float(_direct_in_goal(plan, x)) for x in s_next])


def test_single_states_give_0d_results_and_batches_agree_with_them():
    plan = _plan("push", "paper")
    s = _random_states(plan, 20, seed=7)
    for mode in ("fv", "pb", "none"):
        sh = RewardShaper(plan, mode=mode)
        batch = sh.reward(s[:-1], None, s[1:])
        singles = [sh.reward(a, None, b) for a, b in zip(s[:-1], s[1:])]
        assert all(np.ndim(x) == 0 for x in singles)
        assert batch.dtype == np.float64
        np.testing.assert_array_equal(batch, singles)


def test_float32_and_torch_inputs_are_accepted():
    import torch

    plan = _plan("push", "paper")
    s = _random_states(plan, 50, seed=8)
    sh = RewardShaper(plan, mode="pb")
    r64 = sh.reward(s.astype(np.float32), None, s.astype(np.float32))
    rt = sh.reward(torch.from_numpy(s.astype(np.float32)), None, torch.from_numpy(s.astype(np.float32)))
    assert isinstance(rt, torch.Tensor) and rt.shape == (50,)
    np.testing.assert_array_equal(rt.numpy(), r64)


def test_bad_options_and_shapes_raise_clear_errors():
    plan = _plan("push", "paper")
    with pytest.raises(ConfigError, match="mode"):
        RewardShaper(plan, mode="potential")
    with pytest.raises(ConfigError, match="potential"):
        RewardShaper(plan, potential="cosine")
    with pytest.raises(ConfigError, match="index convention"):
        RewardShaper(plan, index_convention="zero")
    with pytest.raises(ConfigError, match="sigma"):
        RewardShaper(plan, sigma=0.0)
    sh = RewardShaper(plan, mode="pb")
    with pytest.raises(ValueError, match=r"\(10,\) or \(B, 10\)"):
        sh.potential(np.zeros((4, 11)))
    with pytest.raises(ValueError, match="needs the state s"):
        sh.reward(None, None, plan.states)
    bad = np.array(plan.states, dtype=np.float64)
    bad[[3, 7], 4] = [np.nan, np.inf]
    with pytest.raises(ValueError, match=r"s_next holds NaN or infinite values in row\(s\) \[3, 7\]"):
        sh.reward(plan.states, None, bad)  # not a NaN reward that a replay buffer would take
    with pytest.raises(ValueError, match=r"^s holds NaN"):
        sh.potential(bad)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sigma": 1e-200}, r"sigma: expected a width in \[1e-150, 1e\+150\].*got 1e-200"),
        ({"sigma": 1e300}, r"sigma: expected a width .*got 1e\+300"),
        ({"sigma": "0.2"}, r"sigma: expected a number, got '0.2'"),
        ({"sigma": math.nan}, r"sigma: expected a finite number, got nan"),
        ({"gamma": "0.9"}, r"gamma: expected a number, got '0.9'"),
        ({"K": "50"}, r"K: expected a number, got '50'"),
        ({"K": math.inf}, r"K: expected a finite number, got inf"),
    ],
)
def test_unusable_shaping_parameters_are_config_errors_not_arithmetic_errors(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        RewardShaper(_plan("push", "paper"), mode="pb", **kwargs)


@pytest.mark.parametrize("task,example", [("push", "paper"), ("pick-place", "paper")])
def test_fv_reward_of_a_batch_whose_last_block_has_two_states_matches_state_by_state(task, example):
    # The fused goal test reuses a work buffer across blocks; a last block of 2 states once
    # reused the full block's buffer (its first dimension is also 2) and raised ValueError.
    plan = _plan(task, example)
    sh = RewardShaper(plan, mode="fv")
    n = sh._nearest.block_rows + 2
    s_next = _random_states(plan, n, seed=11)
    r = sh.reward(None, None, s_next)
    assert r.shape == (n,)
    np.testing.assert_array_equal(r[-4:], [sh.reward(None, None, x) for x in s_next[-4:]])
    np.testing.assert_array_equal(r[:-2], sh.reward(None, None, s_next[:-2]))
