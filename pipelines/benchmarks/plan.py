"""``fvrs bench plan``: planning time per example over several seeds, split into OMPL, CasADi and toppra."""

from __future__ import annotations

import argparse
import statistics

NAME = "plan"
HELP = "planning time per named example (median and max over seeds; OMPL, CasADi, toppra, total)"
_STAGES = ("ompl", "casadi", "toppra", "total")
GOALS_S = {"push": 0.5, "pick-place": 1.0}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=10, help="seeds per example (default 10)")


def run(args: argparse.Namespace) -> dict:
    from planning.planner import Planner
    from sim.scene import EXAMPLES, make_scene

    results: dict[str, dict] = {}
    for task, examples in EXAMPLES.items():
        for name in examples:
            scene = make_scene(task, name)
            planner = Planner(scene)
            planner.plan(seed=0)  # warm-up: imports, first ipopt load
            times: dict[str, list[float]] = {k: [] for k in _STAGES}
            lengths: list[int] = []
            for seed in range(args.seeds):
                plan = planner.plan(seed=seed)
                lengths.append(len(plan))
                for k in _STAGES:
                    times[k].append(plan.timings_s.get(k, 0.0))
            entry = {
                f"{k}_{stat}_s": round(f(v), 4)
                for k, v in times.items()
                for stat, f in (("median", statistics.median), ("max", max))
            }
            entry["length_median"] = statistics.median(lengths)
            entry["within_goal"] = max(times["total"]) <= GOALS_S[task]
            key = f"{task}/{name}"
            results[key] = entry
            print(
                f"{key:20s} total median {entry['total_median_s']:.3f} s, max {entry['total_max_s']:.3f} s "
                f"(ompl {entry['ompl_median_s']:.3f}, casadi {entry['casadi_median_s']:.3f}, "
                f"toppra {entry['toppra_median_s']:.3f}); goal <= {GOALS_S[task]} s: "
                f"{'met' if entry['within_goal'] else 'MISSED'}"
            )
    return {"seeds": args.seeds, "examples": results}
