"""The report of a comparison with peers (``fvrs bench peers``): one table, the figures, summary.json.

Every method (fvrs's strategies and the SB3 peers) is a list of
:class:`~learning.reports.results.AgentResult`, ranked, tabulated and drawn by the same functions as
an fvrs run's report (:mod:`learning.reports.results`, :mod:`learning.reports.report`):

- ``report.md``: task and protocol, each method's settings, the table (agents, rollout budget,
  consistently successful, rollouts to success 25 % / median / 75 %, best d_a, transitions and
  wall time per agent), the figures and every agent's numbers;
- ``top_quartile.png``: the top quartile's d_a against training rollouts per method (Fig. 2d);
- ``success_fraction.png``: the fraction consistently successful against rollouts (Fig. 2c);
- ``summary.json``: the same numbers for scripts.

Every file is written atomically (a temporary file renamed over the old one).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from learning.reports.report import QUARTILES_NOTE, strategy_curves, success_figure, top_quartile_figure
from learning.reports.results import AgentResult, rollout_grid, success_table
from learning.runs import rundir
from learning.runs.evaluation import default_success_distance

REPORT_MD = "report.md"
SUMMARY_JSON = "summary.json"
TOP_QUARTILE_PNG = "top_quartile.png"
SUCCESS_PNG = "success_fraction.png"


@dataclass
class MethodRecord:
    """One compared method: its agents' results, rollout budget and the settings it ran with."""

    agents: list[AgentResult]
    rollout_budget: int
    settings: dict[str, Any] = field(default_factory=dict)
    source: str = ""  # where its agents are (a run directory), for the reader


def method_row(record: MethodRecord) -> dict[str, Any]:
    """The table's numbers for one method: :func:`~learning.reports.results.success_table` plus the rollout
    budget and the median transitions and wall time per agent."""
    agents = record.agents
    return {
        **success_table(agents),
        "rollout_budget": record.rollout_budget,
        "median_transitions": float(np.median([r.transitions for r in agents])) if agents else None,
        "total_transitions": int(sum(r.transitions for r in agents)),
        "median_wall_s": round(float(np.median([r.wall_s for r in agents])), 1) if agents else None,
        "total_wall_s": round(sum(r.wall_s for r in agents), 1),
    }


def write_comparison(
    out_dir: str | Path, methods: dict[str, MethodRecord], about: dict[str, Any]
) -> dict[str, Path]:
    """Write ``report.md``, ``summary.json`` and the two PNGs of ``methods`` into ``out_dir``.

    ``about`` describes the comparison: ``task``, ``example``, ``scene`` (one line),
    ``protocol`` (``every``, ``episodes``, ``max_steps``, ``success_distance``,
    ``min_rollout_steps``, ``max_rollout_steps``, ``seed``), ``wall_s`` and ``command``, and optionally
    ``invocations`` (how the wall time was counted over the comparison's invocations, e.g.
    ``over 2 invocation(s)``; ``sessions`` is read where it is missing), ``peers_train_s``, ``machine``
    and ``versions``. Returns the written paths.
    """
    out = Path(out_dir)
    protocol = about["protocol"]
    if protocol.get("success_distance") is None:  # left to the task (EvalConfig's default): the task's
        protocol = {**protocol, "success_distance": default_success_distance(about["task"])}
        about = {**about, "protocol": protocol}
    results = {name: m.agents for name, m in methods.items()}
    grid = rollout_grid([r for lst in results.values() for r in lst])
    threshold = float(protocol["success_distance"])
    paths = {
        "top_quartile": _save_png(top_quartile_figure(results, grid, threshold), out / TOP_QUARTILE_PNG),
        "success_fraction": _save_png(success_figure(results, grid, threshold), out / SUCCESS_PNG),
    }
    rows = {name: method_row(m) for name, m in methods.items()}
    summary = {
        **about,
        "quartiles": QUARTILES_NOTE,
        "methods": {
            name: {
                **rows[name],
                **strategy_curves(m.agents, grid),
                "settings": m.settings,
                "source": m.source,
            }
            for name, m in methods.items()
        },
    }
    paths["summary"] = rundir.atomic_write_json(out / SUMMARY_JSON, summary)
    paths["report"] = rundir.atomic_write(out / REPORT_MD, _markdown(methods, rows, about).encode())
    return paths


def _save_png(fig: Any, path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)  # headless: no pyplot, no display
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    return rundir.atomic_write(path, buf.getvalue())


def table_lines(rows: dict[str, dict[str, Any]]) -> list[str]:
    """The comparison table in Markdown, one row per method."""
    lines = [
        "| method | agents | rollout budget | consistently successful | rollouts to success (25 % / median / 75 %) "
        "| best d_a | transitions per agent (median) | wall time per agent (median, s) |",
        "|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for name, t in rows.items():
        quartiles = " / ".join(_n(t[k]) for k in ("q25", "median", "q75"))
        lines.append(
            f"| {name} | {t['agents']} | {t['rollout_budget']} | {t['successful']} | {quartiles} | "
            f"{_d(t['best_d_a'])} | {_n(t['median_transitions'])} | {_n(t['median_wall_s'])} |"
        )
    return lines


def _markdown(
    methods: dict[str, MethodRecord], rows: dict[str, dict[str, Any]], about: dict[str, Any]
) -> str:
    p = about["protocol"]
    lines = [
        f"# fvrs bench peers: {about['task']} {about['example']}",
        "",
        f"`{about.get('command', '')}`: {about.get('wall_s', 0):.0f} s wall time"
        + (f" {counted}" if (counted := about.get("invocations") or about.get("sessions")) else "")
        + (
            f"; the SB3 agents' training time summed over workers: {about['peers_train_s']:.0f} s"
            if about.get("peers_train_s") is not None
            else ""
        )
        + ".",
        "",
        about.get("scene", ""),
        "",
        *_unfinished_lines(methods),
        "## Protocol (the same for every method)",
        "",
        f"Training rollouts of random length, uniform on {p['min_rollout_steps']}..{p['max_rollout_steps']} steps, "
        f"from the fixed start; every {p['every']} rollouts (and at the budget) each agent is tested on "
        f"{p['episodes']} episodes of up to {p['max_steps']} steps with noise on, by the same test code "
        f"(`learning.runs.evaluation.evaluate`); it is consistently successful once the mean final object-goal "
        f"distance d_a < {p['success_distance']:g}, and its training halts then. Seed {p['seed']}; agent i of "
        "every method draws its seeds from `numpy.random.SeedSequence(seed, spawn_key=(i,))`.",
        "",
        "## Rollouts to consistent success",
        "",
        "Agents that never became consistently successful count as never (-): the 25 % and 75 % values are - "
        "where fewer than a quarter or three quarters of the agents succeeded; the median (of an even number "
        "of agents, the lower middle one's) is - unless more than half succeeded, since otherwise a middle "
        "agent is one that never did.",
        "",
        *table_lines(rows),
        "",
        "## Top quartile's d_a against training rollouts",
        "",
        "Agents ranked by rollouts to success, then by best d_a; a halted agent keeps its last d_a.",
        "",
        f"![top quartile]({TOP_QUARTILE_PNG})",
        "",
        "## Consistently successful agents against training rollouts",
        "",
        f"![success fraction]({SUCCESS_PNG})",
        "",
        "## Methods",
        "",
    ]
    for name, m in methods.items():
        shown = ", ".join(f"{k} {_value(v)}" for k, v in m.settings.items())
        lines.append(f"- **{name}**: {shown}" + (f" ({m.source})" if m.source else "") + ".")
    lines += [
        "",
        "## Agents",
        "",
        "| method | agent | rollouts | rollouts to success | best d_a | final d_a | transitions | wall time (s) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, m in methods.items():
        for r in m.agents:
            lines.append(
                f"| {name} | {r.index} | {r.rollouts} | {_n(r.rollouts_to_success)} | {_d(r.best_d_a)} | "
                f"{_d(r.final_d_a)} | {r.transitions} | {r.wall_s:.0f} |"
            )
    machine = about.get("machine")
    if machine:
        lines += [
            "",
            "## Where",
            "",
            f"{machine.get('system')} {machine.get('arch')}, {machine.get('cpu')}, {machine.get('cores')} cores; "
            f"Python {machine.get('python')}; "
            + ", ".join(f"{k} {v}" for k, v in about.get("versions", {}).items()),
        ]
    return "\n".join(lines) + "\n"


def _unfinished_lines(methods: dict[str, MethodRecord]) -> list[str]:
    """A paragraph naming the agents that have not finished (still training, or stopped), if any."""
    unfinished = [
        f"{name} #{r.index} after {r.rollouts} rollouts"
        for name, m in methods.items()
        for r in m.agents
        if not r.finished
    ]
    if not unfinished:
        return []
    return [
        f"**Not finished**: {', '.join(unfinished)}. Their rows hold their tests so far (an SB3 agent's up to "
        "its last checkpoint); each may still become consistently successful within the rollout budget.",
        "",
    ]


def _n(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.0f}"


def _d(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.3f}"


def _value(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "x".join(map(str, v))
    return f"{v:g}" if isinstance(v, float) else str(v)
