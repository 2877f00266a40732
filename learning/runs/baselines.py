"""A plan bank run's baselines, measured on its held-out bank and kept in the run (``baselines.json``).

- :func:`measure_plan_execution`: pure planning, each held-out configuration's plan run by a
  controller in the noisy scene: closed and open loop, closed loop then lifted (push tasks), closed
  loop with replanning (push, pick-and-place) (:func:`planning.execution.execute_plans`),
  under the test protocol of the agents' tests (one episode per configuration, success at the end
  and at any time); measured once per run (a few seconds to a minute), at the end of
  ``fvrs train --plans``.
- :func:`measure_named_example`: each trained agent on a named example's configuration (the
  paper's push example: two pushes around the box), planned now and never in a bank, in the
  per-plan runs' test episodes (terminating on success, d_a over the episodes).

The report (:mod:`learning.reports.universal`) reads the file; :data:`PER_PLAN_DIR` is where
per-plan runs on held-out configurations (``fvrs bench l2e``) live in the run directory.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from learning.runs import rundir
from learning.runs.experiment_config import read_run_config

logger = logging.getLogger(__name__)

BASELINES_JSON = "baselines.json"
PER_PLAN_DIR = "per-plan"


def read_baselines(run_dir: str | Path) -> dict[str, Any]:
    """The run's :data:`BASELINES_JSON` (empty when it has none, or when it cannot be read: logged)."""
    path = Path(run_dir) / BASELINES_JSON
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        logger.warning("%s: not read (%s)", path, e)
        return {}
    return data if isinstance(data, dict) else {}


def _write(run: Path, key: str, value: Any) -> None:
    data = read_baselines(run)
    data[key] = value
    rundir.atomic_write_json(run / BASELINES_JSON, data)


def measure_plan_execution(run_dir: str | Path, force: bool = False) -> dict[str, Any]:
    """The held-out bank's plans executed by each executor of the task (``planning.execution.execution_modes``:
    closed and open loop, lifted, replanning), kept in :data:`BASELINES_JSON`: a mode
    measured before is measured again only with ``force``. Per mode the success rates at the end and at any
    time, d_a and the distances."""
    run = Path(run_dir)
    from planning.execution import MODE_LABELS, execute_plans, execution_modes

    cfg = read_run_config(run)
    known = {} if force else dict(read_baselines(run).get("plan_execution") or {})
    missing = [mode for mode in execution_modes(cfg.task) if mode not in known]
    for mode in missing:
        o = execute_plans(run / rundir.TEST_PLANS, mode, max_steps=cfg.eval.max_steps, seed=cfg.seed)
        known[mode] = {
            "success_rate": o.success_rate,
            "success_any_rate": o.success_any_rate,
            "d_a": o.d_a,
            "distances": list(o.distances),
        }
        logger.info("plans executed %s: %.0f %% at the end", MODE_LABELS[mode], 100 * o.success_rate)
    if missing:
        _write(run, "plan_execution", known)
    return known


def example_scene(run_dir: str | Path, task: str, example: str) -> Any:
    """``task``'s scene of the named ``example`` at the noise of the run's held-out bank (the scenes' noise
    probability of its first plan: a bank of ``fvrs plan-bank --noise`` tests at its own noise)."""
    import dataclasses

    from planning.bank import PlanBank
    from sim import make_scene

    scene = make_scene(task, example)
    held_out = PlanBank.load(Path(run_dir) / rundir.TEST_PLANS).plans
    noise = held_out[0].scene.noise_p if held_out else scene.noise_p
    return scene if noise == scene.noise_p else dataclasses.replace(scene, noise_p=noise)


def measure_named_example(run_dir: str | Path, example: str = "paper", episodes: int = 30) -> dict[str, Any]:
    """Every trained agent of the run on ``example``'s configuration of its task (:func:`example_scene`),
    planned with the run's seed, in ``episodes`` noisy test episodes that end at the goal (the per-plan
    runs' protocol); kept in :data:`BASELINES_JSON` under ``paper_example`` (for ``paper``) or
    ``example_<name>``."""
    from learning.runs.policy import load_universal_policy
    from planning.bank import plan_configuration
    from sim.errors import ConfigError

    run = Path(run_dir)
    cfg = read_run_config(run)
    scene = example_scene(run, cfg.task, example)
    plan, reason, plan_s = plan_configuration(scene, cfg.seed)
    if plan is None:
        raise ConfigError(f"{cfg.task} example {example}: the planner cannot solve it ({reason})")
    agents = []
    for strategy in cfg.strategies:
        for i in range(cfg.agents):
            if not (rundir.agent_dir(run, strategy, i) / rundir.CHECKPOINT).is_file():
                continue
            policy = load_universal_policy(run, strategy, i, bank=[plan])
            o = policy.test_on([plan], episodes, cfg.eval.max_steps, cfg.seed, terminate_on_success=True)
            agents.append(
                {
                    "strategy": strategy,
                    "index": i,
                    "d_a": o.d_a,
                    "success_rate": o.success_rate,
                    "success_any_rate": o.success_any_rate,
                }
            )
    value = {"example": example, "episodes": episodes, "plan_length": len(plan), "agents": agents}
    _write(run, "paper_example" if example == "paper" else f"example_{example}", value)
    return value
