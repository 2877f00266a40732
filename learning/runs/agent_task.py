"""The per-agent task: train (or continue) one agent of one strategy, everything read from the run directory.

The task's arguments are a few strings (the run directory, the strategy label, the
agent's index), so it runs in any process or on any node that sees the directory;
:mod:`learning.runs.executors` runs it (job kind ``agent``) on a process pool or Ray, as it
runs the SB3 peers' task (:func:`learning.runs.peers.run_peer_task`).

Seeds: agent i of every strategy gets the child i of ``SeedSequence(seed)``, so
strategies are compared on common random numbers (the same initial weights and
noise streams), and adding agents or strategies never changes existing agents.
"""

from __future__ import annotations

import logging
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from learning.agents.algorithms import build_algorithm
from learning.runs import rundir
from learning.runs.experiment_config import read_run_config
from learning.runs.progress import needs_more_training
from learning.runs.strategies import parse_strategy
from learning.runs.training import TrainingInterrupted

logger = logging.getLogger(__name__)

ERROR_FILE = "error.txt"  # in the agent's directory: the traceback of the error that made it fail


def make_goal_env(scene: Any, **kwargs: Any) -> Any:
    """The env HER's agents train and test in: ``scene``'s goal-conditioned env, flat
    (:class:`learning.agents.her.GoalInObservation`). ``kwargs``: :func:`sim.make_env`'s
    (``terminate_on_success``, ``max_episode_steps``)."""
    import sim
    from learning.agents.her import GoalInObservation

    return GoalInObservation(sim.make_env(scene, goal_conditioned=True, **kwargs))


def make_bank_env(cfg: Any, strategy: Any, bank: Any, max_steps: int, **kwargs: Any) -> Any:
    """The env a plan bank run's agent of ``strategy`` acts in, over ``bank`` (a bank file, a PlanBank or a
    list of plans; :mod:`shaping.plan_env`): l2e's plan-conditioned env (FV-RS of each episode's plan; with
    ``residual=tracker``, ``lift`` or ``replan`` its actions added to that tracker's), her's goal-conditioned one, flat
    (``[state | goal]``). ``kwargs``: the env's (``order``, ``terminate_on_success``)."""
    import gymnasium as gym

    import sim
    from learning.agents.her import GoalInObservation

    if strategy.mode == "her":
        env = gym.make(sim.GOAL_FAMILY_ENV_IDS[cfg.task], bank=bank, max_episode_steps=max_steps, **kwargs)
        return GoalInObservation(env)
    env = gym.make(
        sim.PLAN_ENV_IDS[cfg.task], bank=bank, sigma=strategy.sigma, max_episode_steps=max_steps, **kwargs
    )
    if strategy.residual != "none":
        from learning.runs.strategies import RESIDUAL_TRACKERS
        from shaping.plan_env import TrackerResidual

        return TrackerResidual(env, tracker=RESIDUAL_TRACKERS[strategy.residual], reward=strategy.reward)
    return env


def make_universal_envs(run: Path, cfg: Any, strategy: Any) -> tuple[Any, Any]:
    """A plan bank run's envs (:func:`make_bank_env`): training on the run's ``plans.npz`` (a random
    configuration each rollout; ``l2e[demos=p]``: a share p of them driven by the plan tracker), testing
    on ``test_plans.npz`` (its configurations one after another, each episode to its end: success is
    read at the end and at any step)."""
    train_env = make_bank_env(cfg, strategy, str(run / rundir.PLANS), cfg.train.max_rollout_steps)
    if strategy.demos > 0:  # a share of the training rollouts driven by the plan tracker
        from shaping.plan_env import TrackerDemonstrations

        train_env = TrackerDemonstrations(train_env, strategy.demos)
    test_env = make_bank_env(cfg, strategy, str(run / rundir.TEST_PLANS), cfg.eval.max_steps, order="cycle")
    return train_env, test_env


def agent_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of agent ``index``: child ``index`` of ``SeedSequence(seed)``."""
    return np.random.SeedSequence(seed, spawn_key=(index,))


def train_one_agent(
    run_dir: str, strategy: str, index: int, should_stop: Callable[[], bool] | None = None
) -> dict[str, Any]:
    """Train (or continue) agent ``index`` of ``strategy`` in ``run_dir``; returns its ``done.json`` content.

    It rebuilds the env from the plan's scene (``plan.npz``), wraps it with the
    strategy's shaped reward (``her``: the goal-conditioned view, :mod:`learning.agents.her`) and
    runs :func:`learning.runs.training.train_agent` with the run's ``config.json``. An agent that finished at a smaller rollout budget than the
    run's (extended on resume) continues from its last checkpoint.
    ``should_stop``: see :func:`learning.runs.training.train_agent`.
    """
    import torch

    import sim
    from learning.runs.training import train_agent
    from planning.plan import Plan
    from shaping import PlanShapingWrapper

    run = Path(run_dir)
    cfg = read_run_config(run)
    adir = rundir.agent_dir(run, strategy, index)
    identity = rundir.agent_identity(strategy, index, cfg.seed)
    done = adir / rundir.DONE
    if done.exists():
        record = rundir.read_done(adir, identity, who=f"agent {strategy} #{index}")
        if not needs_more_training(record, cfg):
            return record
        done.unlink()  # the budget was extended: continue from the checkpoint written with done.json
    if should_stop is not None and should_stop():
        raise TrainingInterrupted(f"{adir}: not started (stopping)")
    rundir.check_no_links(adir, run_dir=run)  # before the replay buffer's memory map opens its file
    strat = parse_strategy(strategy, cfg.shaping, cfg.plan_replay)
    torch_seed, algo_seed, loop_seed = agent_seed(cfg.seed, index).spawn(3)
    torch.manual_seed(int(torch_seed.generate_state(1)[0]))

    algo_gamma = cfg.ddpg.gamma if cfg.algo == "ddpg" else cfg.ppo.gamma
    train_steps, test_steps = cfg.train.max_rollout_steps, cfg.eval.max_steps
    train_env: Any
    if cfg.plans:
        train_env, test_env = make_universal_envs(run, cfg, strat)
    elif strat.shaped:
        plan = Plan.load(run / rundir.PLAN)
        base = sim.make_env(plan.scene, terminate_on_success=False, max_episode_steps=train_steps)
        train_env = PlanShapingWrapper(base, plan, **strat.wrapper_kwargs(algo_gamma))
        test_env = sim.make_env(plan.scene, terminate_on_success=True, max_episode_steps=test_steps)
    else:  # her: the sparse reward, the task's fixed goal appended to the observation
        plan = Plan.load(run / rundir.PLAN)
        train_env = make_goal_env(plan.scene, terminate_on_success=False, max_episode_steps=train_steps)
        test_env = make_goal_env(plan.scene, terminate_on_success=True, max_episode_steps=test_steps)
    algo = build_algorithm(
        cfg, train_env, rng=np.random.default_rng(algo_seed), buffer_path=adir / rundir.REPLAY, strategy=strat
    )
    result = train_agent(
        algo,
        train_env,
        test_env,
        cfg.train,
        cfg.eval,
        seed=int(loop_seed.generate_state(1)[0]),
        agent_dir=adir,
        should_stop=should_stop,
        identity=identity,
    )
    train_env.close()
    test_env.close()
    out = rundir.read_done(adir)
    logger.info(
        "%s agent %d: %d rollouts, to success %s",
        strategy,
        index,
        result.rollouts,
        result.rollouts_to_success,
    )
    return out


def run_agent_task(
    run_dir: str, strategy: str, index: int, should_stop: Callable[[], bool] | None = None
) -> dict[str, Any]:
    """The executors' task: :func:`train_one_agent`, recording a Python error in the agent's :data:`ERROR_FILE`."""
    try:
        return train_one_agent(run_dir, strategy, index, should_stop)
    except TrainingInterrupted:
        raise
    except Exception:
        adir = rundir.agent_dir(run_dir, strategy, index)
        try:
            rundir.atomic_write(adir / ERROR_FILE, traceback.format_exc().encode())
        except OSError as e:  # e.g. the disk that made the agent fail: report the agent's error, not this
            logger.error("%s: could not record the error in %s (%s)", adir, ERROR_FILE, e)
        raise
