"""``fvrs bench l2e RUN``: a plan bank run's baselines, on its held-out bank, in its report.

``RUN`` is a run of universal agents (``fvrs train --plans BANK``, strategies ``l2e`` and ``her``).
This measures, and keeps in the run directory (:mod:`learning.runs.baselines`):

1. pure planning: each held-out configuration's plan executed closed and open loop in the noisy
   scene (a minute at most);
2. the paper's example (``--example``), never in a bank, run by every trained agent in 30 noisy
   test episodes: how many solve it (d_a < 0.1), which per-plan agents do for 2 of 8 on push;
3. what a new task costs without a universal policy: per-plan FV-RS agents (fvrs's default
   per-plan learner) trained from scratch on the first ``--per-plan-configs`` held-out
   configurations (``RUN/per-plan/config-NNN``, each an ordinary per-plan run; ``--resume``
   continues them);

then writes the run's report (``report.md``, ``heldout_success.png``, ``summary.json``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from pipelines.options import count_value
from pipelines.progress import add_progress_arguments, run_with_progress
from planning.execution import MODE_LABELS, in_mode_order

NAME = "l2e"
HELP = (
    "a plan bank run's baselines on its held-out bank: the plans executed closed and open loop, the paper's "
    "example run by every agent, per-plan FV-RS agents trained on held-out configurations; then its report"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", metavar="RUN", help="a plan bank run (fvrs train --plans)")
    p.add_argument("--example", default="paper", help="the named example every agent runs (default: paper)")
    p.add_argument(
        "--per-plan-configs",
        type=int,
        default=2,
        metavar="INT",
        help="held-out configurations that get per-plan FV-RS agents (default 2; 0: none)",
    )
    p.add_argument(
        "--per-plan-agents",
        type=count_value,
        default=2,
        metavar="INT",
        help="agents per configuration (default 2)",
    )
    p.add_argument(
        "--per-plan-rollouts",
        type=count_value,
        default=300,
        metavar="INT",
        help="rollout budget of a per-plan agent (default 300, the committed per-plan runs')",
    )
    p.add_argument(
        "--workers", type=int, default=0, metavar="INT", help="parallel agents (default 0: all cores)"
    )
    p.add_argument(
        "--resume", action="store_true", help="continue the per-plan runs already in RUN (their own settings)"
    )
    add_progress_arguments(p)


def run(args: argparse.Namespace) -> dict[str, Any]:
    from learning.reports.universal import reading_lines, write_universal_report
    from learning.runs import rundir
    from learning.runs.baselines import measure_named_example, measure_plan_execution
    from learning.runs.experiment_config import read_run_config
    from sim.errors import ConfigError

    run = Path(args.run_dir)
    if not (run / rundir.CONFIG).is_file():
        raise ConfigError(f"{run}: not a run directory (no {rundir.CONFIG})")
    cfg = read_run_config(run)
    if not cfg.plans:
        raise ConfigError(
            f"{run}: a run of one plan; fvrs bench l2e takes a plan bank run (fvrs train --plans)"
        )
    if args.per_plan_configs < 0:
        raise ConfigError(f"--per-plan-configs: expected a whole number >= 0, got {args.per_plan_configs}")
    t0 = time.perf_counter()
    execution = measure_plan_execution(run)
    for mode, o in in_mode_order(execution):
        print(f"plans executed {MODE_LABELS[mode]}: {100 * o['success_rate']:.0f} % at the end, "
              f"{100 * o['success_any_rate']:.0f} % at any time")  # fmt: skip
    example = measure_named_example(run, args.example)
    d = cfg.eval.success_distance
    solved = sum(a["d_a"] < d for a in example["agents"])
    print(f"{cfg.task} example {args.example}: {solved} of {len(example['agents'])} agents reach d_a < {d}")
    per_plan = [_per_plan_run(args, run, cfg, i) for i in range(args.per_plan_configs)]
    paths = write_universal_report(run, None, include_running=False)
    for line in reading_lines(rundir.read_json(paths["summary"])):  # the summary the report just wrote
        print(line)
    print(f"report: {paths['report']}")
    return {
        "run_dir": str(run),
        "plan_execution": {
            m: {k: o[k] for k in ("success_rate", "success_any_rate", "d_a")} for m, o in execution.items()
        },
        "example": {"name": args.example, "solved": solved, "agents": len(example["agents"])},
        "per_plan_runs": [str(p) for p in per_plan],
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def _per_plan_run(args: argparse.Namespace, run: Path, cfg: Any, i: int) -> Path:
    """Per-plan FV-RS agents on held-out configuration ``i`` (its plan as the run's plan), in
    ``RUN/per-plan/config-NNN``."""
    import dataclasses

    from learning.runs import rundir
    from learning.runs.baselines import PER_PLAN_DIR
    from learning.runs.experiment_config import ExperimentConfig, read_run_config
    from planning.bank import PlanBank
    from sim.errors import ConfigError

    plans = PlanBank.load(run / rundir.TEST_PLANS).plans
    if i >= len(plans):
        raise ConfigError(
            f"--per-plan-configs {args.per_plan_configs}: the held-out bank has {len(plans)} plans"
        )
    out = run / PER_PLAN_DIR / f"config-{i:03d}"
    if (out / rundir.CONFIG).is_file():
        if not args.resume:
            raise ConfigError(f"{out}: already holds a per-plan run; give --resume to continue it")
        new = dataclasses.replace(read_run_config(out), resume=True, workers=args.workers)
    else:
        source = run / PER_PLAN_DIR / f"config-{i:03d}.npz"
        source.parent.mkdir(parents=True, exist_ok=True)
        plans[i].save(source)
        base = ExperimentConfig()
        new = dataclasses.replace(
            base,
            plan=str(source),
            strategies=("fv",),
            agents=args.per_plan_agents,
            seed=cfg.seed,
            workers=args.workers,
            out=str(out),
            train=dataclasses.replace(base.train, rollouts=args.per_plan_rollouts),
        )
    return run_with_progress(
        new, show=not args.no_progress, every_s=args.progress_every, title=f"fvrs bench l2e {out.name}"
    )
