"""``fvrs bench repro``: the paper's comparison (FV-RS vs PB-RS vs none) at a budget you choose.

One example, or with ``--all`` every named example of both tasks (push ``paper``,
``easy``, ``hard``; pick-and-place ``paper``, ``second``), each in its own run
directory ``OUT/<task>-<example>``. ``--resume`` continues unfinished runs as their
``config.json`` has them (agents that finished are kept; the wall time adds up over the training invocations; with
``--all`` an example not started yet takes the started ones' settings), and ``--results DIR``
copies each run's report, figures, ``config.json`` and ``summary.json`` (never
checkpoints or replay buffers) to ``DIR/<task>-<example>/``. The learner is fvrs's default
(``--preset paper``) unless ``--preset`` or ``--ddpg.*`` options say otherwise; every strategy
gets the same one.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

from pipelines.benchmarks import RUN_OPTION_DEFAULTS, run_options
from pipelines.options import seed_value
from pipelines.progress import add_progress_arguments, run_with_progress

NAME = "repro"
HELP = (
    "plan, train A agents per strategy (fv, pb, none) and report rollouts-to-success and best d_a per "
    "strategy, with wall time (the paper's experiment at a budget you choose; --all: every example)"
)

# Every named example, in the order --all runs them.
ALL_EXAMPLES: tuple[tuple[str, str], ...] = (
    ("push", "paper"),
    ("pick-place", "paper"),
    ("push", "easy"),
    ("push", "hard"),
    ("pick-place", "second"),
)
# A new run's values for the options not given (a resumed run keeps its own).
DEFAULTS: dict[str, Any] = {**RUN_OPTION_DEFAULTS, "strategies": "fv,pb,none", "workers": 0}
WALL_FILE = "bench_wall.json"  # the run's wall time, summed over the invocations that trained it
PUBLISHED = (
    "report.md",
    "success_fraction.png",
    "top_quartile.png",
    "plan.png",
    "config.json",
    "summary.json",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from learning.agents.ddpg_config import DDPGConfig
    from pipelines.commands.train import add_preset_argument
    from pipelines.config import add_dataclass_arguments

    # Defaults live in DEFAULTS, not in argparse: with --resume an option left out means "as the run
    # has it", so only the options given reach the run's config (and a difference is refused).
    p.add_argument(
        "task", nargs="?", default=None, choices=["push", "pick-place"], help="the task (default: push)"
    )
    p.add_argument("--example", default=None, help="named start/goal (default: paper)")
    p.add_argument("--all", action="store_true", help="every named example of both tasks, one after another")
    p.add_argument("--agents", type=int, default=None, help="agents per strategy (default: 4; paper: 40)")
    p.add_argument(
        "--rollouts", type=int, default=None, help="rollout budget per agent (default: 300; paper: 1000-1500)"
    )
    p.add_argument("--eval-every", type=int, default=None, help="test every this many rollouts (default: 20)")
    p.add_argument(
        "--test-episodes",
        type=int,
        default=None,
        help="test episodes per evaluation (default: 30, the paper's)",
    )
    p.add_argument("--strategies", default=None, help="comma-separated strategies (default: fv,pb,none)")
    p.add_argument("--workers", type=int, default=None, help="parallel agents (default: 0, all cores)")
    p.add_argument("--seed", type=seed_value, default=None, help="experiment seed (default: 0)")
    p.add_argument(
        "--out",
        default=None,
        help="run directory (default: runs/repro-<task>-<time>; with --all the parent of one directory "
        "per example, runs/repro-all-<time>)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the runs in --out (needs --out) as each run's config.json has them (options left "
        "out are the run's own); with --all an example not started yet takes the others' agents, budget, "
        "strategies, seed and learner",
    )
    p.add_argument(
        "--results",
        default=None,
        help="copy each run's report, PNGs, config.json and summary.json to RESULTS/<task>-<example>/",
    )
    add_progress_arguments(p)
    add_preset_argument(p, "--ddpg.* options")
    add_dataclass_arguments(p, DDPGConfig, prefix="ddpg.", defaults=DDPGConfig.paper())


def run(args: argparse.Namespace) -> dict:
    from learning.runs import rundir
    from sim.errors import ConfigError

    if args.resume and not args.out:
        raise ConfigError("--resume needs --out (the run directory, or with --all its parent)")
    if not args.all:
        out = (
            Path(args.out)
            if args.out
            else Path("runs") / rundir.new_run_name(f"repro-{args.task or DEFAULTS['task']}")
        )
        return _one(args, args.task, args.example, out)
    parent = Path(args.out) if args.out else Path("runs") / rundir.new_run_name("repro-all")
    dirs = [(task, example, parent / f"{task}-{example}") for task, example in ALL_EXAMPLES]
    # A resume of --all starts the examples that never started with the settings of those that did.
    like = next((d for _, _, d in dirs if args.resume and (d / rundir.CONFIG).is_file()), None)
    runs = [_one(args, task, example, out, like) for task, example, out in dirs]
    return {"all": True, "runs": runs, "wall_s": round(sum(r["wall_s"] for r in runs), 1)}


def _one(
    args: argparse.Namespace, task: str | None, example: str | None, out: Path, like: Path | None = None
) -> dict[str, Any]:
    """One example's run in ``out``; ``like``: a sibling run (``--all --resume``) whose agents, budget,
    strategies, seed and learner a run not started yet takes where no option says otherwise."""
    from learning.config.files import split_list
    from learning.reports.report import outcome_line, write_report
    from learning.reports.results import load_results, success_table
    from learning.runs import rundir
    from learning.runs.experiment import ExperimentConfig
    from learning.runs.experiment_config import read_run_config
    from learning.runs.provenance import read_invocations, wall_time_s
    from pipelines.commands.train import preset_ddpg
    from pipelines.config import dataclass_from_args
    from planning.plan import Plan
    from planning.plot import plot_top_view
    from sim.errors import ConfigError

    resume = args.resume and (out / rundir.CONFIG).exists()
    if args.resume and not resume and not args.all:
        # One example: nothing to continue is a mistyped --out, not a 2-hour run to start. (With
        # --all, an example not started yet starts: see the option's help.)
        raise ConfigError(f"{out}: not a run directory to resume (no {rundir.CONFIG})")
    # A new run starts from fvrs's defaults, a resumed one from its own config.json; --preset and the
    # options given go on top. A resume refuses any difference from the run's own
    # (learning.runs.run_setup.resumed_config), so nothing given is ignored.
    # The values of the options left out: the run's own, else (--all --resume) a started sibling's
    # but for its task and example, else a new run's defaults.
    if resume:
        base = read_run_config(out)
        defaults = {**run_options(base), "workers": base.workers}
    else:
        base, defaults = ExperimentConfig(), dict(DEFAULTS)
        if like is not None:
            sibling = read_run_config(like)
            base = ExperimentConfig(ddpg=sibling.ddpg)
            defaults.update(
                run_options(sibling),
                task=DEFAULTS["task"],
                example=DEFAULTS["example"],
                workers=sibling.workers,
            )
    opt = {k: defaults[k] if getattr(args, k) is None else getattr(args, k) for k in DEFAULTS}
    if isinstance(opt["strategies"], str):  # given as an option, or DEFAULTS' "fv,pb,none"
        opt["strategies"] = split_list(opt["strategies"])
    if args.preset:
        base = dataclasses.replace(base, ddpg=preset_ddpg(args.preset))
    cfg = dataclasses.replace(
        base,
        task=task or opt["task"],
        example=example or opt["example"],
        strategies=tuple(opt["strategies"]),
        agents=opt["agents"],
        seed=opt["seed"],
        workers=opt["workers"],
        out=str(out),
        resume=resume,
        train=dataclasses.replace(base.train, rollouts=opt["rollouts"]),
        eval=dataclasses.replace(base.eval, every=opt["eval_every"], episodes=opt["test_episodes"]),
    )
    cfg = dataclass_from_args(ExperimentConfig, args, cfg)  # the --ddpg.* options given
    # Earlier calls' time: bench_wall.json holds the completed calls' (planning included), the run's
    # invocations.json counts a killed call's training up to its last heartbeat; the larger of the two.
    before = 0.0
    if resume:
        written = float(rundir.read_json(out / WALL_FILE)["wall_s"]) if (out / WALL_FILE).exists() else 0.0
        before = max(written, wall_time_s(read_invocations(out)))
    t0 = time.perf_counter()
    run_dir = run_with_progress(
        cfg, show=not args.no_progress, every_s=args.progress_every, title=f"fvrs bench repro {out.name}"
    )
    wall = before + time.perf_counter() - t0
    rundir.atomic_write_json(run_dir / WALL_FILE, {"wall_s": round(wall, 1)})
    if not (run_dir / "plan.png").exists():
        plot_top_view(Plan.load(run_dir / rundir.PLAN), run_dir / "plan.png")
    write_report(run_dir, None, include_running=False)
    stored = rundir.read_json(run_dir / rundir.CONFIG)
    tables = {s: success_table(rs) for s, rs in load_results(run_dir).items()}
    task, example = cfg.task, cfg.example
    print(
        f"{task} {example}: {stored['agents']} agents per strategy, {stored['train']['rollouts']} rollouts, "
        f"{wall:.0f} s"
    )
    for s, t in tables.items():
        print(outcome_line(s, t))
    print(f"report: {run_dir / 'report.md'}")
    if args.results:
        dest = Path(args.results) / f"{task}-{example}"
        dest.mkdir(parents=True, exist_ok=True)
        for name in PUBLISHED:
            if (run_dir / name).exists():
                rundir.atomic_write(dest / name, (run_dir / name).read_bytes())
        rundir.atomic_write_json(dest / WALL_FILE, {"wall_s": round(wall, 1)})
        print(f"results: {dest}")
    return {
        "task": task,
        "example": example,
        "agents": stored["agents"],
        "rollouts": stored["train"]["rollouts"],
        "wall_s": round(wall, 1),
        "run_dir": str(run_dir),
        "strategies": tables,
    }
