"""``fvrs run``: the end-to-end job: plan, save the plan in the run directory, train, evaluate, report."""

from __future__ import annotations

import argparse
import dataclasses
import time
from datetime import datetime
from pathlib import Path

from pipelines.commands.train import add_experiment_arguments, config_from_args, run_with_progress
from pipelines.config import option_given
from pipelines.options import add_scene_arguments, scene_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="end to end: plan for a task and start/goal, train agents per strategy, write the report",
        description="Plans a noise-free approximate plan for the task's start and goal (OMPL, CasADi, toppra), "
        "saves it (plan.npz, plan.png) in the run directory, trains A agents per shaping strategy with the "
        "paper's protocol, and writes the report (report.md, success_fraction.png, top_quartile.png). "
        "Defaults are the paper's (40 agents, 1500 rollouts). `fvrs run --config RUN_DIR/config.json` reruns "
        "a run with its plan, into a new directory unless --out names one.",
    )
    p.add_argument(
        "task",
        nargs="?",
        choices=["push", "pick-place"],
        help="the manipulation task (optional with --config)",
    )
    add_scene_arguments(p, task_positional=False)
    add_experiment_arguments(p, skip=("task", "example"))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learning import rundir
    from learning.report import outcome_line, write_report
    from learning.results import load_results, success_table
    from planning import Plan, plan_scene
    from planning.plot import plot_top_view
    from sim.errors import ConfigError

    cfg = config_from_args(args)
    task = args.task or cfg.task
    if args.task and cfg.task and args.task != cfg.task:
        raise ConfigError(f"task {args.task!r} contradicts the config's task {cfg.task!r}")
    if not cfg.resume:
        if not task and not cfg.plan:
            raise ConfigError("give the task (push or pick-place), or --config FILE")
        out = Path(cfg.out) if cfg.out else None
        if out is None or (not option_given(args, "out") and (out / rundir.CONFIG).exists()):
            fresh = Path("runs") / f"{task or 'run'}-{datetime.now():%Y%m%d-%H%M%S}"
            if out is not None:
                print(f"{out} holds a run already; rerunning into {fresh}")
            out = fresh
        if (out / rundir.CONFIG).exists():
            raise ConfigError(f"{out}: already holds a run; use --resume to continue it or another --out")
        cfg = dataclasses.replace(cfg, out=str(out))
        scene_given = any(getattr(args, k) for k in ("example", "ee_start", "object_start", "goal"))
        if scene_given or not cfg.plan:
            if not scene_given:
                args.example = cfg.example
            scene = scene_from_args(args, task=task)
            t0 = time.perf_counter()
            plan = plan_scene(scene, seed=cfg.seed)
            with rundir.writing(out):
                path = plan.save(out / rundir.PLAN)
            print(
                f"planned {task} example {scene.example.name}: L = {len(plan)} states in "
                f"{time.perf_counter() - t0:.2f} s, final object distance {plan.final_distance:.4f}"
            )
            cfg = dataclasses.replace(cfg, plan=str(path), task=task)
    run_dir = Path(run_with_progress(cfg, show=not args.no_progress))
    plan_png = plot_top_view(Plan.load(run_dir / rundir.PLAN), run_dir / "plan.png")
    paths = write_report(run_dir, None, include_running=False)
    for strategy, results in load_results(run_dir).items():  # in the config's order
        print(outcome_line(strategy, success_table(results)))
    print(f"run directory: {run_dir}")
    print(f"plan plot: {plan_png}")
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0
