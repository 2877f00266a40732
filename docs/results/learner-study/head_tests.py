"""Would another head have passed? (python head_tests.py RUN_DIR [EPISODES])

For every FV-RS agent of a heads run (``--ddpg.heads K``), loads its last checkpoint and runs each
head's deterministic policy for EPISODES (default 30) noisy test episodes, printing each head's d_a
and its critic's value of the start state (the tests use the head with the highest, marked *);
with ``--ddpg.hindsight-goals``, also the goal-conditioned head's policy towards the task's goal.
Not part of the package: it documents in learner-study.md that the tested head's choice is not
what stops the unsuccessful agents.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

import sim
from learning import rundir
from learning.evaluation import evaluate
from learning.policy import load_agent
from planning.plan import Plan


def main(run: Path, episodes: int) -> None:
    torch.set_num_threads(1)
    scene = Plan.load(run / rundir.PLAN).scene
    for adir in sorted((run / "agents" / "fv").iterdir()):
        algo = load_agent(run, "fv", int(adir.name))
        values = [h.value(algo._start_obs) for h in algo.heads]
        env = sim.make_env(scene)
        rows = []
        for k, head in enumerate(algo.heads):
            env.reset(seed=1000 + int(adir.name))
            d_a, _, _ = evaluate(head.act, env, episodes)
            rows.append(f"head {k}{'*' if k == algo.tested else ''} d_a {d_a:.3f} V {values[k]:.3f}")
        if algo.hindsight is not None:  # --ddpg.hindsight-goals: its policy towards the task's goal
            env.reset(seed=1000 + int(adir.name))
            d_a, _, _ = evaluate(algo.hindsight.act, env, episodes)
            rows.append(f"goal-conditioned head d_a {d_a:.3f}")
        env.close()
        print(f"{adir.name}: " + " | ".join(rows), flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 30)
