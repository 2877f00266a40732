"""Do a seed's rows differ in how many agents they make successful? (python rates.py SEED [HEADS])

Reads study.json, takes the finished runs of SEED (with HEADS heads, default 3: the default learner
and its one-change variants), and prints each run's count of consistently successful agents, the
pooled rate, a permutation test of the hypothesis that every run has the pooled rate (the p-value of
a spread of counts at least as large as the observed, 20,000 shuffles of the agents between runs)
and the chances that an 8-agent run makes 3 or more, and 4 or more, at the pooled rate and at 0.5.
Not part of the package: it documents the conclusion in learner-study.md.
"""

from __future__ import annotations

import json
import sys
from math import comb
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def main(seed: int, heads: int) -> None:
    runs = [
        r
        for r in json.loads((HERE / "study.json").read_text())
        if r["seed"] == seed
        and (r["ddpg"].get("heads") or 1) == heads
        and all(a["finished"] for a in r["agents"])
    ]
    counts = np.array([sum(a["rollouts_to_success"] is not None for a in r["agents"]) for r in runs])
    sizes = np.array([len(r["agents"]) for r in runs])
    for r, k, n in zip(runs, counts, sizes, strict=True):
        print(f"{r['name']}: {k} of {n}")
    rate = counts.sum() / sizes.sum()
    pool = np.zeros(sizes.sum(), dtype=int)
    pool[: counts.sum()] = 1
    rng, bounds = np.random.default_rng(0), np.cumsum(sizes)[:-1]

    def spread(k: np.ndarray) -> float:
        return float(((k - sizes * rate) ** 2 / sizes).sum())

    observed, shuffles, larger = spread(counts), 20_000, 0
    for _ in range(shuffles):
        rng.shuffle(pool)
        larger += spread(np.array([p.sum() for p in np.split(pool, bounds)])) >= observed - 1e-12

    def at_least(m: int, p: float) -> float:  # P(an 8-agent run makes m or more) at rate p
        return sum(comb(8, k) * p**k * (1 - p) ** (8 - k) for k in range(m, 9))

    print(
        f"pooled: {counts.sum()} of {sizes.sum()} ({rate:.3f}); permutation p = {larger / shuffles:.2f} "
        f"(a common rate); P(>= 3 of 8) = {at_least(3, rate):.2f} at the pooled rate, "
        f"{at_least(3, 0.5):.2f} at 0.5; P(>= 4 of 8) = {at_least(4, rate):.2f} and {at_least(4, 0.5):.2f}"
    )


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 3)
