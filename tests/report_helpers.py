"""A finished run directory written without training: config.json, plan.npz and each agent's done.json,
for the report's tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from learning_helpers import short_push_plan

from learning.runs import rundir
from learning.runs.evaluation import EvalConfig
from learning.runs.experiment_config import ExperimentConfig
from learning.runs.training import TrainConfig


def finished_run(
    run: Path, successes: dict[str, list[int | None]], rollouts: int = 100, every: int = 20, **config: Any
) -> Path:
    """A run whose agent i of strategy s became consistently successful after ``successes[s][i]`` rollouts
    (``None``: never, trained to the ``rollouts`` budget); ``config``: more ExperimentConfig fields."""
    run.mkdir(parents=True)
    short_push_plan().save(run / rundir.PLAN)
    agents = {len(v) for v in successes.values()}
    assert len(agents) == 1, "every strategy needs the same number of agents"
    cfg = ExperimentConfig(
        plan=rundir.PLAN,
        task="push",
        example="custom",
        strategies=tuple(successes),
        agents=agents.pop(),
        out=".",
        train=TrainConfig(rollouts=rollouts, tensorboard=False),
        eval=EvalConfig(every=every, episodes=2, max_steps=30),
        **config,
    ).with_task_defaults()
    rundir.atomic_write_json(run / rundir.CONFIG, cfg.to_dict())
    for strategy, hits in successes.items():
        for i, hit in enumerate(hits):
            end = rollouts if hit is None else hit
            history = [
                {
                    "rollouts": r,
                    "transitions": 10 * r,
                    "d_a": 0.05 if hit is not None and r >= hit else 1.0 - r / 1000,
                }
                for r in range(0, end + 1, every)
            ]
            adir = rundir.agent_dir(run, strategy, i)
            adir.mkdir(parents=True)
            done = {
                "agent": rundir.agent_identity(strategy, i, cfg.seed),
                "rollouts": end,
                "transitions": 10 * end,
                "history": history,
                "rollouts_to_success": hit,
                "transitions_to_success": None if hit is None else 10 * hit,
                "wall_s": 1.0,
            }
            rundir.atomic_write_json(adir / rundir.DONE, done)
    return run
