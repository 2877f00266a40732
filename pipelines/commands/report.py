"""``fvrs report RUN_DIR``: PNGs and a Markdown summary of a training run (paper Fig. 2c/2d and a table)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="plots and a Markdown summary of a training run",
        description="Write success_fraction.png (fraction of consistently successful agents vs training rollouts, "
        "per strategy), top_quartile.png (the top quartile's d_a vs rollouts), summary.json and report.md "
        "(rollouts-to-success per strategy: median, quartiles, fraction successful) for RUN_DIR; for a plan bank "
        "run (fvrs train --plans), heldout_success.png (held-out success against transitions, at the end and at "
        "any time, beside the plans executed without learning), summary.json and report.md; for a comparison of "
        "fvrs bench peers (its --out), its report.md, figures and summary.json as it stands, with the agents "
        "still training or stopped (their tests so far).",
    )
    p.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a run directory written by fvrs train / fvrs run, or a comparison of fvrs bench peers",
    )
    p.add_argument("-o", "--out", metavar="DIR", default=None, help="where to write (default: RUN_DIR)")
    p.add_argument(
        "--finished-only",
        action="store_true",
        help="leave out agents that have not finished (default: include them)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learning.reports.report import write_report
    from learning.reports.universal import write_universal_report
    from learning.runs import rundir
    from learning.runs.experiment_config import stored_run_config
    from pipelines.benchmarks import peers
    from sim.errors import ConfigError

    run_dir = Path(args.run_dir)
    comparison = (run_dir / peers.OPTIONS).is_file()
    if not comparison and not (run_dir / rundir.CONFIG).is_file():
        raise ConfigError(f"{run_dir}: not a run directory (no {rundir.CONFIG})")
    out = Path(args.out) if args.out is not None else run_dir
    if out.exists() and not out.is_dir():
        raise ConfigError(f"-o {out}: is a file; give a directory for the report's files")
    try:
        if comparison:
            write = peers.write_stored_report
        else:
            # a plan bank run's agents are universal: held-out success, not one plan's rollouts to success
            write = write_universal_report if stored_run_config(run_dir).plans else write_report
        paths = write(run_dir, out, include_running=not args.finished_only)
    except OSError as e:  # a read-only run directory, a full disk: nothing half-written (atomic writes)
        where = "-o " + str(out) if args.out is not None else str(out)
        raise ConfigError(
            f"{where}: cannot write the report ({e.strerror or type(e).__name__}: {e.filename or out})"
            + ("; give a writable directory with -o DIR" if args.out is None else "")
        ) from None
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0
