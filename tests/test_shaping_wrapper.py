"""PlanShapingWrapper on the real SAPIEN envs: the same rewards as the batched function, and plan/env checks."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401  (registers the envs)
from planning.handmade import straight_plan
from planning.plan import PlanError
from shaping import PlanShapingWrapper, RewardShaper
from sim.layout import EE
from sim.scene import make_scene


def _follow_plan(env, plan, steps, seed=0):
    """Roll out the plan's end-effector moves (noisy env), recording (s, a, s', r, info)."""
    obs, info = env.reset(seed=seed)
    rec = {"s": [], "s_next": [], "r": [], "sparse": [], "potential": [info["potential"]]}
    for t in range(steps):
        target = plan.states[min(t + 1, len(plan) - 1), EE]
        a = np.clip(target - obs[EE], -0.1, 0.1)
        nxt, r, terminated, truncated, info = env.step(a)
        assert isinstance(r, float)
        rec["s"].append(obs)
        rec["s_next"].append(nxt)
        rec["r"].append(r)
        rec["sparse"].append(info["sparse_reward"])
        rec["potential"].append(info["potential"])
        obs = nxt
        if terminated or truncated:
            break
    return {k: np.asarray(v) for k, v in rec.items()}


@pytest.mark.parametrize(
    "env_id,task,example", [("fvrs/Push-v0", "push", "easy"), ("fvrs/PickPlace-v0", "pick-place", "paper")]
)
@pytest.mark.parametrize("mode", ["fv", "pb", "none"])
def test_wrapper_reward_equals_batched_reward_on_recorded_transitions(env_id, task, example, mode):
    plan = straight_plan(make_scene(task, example))
    env = PlanShapingWrapper(gym.make(env_id, example=example, noise_p=0.1), plan, mode=mode)
    rec = _follow_plan(env, plan, len(plan) + 10)
    sh = RewardShaper(plan, mode=mode)
    assert np.array_equal(rec["r"], sh.reward(rec["s"], None, rec["s_next"]))
    assert np.array_equal(rec["sparse"], sh.sparse(rec["s_next"]))
    scale = sh.K if mode == "pb" else 1.0
    assert np.array_equal(rec["potential"][1:], scale * sh.potential(rec["s_next"]))
    if mode == "fv":
        # Following the plan makes progress along it: the shaped reward grows.
        assert rec["r"][len(plan) // 2] > rec["r"][1]


def test_wrapper_reaches_reward_one_at_the_goal_and_reports_the_sparse_reward():
    plan = straight_plan(make_scene("push", "easy"))
    env = PlanShapingWrapper(gym.make("fvrs/Push-v0", example="easy", noise_p=0.0), plan, mode="fv")
    rec = _follow_plan(env, plan, len(plan) + 5)
    assert rec["sparse"].max() == 1.0, "the straight plan pushes the box into the goal in the noise-free env"
    assert (rec["r"][rec["sparse"] == 1.0] == 1.0).all()
    assert (rec["r"][rec["sparse"] == 0.0] < 1.0).all()


def test_pb_wrapper_keeps_the_previous_potential_from_reset():
    plan = straight_plan(make_scene("push", "easy"))
    env = PlanShapingWrapper(
        gym.make("fvrs/Push-v0", example="easy", noise_p=0.0), plan, mode="pb", gamma=0.9
    )
    obs0, info0 = env.reset(seed=0)
    obs1, r, *_, info1 = env.step(np.array([0.0, 0.0, 0.1], dtype=np.float32))
    assert r == pytest.approx(
        info1["sparse_reward"] + 0.9 * info1["potential"] - info0["potential"], abs=1e-15
    )
    assert info0["potential"] == pytest.approx(50.0 * float(RewardShaper(plan).potential(obs0)), rel=1e-12)


def test_wrapper_rejects_a_plan_for_another_task():
    plan = straight_plan(make_scene("push", "paper"))
    with pytest.raises(PlanError, match="task 'push'"):
        PlanShapingWrapper(gym.make("fvrs/PickPlace-v0", example="paper"), plan)


def test_wrapper_rejects_a_plan_for_another_start_or_goal():
    plan = straight_plan(make_scene("push", "paper"))
    with pytest.raises(PlanError) as e:
        PlanShapingWrapper(gym.make("fvrs/Push-v0", example="easy"), plan)
    # The coordinates as a user typed them (not numpy's reprs, np.float64(-0.6)).
    assert "plan's ee_start (-0.6, 0.5, 0.09) does not match the env's (-1.0, 0.0, 0.09)" in str(e.value)
    moved = make_scene("push", "paper", goal=(0.9, 0.7))
    with pytest.raises(PlanError, match="goal"):
        PlanShapingWrapper(gym.make("fvrs/Push-v0", scene=moved), plan)


def test_wrapper_rejects_a_plan_with_another_goal_tolerance():
    scene = make_scene("push", "paper")
    plan = straight_plan(scene)
    env = gym.make("fvrs/Push-v0", scene=dataclasses.replace(scene, goal_tolerance=0.05))
    with pytest.raises(PlanError, match=r"centre \(1\.0, 0\.7, 0\.\d+\), tolerance 0\.1\) differs"):
        PlanShapingWrapper(env, plan)


def test_wrapper_needs_reset_before_step():
    plan = straight_plan(make_scene("push", "paper"))
    env = PlanShapingWrapper(gym.make("fvrs/Push-v0", example="paper"), plan)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(3, dtype=np.float32))
