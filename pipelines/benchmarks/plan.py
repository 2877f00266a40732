"""``fvrs bench plan``: planning time per example over several seeds, split into OMPL, CasADi and toppra.

The Panda tasks' examples are timed too (their planner also reports ``ik``: the contact phases'
end-effector paths mapped to joints, and the table checks along them).
"""

from __future__ import annotations

import argparse
import statistics

from pipelines.options import count_value

NAME = "plan"
HELP = "planning time per named example (median and max over seeds; OMPL, CasADi, IK, toppra, total)"
_STAGES = ("ompl", "casadi", "ik", "toppra", "total")
GOALS_S = {"push": 0.5, "pick-place": 1.0, "panda-push": 1.0, "panda-pick-place": 1.0}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=count_value, default=10, help="seeds per example (default 10)")
    p.add_argument(
        "--tasks",
        default=None,
        help="comma-separated tasks whose examples to time (default: all; the Panda tasks when the panda extra "
        "is installed)",
    )


def run(args: argparse.Namespace) -> dict:
    from planning.panda_planner import PandaPlanner
    from planning.planner import Planner
    from sim.errors import ConfigError
    from sim.panda_robot import have_robot_files
    from sim.panda_scene import PANDA_EXAMPLES, make_panda_scene
    from sim.scene import EXAMPLES, make_scene

    if args.tasks is None:
        tasks = [t for t in GOALS_S if t not in PANDA_EXAMPLES or have_robot_files()]
    else:
        tasks = [t for t in args.tasks.split(",") if t]
    unknown = [t for t in tasks if t not in GOALS_S]
    if unknown or not tasks:  # args.tasks is not None here: the default lists known tasks
        raise ConfigError(
            f"--tasks {args.tasks!r}: expected a comma-separated subset of {', '.join(GOALS_S)}"
        )
    results: dict[str, dict] = {}
    all_examples = {**EXAMPLES, **PANDA_EXAMPLES}
    for task in tasks:
        for name in all_examples[task]:
            planner: Planner | PandaPlanner
            if task in PANDA_EXAMPLES:
                planner = PandaPlanner(make_panda_scene(task, name))
            else:
                planner = Planner(make_scene(task, name))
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
                f"{key:24s} L {entry['length_median']:g}, total median {entry['total_median_s']:.3f} s, max "
                f"{entry['total_max_s']:.3f} s (ompl {entry['ompl_median_s']:.3f}, casadi {entry['casadi_median_s']:.3f}, "
                f"ik {entry['ik_median_s']:.3f}, toppra {entry['toppra_median_s']:.3f}); goal <= {GOALS_S[task]} s: "
                f"{'met' if entry['within_goal'] else 'MISSED'}"
            )
    return {"seeds": args.seeds, "examples": results}
