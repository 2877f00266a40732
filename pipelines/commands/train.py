"""``fvrs train --plan FILE``: train A agents per shaping strategy on a saved plan and write a run directory."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from pipelines.config import add_dataclass_arguments, dataclass_from_args, from_dict, read_config_file


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train agents per shaping strategy on a saved plan (learn-from-saved-plans job)",
        description="Train A agents per shaping strategy (fv, pb, none) on the env rebuilt from a plan's scene, "
        "testing each every E rollouts with the paper's protocol; writes config, metrics, checkpoints and "
        "TensorBoard logs to a run directory that --resume continues after any kill. "
        "Defaults are the paper's values; every option is also a field of a --config file (TOML/YAML/JSON).",
    )
    add_experiment_arguments(p)
    p.set_defaults(func=run)


def add_experiment_arguments(p: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
    """--config, --preset, --no-progress and one option per ExperimentConfig field but ``skip`` (shared with run)."""
    from learning.experiment import ExperimentConfig

    p.add_argument(
        "--config",
        metavar="FILE",
        help="a TOML, YAML or JSON file of these options (e.g. a run's config.json)",
    )
    p.add_argument(
        "--preset",
        choices=["paper", "authors"],
        default=None,
        help="DDPG defaults: the paper's (default) or the authors' code's (deep nets, epsilon 0.8, 10 buffer passes)",
    )
    p.add_argument("--no-progress", action="store_true", help="no live progress display")
    add_dataclass_arguments(p, ExperimentConfig, skip=skip)


def config_from_args(args: argparse.Namespace):
    """The ExperimentConfig the options describe: defaults < --preset < --config file < options."""
    from learning.ddpg import DDPGConfig
    from learning.experiment import ExperimentConfig

    base = ExperimentConfig()
    if args.config:
        base = from_dict(ExperimentConfig, read_config_file(args.config), where=args.config)
    if args.preset == "authors":
        base = dataclasses.replace(base, ddpg=DDPGConfig.authors())
    return dataclass_from_args(ExperimentConfig, args, base)


def run(args: argparse.Namespace) -> int:
    from sim.errors import ConfigError

    cfg = config_from_args(args)
    if not cfg.plan and not cfg.task and not cfg.resume:
        raise ConfigError("give --plan FILE (a plan made by `fvrs plan`), or --resume --out RUN_DIR")
    run_dir = run_with_progress(cfg, show=not args.no_progress)
    print(f"run directory: {run_dir}")
    print(f"report: fvrs report {run_dir}")
    return 0


def progress_table(snapshot, total_rollouts: int):
    """A rich table of the progress snapshot: agents done per strategy, rollouts, best d_a."""
    from rich.table import Table

    t = Table(title="fvrs train")
    for col in ("strategy", "done", "successful", "rollouts", "best d_a"):
        t.add_column(col, justify="right" if col != "strategy" else "left")
    for name, p in snapshot.items():
        best = "-" if p.best_d_a is None else f"{p.best_d_a:.3f}"
        t.add_row(
            name, f"{p.done}/{p.agents}", str(p.successful), f"{p.rollouts}/{p.agents * total_rollouts}", best
        )
    return t


def run_with_progress(cfg, show: bool = True):
    """Run the experiment, with a live rich table on a terminal; returns the run directory."""
    from rich.console import Console
    from rich.live import Live

    from learning.experiment import run_experiment

    if not (show and sys.stderr.isatty()):
        return run_experiment(cfg)
    console = Console(stderr=True)
    with Live(console=console, refresh_per_second=2, transient=False) as live:

        def show(snapshot):
            live.update(progress_table(snapshot, cfg.train.rollouts))

        return run_experiment(cfg, progress=show)
