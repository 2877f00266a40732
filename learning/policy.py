"""A trained agent's deterministic policy, loaded from its checkpoint in a run directory (for videos).

The policy maps the task env's own observation to an action for every strategy: a ``her``
agent's, which acts on ``[observation | goal]``, gets the scene's goal appended.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from learning import rundir
from learning.algorithms import build_algorithm
from learning.experiment_config import read_run_config
from learning.strategies import parse_strategy
from sim.errors import ConfigError


def load_policy(run_dir: str | Path, strategy: str, index: int) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic policy of agent ``index`` of ``strategy`` from its last checkpoint in ``run_dir``."""
    import sim
    from learning import checkpoint
    from learning.her import make_goal_env, task_policy
    from planning.plan import Plan

    run = Path(run_dir)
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
    state = checkpoint.load(ckpt, "cpu", agent=f"agent {strategy} #{index}")
    algo.load_state_dict(state["algo"])
    return algo.act if strat.shaped else task_policy(algo.act, scene.goal_position)
