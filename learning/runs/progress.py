"""Progress of a run, read from its files: agents done, consistently successful, rollouts and best d_a.

Only files are read (``config.json``, each agent's ``done.json`` or ``status.json``),
so progress can be polled from any process while the agents train elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from learning.runs import rundir
from learning.runs.experiment_config import ExperimentConfig, read_run_config


@dataclass
class StrategyProgress:
    """Live state of one strategy's agents."""

    agents: int
    budget: int = 0  # the run's rollout budget per agent (config.json's train.rollouts)
    done: int = 0
    successful: int = 0
    rollouts: int = 0  # summed over the agents
    best_d_a: float | None = None
    left: int = 0  # rollouts the unfinished agents may still train (at most: success halts sooner)

    @property
    def total_rollouts(self) -> int:
        """The most rollouts the strategy's agents can train: agents x budget (success halts sooner)."""
        return self.agents * self.budget


def needs_more_training(done: dict[str, Any], cfg: ExperimentConfig) -> bool:
    """Whether a finished agent (its ``done.json``) has rollouts left in ``cfg``'s budget: not halted by
    success and stopped at a smaller budget than ``cfg.train.rollouts`` (the run was extended)."""
    halted = done.get("rollouts_to_success") is not None and cfg.eval.halt_on_success
    return not halted and int(done.get("rollouts", 0)) < cfg.train.rollouts


def read_progress(run_dir: str | Path) -> dict[str, StrategyProgress]:
    """Agents done, consistently successful, rollouts so far and best d_a per strategy (from the files)."""
    run = Path(run_dir)
    cfg = read_run_config(run)
    out = {}
    for s in cfg.strategies:
        p = StrategyProgress(agents=cfg.agents, budget=cfg.train.rollouts)
        for i in range(p.agents):
            adir = rundir.agent_dir(run, s, i)
            rollouts, best = 0, None
            try:
                if (adir / rundir.DONE).exists():
                    d = rundir.read_done(adir)
                    rollouts = int(d.get("rollouts", 0))
                    best = min((h["d_a"] for h in d.get("history", [])), default=None)
                    if needs_more_training(d, cfg):  # finished at a smaller budget; the run was extended
                        p.left += p.budget - rollouts
                    else:
                        p.done += 1
                        p.successful += d.get("rollouts_to_success") is not None
                elif (adir / rundir.STATUS).exists():
                    st = rundir.read_json(adir / rundir.STATUS)
                    rollouts = int(st.get("rollouts", 0))
                    best = st.get("best_d_a")
                    if best is not None and not rundir.is_number(best):
                        raise ValueError(f"status.json: best_d_a {best!r} is not a number")
                    p.left += max(0, p.budget - rollouts)
                else:
                    p.left += p.budget
            except (
                OSError,
                ValueError,
            ):  # a file being replaced right now (the next poll reads it), or garbage
                rollouts, best = 0, None
                p.left += p.budget
            p.rollouts += rollouts
            if best is not None and (p.best_d_a is None or best < p.best_d_a):
                p.best_d_a = best
        out[s] = p
    return out
