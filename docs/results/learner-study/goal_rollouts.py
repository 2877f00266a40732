"""Training rollouts that reached the goal region, per agent (run: python goal_rollouts.py RUN_DIR...).

Reads every agent's metrics.jsonl: a rollout reached the goal when its sparse return is positive
(the object was in the goal region after at least one of its steps). Prints per agent the count
and the first such rollout, and per run how many agents had any. Works for every learner (heads
too), finished or running. Not part of the package: it documents the counts in learner-study.md.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(runs: list[str]) -> None:
    for run in map(Path, runs):
        for sdir in sorted((run / "agents").iterdir()):
            cells, visited = [], 0
            for adir in sorted(sdir.iterdir()):
                rows = [json.loads(x) for x in (adir / "metrics.jsonl").read_text().splitlines()]
                hits = [
                    r["rollouts"]
                    for r in rows
                    if r.get("type") == "rollout" and r.get("sparse_return", 0) > 0
                ]
                visited += bool(hits)
                cells.append(f"{adir.name}: {len(hits)}" + (f" (first {hits[0]})" if hits else ""))
            print(f"{run.name} {sdir.name} ({visited} of {len(cells)} agents): " + ", ".join(cells))


if __name__ == "__main__":
    main(sys.argv[1:])
