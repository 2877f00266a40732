"""Would another head have passed? (python head_tests.py RUN_DIR [EPISODES])

For every FV-RS agent of a heads run (``--ddpg.heads K``), loads its last checkpoint and runs each
head's deterministic policy for EPISODES (default 30) noisy test episodes, printing each head's d_a
and its critic's value of the start state (the tests use the head with the highest, marked *).
Not part of the package: it documents in learner-study.md that the tested head's choice is not
what stops the unsuccessful agents.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch

import sim
from learning import checkpoint, rundir
from learning.algorithms import build_algorithm
from learning.evaluation import evaluate
from learning.experiment_config import read_run_config
from learning.strategies import parse_strategy
from planning.plan import Plan


def main(run: Path, episodes: int) -> None:
    torch.set_num_threads(1)
    cfg = dataclasses.replace(read_run_config(run), device="cpu")
    scene = Plan.load(run / rundir.PLAN).scene
    strategy = parse_strategy("fv", cfg.shaping)
    for adir in sorted((run / "agents" / "fv").iterdir()):
        env = sim.make_env(scene)
        algo = build_algorithm(cfg, env, rng=np.random.default_rng(0), strategy=strategy)
        algo.load_state_dict(
            checkpoint.load(adir / rundir.CHECKPOINT, "cpu", agent=f"fv #{adir.name}")["algo"]
        )
        values = [h.value(algo._start_obs) for h in algo.heads]
        rows = []
        for k, head in enumerate(algo.heads):
            env.reset(seed=1000 + int(adir.name))
            d_a, _, _ = evaluate(head.act, env, episodes)
            rows.append(f"head {k}{'*' if k == algo.tested else ''} d_a {d_a:.3f} V {values[k]:.3f}")
        env.close()
        print(f"{adir.name}: " + " | ".join(rows), flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 30)
