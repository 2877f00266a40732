"""Can a reset head re-learn an agent's buffer? (python reset_probe.py RUN_DIR AGENT STEPS [EPISODES [SHRINK]])

Loads FV-RS agent AGENT of a heads run (``--ddpg.heads K``) from its last checkpoint, with its replay
buffer (the run's ``replay.npy``), tests each head's deterministic policy for EPISODES (default 10)
noisy test episodes, resets the head after the tested one (``DDPG.reset``; SHRINK > 0: shrink and
perturb) and lets it take STEPS gradient steps on its own rows in four chunks, printing its d_a and
its critic's value of the start state after each (and the other heads' values). Not part of the
package: it documents in learner-study.md how many steps ``--ddpg.reset-updates`` needs.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

import sim
from learning import rundir
from learning.evaluation import evaluate
from learning.policy import load_agent
from planning.plan import Plan


def main(run: Path, agent: int, steps: int, episodes: int, shrink: float) -> None:
    torch.set_num_threads(1)
    algo = load_agent(run, "fv", agent)
    # load_agent restores the weights for acting; training needs the rows, which the run keeps in a file.
    algo.buffer.data[:] = np.load(rundir.agent_dir(run, "fv", agent) / "replay.npy", mmap_mode="r")
    env = sim.make_env(Plan.load(run / rundir.PLAN).scene)

    def d_a(head) -> float:
        env.reset(seed=1000 + agent)
        return evaluate(head.act, env, episodes)[0]

    print(
        f"{len(algo.buffer)} rows; heads' d_a {[round(d_a(h), 3) for h in algo.heads]}, tested {algo.tested}"
    )
    k = (algo.tested + 1) % len(algo.heads)
    head = algo.heads[k]
    head.reset(shrink)
    print(f"head {k} reset (shrink {shrink}): d_a {d_a(head):.3f}", flush=True)
    done = 0
    for _ in range(4):
        t = time.perf_counter()
        head.train_steps(steps // 4)
        done += steps // 4
        values = [round(h.value(algo._start_obs), 3) for h in algo.heads]
        print(
            f"after {done} steps ({time.perf_counter() - t:.1f} s): d_a {d_a(head):.3f}, V(start) {values}",
            flush=True,
        )
    env.close()


if __name__ == "__main__":
    args = sys.argv[1:]
    main(
        Path(args[0]),
        int(args[1]),
        int(args[2]),
        int(args[3]) if len(args) > 3 else 10,
        float(args[4]) if len(args) > 4 else 0.0,
    )
