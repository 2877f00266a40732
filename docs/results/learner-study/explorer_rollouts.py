"""Where the novelty head's training rollouts end, against the other heads' (run: python
explorer_rollouts.py RUN_DIR...).

Reads every FV-RS agent's metrics.jsonl. A rollout row's ``explorer`` is the head the rollout
explored with; the novelty head is the last one (``--ddpg.heads`` - 1, 3 for the study's novelty
learners). With ``--ddpg.novelty-handoff`` a row's ``handoff`` is the step at which the novelty
head took over (-1: not a novelty rollout); a novelty rollout that ended before its handoff was
the tested head's alone and counts as neither. Prints per run, over the rollouts after the first
100 (when every agent has learnt the first push), how many rollouts of each kind there were, the
median and 10th percentile of their final distance to the goal, and the fraction that ended within
0.3 of it; and per agent which head's rollout first reached the goal region. Not part of the
package: it documents the counts in learner-study.md.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

AFTER = 100  # rollouts left out at the start
NEAR = 0.3  # final distance that counts as near the goal


def summary(distances: list[float]) -> str:
    d = np.asarray(distances)
    if not len(d):
        return "none"
    return (
        f"{len(d)} rollouts, final distance median {np.median(d):.2f}, 10th percentile "
        f"{np.percentile(d, 10):.2f}, within {NEAR}: {np.mean(d < NEAR):.3f}"
    )


def main(runs: list[str]) -> None:
    for run in map(Path, runs):
        novelty: list[float] = []
        others: list[float] = []
        first: list[str] = []
        for path in sorted(run.glob("agents/fv/*/metrics.jsonl")):
            rows = [json.loads(x) for x in path.read_text().splitlines()]
            rows = [r for r in rows if r.get("type") == "rollout" and "explorer" in r]
            last = max(int(r["explorer"]) for r in rows)
            for r in rows:
                handed_off = r["steps"] > r.get("handoff", 0)  # no handoff: explores from step 0
                if r["rollouts"] <= AFTER or (r["explorer"] == last and not handed_off):
                    continue
                (novelty if r["explorer"] == last else others).append(r["final_distance"])
            goal = next((r for r in rows if r["sparse_return"] > 0), None)
            if goal is not None:
                by = "novelty head" if goal["explorer"] == last else f"head {int(goal['explorer'])}"
                first.append(f"{path.parent.name}: {by} at {goal['rollouts']}")
        print(f"{run.name} (after rollout {AFTER}):")
        print(f"  novelty head: {summary(novelty)}")
        print(f"  other heads:  {summary(others)}")
        print(f"  first goal-region rollout: {', '.join(first) or 'none'}")


if __name__ == "__main__":
    main(sys.argv[1:])
