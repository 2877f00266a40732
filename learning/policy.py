"""A trained agent's deterministic policy, loaded from its checkpoint in a run directory (for videos)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from learning import rundir
from learning.algorithms import build_algorithm
from learning.experiment_config import read_run_config
from sim.errors import ConfigError


def load_policy(run_dir: str | Path, strategy: str, index: int) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic policy of agent ``index`` of ``strategy`` from its last checkpoint in ``run_dir``."""
    import sim
    from learning import checkpoint
    from planning.plan import Plan

    run = Path(run_dir)
    cfg = read_run_config(run)
    ckpt = rundir.agent_dir(run, strategy, index) / rundir.CHECKPOINT
    if not ckpt.is_file():
        raise ConfigError(f"{ckpt}: no checkpoint of agent {strategy}/{index} in this run")
    env = sim.make_env(Plan.load(run / rundir.PLAN).scene)
    # CPU here whatever device trained it: a video needs no GPU.
    algo = build_algorithm(dataclasses.replace(cfg, device="cpu"), env, rng=np.random.default_rng(0))
    env.close()
    state = checkpoint.load(ckpt, "cpu", agent=f"agent {strategy} #{index}")
    algo.load_state_dict(state["algo"])
    return algo.act
