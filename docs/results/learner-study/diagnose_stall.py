"""Is the stall a critic or an actor problem? (python diagnose_stall.py RUN_DIR AGENT_INDEX)

Rolls the FV-RS agent's last checkpoint out for 150 steps (noise on, seed 0), prints the critic's
Q of a few actions there, and the discounted shaped return of 8 steps of +y (then the policy)
against 8 steps of hovering. Not part of the package: it documents the diagnosis in
learner-study.md.
"""

from __future__ import annotations

import dataclasses
import json
import sys

import numpy as np
import torch

import sim
from learning.ddpg import DDPG
from learning.ddpg_config import DDPGConfig
from planning.plan import Plan
from shaping import PlanShapingWrapper

GAMMA = 0.9
ACTIONS = {"hover": (0, 0, 0), "+y": (0, 0.1, 0), "+y half": (0, 0.05, 0), "-y": (0, -0.1, 0),
           "+x": (0.1, 0, 0), "-x": (-0.1, 0, 0), "+z": (0, 0, 0.1), "-z": (0, 0, -0.1)}  # fmt: skip


def load_agent(run: str, index: int) -> DDPG:
    cfg = json.load(open(f"{run}/config.json"))
    names = {f.name for f in dataclasses.fields(DDPGConfig)}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg["ddpg"].items() if k in names}
    agent = DDPG(10, 3, 0.1, DDPGConfig(**values), rng=np.random.default_rng(0))
    path = f"{run}/agents/fv/{index:03d}/checkpoint.pt"
    try:
        from learning import checkpoint

        state = checkpoint.load(path, "cpu")
    except Exception:  # a checkpoint of an older fvrs: only for run directories you made yourself
        state = torch.load(path, weights_only=False)
    agent.load_state_dict(state["algo"])
    return agent


def stalled_env(plan: Plan, agent: DDPG, steps: int = 150) -> tuple[PlanShapingWrapper, np.ndarray, float]:
    """The FV-RS env after ``steps`` steps of the agent's policy from reset(seed=0) (the stall), its
    last observation and reward."""
    env = PlanShapingWrapper(sim.make_env(plan.scene, max_episode_steps=400), plan, mode="fv")
    obs, _ = env.reset(seed=0)
    reward = 0.0
    for _ in range(steps):
        obs, reward, *_ = env.step(agent.act(obs))
    return env, obs, float(reward)


def main(run: str, index: int) -> None:
    torch.set_num_threads(1)
    plan = Plan.load(f"{run}/plan.npz")
    agent = load_agent(run, index)
    _, obs, reward = stalled_env(plan, agent)
    print("state", obs[:6].round(3), "reward", round(reward, 4), "policy action", agent.act(obs).round(3))
    o = torch.as_tensor(obs, dtype=torch.float32)[None]
    with torch.no_grad():
        for name, act in {"policy": tuple(agent.act(obs)), **ACTIONS}.items():
            q = agent.critic(o, torch.tensor([act], dtype=torch.float32)).item()
            print(f"Q({name:8s}) = {q:.4f}")
    for name in ("+y", "hover"):
        env, obs, _ = stalled_env(plan, agent)
        ret, discount = 0.0, 1.0
        for t in range(60):
            act = np.asarray(ACTIONS[name], np.float32) if t < 8 else agent.act(obs)
            obs, r, *_ = env.step(act)
            ret, discount = ret + discount * float(r), discount * GAMMA
        print(f"8 steps of {name}, then the policy: discounted return {ret:.4f}, box at {obs[3:5].round(2)}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
