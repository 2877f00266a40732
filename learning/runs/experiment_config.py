"""The experiment's configuration: :class:`ExperimentConfig` and the readers of config files and run directories.

A run directory's ``config.json`` is an :class:`ExperimentConfig`, resolved (the plan,
task, example and run directory filled in) and written with :meth:`ExperimentConfig.to_dict`;
:func:`read_run_config` reads it back. Every field is checked when the config is built,
so a bad value is a ConfigError naming the field before anything is written.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from learning.agents.ddpg_config import DDPGConfig, drop_removed_options
from learning.agents.ppo_config import PPOConfig
from learning.config import files as config_file
from learning.config.validation import at_least, check_fields, field_label
from learning.runs import rundir
from learning.runs.evaluation import EvalConfig
from learning.runs.strategies import PLAN_MODES, ShapingConfig, parse_strategy
from learning.runs.training import TrainConfig
from planning.execution import LIFT_TASKS, REPLAN_TASKS
from sim.errors import ConfigError


@dataclass
class ExperimentConfig:
    """Everything that defines an experiment; ``config.json`` of a run directory is this, resolved."""

    plan: str = field(default="", metadata={"metavar": "FILE"})
    """plan file (.npz) the agents are shaped with and whose scene they train in"""
    plans: str = field(default="", metadata={"flag": "--plans", "metavar": "FILE"})
    """plan bank (.npz, from fvrs plan-bank): train universal plan-conditioned agents (strategy l2e) on its
    configurations instead of agents of one plan"""
    test_plans: str = field(default="", metadata={"flag": "--test-plans", "metavar": "FILE"})
    """with --plans: the held-out plan bank the universal agents are tested on, made with another seed
    (default: 100 configurations of the task family planned with the training bank's seed + 1)"""
    plan_replay: Literal["none", "uniform", "reward"] = field(
        default="uniform", metadata={"flag": "--plan-replay"}
    )
    """with --plans: l2e's plan replay: each transition also stored under k other plans of the bank, drawn
    uniformly or biased towards plans that reward it; none: L2E without plan replay"""
    task: str = ""
    """with no plan: the task to plan for first (push, pick-place, panda-push, panda-pick-place); with one:
    checked"""
    example: str = ""
    """with no plan: the named start/goal to plan for (default: paper); with one: checked (config.json records
    the plan's: a name, or custom for coordinates)"""
    strategies: tuple[str, ...] = field(default=("fv", "pb", "none"), metadata={"flag": "--strategies"})
    """strategies, each fv, pb or none (shaping), or her (sparse reward with Hindsight Experience Replay),
    optionally with parameters, e.g. 'fv,pb[potential=dist;K=50],fv[sigma=0.4],her[k=8]'"""
    agents: int = field(default=40, metadata={"flag": "--agents"})
    """A: agents per strategy (paper: 40)"""
    algo: Literal["ddpg", "ppo"] = field(default="ddpg", metadata={"flag": "--algo"})
    """learning algorithm"""
    seed: int = field(default=0, metadata={"flag": "--seed"})
    """experiment seed; agents' seeds derive from it"""
    out: str = field(default="", metadata={"flag": "--out", "metavar": "DIR"})
    """run directory: new, empty or holding a run to --resume (default: runs/<task>-<time>)"""
    resume: bool = field(default=False, metadata={"flag": "--resume"})
    """continue the run in --out from its config.json and checkpoints; a larger --rollouts extends it, and
    --workers, --executor, --address, --max-retries, --device may change"""
    restart_broken: bool = field(default=False, metadata={"flag": "--restart-broken"})
    """with --resume: restart from scratch every agent whose checkpoint or replay buffer is broken (the others
    continue)"""
    executor: Literal["local", "ray"] = field(default="local", metadata={"flag": "--executor"})
    """local process pool or Ray"""
    address: str = field(default="", metadata={"flag": "--address"})
    """Ray cluster address (default: start a local Ray)"""
    workers: int = field(default=0, metadata={"flag": "--workers"})
    """parallel agents (default 0: all CPU cores)"""
    max_retries: int = 3
    """times an agent whose worker died is restarted"""
    device: str = field(default="cpu", metadata={"flag": "--device"})
    """torch device of every agent: cpu or cuda"""
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    ddpg: DDPGConfig = field(default_factory=DDPGConfig.paper)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        if self.plans and tuple(self.strategies) == DEFAULT_STRATEGIES:
            self.strategies = UNIVERSAL_STRATEGIES  # a plan bank's run: the universal agents
        if self.plans and self.ddpg == DDPGConfig.paper():
            self.ddpg = DDPGConfig.universal()  # and their learner
        self.validate()

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], where: str = "config", base: ExperimentConfig | None = None
    ) -> ExperimentConfig:
        """The config a dictionary (a config file's content) describes, over ``base`` (default: the defaults).

        Unknown keys and bad values are ConfigErrors naming ``where`` and the dotted field.
        """
        return config_file.from_dict(cls, data, where=where, base=base)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary of every field (nested configs as tables)."""
        return config_file.to_dict(self)

    def for_task(self, task: str) -> ExperimentConfig:
        """This config with every setting left to the task set to ``task``'s: the shaping width
        ``shaping.sigma`` and the success distance ``eval.success_distance`` (both lengths, so they scale
        with the task's scene), and DDPG's observation normalisation and critic action scaling (on for
        the Panda tasks, :data:`learning.agents.ddpg_config.ARM_SCALE_SETTINGS`); an explicit value is kept.
        ``config.json`` holds them so resolved."""
        return dataclasses.replace(
            self,
            shaping=self.shaping.for_task(task),
            eval=self.eval.for_task(task),
            ddpg=self.ddpg.for_task(task),
        )

    def with_task_defaults(self) -> ExperimentConfig:
        """:meth:`for_task` of this config's own ``task``; unchanged while the task is not known yet."""
        return self.for_task(self.task) if self.task else self

    def validate(self) -> None:
        """Raise a ConfigError naming the first bad field (of this config or the ones it holds)."""
        check_fields(
            self,
            "",
            {
                "agents": at_least(1),
                "seed": at_least(0),
                "workers": at_least(0),
                "max_retries": at_least(0),
            },
        )
        for name in ("plan", "plans", "test_plans", "task", "example", "out", "address", "device"):
            if not isinstance(getattr(self, name), str):
                raise ConfigError(
                    f"{field_label(ExperimentConfig, '', name)}: expected a string, got {getattr(self, name)!r}"
                )
        if not re.fullmatch(r"cpu|cuda(:\d+)?", self.device):
            raise ConfigError(f"device (--device): expected cpu, cuda or cuda:N, got {self.device!r}")
        self.shaping.validate("shaping")
        self.train.validate("train")
        self.eval.validate("eval")
        self.ddpg.validate("ddpg")
        self.ppo.validate("ppo")
        label = field_label(ExperimentConfig, "", "strategies")
        if (
            not isinstance(self.strategies, tuple | list)
            or not self.strategies
            or not all(isinstance(s, str) for s in self.strategies)
        ):
            raise ConfigError(
                f"{label}: expected a list of strategies such as fv,pb,none, got {self.strategies!r}"
            )
        self._check_plan_sources()
        for s in self.strategies:
            strategy = parse_strategy(s, self.shaping, self.plan_replay)
            mode = strategy.mode
            self._check_residual_task(label, s, strategy.residual)
            if mode in ("her", "l2e") and self.algo != "ddpg":
                raise ConfigError(
                    f"{label}: {s} relabels DDPG's replay buffer, so it needs --algo ddpg, got {self.algo}"
                )
            if mode in PLAN_MODES and not self.plans:
                raise ConfigError(f"{label}: {s} trains on a plan bank (--plans)")
            if self.plans and mode not in (*PLAN_MODES, "her"):
                raise ConfigError(
                    f"{label}: {s} trains on one plan; a plan bank's run (--plans) trains l2e agents, and her "
                    "agents on the bank's goals"
                )
            if mode == "l2e" and self.ddpg.heads > 1:
                raise ConfigError(
                    f"{label}: {s} trains one actor-critic, got --ddpg.heads {self.ddpg.heads} (--preset universal "
                    "is a plan bank's learner)"
                )
        if len(set(self.strategies)) != len(self.strategies):
            raise ConfigError(f"{label}: expected distinct strategies, got {', '.join(self.strategies)}")

    def _check_residual_task(self, label: str, text: str, residual: str) -> None:
        """Refuse a residual tracker that the (known) task has not: lift for a held object, replan beyond
        :data:`planning.execution.REPLAN_TASKS`."""
        if not self.task:
            return
        if residual == "lift" and self.task not in LIFT_TASKS:
            raise ConfigError(
                f"{label}: {text} lifts the end effector after the plan's end, which would carry a held "
                f"{self.task} object off its goal; residual=lift is for {', '.join(LIFT_TASKS)}"
            )
        if residual == "replan" and self.task not in REPLAN_TASKS:
            raise ConfigError(
                f"{label}: {text} plans again mid-episode, which fvrs does for {', '.join(REPLAN_TASKS)}, not "
                f"{self.task}"
            )

    def _check_plan_sources(self) -> None:
        if self.plan_replay not in ("none", "uniform", "reward"):
            raise ConfigError(
                f"plan_replay (--plan-replay): expected none, uniform or reward, got {self.plan_replay!r}"
            )
        if self.plans and self.plan:
            raise ConfigError(
                "--plan and --plans: give one plan (agents per plan) or a plan bank (universal agents)"
            )
        if self.test_plans and not self.plans:
            raise ConfigError(
                "--test-plans: the held-out bank of a universal run; give the training bank with --plans"
            )
        if self.plans and self.example:
            raise ConfigError(
                "--example: a plan bank holds many configurations; leave out --example with --plans"
            )


DEFAULT_STRATEGIES = ("fv", "pb", "none")
UNIVERSAL_STRATEGIES = ("l2e",)
PATH_FIELDS = (
    "plan",
    "plans",
    "test_plans",
    "out",
)  # relative to the config file's directory when read from one
PLAN_HASH = "plan_sha256"  # config.json's SHA-256 of the run's plan file: a fact of the run, not a setting
# The same for a universal run's two plan banks.
HASHED_FILES = {PLAN_HASH: rundir.PLAN, "plans_sha256": rundir.PLANS, "test_plans_sha256": rundir.TEST_PLANS}


def config_from_file(path: str | Path, base: ExperimentConfig | None = None) -> ExperimentConfig:
    """An ExperimentConfig from a TOML, YAML or JSON file, layered over ``base`` (default: the defaults).

    Relative paths in the file (``plan``, ``out``) are taken relative to the file's directory.
    """
    data = _without_removed_options(config_file.read_config_file(path), str(path))
    for key in HASHED_FILES:
        data.pop(key, None)
    for name in PATH_FIELDS:
        value = data.get(name)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            data[name] = os.path.normpath(Path(path).parent / value)
    return ExperimentConfig.from_dict(data, where=str(path), base=base)


def _without_removed_options(data: dict[str, Any], where: str, strict: bool = True) -> dict[str, Any]:
    """A config file's content without the learner options removed from fvrs
    (:func:`learning.agents.ddpg_config.drop_removed_options`)."""
    ddpg = data.get("ddpg")
    if not isinstance(ddpg, dict):
        return data
    return {**data, "ddpg": drop_removed_options(ddpg, where, strict)}


def stored_run_config(run_dir: str | Path) -> ExperimentConfig:
    """A run's ``config.json`` as the run wrote it (paths as stored, relative to the run), with the task's
    defaults; learner options removed from fvrs are left out whatever their value (a report needs no
    learner: the study's runs of those options still report)."""
    path = Path(run_dir) / rundir.CONFIG
    data = _without_removed_options(config_file.read_config_file(path), str(path), strict=False)
    for key in HASHED_FILES:
        data.pop(key, None)
    # A ConfigError names a missing or malformed file, or a field of the wrong type.
    return ExperimentConfig.from_dict(data, where=str(path)).with_task_defaults()


def read_run_config(run_dir: str | Path) -> ExperimentConfig:
    """The ExperimentConfig of a run directory's ``config.json`` (a ConfigError names a malformed file).

    Its paths (``plan``, ``out``) are relative to the run directory, so a moved run still reads.
    Settings left to the task (none in a ``config.json`` that fvrs wrote) are the task's; DDPG
    settings it lacks are standard DDPG's (``DDPGConfig()``).
    """
    # A field missing from a config.json that fvrs wrote is newer than the run: the run had the
    # behaviour of standard DDPG's value for it (DDPGConfig()), not of today's default learner's.
    base = ExperimentConfig(ddpg=DDPGConfig())
    return config_from_file(Path(run_dir) / rundir.CONFIG, base=base).with_task_defaults()
