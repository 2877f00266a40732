"""The report of a plan bank run: held-out success of universal agents against transitions, and baselines.

A plan bank run (``fvrs train --plans``) trains agents that each act on every configuration of
the task family: ``l2e`` agents see the episode's plan, ``her`` agents its goal. Every test runs
one noisy episode of each configuration of the run's held-out bank (``test_plans.npz``, drawn with
another seed) to its end, so the report reads, per agent and per strategy:

- **held-out success** at the end of the episode (the object in the goal region at its last step:
  the paper's success criterion, per configuration) and **at any time** (it was in the region at
  some step), against the agent's training transitions;
- the **baselines** measured on the same held-out bank, where the run directory holds them
  (:data:`learning.runs.baselines.BASELINES_JSON`, :mod:`learning.runs.baselines`): the plans executed without learning, closed and open loop
  (:mod:`planning.execution`), the paper's example configuration run by each trained agent, and
  per-plan FV-RS agents trained on a few held-out configurations (their run directories under
  :data:`learning.runs.baselines.PER_PLAN_DIR`): what one new task costs without a universal policy.

Files: ``heldout_success.png`` (two panels: at the end, at any time; a strategy's median agent as a
line, its agents' range shaded, the baselines as horizontal lines), ``summary.json`` and
``report.md``, written atomically into the run directory (or ``out_dir``).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from learning.reports.report import (
    REPORT_MD,
    SUMMARY_JSON,
    _invocation_lines,
    _learner_lines,
    _save,
    _style,
)
from learning.reports.results import AgentResult, load_results, success_table
from learning.runs import rundir
from learning.runs.baselines import PER_PLAN_DIR, read_baselines
from learning.runs.experiment_config import ExperimentConfig, stored_run_config
from learning.runs.provenance import read_invocations, wall_time_s
from planning.execution import MODE_DESCRIPTIONS, MODE_LABELS, in_mode_order

logger = logging.getLogger(__name__)

HELDOUT_PNG = "heldout_success.png"
RATES = (("success_rate", "at the episode's end"), ("success_any_rate", "at any time"))


def strategy_curves(results: list[AgentResult]) -> dict[str, Any]:
    """A strategy's held-out success at each test: the agents' mean transitions, and the median, minimum and
    maximum over agents of both rates (tests at the same rollout counts line up; a test only some agents
    reached counts those)."""
    by_rollouts: dict[int, list[Any]] = {}
    for r in results:
        for h in r.history:
            by_rollouts.setdefault(h.rollouts, []).append(h)
    out: dict[str, Any] = {"rollouts": [], "transitions": [], "agents_tested": []}
    for key, _ in RATES:
        out.update({f"{key}_median": [], f"{key}_min": [], f"{key}_max": []})
    for x in sorted(by_rollouts):
        hs = by_rollouts[x]
        out["rollouts"].append(x)
        out["transitions"].append(round(float(np.mean([h.transitions for h in hs]))))
        out["agents_tested"].append(len(hs))
        for key, _ in RATES:
            v = np.array([_rate(h, key) for h in hs])
            out[f"{key}_median"].append(float(np.median(v)))
            out[f"{key}_min"].append(float(v.min()))
            out[f"{key}_max"].append(float(v.max()))
    return out


def _rate(h: Any, key: str) -> float:
    v = getattr(h, key)
    return float(h.success_rate if v is None else v)


def agent_row(r: AgentResult) -> dict[str, Any]:
    """One agent's held-out figures: its last test's rates, its best, and its transitions."""
    last = r.history[-1] if r.history else None
    best = max(r.history, key=lambda h: (h.success_rate, -h.rollouts)) if r.history else None
    return {
        "index": r.index,
        "finished": r.finished,
        "rollouts": r.rollouts,
        "transitions": last.transitions if last else 0,
        "final_success": last.success_rate if last else None,
        "final_success_any": _rate(last, "success_any_rate") if last else None,
        "best_success": best.success_rate if best else None,
        "best_at_transitions": best.transitions if best else None,
        "final_mean_distance": last.d_a if last else None,
        "wall_s": r.wall_s,
    }


def universal_summary(run_dir: str | Path, include_running: bool = True) -> dict[str, Any]:
    """``summary.json`` of plan bank run ``run_dir``: per strategy its curves, agents and last tests, the
    baselines and the per-plan runs found in it."""
    run = Path(run_dir)
    results = load_results(run, include_running=include_running)
    return _summarise(run, stored_run_config(run), results, read_invocations(run))


def _summarise(
    run: Path, cfg: ExperimentConfig, results: dict[str, list[AgentResult]], invocations: list
) -> dict[str, Any]:
    strategies = {}
    for s, lst in results.items():
        rows = [agent_row(r) for r in lst]
        strategies[s] = {"curves": strategy_curves(lst), "agents": rows, **_final(rows)}
    summary: dict[str, Any] = {
        "run_dir": str(run),
        "kind": "plan bank",
        "task": cfg.task,
        "train_configurations": _bank_size(run / rundir.PLANS),
        "test_configurations": _bank_size(run / rundir.TEST_PLANS),
        "rollout_budget": cfg.train.rollouts,
        "strategies": strategies,
        "baselines": read_baselines(run),
        "per_plan": per_plan_runs(run),
    }
    if invocations:
        summary["wall_s"] = round(wall_time_s(invocations), 1)
    return summary


def write_universal_report(
    run_dir: str | Path, out_dir: str | Path | None = None, include_running: bool = True
) -> dict[str, Path]:
    """Write ``heldout_success.png``, ``summary.json`` and ``report.md`` of plan bank run ``run_dir``."""
    run = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run
    cfg = stored_run_config(run)
    results = load_results(run, include_running=include_running)
    invocations = read_invocations(run)
    summary = _summarise(run, cfg, results, invocations)
    paths: dict[str, Path] = {}
    _save(heldout_figure(summary["strategies"], summary["baselines"], cfg), out / HELDOUT_PNG)
    paths["heldout_success"] = out / HELDOUT_PNG
    rundir.atomic_write_json(out / SUMMARY_JSON, summary)
    paths["summary"] = out / SUMMARY_JSON
    md = _markdown(cfg, summary, results, invocations)
    rundir.atomic_write(out / REPORT_MD, md.encode())
    paths["report"] = out / REPORT_MD
    return paths


def _final(rows: list[dict[str, Any]]) -> dict[str, Any]:
    r"""The strategy's median, minimum and maximum agent at its last test (each agent's own last), from its
    agents' :func:`agent_row`\ s."""
    rows = [row for row in rows if row["final_success"] is not None]  # agents tested at least once
    out: dict[str, Any] = {"agents_tested": len(rows)}
    for key in ("final_success", "final_success_any", "best_success"):
        v = [row[key] for row in rows]
        out[key] = {"median": float(np.median(v)), "min": float(min(v)), "max": float(max(v))} if v else None
    out["transitions"] = int(np.median([row["transitions"] for row in rows])) if rows else 0
    return out


def _bank_size(path: Path) -> int | None:
    from planning.bank import PlanBank

    try:
        return len(PlanBank.load(path).plans)
    except Exception as e:  # a report of a damaged run still draws what it can
        logger.warning("%s: not read (%s)", path, e)
        return None


def per_plan_runs(run: Path) -> list[dict[str, Any]]:
    """The per-plan runs under :data:`PER_PLAN_DIR`: each held-out configuration's index, agents, how many
    became consistently successful and their median rollouts and transitions to success."""
    root = run / PER_PLAN_DIR
    if not root.is_dir():
        return []
    found = []
    for sub in sorted(p for p in root.iterdir() if (p / rundir.CONFIG).is_file()):
        try:
            results = load_results(sub, include_running=True)
        except Exception as e:  # one unreadable per-plan run leaves the others
            logger.warning("%s: not read (%s)", sub, e)
            continue
        for s, lst in results.items():
            table = success_table(lst)
            hits = sorted(r.transitions_to_success for r in lst if r.transitions_to_success is not None)
            found.append(
                {
                    "run": sub.name,
                    "strategy": s,
                    "agents": table["agents"],
                    "successful": table["successful"],
                    "median_rollouts_to_success": table["median"],
                    "transitions_to_success": hits,
                    "best_d_a": table["best_d_a"],
                    "transitions": [r.transitions for r in lst],
                }
            )
    return found


# The plan-execution baselines' lines (colour, line style) in the held-out figure, one per executor mode.
_EXECUTION_STYLES = {
    "closed": ("0.35", ":"),
    "open": ("0.35", "--"),
    "lift": ("0.35", "-."),
    "replan": ("0.1", "-"),
}


def heldout_figure(strategies: dict[str, Any], baselines: dict[str, Any], cfg: ExperimentConfig) -> Any:
    """Held-out success against transitions, at the end (left) and at any time (right): each strategy's median
    agent, its agents' range shaded; the plan-execution baselines as horizontal lines."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    execution = baselines.get("plan_execution", {})
    for ax, (key, title) in zip(axes, RATES, strict=True):
        for k, (s, data) in enumerate(strategies.items()):
            c = data["curves"]
            if not c["transitions"]:
                continue
            x = np.array(c["transitions"]) / 1e3
            style = _style(k, len(x))
            (line,) = ax.plot(x, c[f"{key}_median"], **style, label=f"{s} (A={len(data['agents'])})")
            ax.fill_between(x, c[f"{key}_min"], c[f"{key}_max"], color=line.get_color(), alpha=0.12, lw=0)
        for mode, outcome in in_mode_order(execution):
            color, ls = _EXECUTION_STYLES.get(mode, ("0.35", ":"))
            ax.axhline(outcome[key], color=color, ls=ls, lw=1.2, label=f"plan executed, {MODE_LABELS[mode]}")
        ax.set_title(f"held-out success {title}")
        ax.set_xlabel("training transitions per agent (thousands)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"fraction of the {cfg.eval.episodes} held-out configurations")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4) or 1, fontsize=8)
    return fig


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.0f} %"


def _range(d: dict[str, float] | None) -> str:
    return "-" if not d else f"{_pct(d['median'])} ({_pct(d['min'])} to {_pct(d['max'])})"


def _markdown(
    cfg: ExperimentConfig, summary: dict[str, Any], results: dict[str, list[AgentResult]], invocations: list
) -> str:
    ev, tr = cfg.eval, cfg.train
    n_test = summary["test_configurations"]
    lines = [
        f"# fvrs report: universal agents on the {cfg.task} task family",
        "",
        "## Protocol",
        "",
        f"Training bank: {summary['train_configurations']} planned configurations (`{rundir.PLANS}`); held-out "
        f"bank: {n_test} configurations drawn with another seed (`{rundir.TEST_PLANS}`), never trained on. "
        f"{cfg.agents} agent{'s' if cfg.agents != 1 else ''} per strategy, at most {tr.rollouts} training rollouts each (lengths uniform on "
        f"{tr.min_rollout_steps}..{tr.max_rollout_steps} steps), a random training configuration each rollout, "
        f"experiment seed {cfg.seed}. Every {ev.every} rollouts each agent runs one noisy episode of "
        f"{ev.max_steps} steps of every held-out configuration with its deterministic policy: a success at the "
        f"end leaves the object within {ev.success_distance} of the goal at the last step (the paper's "
        "criterion), a success at any time had it there at some step.",
        "",
        "Strategies: `l2e` acts on the state and the episode's plan (16 points) and learns from FV-RS of that "
        "plan, with plan replay (`replay=uniform` or `reward`, each transition also stored under other plans "
        "of the bank) or without (`replay=none`); `her` acts on the state and the goal and learns from the "
        "sparse reward with Hindsight Experience Replay.",
        "",
    ]
    lines += _learner_lines(cfg, cfg.algo)
    lines += [
        "## Held-out success",
        "",
        "Each agent's last test; median agent (fewest to most successful).",
        "",
        "| strategy | agents | transitions per agent | at the end | at any time | best test, at the end |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for s, d in summary["strategies"].items():
        lines.append(
            f"| {s} | {len(d['agents'])} | {d['transitions']:,} | {_range(d['final_success'])} | "
            f"{_range(d['final_success_any'])} | {_range(d['best_success'])} |"
        )
    execution = summary["baselines"].get("plan_execution", {})
    for mode, o in in_mode_order(execution):
        lines.append(
            f"| plan executed, {MODE_LABELS[mode]} (no learning) | - | 0 | {_pct(o['success_rate'])} | "
            f"{_pct(o['success_any_rate'])} | - |"
        )
    lines += ["", f"![held-out success]({HELDOUT_PNG})", ""]
    lines += _baseline_lines(summary, cfg)
    lines += _universal_agent_lines(summary)
    lines += _invocation_lines(invocations, results)
    return "\n".join(lines)


def _baseline_lines(summary: dict[str, Any], cfg: ExperimentConfig) -> list[str]:
    lines: list[str] = []
    execution = summary["baselines"].get("plan_execution")
    if execution:
        modes = [f"- {MODE_LABELS[mode]}: {MODE_DESCRIPTIONS[mode]}" for mode, _ in in_mode_order(execution)]
        lines += [
            "## The plans executed without learning",
            "",
            "Each held-out configuration's plan run in the same noisy scene by a controller:",
            "",
            *modes,
            "",
        ]
    paper = summary["baselines"].get("paper_example")
    if paper:
        d = cfg.eval.success_distance
        solved = sum(a["d_a"] < d for a in paper["agents"])
        lines += [
            "## The paper's example, never trained on",
            "",
            f"The {paper['example']} configuration's plan, run by each trained agent in {paper['episodes']} noisy "
            f"test episodes (the per-plan runs' protocol): {solved} of {len(paper['agents'])} agents reach "
            f"d_a < {d} (mean final distance over the episodes).",
            "",
            "| strategy | agent | d_a | success at the end | at any time |",
            "|---|---:|---:|---:|---:|",
            *(
                f"| {a['strategy']} | {a['index']} | {a['d_a']:.3f} | {_pct(a['success_rate'])} | "
                f"{_pct(a['success_any_rate'])} |"
                for a in paper["agents"]
            ),
            "",
        ]
    per_plan = summary["per_plan"]
    if per_plan:
        lines += [
            "## What a new task costs without a universal policy",
            "",
            "Per-plan agents (fvrs's default per-plan learner) trained from scratch on single held-out "
            "configurations; a universal agent runs them with no further training.",
            "",
            "| held-out run | strategy | agents | consistently successful | transitions to success | best d_a |",
            "|---|---|---:|---:|---|---:|",
        ]
        for p in per_plan:
            hits = ", ".join(f"{t:,}" for t in p["transitions_to_success"]) or "-"
            best = (
                "-" if p["best_d_a"] is None or not math.isfinite(p["best_d_a"]) else f"{p['best_d_a']:.3f}"
            )
            lines.append(
                f"| {p['run']} | {p['strategy']} | {p['agents']} | {p['successful']} | {hits} | {best} |"
            )
        lines.append("")
    return lines


def _universal_agent_lines(summary: dict[str, Any]) -> list[str]:
    lines = [
        "## Agents",
        "",
        "| strategy | agent | rollouts | transitions | at the end | at any time | best, at the end (at transitions) | "
        "wall time (s) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s, d in summary["strategies"].items():
        for a in d["agents"]:
            best_at = "" if a["best_at_transitions"] is None else f" ({a['best_at_transitions']:,})"
            lines.append(
                f"| {s} | {a['index']} | {a['rollouts']}{'' if a['finished'] else ' (running)'} | "
                f"{a['transitions']:,} | {_pct(a['final_success'])} | {_pct(a['final_success_any'])} | "
                f"{_pct(a['best_success'])}{best_at} | {a['wall_s']:.0f} |"
            )
    return [*lines, ""]


def reading_lines(summary: dict[str, Any]) -> list[str]:
    """What a plan bank run's outcome shows, in a few lines for the end of ``fvrs train``."""
    lines = []
    for s, d in summary["strategies"].items():
        if d["final_success"] is None:
            continue
        lines.append(
            f"{s}: the median agent succeeds on {_pct(d['final_success']['median'])} of the held-out "
            f"configurations at the episode's end ({_pct(d['final_success_any']['median'])} at any time) after "
            f"{d['transitions']:,} transitions."
        )
    for mode, o in in_mode_order(summary["baselines"].get("plan_execution", {})):
        lines.append(f"The plans executed {MODE_LABELS[mode]}, without learning: {_pct(o['success_rate'])}.")
    lines.append(f"{HELDOUT_PNG} draws held-out success against transitions per strategy.")
    return lines
