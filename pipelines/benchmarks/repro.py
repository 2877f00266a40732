"""``fvrs bench repro``: a scaled-down reproduction of the paper's comparison (FV-RS vs PB-RS vs none)."""

from __future__ import annotations

import argparse
import time
from datetime import datetime
from pathlib import Path

NAME = "repro"
HELP = (
    "plan, train A agents per strategy (fv, pb, none) and report rollouts-to-success and best d_a per "
    "strategy, with wall time (the paper's experiment at a budget you choose)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", nargs="?", default="push", choices=["push", "pick-place"], help="the task")
    p.add_argument("--example", default="paper", help="named start/goal (default: paper)")
    p.add_argument("--agents", type=int, default=4, help="agents per strategy (paper: 40)")
    p.add_argument("--rollouts", type=int, default=300, help="rollout budget per agent (paper: 1000-1500)")
    p.add_argument("--eval-every", type=int, default=20, help="test every this many rollouts")
    p.add_argument("--test-episodes", type=int, default=30, help="test episodes per evaluation (paper: 30)")
    p.add_argument("--strategies", default="fv,pb,none", help="comma-separated strategies")
    p.add_argument("--workers", type=int, default=0, help="parallel agents (0: all cores)")
    p.add_argument("--seed", type=int, default=0, help="experiment seed")
    p.add_argument("--out", default=None, help="run directory (default: runs/repro-<task>-<time>)")


def run(args: argparse.Namespace) -> dict:
    from learning.evaluation import EvalConfig
    from learning.experiment import ExperimentConfig, run_experiment
    from learning.report import outcome_line, write_report
    from learning.results import load_results, success_table
    from learning.training import TrainConfig

    out = Path(args.out) if args.out else Path("runs") / f"repro-{args.task}-{datetime.now():%Y%m%d-%H%M%S}"
    cfg = ExperimentConfig(
        task=args.task,
        example=args.example,
        strategies=tuple(s.strip() for s in args.strategies.split(",") if s.strip()),
        agents=args.agents,
        seed=args.seed,
        out=str(out),
        workers=args.workers,
        train=TrainConfig(rollouts=args.rollouts),
        eval=EvalConfig(every=args.eval_every, episodes=args.test_episodes),
    )
    t0 = time.perf_counter()
    run_dir = run_experiment(cfg)
    wall = time.perf_counter() - t0
    write_report(run_dir, None, include_running=False)
    tables = {s: success_table(rs) for s, rs in load_results(run_dir).items()}
    print(
        f"{args.task} {args.example}: {args.agents} agents per strategy, {args.rollouts} rollouts, {wall:.0f} s"
    )
    for s, t in tables.items():
        print(outcome_line(s, t))
    print(f"report: {run_dir / 'report.md'}")
    return {
        "task": args.task,
        "example": args.example,
        "agents": args.agents,
        "rollouts": args.rollouts,
        "wall_s": round(wall, 1),
        "run_dir": str(run_dir),
        "strategies": tables,
    }
