"""Is the stall the shaped reward's optimum? (python recovery_return.py RUN_DIR AGENT_INDEX [SEEDS])

From the stalled state of an FV-RS agent (its last checkpoint rolled out for 150 noisy steps, as in
diagnose_stall.py), compares the discounted FV-RS return (gamma 0.9, 80 steps) and the box's final
distance to the goal of three ways to go on, each over SEEDS noise seeds: hovering, the agent's own
policy, and a scripted closed-loop push that first re-centres the finger behind the box on the
box-goal line and then pushes towards the goal with lateral corrections. If the scripted push
returns more than hovering, a better policy exists under the shaped reward from there, and the
stall is a learning problem; if less, hovering is locally optimal under gamma 0.9.
Not part of the package: it documents the diagnosis in learner-study.md.
"""

from __future__ import annotations

import sys

import numpy as np
import torch
from diagnose_stall import stalled_env

from learning.policy import load_agent
from planning.plan import Plan

GAMMA, STEPS, Z = 0.9, 80, 0.09


def scripted_push(obs: np.ndarray, goal: np.ndarray, reach: float) -> np.ndarray:
    """Re-centre behind the box on the box-goal line, then push along it (bounded to 0.1 per axis)."""
    finger, box = obs[0:2], obs[3:5]
    to_goal = goal - box
    dist = float(np.linalg.norm(to_goal))
    if dist < 0.07:
        return np.zeros(3, np.float32)  # there: stay (the sparse reward is 1 within 0.1)
    u = to_goal / dist
    spot = box - u * (reach + 0.01)  # where the finger touches the face opposite the goal
    err = spot - finger
    along, lateral = float(err @ u), err - (err @ u) * u
    if np.linalg.norm(lateral) > 0.03 or along > 0.05:
        move = lateral + max(along, 0.0) * u  # slide sideways (and back) before pushing
    else:
        move = min(0.1, dist) * u + 0.8 * lateral  # push, slowing down near the goal, correcting drift
    dz = Z - obs[2]
    return np.clip(np.array([move[0], move[1], dz], np.float32), -0.1, 0.1)


def main(run: str, index: int, seeds: int) -> None:
    torch.set_num_threads(1)
    plan = Plan.load(f"{run}/plan.npz")
    agent = load_agent(run, "fv", index)  # any fvrs learner's checkpoint (DDPG or heads)
    goal = np.asarray(plan.scene.example.goal, dtype=np.float64)
    reach = plan.scene.push_reach[1]
    policies = {
        "hover": lambda o: np.zeros(3, np.float32),
        "policy": agent.act,
        "scripted push": lambda o: scripted_push(o, goal, reach),
    }
    for name, act in policies.items():
        returns, finals = [], []
        for seed in range(seeds):
            env, obs, _ = stalled_env(plan, agent)
            env.unwrapped.np_random = np.random.default_rng(1000 + seed)  # the noise from here on
            ret, discount = 0.0, 1.0
            for _ in range(STEPS):
                obs, r, *_ = env.step(act(obs))
                ret, discount = ret + discount * float(r), discount * GAMMA
            returns.append(ret)
            finals.append(float(np.linalg.norm(obs[3:5] - goal)))
        print(
            f"{name:14s} discounted return {np.mean(returns):.3f} +- {np.std(returns):.3f}, "
            f"final box-goal distance {np.mean(finals):.3f} (min {np.min(finals):.3f}) over {seeds} seeds"
        )


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else 5)
