"""Where along the plan do agents stall? (python plan_progress.py RUN_DIR STRATEGY...)

For every agent of each strategy, rolls its last checkpoint's deterministic policy out for 300
noisy steps (seeds 0-4) and prints, per episode, the furthest plan index k(s) reached, the index at
the end, on pick-and-place the fraction of steps with the disk held, Phi_FV at the end and the
final distance d. Not part of the package: it documents the stall diagnosis in learner-study.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import sim
from learning.policy import load_policy
from planning.plan import Plan
from shaping.rewards import RewardShaper
from sim.layout import GRASP


def main(run: str, strategies: list[str]) -> None:
    plan = Plan.load(Path(run) / "plan.npz")
    shaper = RewardShaper(plan, "fv")
    pnp = plan.scene.task == "pick-place"
    grasp = f", grasped from k = {int(np.argmax(plan.states[:, GRASP] > 0.5))}" if pnp else ""
    print(f"plan: L = {len(plan.states)}{grasp}")
    for s in strategies:
        for adir in sorted((Path(run) / "agents" / s).iterdir()):
            act = load_policy(run, s, int(adir.name))
            rows = []
            for seed in range(5):
                env = sim.make_env(plan.scene)
                obs, _ = env.reset(seed=seed)
                ks, held = [], []
                for _ in range(300):
                    obs, _, term, trunc, info = env.step(act(obs))
                    ks.append(int(shaper.nearest_index(obs)))
                    held.append(pnp and obs[GRASP] > 0.5)
                    if term or trunc:
                        break
                rows.append(
                    f"max k {max(ks):2d} end k {ks[-1]:2d}"
                    + (f" held {np.mean(held):.2f}" if pnp else "")
                    + f" Phi {float(shaper.potential(obs)):.3f} d {info['distance']:.2f}"
                )
                env.close()
            print(f"{s}/{adir.name}: " + " | ".join(rows))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
