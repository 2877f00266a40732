"""Executing a new task with a trained universal agent (``fvrs execute``): plan its configuration, then run
the plan bank run's agent on that plan under the test protocol.

A plan bank run (``fvrs train --plans``) trains universal agents on many configurations of its task's
family: ``l2e`` conditioned on each configuration's plan, ``her`` on its goal. :func:`execute_task` gives
one of them a configuration it has not seen (a scene of the run's task, within the family's bounds
that its training bank was drawn from): it plans the scene (:func:`planning.bank.plan_configuration`,
as ``fvrs plan-bank`` plans a bank's configurations), runs ``episodes`` noisy episodes of that plan in the
agent's env family (the plan-conditioned env or the goal family, ``bank=[plan]``) with the
deterministic policy, as the run's test episodes (:func:`learning.runs.evaluation.run_test_episodes`:
each episode to its end, at most the run's ``eval.max_steps`` steps, success read at the end and at
any step), and returns what it measured with the paper's criterion (d_a below the run's success
distance, :func:`learning.runs.evaluation.consistently_successful`).
"""

from __future__ import annotations

import logging
import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from learning.runs.evaluation import EpisodeOutcome, consistently_successful
from learning.runs.policy import UniversalPolicy, check_agent, load_universal_policy, read_bank_run_config
from sim.errors import ConfigError, FvrsError
from sim.task_family import TaskFamily, task_family

if TYPE_CHECKING:
    from learning.runs.experiment_config import ExperimentConfig
    from planning.plan import Plan
    from sim.panda_scene import PandaScene
    from sim.scene import Scene

logger = logging.getLogger(__name__)


class UnsolvableTaskError(FvrsError):
    """The planner found no plan for the configuration to execute; the message gives its reason."""


@dataclass
class TaskOutcome:
    """What :func:`execute_task` measured: the plan it made, and the agent's test episodes on it."""

    run: Path
    policy: UniversalPolicy
    scene: Scene | PandaScene
    plan: Plan
    plan_seed: int
    plan_time_s: float
    seed: int  # of the episodes' noise
    max_steps: int  # each episode's length (the run's eval.max_steps)
    success_distance: float  # m: the run's eval.success_distance
    tested: EpisodeOutcome

    @property
    def episodes(self) -> int:
        return len(self.tested.distances)

    @property
    def distances(self) -> list[float]:
        """The object's final distance to the goal in each episode, m."""
        return list(self.tested.distances)

    @property
    def d_a(self) -> float:
        """The mean final distance."""
        return self.tested.d_a

    @property
    def median_distance(self) -> float:
        return float(statistics.median(self.tested.distances))

    @property
    def successes(self) -> int:
        """Episodes that ended in the goal region."""
        return round(self.tested.success_rate * self.episodes)

    @property
    def successes_any_time(self) -> int:
        """Episodes in the goal region at any step."""
        return round(self.tested.success_any_rate * self.episodes)

    @property
    def consistently_successful(self) -> bool:
        """The paper's criterion: d_a below the success distance."""
        return consistently_successful(self.d_a, self.success_distance)


def execute_task(
    run_dir: str | Path,
    scene: Scene | PandaScene,
    *,
    strategy: str = "l2e",
    index: int = 0,
    episodes: int = 30,
    seed: int = 0,
    plan_seed: int = 0,
) -> TaskOutcome:
    """Plan ``scene`` (with ``plan_seed``) and run agent ``index`` of ``strategy`` of the plan bank run
    ``run_dir`` on the plan for ``episodes`` test episodes (noise seeded with ``seed``); the module
    docstring says how.

    One-line errors (:class:`~sim.errors.FvrsError`): a directory that is no plan bank run, a strategy,
    agent or checkpoint it lacks, a scene of another task or outside the family the run's agents were
    trained on, and a configuration the planner cannot solve (:class:`UnsolvableTaskError`, with the
    planner's reason).
    """
    from planning.bank import plan_configuration

    run = Path(run_dir)
    cfg = read_bank_run_config(run)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes: expected an integer >= 1, got {episodes!r}")
    if scene.task != cfg.task:
        raise ConfigError(
            f"the task is {scene.task}, but the agents of {run} were trained on {cfg.task}: execute a {cfg.task} "
            "configuration"
        )
    check_in_family(scene, trained_family(cfg))
    check_agent(run, cfg, strategy, index)  # before planning: a typo costs no plan
    plan, reason, seconds = plan_configuration(scene, plan_seed)
    if plan is None:
        raise UnsolvableTaskError(
            f"the planner found no plan for this configuration (in {seconds:.2f} s, seed {plan_seed}): {reason}"
        )
    logger.info("planned %d states in %.2f s", len(plan), seconds)
    policy = load_universal_policy(run, strategy, index, bank=[plan])
    max_steps = cfg.eval.max_steps
    tested = policy.test_on([plan], episodes, max_steps, seed, order="cycle")
    success_distance = cfg.eval.success_distance
    assert success_distance is not None  # read_run_config resolves it for the task
    return TaskOutcome(
        run=run,
        policy=policy,
        scene=scene,
        plan=plan,
        plan_seed=plan_seed,
        plan_time_s=seconds,
        seed=seed,
        max_steps=max_steps,
        success_distance=float(success_distance),
        tested=tested,
    )


def trained_family(cfg: ExperimentConfig) -> TaskFamily:
    """The family whose configurations the run's training bank holds: the bounds its file records, or the
    task's family (a bank of given scenes records none)."""
    from planning.bank import PlanBank

    try:
        recorded = PlanBank.load(cfg.plans).family
        if recorded is not None:
            family = TaskFamily.from_dict(recorded)
            if family.task == cfg.task:
                return family
    except (TypeError, FvrsError) as e:
        logger.info("%s: no family read from the bank (%s); the task's family is used", cfg.plans, e)
    return task_family(cfg.task)


def check_in_family(scene: Scene | PandaScene, family: TaskFamily) -> None:
    """Raise a ConfigError unless ``scene``'s start and goal lie within ``family``'s bounds and its object
    starts outside the goal region."""
    outside = family.outside(scene.example)
    if outside:
        raise ConfigError(
            f"the configuration lies outside the {family.task} family the agents were trained on "
            f"({'; '.join(outside)}): give a start and goal within its bounds"
        )
    (ox, oy), (gx, gy) = scene.example.object_start, scene.example.goal
    d, least = math.hypot(gx - ox, gy - oy), family.goal_distance(scene)
    if d < least:
        raise ConfigError(
            f"the object starts {d:.3f} m from the goal, inside the goal region (less than {least:g} m): "
            "nothing to execute"
        )
