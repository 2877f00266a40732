"""The report of a run: Fig. 2c/2d-style PNGs and a Markdown summary with the rollouts-to-success table.

- ``success_fraction.png``: fraction of consistently successful agents against
  training rollouts, per strategy (paper Fig. 2c);
- ``top_quartile.png``: the top quartile's d_a against training rollouts, median
  and range per strategy (paper Fig. 2d);
- ``report.md``: the table of rollouts-to-success per strategy (median, quartiles,
  fraction successful) and the two figures.

Plots use matplotlib's headless Agg backend; every file is written atomically.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path
from typing import Any

import numpy as np

from learning import rundir
from learning.config_file import read_config_file
from learning.results import (
    AgentResult,
    load_results,
    rollout_grid,
    success_fraction,
    success_table,
    top_quartile,
)

logger = logging.getLogger(__name__)

SUCCESS_PNG = "success_fraction.png"
TOP_QUARTILE_PNG = "top_quartile.png"
REPORT_MD = "report.md"
SUMMARY_JSON = "summary.json"


def _save(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    rundir.atomic_write(path, buf.getvalue())


def write_report(
    run_dir: str | Path, out_dir: str | Path | None = None, include_running: bool = True
) -> dict[str, Path]:
    """Write the PNGs, ``report.md`` and ``summary.json`` of ``run_dir`` (into ``out_dir``, default the run dir).

    With ``include_running`` agents that have not finished count with their
    progress so far (they are marked in the table). Returns the written paths.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run
    cfg = read_config_file(run / rundir.CONFIG)  # a ConfigError names a missing or malformed file
    results = load_results(run, include_running=include_running)
    everyone = [r for lst in results.values() for r in lst]
    grid = rollout_grid(everyone)
    paths: dict[str, Path] = {}

    fig, ax = plt.subplots(figsize=(6, 4))
    for s, lst in results.items():
        ax.step(grid, success_fraction(lst, grid), where="post", label=f"{s} (A={len(lst)})")
    ax.set_xlabel("training rollouts")
    ax.set_ylabel("fraction consistently successful")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"consistently successful agents (d_a < {cfg['eval']['success_distance']:.2g})")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, out / SUCCESS_PNG)
    plt.close(fig)
    paths["success_fraction"] = out / SUCCESS_PNG

    fig, ax = plt.subplots(figsize=(6, 4))
    for s, lst in results.items():
        top = top_quartile(lst)
        if not top:
            continue
        curves = np.array([r.d_a_at(grid) for r in top])
        with np.errstate(all="ignore"):
            med = np.nanmedian(curves, axis=0)
            lo, hi = np.nanmin(curves, axis=0), np.nanmax(curves, axis=0)
        (line,) = ax.plot(grid, med, label=f"{s} (top {len(top)})")
        ax.fill_between(grid, lo, hi, color=line.get_color(), alpha=0.2)
    ax.axhline(cfg["eval"]["success_distance"], color="k", lw=0.8, ls="--")
    ax.set_xlabel("training rollouts")
    ax.set_ylabel("mean final distance d_a")
    ax.set_title("top quartile: median and range of d_a")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, out / TOP_QUARTILE_PNG)
    plt.close(fig)
    paths["top_quartile"] = out / TOP_QUARTILE_PNG

    tables = {s: success_table(lst) for s, lst in results.items()}
    running = {s: sum(not r.finished for r in lst) for s, lst in results.items()}
    strategies = {s: {**tables[s], **strategy_curves(lst, grid)} for s, lst in results.items()}
    summary = {
        "run_dir": str(run),
        "task": cfg.get("task"),
        "example": cfg.get("example"),
        "algo": cfg.get("algo"),
        "rollout_budget": cfg["train"]["rollouts"],
        "strategies": strategies,
    }
    rundir.atomic_write_json(out / SUMMARY_JSON, summary)
    paths["summary"] = out / SUMMARY_JSON
    rundir.atomic_write(out / REPORT_MD, _markdown(cfg, results, tables, running).encode())
    paths["report"] = out / REPORT_MD
    return paths


def strategy_curves(results: list[AgentResult], grid: np.ndarray) -> dict[str, Any]:
    """What a script needs to check a strategy's claims: each agent's rollouts to success (None if
    never), the fraction consistently successful and the top quartile's median d_a at every rollout
    count in ``grid`` (as ``[rollouts, value]`` pairs), and the agents' wall times in seconds."""
    top = top_quartile(results)
    with np.errstate(all="ignore"):
        top_d_a = (
            np.nanmedian(np.array([r.d_a_at(grid) for r in top]), axis=0)
            if top
            else np.full(len(grid), np.nan)
        )
    return {
        "rollouts_to_success": [r.rollouts_to_success for r in results],
        "best_d_a_per_agent": [
            None if not np.isfinite(r.best_d_a) else round(r.best_d_a, 4) for r in results
        ],
        "success_curve": [
            [int(x), float(f)] for x, f in zip(grid, success_fraction(results, grid), strict=True)
        ],
        "top_quartile_d_a": [
            [int(x), None if not np.isfinite(v) else round(float(v), 4)]
            for x, v in zip(grid, top_d_a, strict=True)
        ],
        "wall_s": [round(r.wall_s, 1) for r in results],
    }


def outcome_line(strategy: str, table: dict) -> str:
    """One line of a strategy's :func:`~learning.results.success_table`, for a terminal."""
    best = "-" if table["best_d_a"] is None else f"{table['best_d_a']:.3f}"
    return (
        f"{strategy:>8}: {table['successful']}/{table['agents']} agents consistently successful, "
        f"median rollouts to success {_fmt(table['median'])}, best d_a {best}"
    )


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f}"


def _markdown(
    cfg: dict[str, Any],
    results: dict[str, list[AgentResult]],
    tables: dict[str, dict],
    running: dict[str, int],
) -> str:
    ev, tr = cfg["eval"], cfg["train"]
    lines = [
        f"# fvrs report: {cfg.get('task')} with {cfg.get('algo', 'ddpg').upper()}",
        "",
        f"Plan `{cfg.get('plan')}`; {cfg['agents']} agents per strategy, at most {tr['rollouts']} rollouts each, "
        f"seed {cfg['seed']}. Every {ev['every']} rollouts each agent is tested on {ev['episodes']} episodes of up to "
        f"{ev['max_steps']} steps; it is consistently successful once the mean final object-goal distance "
        f"d_a < {ev['success_distance']} (its training halts then).",
        "",
        "## Rollouts to consistent success",
        "",
        "Quartiles count agents that never succeeded as never (-).",
        "",
        "| strategy | agents | successful | fraction | 25 % | median | 75 % | best d_a | still running |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s, t in tables.items():
        best = "-" if t["best_d_a"] is None or not np.isfinite(t["best_d_a"]) else f"{t['best_d_a']:.3f}"
        lines.append(
            f"| {s} | {t['agents']} | {t['successful']} | {t['fraction_successful']:.2f} | {_fmt(t['q25'])} | "
            f"{_fmt(t['median'])} | {_fmt(t['q75'])} | {best} | {running.get(s, 0)} |"
        )
    lines += [
        "",
        "## Consistently successful agents against training rollouts (paper Fig. 2c)",
        "",
        f"![success fraction]({SUCCESS_PNG})",
        "",
        "## Top quartile's d_a against training rollouts (paper Fig. 2d)",
        "",
        "Agents ranked by rollouts to success, then by best d_a; a halted agent keeps its last d_a.",
        "",
        f"![top quartile]({TOP_QUARTILE_PNG})",
        "",
    ]
    return "\n".join(lines)
