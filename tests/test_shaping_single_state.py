"""The single-state path of the shaped rewards (the wrapper's per step) gives the batched values, bit for bit."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

import sim
from planning.handmade import straight_plan
from planning.plan import Plan
from shaping import PlanShapingWrapper, RewardShaper
from shaping.nearest import NearestPlanPoint, SingleStateNearest
from sim.layout import EE, GRASP, OBJ_POS
from sim.scene import make_scene

SETTINGS = list(itertools.product(["fv", "pb", "none"], ["gauss", "dist"], ["paper", "authors"]))
SCENES = [("push", "easy"), ("pick-place", "paper")]  # the straight plan reaches the goal in both


def _random_states(plan: Plan, n: int, seed: int) -> np.ndarray:
    """float32 states around the plan (as a replay buffer holds them), some in the goal region, random grasp flags."""
    rng = np.random.default_rng(seed)
    s = plan.states[rng.integers(0, len(plan), n)] + rng.normal(scale=0.15, size=(n, plan.states.shape[1]))
    s[: n // 10, OBJ_POS] = np.asarray(plan.scene.goal_position) + rng.uniform(-0.08, 0.08, size=(n // 10, 3))
    if plan.task == "pick-place":
        s[:, GRASP] = rng.integers(0, 2, n)
    return s.astype(np.float32)


def _single(sh: RewardShaper, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pairs = [sh.sparse_and_potential(s) for s in states]
    assert all(type(r) is float and type(p) is float for r, p in pairs)
    return np.array([r for r, _ in pairs]), np.array([p for _, p in pairs])


@pytest.mark.parametrize("task,example", SCENES)
@pytest.mark.parametrize("mode,potential,index_convention", SETTINGS)
def test_single_state_values_equal_the_batched_ones_on_random_states(
    task, example, mode, potential, index_convention
):
    plan = straight_plan(make_scene(task, example))
    sh = RewardShaper(plan, mode=mode, potential=potential, index_convention=index_convention)
    states = _random_states(plan, 2000, seed=len(task) + len(mode))
    sparse, phi = _single(sh, states)
    assert 0 < sparse.sum() < len(sparse)
    assert np.array_equal(sparse, sh.sparse(states))
    assert np.array_equal(phi, sh.shaping_potential(states))
    # float64 input (a caller's own states) too.
    assert np.array_equal(_single(sh, states[:200].astype(np.float64))[1], sh.shaping_potential(states[:200]))


@pytest.mark.parametrize("L", [1, 2, 5, 128])
def test_single_state_nearest_point_equals_the_batched_one_for_any_plan_length(L):
    base = straight_plan(make_scene("pick-place", "paper"))
    t = np.linspace(0, len(base) - 1, L)
    pts = np.stack([np.interp(t, np.arange(len(base)), base.states[:, j]) for j in base.compared_indices], 1)
    nearest = NearestPlanPoint(pts)
    cols = np.asarray(base.compared_indices)
    one = SingleStateNearest(nearest, cols, width=11)
    states = _random_states(base, 3000, seed=L)
    k, d2 = nearest(states, cols)
    got = [one(s)[:2] for s in states]
    assert np.array_equal([g[0] for g in got], k)
    assert np.array_equal([g[1] for g in got], d2)


def test_single_state_nearest_point_takes_the_first_of_repeated_plan_points():
    # A plan that pauses: points 3..6 are equal (the end effector waits), so are 0 and 1.
    pts = np.linspace([0.0, 0.0, 0.0], [1.0, 0.5, 0.2], 10)
    pts[4:7] = pts[3]
    pts[1] = pts[0]
    nearest = NearestPlanPoint(pts)
    one = SingleStateNearest(nearest, np.array([0, 1, 2]), width=4)
    rng = np.random.default_rng(0)
    states = np.concatenate([pts[rng.integers(0, 10, 500)] + rng.normal(scale=0.03, size=(500, 3)), pts])
    states = np.column_stack([states, rng.normal(size=len(states))])  # a column that is not compared
    k = np.array([one(s)[0] for s in states])
    assert not np.isin(k, [1, 4, 5, 6]).any()
    assert np.array_equal(k, nearest(states, np.array([0, 1, 2]))[0])


def test_single_state_path_checks_the_state_shape():
    sh = RewardShaper(straight_plan(make_scene("push", "paper")))
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        sh.sparse_and_potential(np.zeros(11, dtype=np.float32))


@pytest.mark.parametrize("task,example", SCENES)
@pytest.mark.parametrize("mode,potential,index_convention", SETTINGS)
def test_wrapper_rewards_equal_the_batched_rewards_on_real_states(
    task, example, mode, potential, index_convention
):
    plan = straight_plan(make_scene(task, example))
    kw = {"mode": mode, "potential": potential, "index_convention": index_convention}
    env = PlanShapingWrapper(gym.make(sim.ENV_IDS[task], example=example, noise_p=0.1), plan, **kw)
    obs, info = env.reset(seed=0)
    s, s_next, r, sparse, phi = [], [], [], [], [info["potential"]]
    for t in range(len(plan) + 10):
        a = np.clip(plan.states[min(t + 1, len(plan) - 1), EE] - obs[EE], -0.1, 0.1)
        nxt, reward, *_, info = env.step(a.astype(np.float32))
        s.append(obs)
        s_next.append(nxt)
        r.append(reward)
        sparse.append(info["sparse_reward"])
        phi.append(info["potential"])
        obs = nxt
    s, s_next = np.asarray(s), np.asarray(s_next)
    sh = RewardShaper(plan, **kw)
    if task == "pick-place":
        assert s_next[:, GRASP].max() == 1.0, "the disk is grasped on the way"
    assert 0 < np.sum(sparse) < len(sparse), "the goal region is reached"
    assert np.array_equal(r, sh.reward(s, None, s_next))
    assert np.array_equal(sparse, sh.sparse(s_next))
    assert np.array_equal(phi[1:], sh.shaping_potential(s_next))
