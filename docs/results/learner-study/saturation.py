"""How saturated each agent's tanh actor is (run: python saturation.py RUN_DIR...).

For every FV-RS agent of the runs, 4,000 states drawn from its replay buffer (replay.npy) go
through its actor (checkpoint.pt); printed: the fraction of (state, action coordinate) pairs whose
pre-tanh output z has |z| > 3 (tanh'(z) < 0.01: the actor's gradient is nearly gone there), the
median and the largest |z|, and the agent's best d_a. Not part of the package: it documents how
the table "Saturated actors" in learner-study.md was made.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch


def preactivations(actor: dict[str, torch.Tensor], obs: np.ndarray) -> torch.Tensor:
    params = list(actor.values())  # weight, bias of each linear layer, ReLU between them
    h = torch.as_tensor(obs)
    for i in range(0, len(params), 2):
        h = h @ params[i].T + params[i + 1]
        if i < len(params) - 2:
            h = torch.relu(h)
    return h


def main(runs: list[str]) -> None:
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    for run in runs:
        for agent in sorted(Path(run).glob("agents/fv/*")):
            actor = torch.load(agent / "checkpoint.pt", weights_only=False, map_location="cpu")["algo"][
                "actor"
            ]
            obs_dim = next(iter(actor.values())).shape[1]
            buf = np.load(agent / "replay.npy", mmap_mode="r")
            filled = int(np.count_nonzero(np.abs(buf[:, :obs_dim]).sum(1)))
            z = preactivations(actor, np.asarray(buf[rng.integers(0, filled, 4000), :obs_dim])).abs()
            evals = [
                json.loads(x) for x in (agent / "metrics.jsonl").read_text().splitlines() if '"eval"' in x
            ]
            best = min(e["d_a"] for e in evals)
            print(
                f"{Path(run).name}/{agent.name}: best d_a {best:.3f}, saturated (|z| > 3) "
                f"{float((z > 3).float().mean()):.2f}, median |z| {float(z.median()):.1f}, max |z| {float(z.max()):.0f}"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
