"""Where does the goal-conditioned head take the box? (python hindsight_probe.py RUN_DIR [EPISODES])

For every FV-RS agent of a run with ``--ddpg.hindsight-goals``, loads its last checkpoint and runs
the goal-conditioned head's deterministic policy for EPISODES (default 5) noisy episodes of 300
steps towards each of five goals: the plan's object positions a quarter, half and three quarters of
the way along the object's path (by length) and at its end (the task's goal), and the object's start
(a goal reached by not moving it).
Prints per goal the mean final distance of the object from that goal and that goal's distance
from the object's start, so that a head which learnt to push shows distances below the start's.
Not part of the package: it documents the goal-conditioned head in learner-study.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

import sim
from learning import rundir
from learning.policy import load_agent
from planning.plan import Plan
from sim.layout import OBJ_POS

FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)


def final_distance(act, env, goal: np.ndarray, episodes: int) -> float:
    out = []
    for _ in range(episodes):
        obs, info = env.reset(options={"goal": goal})
        for _ in range(300):
            obs, _, terminated, truncated, info = env.step(act(np.concatenate([obs["observation"], goal])))
            if terminated or truncated:
                break
        out.append(float(info["distance"]))
    return float(np.mean(out))


def main(run: Path, episodes: int) -> None:
    torch.set_num_threads(1)
    plan = Plan.load(run / rundir.PLAN)
    path = plan.states[:, OBJ_POS]
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    goals = [path[int(np.searchsorted(along, f * along[-1]))].astype(np.float64) for f in FRACTIONS]
    start = path[0]
    print(
        "goals (fraction of the object's path: distance from its start): "
        + ", ".join(f"{f}: {np.linalg.norm(g - start):.2f}" for f, g in zip(FRACTIONS, goals, strict=True))
    )
    for adir in sorted((run / "agents" / "fv").iterdir()):
        algo = load_agent(run, "fv", int(adir.name))
        if getattr(algo, "hindsight", None) is None:
            raise SystemExit(f"{adir}: no goal-conditioned head (run without --ddpg.hindsight-goals)")
        env = sim.make_env(plan.scene, goal_conditioned=True, max_episode_steps=300)
        env.reset(seed=2000 + int(adir.name))
        rows = [
            f"{f}: {final_distance(algo.hindsight.agent.act, env, g, episodes):.2f}"
            for f, g in zip(FRACTIONS, goals, strict=True)
        ]
        env.close()
        print(f"{adir.name}: final distance from the goal, per goal: " + ", ".join(rows), flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 5)
