"""Agents' results: loading them from a run directory, ranking, the top quartile and the curves of Fig. 2c/d.

Ranking (paper Sec. 5.2): agents are ranked by how quickly they became
consistently successful (fewer rollouts first), and agents that never did by how
close they got (smallest best d_a first, then smallest final d_a).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from learning.runs import rundir
from learning.runs.evaluation import EvalRecord
from learning.runs.experiment_config import stored_run_config


@dataclass
class AgentResult:
    """One finished (or, for the report, running) agent of one strategy."""

    strategy: str
    index: int
    history: list[EvalRecord] = field(default_factory=list)
    rollouts: int = 0
    transitions: int = 0
    rollouts_to_success: int | None = None
    transitions_to_success: int | None = None
    finished: bool = True
    wall_s: float = 0.0

    @property
    def successful(self) -> bool:
        return self.rollouts_to_success is not None

    @property
    def best_d_a(self) -> float:
        return min((h.d_a for h in self.history), default=math.inf)

    @property
    def final_d_a(self) -> float:
        return self.history[-1].d_a if self.history else math.inf

    def d_a_at(self, rollouts: np.ndarray) -> np.ndarray:
        """d_a of the latest test at or before each rollout count (NaN before the first test).

        A halted (consistently successful) agent keeps its last d_a: it is done.
        """
        if not self.history:
            return np.full(len(rollouts), np.nan)
        xs = np.array([h.rollouts for h in self.history])
        ys = np.array([h.d_a for h in self.history])
        pos = np.searchsorted(xs, rollouts, side="right") - 1
        out = np.where(pos >= 0, ys[np.clip(pos, 0, None)], np.nan)
        return out

    @classmethod
    def from_dict(cls, strategy: str, index: int, d: dict[str, Any], finished: bool = True) -> AgentResult:
        return cls(
            strategy=strategy,
            index=index,
            history=[EvalRecord.from_dict(h) for h in d.get("history", [])],
            rollouts=int(d.get("rollouts", 0)),
            transitions=int(d.get("transitions", 0)),
            rollouts_to_success=d.get("rollouts_to_success"),
            transitions_to_success=d.get("transitions_to_success"),
            finished=finished,
            wall_s=float(d.get("wall_s", 0.0)),
        )


def rank_key(r: AgentResult) -> tuple[float, float, float]:
    """Sort key: successful agents by rollouts-to-success, then the others by best and final d_a."""
    if r.rollouts_to_success is not None:
        return (0.0, float(r.rollouts_to_success), r.best_d_a)
    return (1.0, r.best_d_a, r.final_d_a)


def rank_agents(results: list[AgentResult]) -> list[AgentResult]:
    """The agents best first (paper Sec. 5.2)."""
    return sorted(results, key=lambda r: (*rank_key(r), r.index))


def top_quartile(results: list[AgentResult]) -> list[AgentResult]:
    """The best-ranked quarter of the agents (at least one; ceil(A/4))."""
    if not results:
        return []
    return rank_agents(results)[: max(1, math.ceil(len(results) / 4))]


def success_fraction(results: list[AgentResult], rollouts: np.ndarray) -> np.ndarray:
    """Fraction of agents consistently successful after each rollout count (paper Fig. 2c)."""
    if not results:
        return np.zeros(len(rollouts))
    hit = np.array(
        [r.rollouts_to_success if r.rollouts_to_success is not None else np.inf for r in results], dtype=float
    )
    return (hit[None, :] <= np.asarray(rollouts, dtype=float)[:, None]).mean(axis=1)


def top_quartile_d_a(
    results: list[AgentResult], grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The top quartile's median, minimum and maximum d_a at each rollout count (paper Fig. 2d);
    NaN where no agent of it had been tested yet, or for no agents."""
    top = top_quartile(results)
    if not top:
        nan = np.full(len(grid), np.nan)
        return nan, nan.copy(), nan.copy()
    curves = np.array([r.d_a_at(grid) for r in top])
    with np.errstate(all="ignore"):
        return np.nanmedian(curves, axis=0), np.nanmin(curves, axis=0), np.nanmax(curves, axis=0)


def rollout_grid(results: list[AgentResult]) -> np.ndarray:
    """All rollout counts at which any agent was tested, sorted."""
    xs = sorted({h.rollouts for r in results for h in r.history})
    return np.array(xs if xs else [0], dtype=int)


def success_table(results: list[AgentResult]) -> dict[str, Any]:
    """Rollouts-to-success statistics of one strategy: counts, fraction, median and quartiles.

    Quartiles count agents that never succeeded as infinitely slow: ``q25`` and ``q75`` are the
    rollouts by which a quarter and three quarters of the agents had succeeded (``None`` where fewer
    did). The median is the middle agent's, for an even count the lower of the two middle agents', and
    ``None`` unless more than half succeeded: with exactly half, the upper middle agent never did, so
    the median lies between a success and never and is undefined.
    """
    n = len(results)
    hits = np.array(
        [r.rollouts_to_success if r.rollouts_to_success is not None else np.inf for r in results], dtype=float
    )
    ok = int(np.isfinite(hits).sum())

    def q(p: float) -> float | None:
        if n == 0:
            return None
        v = float(np.quantile(hits, p, method="inverted_cdf"))
        return None if math.isinf(v) else v

    return {
        "agents": n,
        "successful": ok,
        "fraction_successful": ok / n if n else 0.0,
        "q25": q(0.25),
        "median": q(0.5) if 2 * ok > n else None,
        "q75": q(0.75),
        "best_d_a": min((r.best_d_a for r in results), default=None),
    }


def load_results(run_dir: str | Path, include_running: bool = False) -> dict[str, list[AgentResult]]:
    """Every agent's result of a run, grouped by strategy in the order of the run's config.

    Finished agents are read from ``done.json``; with ``include_running`` also the
    agents still running (or killed), from their metrics so far.
    """
    run_dir = Path(run_dir)
    cfg = stored_run_config(run_dir)
    out: dict[str, list[AgentResult]] = {}
    for strategy in cfg.strategies:
        lst = []
        for i in range(cfg.agents):
            adir = rundir.agent_dir(run_dir, strategy, i)
            if (adir / rundir.DONE).exists():
                identity = rundir.agent_identity(strategy, i, cfg.seed)
                done = rundir.read_done(adir, identity, who=f"agent {strategy} #{i}")
                lst.append(AgentResult.from_dict(strategy, i, done))
            elif include_running and (adir / rundir.METRICS).exists():
                lines = rundir.read_jsonl(adir / rundir.METRICS)
                evals = [x for x in lines if x.get("type") == "eval" and not rundir.evaluation_problem(x)]
                lines = [x for x in lines if rundir.is_count(x.get("rollouts"))]
                limit = cfg.eval.success_distance
                first = next((e for e in evals if e["d_a"] < limit), None)
                d = {
                    "history": evals,
                    "rollouts": max((x.get("rollouts", 0) for x in lines), default=0),
                    "rollouts_to_success": first["rollouts"] if first else None,
                }
                lst.append(AgentResult.from_dict(strategy, i, d, finished=False))
        out[strategy] = lst
    return out
