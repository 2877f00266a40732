"""``fvrs train --plan FILE``: train A agents per shaping strategy on a saved plan and write a run directory."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from pipelines.config import add_dataclass_arguments, dataclass_from_args, from_dict, read_config_file


def register(sub: argparse._SubParsersAction) -> None:
    from learning.experiment import ExperimentConfig

    p = sub.add_parser(
        "train",
        help="train agents per shaping strategy on a saved plan (learn-from-saved-plans job)",
        description="Train A agents per shaping strategy (fv, pb, none) on the env rebuilt from a plan's scene, "
        "testing each every E rollouts with the paper's protocol; writes config, metrics, checkpoints and "
        "TensorBoard logs to a run directory that --resume continues after any kill. "
        "Defaults are the paper's values; every option is also a field of a --config file (TOML/YAML/JSON).",
    )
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
    add_dataclass_arguments(p, ExperimentConfig)
    p.set_defaults(func=run)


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
    from learning.experiment import run_experiment
    from sim.errors import ConfigError

    cfg = config_from_args(args)
    if not cfg.plan and not cfg.task and not cfg.resume:
        raise ConfigError("give --plan FILE (a plan made by `fvrs plan`), or --resume --out RUN_DIR")
    show = not args.no_progress and sys.stderr.isatty()
    if show:
        run_dir = _with_live_progress(cfg)
    else:
        run_dir = run_experiment(cfg)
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


def _with_live_progress(cfg):
    from rich.console import Console
    from rich.live import Live

    from learning.experiment import run_experiment

    console = Console(stderr=True)
    with Live(console=console, refresh_per_second=2, transient=False) as live:

        def show(snapshot):
            live.update(progress_table(snapshot, cfg.train.rollouts))

        return run_experiment(cfg, progress=show)
