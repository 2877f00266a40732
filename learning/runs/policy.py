"""A trained agent, or its deterministic policy, loaded from its checkpoint in a run directory (for videos).

Nothing in the run directory runs: the checkpoint is read by :func:`learning.runs.checkpoint.load`
(``torch.load(weights_only=True)``: tensors and plain values, anything else refused), the plan by
:meth:`planning.plan.Plan.load` (``allow_pickle=False``), the config as JSON; a checkpoint that
does not fit the agent the config builds is a one-line :class:`~learning.runs.checkpoint.CheckpointError`.

The policy maps the task env's own observation to an action for every strategy: a ``her``
agent's, which acts on ``[observation | goal]``, gets the scene's goal appended.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from learning.agents.algorithms import build_algorithm
from learning.runs import rundir
from learning.runs.experiment_config import read_run_config
from learning.runs.strategies import parse_strategy
from sim.errors import ConfigError, FvrsError


def load_agent(run_dir: str | Path, strategy: str, index: int) -> Any:
    """Agent ``index`` of ``strategy`` (its algorithm: DDPG, heads, HER or PPO) restored on the CPU from
    its last checkpoint in ``run_dir``."""
    return _restore(Path(run_dir), strategy, index)[0]


def load_policy(run_dir: str | Path, strategy: str, index: int) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic policy of agent ``index`` of ``strategy`` from its last checkpoint in ``run_dir``."""
    from learning.agents.her import task_policy

    algo, shaped, goal = _restore(Path(run_dir), strategy, index)
    return algo.act if shaped else task_policy(algo.act, goal)


def _restore(run: Path, strategy: str, index: int) -> tuple[Any, bool, tuple[float, float, float]]:
    """The restored agent, whether its strategy is shaped (else it acts on [state | goal]) and the goal."""
    import sim
    from learning.runs import checkpoint
    from learning.runs.agent_task import make_goal_env
    from planning.plan import Plan

    cfg = read_run_config(run)
    ckpt = rundir.agent_dir(run, strategy, index) / rundir.CHECKPOINT
    if not ckpt.is_file():
        raise ConfigError(f"{ckpt}: no checkpoint of agent {strategy}/{index} in this run")
    strat = parse_strategy(strategy, cfg.shaping)
    scene = Plan.load(run / rundir.PLAN).scene
    env = sim.make_env(scene) if strat.shaped else make_goal_env(scene)
    # CPU here whatever device trained it: a video needs no GPU.
    algo = build_algorithm(
        dataclasses.replace(cfg, device="cpu"), env, rng=np.random.default_rng(0), strategy=strat
    )
    env.close()
    who = f"agent {strategy} #{index}"
    # weights_only=True: tensors and plain values; a checkpoint that needs unpickling is refused.
    state = checkpoint.load(ckpt, "cpu", agent=who)
    try:
        algo.load_state_dict(state["algo"])
    except FvrsError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, RuntimeError, AttributeError) as e:
        # e.g. networks of other sizes than the run's config.json builds (torch's message takes several lines)
        detail = " ".join(str(e).split())
        detail = detail if len(detail) <= 300 else detail[:297] + "..."
        raise checkpoint.CheckpointError(
            f"{who}: {ckpt} does not fit the {cfg.algo} agent that the run's {rundir.CONFIG} builds "
            f"({type(e).__name__}: {detail})"
        ) from None
    return algo, strat.shaped, scene.goal_position
