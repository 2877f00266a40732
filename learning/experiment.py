"""Experiments: A agents per shaping strategy trained on one plan, on a process pool or Ray (paper Sec. 5.2).

:func:`run_experiment` is the entry point: it resolves the plan, writes the run
directory's ``config.json`` and ``plan.npz``, trains every agent that has no
``done.json`` yet (each agent is one task; killed agents continue from their
checkpoints) and returns the run directory. :func:`train_one_agent` is the task:
it rebuilds the env from the plan's scene, wraps it with the strategy's shaped
reward and runs :func:`learning.training.train_agent`.

Seeds: agent i of every strategy gets the child i of ``SeedSequence(seed)``, so
strategies are compared on common random numbers (the same initial weights and
noise streams), and adding agents or strategies never changes existing agents.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import re
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np

from learning import rundir
from learning.ddpg import DDPGConfig
from learning.evaluation import EvalConfig
from learning.ppo import PPOConfig
from learning.training import TrainConfig, TrainingInterrupted
from learning.validation import Rule, at_least, check_fields, field_label
from shaping.rewards import SIGMA_MAX, SIGMA_MIN
from sim.errors import ConfigError, FvrsError

logger = logging.getLogger(__name__)

MODES = ("fv", "pb", "none")
_STRATEGY_KEYS = ("potential", "sigma", "K", "gamma", "index_convention")


@dataclass
class ShapingConfig:
    """Default shaping parameters of every strategy (a strategy string can override them)."""

    potential: Literal["gauss", "dist"] = field(
        default="gauss",
        metadata={"help": "potential Phi: the Gaussian plan potential or minus the object's distance"},
    )
    sigma: float = field(
        default=0.2, metadata={"help": "width of the Gaussian potential (paper: 0.2; authors: 0.1)"}
    )
    K: float | None = field(
        default=None,
        metadata={"help": "PB-RS scale K (default: 50 for push, 30 for pick-and-place, as the paper)"},
    )
    gamma: float | None = field(
        default=None,
        metadata={"help": "PB-RS discount gamma~ (default: the algorithm's gamma; paper: 0.9 = gamma)"},
    )
    index_convention: Literal["paper", "authors"] = field(
        default="paper", metadata={"help": "plan index weight (k+1)/L (paper) or k/L (authors' code)"}
    )

    def validate(self, section: str = "shaping") -> None:
        """Raise a ConfigError naming the first field outside its range."""
        check_fields(self, section, SHAPING_RULES)


# Also applied to each strategy's own parameters (parse_strategy).
SHAPING_RULES = {
    "sigma": Rule(low=SIGMA_MIN, high=SIGMA_MAX),
    "K": Rule(optional=True),
    "gamma": Rule(low=0.0, high=1.0, low_open=True, optional=True),
}


@dataclass
class ExperimentConfig:
    """Everything that defines an experiment; ``config.json`` of a run directory is this, resolved."""

    plan: str = field(
        default="",
        metadata={"help": "plan file (.npz) the agents are shaped with and whose scene they train in"},
    )
    task: str = field(
        default="",
        metadata={"help": "with no plan: the task to plan for first (push, pick-place); with one: checked"},
    )
    example: str = field(
        default="",
        metadata={
            "help": "with no plan: the named start/goal to plan for (default: paper); with one: checked "
            "(config.json records the plan's: a name, or custom for coordinates)"
        },
    )
    strategies: tuple[str, ...] = field(
        default=("fv", "pb", "none"),
        metadata={
            "help": "shaping strategies, each fv, pb or none, optionally with parameters, e.g. "
            "'fv,pb[potential=dist;K=50],fv[sigma=0.4]'",
            "flag": "--strategies",
        },
    )
    agents: int = field(
        default=40, metadata={"help": "A: agents per strategy (paper: 40)", "flag": "--agents"}
    )
    algo: Literal["ddpg", "ppo"] = field(
        default="ddpg", metadata={"help": "learning algorithm", "flag": "--algo"}
    )
    seed: int = field(
        default=0, metadata={"help": "experiment seed; agents' seeds derive from it", "flag": "--seed"}
    )
    out: str = field(
        default="",
        metadata={
            "help": "run directory: new, empty or holding a run to --resume (default: runs/<task>-<time>)",
            "flag": "--out",
        },
    )
    resume: bool = field(
        default=False,
        metadata={
            "help": "continue the run in --out from its config.json and checkpoints; a larger --rollouts "
            "extends it, and --workers, --executor, --address, --max-retries, --device may change",
            "flag": "--resume",
        },
    )
    restart_broken: bool = field(
        default=False,
        metadata={
            "help": "with --resume: restart from scratch every agent whose checkpoint or replay buffer is "
            "broken (the others continue)",
            "flag": "--restart-broken",
        },
    )
    executor: Literal["local", "ray"] = field(
        default="local", metadata={"help": "local process pool or Ray", "flag": "--executor"}
    )
    address: str = field(
        default="", metadata={"help": "Ray cluster address (default: start a local Ray)", "flag": "--address"}
    )
    workers: int = field(
        default=0, metadata={"help": "parallel agents (default 0: all CPU cores)", "flag": "--workers"}
    )
    max_retries: int = field(default=3, metadata={"help": "times an agent whose worker died is restarted"})
    device: str = field(
        default="cpu", metadata={"help": "torch device of every agent: cpu or cuda", "flag": "--device"}
    )
    shaping: ShapingConfig = field(default_factory=ShapingConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)

    def __post_init__(self) -> None:
        self.validate()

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
        for name in ("plan", "task", "example", "out", "address", "device"):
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
        for s in self.strategies:
            parse_strategy(s, self.shaping)
        if len(set(self.strategies)) != len(self.strategies):
            raise ConfigError(f"{label}: expected distinct strategies, got {', '.join(self.strategies)}")


@dataclass(frozen=True)
class Strategy:
    """One shaping strategy: a label (as given), the mode and the wrapper's parameters."""

    label: str
    mode: str
    potential: str
    sigma: float
    K: float | None
    gamma: float | None
    index_convention: str

    def wrapper_kwargs(self, default_gamma: float) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "potential": self.potential,
            "sigma": self.sigma,
            "K": self.K,
            "gamma": self.gamma if self.gamma is not None else default_gamma,
            "index_convention": self.index_convention,
        }


def parse_strategy(text: str, defaults: ShapingConfig | None = None) -> Strategy:
    """Parse ``fv``, ``pb[potential=dist;K=50]`` etc. into a :class:`Strategy`."""
    defaults = defaults or ShapingConfig()
    text = text.strip()
    name, _, rest = text.partition("[")
    name = name.strip()
    if name not in MODES:
        raise ConfigError(f"strategy {text!r}: expected fv, pb or none, optionally with [key=value;...]")
    values: dict[str, Any] = dataclasses.asdict(defaults)
    if rest:
        if not rest.endswith("]"):
            raise ConfigError(f"strategy {text!r}: parameters must end with ']'")
        for item in filter(None, (p.strip() for p in rest[:-1].split(";"))):
            key, eq, val = item.partition("=")
            key = key.strip()
            if not eq or key not in _STRATEGY_KEYS:
                raise ConfigError(
                    f"strategy {text!r}: unknown parameter {item!r} (known: {', '.join(_STRATEGY_KEYS)})"
                )
            if key in ("potential", "index_convention"):
                values[key] = val.strip()
            else:
                try:
                    values[key] = float(val)
                except ValueError:
                    raise ConfigError(f"strategy {text!r}: {key} must be a number, got {val!r}") from None
    if values["potential"] not in ("gauss", "dist"):
        raise ConfigError(f"strategy {text!r}: potential must be gauss or dist, got {values['potential']!r}")
    if values["index_convention"] not in ("paper", "authors"):
        raise ConfigError(f"strategy {text!r}: index_convention must be paper or authors")
    strategy = Strategy(label=text, mode=name, **values)
    for key, rule in SHAPING_RULES.items():
        if not rule.accepts(getattr(strategy, key)):
            raise ConfigError(
                f"strategy {text!r}: {key}: expected {rule.describe()}, got {getattr(strategy, key)!r}"
            )
    return strategy


def agent_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The seed sequence of agent ``index``: child ``index`` of ``SeedSequence(seed)``."""
    return np.random.SeedSequence(seed, spawn_key=(index,))


# -- the task ---------------------------------------------------------------------------------------
def build_algorithm(
    cfg: ExperimentConfig, env: Any, rng: np.random.Generator, buffer_path: Path | None = None
) -> Any:
    """The configured DDPG or PPO agent for ``env``'s observation and action spaces."""
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    act_limit = float(env.action_space.high[0])
    if cfg.algo == "ddpg":
        from learning.ddpg import DDPG

        ddpg = dataclasses.replace(cfg.ddpg, device=cfg.device)
        return DDPG(obs_dim, act_dim, act_limit, ddpg, rng=rng, buffer_path=buffer_path)
    from learning.ppo import PPO

    return PPO(obs_dim, act_dim, act_limit, dataclasses.replace(cfg.ppo, device=cfg.device), rng=rng)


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


def train_one_agent(
    run_dir: str, strategy: str, index: int, should_stop: Callable[[], bool] | None = None
) -> dict[str, Any]:
    """Train (or continue) agent ``index`` of ``strategy`` in ``run_dir``; returns its ``done.json`` content.

    Everything it needs is read from the run directory (``config.json``,
    ``plan.npz``), so the task is a few strings and can run in any process or on
    any node that sees the directory. An agent that finished at a smaller rollout budget
    than the run's (extended on resume) continues from its last checkpoint.
    ``should_stop``: see :func:`learning.training.train_agent`.
    """
    import torch

    import sim
    from learning.training import train_agent
    from planning.plan import Plan
    from shaping import PlanShapingWrapper

    run = Path(run_dir)
    cfg = read_run_config(run)
    adir = rundir.agent_dir(run, strategy, index)
    done = adir / rundir.DONE
    if done.exists():
        if not needs_more_training(rundir.read_json(done), cfg):
            return rundir.read_json(done)
        done.unlink()  # the budget was extended: continue from the checkpoint written with done.json
    if should_stop is not None and should_stop():
        raise TrainingInterrupted(f"{adir}: not started (stopping)")
    plan = Plan.load(run / rundir.PLAN)
    strat = parse_strategy(strategy, cfg.shaping)
    torch_seed, algo_seed, loop_seed = agent_seed(cfg.seed, index).spawn(3)
    torch.manual_seed(int(torch_seed.generate_state(1)[0]))

    algo_gamma = cfg.ddpg.gamma if cfg.algo == "ddpg" else cfg.ppo.gamma
    base = sim.make_env(plan.scene, terminate_on_success=False, max_episode_steps=cfg.train.max_rollout_steps)
    train_env = PlanShapingWrapper(base, plan, **strat.wrapper_kwargs(algo_gamma))
    test_env = sim.make_env(plan.scene, terminate_on_success=True, max_episode_steps=cfg.eval.max_steps)
    algo = build_algorithm(
        cfg, train_env, rng=np.random.default_rng(algo_seed), buffer_path=adir / rundir.REPLAY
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
    )
    train_env.close()
    test_env.close()
    out = rundir.read_json(done)
    logger.info(
        "%s agent %d: %d rollouts, to success %s",
        strategy,
        index,
        result.rollouts,
        result.rollouts_to_success,
    )
    return out


def needs_more_training(done: dict[str, Any], cfg: ExperimentConfig) -> bool:
    """Whether a finished agent (its ``done.json``) has rollouts left in ``cfg``'s budget: not halted by
    success and stopped at a smaller budget than ``cfg.train.rollouts``."""
    halted = done.get("rollouts_to_success") is not None and cfg.eval.halt_on_success
    return not halted and int(done.get("rollouts", 0)) < cfg.train.rollouts


def _task(
    run_dir: str, strategy: str, index: int, should_stop: Callable[[], bool] | None = None
) -> dict[str, Any]:
    """The executor's task: :func:`train_one_agent`, recording a Python error in the agent's directory."""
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


ERROR_FILE = "error.txt"


def read_run_config(run_dir: str | Path) -> ExperimentConfig:
    """The ExperimentConfig of a run directory's ``config.json`` (a ConfigError names a malformed file).

    Its paths (``plan``, ``out``) are relative to the run directory, so a moved run still reads.
    """
    return config_from_file(Path(run_dir) / rundir.CONFIG)


PATH_FIELDS = ("plan", "out")  # relative to the config file's directory when read from one


def config_from_file(path: str | Path, base: ExperimentConfig | None = None) -> ExperimentConfig:
    """An ExperimentConfig from a TOML, YAML or JSON file, layered over ``base`` (default: the defaults).

    Relative paths in the file (``plan``, ``out``) are taken relative to the file's directory.
    """
    from learning.config_file import from_dict, read_config_file

    data = read_config_file(path)
    for name in PATH_FIELDS:
        value = data.get(name)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            data[name] = os.path.normpath(Path(path).parent / value)
    return from_dict(ExperimentConfig, data, where=str(path), base=base)


# -- progress ---------------------------------------------------------------------------------------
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


def read_progress(run_dir: str | Path) -> dict[str, StrategyProgress]:
    """Agents done, consistently successful, rollouts so far and best d_a per strategy (from the files)."""
    run = Path(run_dir)
    cfg = rundir.read_json(run / rundir.CONFIG)
    out = {}
    for s in cfg["strategies"]:
        p = StrategyProgress(agents=int(cfg["agents"]), budget=int(cfg["train"]["rollouts"]))
        for i in range(p.agents):
            adir = rundir.agent_dir(run, s, i)
            rollouts, best = 0, None
            try:
                if (adir / rundir.DONE).exists():
                    d = rundir.read_json(adir / rundir.DONE)
                    rollouts = int(d.get("rollouts", 0))
                    best = min((h["d_a"] for h in d.get("history", [])), default=None)
                    halted = d.get("rollouts_to_success") is not None and cfg["eval"].get(
                        "halt_on_success", True
                    )
                    if halted or rollouts >= p.budget:
                        p.done += 1
                        p.successful += d.get("rollouts_to_success") is not None
                    else:  # finished at a smaller budget; the run was extended
                        p.left += p.budget - rollouts
                elif (adir / rundir.STATUS).exists():
                    st = rundir.read_json(adir / rundir.STATUS)
                    rollouts = int(st.get("rollouts", 0))
                    best = st.get("best_d_a")
                    p.left += max(0, p.budget - rollouts)
                else:
                    p.left += p.budget
            except (OSError, ValueError):
                p.left += p.budget  # a file being replaced right now; the next poll reads it
            p.rollouts += rollouts
            if best is not None and (p.best_d_a is None or best < p.best_d_a):
                p.best_d_a = best
        out[s] = p
    return out


# -- the experiment ---------------------------------------------------------------------------------
def prepare_run(config: ExperimentConfig, held: contextlib.ExitStack) -> tuple[Path, ExperimentConfig]:
    """Create (or, with ``resume``, reopen) the run directory; return it and the config to run.

    The run directory's lock (:func:`learning.rundir.locked`) is entered on ``held``: the
    caller holds it until ``held`` closes. ``config.json`` stores the plan and the run
    directory relative to itself (``plan.npz``, ``.``), so a moved run still reads.
    """
    if config.resume:
        if not config.out:
            raise ConfigError("--resume needs --out RUN_DIR")
        run = Path(config.out)
        if not (run / rundir.CONFIG).is_file():
            raise ConfigError(f"{run}: not a run directory to resume (no {rundir.CONFIG})")
        stored = read_run_config(run)
        resumed = resumed_config(stored, config, run)
        with rundir.writing(run):
            held.enter_context(rundir.locked(run))
            if resumed.train.rollouts != stored.train.rollouts:
                logger.info("%s: rollout budget extended to %d", run, resumed.train.rollouts)
                rundir.atomic_write_json(run / rundir.CONFIG, _stored_dict(resumed))
        return run, resumed

    config.validate()  # again: fields may have been assigned since the config was built
    if config.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError("--device cuda: torch sees no CUDA device on this machine")
    if config.out:
        rundir.check_new_run_dir(config.out)
    plan = _resolve_plan(config)
    run = Path(config.out) if config.out else Path("runs") / f"{plan.task}-{datetime.now():%Y%m%d-%H%M%S}"
    if (run / rundir.CONFIG).exists():
        raise ConfigError(f"{run}: already holds a run; use --resume to continue it or another --out")
    with rundir.writing(run):
        run.mkdir(parents=True, exist_ok=True)
        held.enter_context(rundir.locked(run))
        if (run / rundir.CONFIG).exists():  # written while we waited for the directory
            raise ConfigError(f"{run}: already holds a run; use --resume to continue it or another --out")
        if not (run / rundir.PLAN).exists() or not _same_plan(plan, run / rundir.PLAN):
            plan.save(run / rundir.PLAN)
        resolved = dataclasses.replace(
            config,
            plan=str(run / rundir.PLAN),
            task=plan.task,
            example=plan.scene.example.name,
            out=str(run),
        )
        rundir.atomic_write_json(run / rundir.CONFIG, _stored_dict(resolved))
    return run, resolved


def _stored_dict(config: ExperimentConfig) -> dict[str, Any]:
    """``config`` as ``config.json`` holds it: the plan and the run directory relative to the run."""
    from learning.config_file import to_dict

    return to_dict(config) | {"plan": rundir.PLAN, "out": ".", "resume": False, "restart_broken": False}


# What may differ from a run's config.json on --resume: where and how it runs, not what it trains.
CHANGEABLE_ON_RESUME = (
    "out",
    "resume",
    "restart_broken",
    "executor",
    "address",
    "workers",
    "max_retries",
    "device",
)


def resumed_config(stored: ExperimentConfig, requested: ExperimentConfig, run: Path) -> ExperimentConfig:
    """The config a resume of ``run`` runs: ``stored`` with ``requested``'s changes that are safe.

    Safe are the execution settings (:data:`CHANGEABLE_ON_RESUME`) and a larger
    ``train.rollouts``, which extends the run (agents that stopped at the old budget
    continue from their checkpoints). Empty ``plan``, ``task`` and ``example`` mean "as
    stored". Any other difference is a ConfigError naming the options, what the run has
    and what was asked, so that nothing given is ignored silently.
    """
    from learning.config_file import to_dict

    have, want = _flat(to_dict(stored)), _flat(to_dict(requested))
    refused = []
    for key, value in want.items():
        if key in CHANGEABLE_ON_RESUME or value == have.get(key):
            continue
        if key in ("plan", "task", "example") and value == "":
            continue
        if key == "plan" and _same_plan_file(value, run / rundir.PLAN):
            continue
        if key == "train.rollouts" and value > have[key]:
            continue
        refused.append(f"{_flag(key)} {_shown(value)} (the run has {_shown(have.get(key))})")
    if refused:
        raise ConfigError(
            f"{run}: --resume continues the run as its {rundir.CONFIG} says; refused: {'; '.join(refused)}. "
            "Only a larger --rollouts (to extend it), --workers, --executor, --address, --max-retries, "
            "--device and --restart-broken can change; start a new run for the rest"
        )
    changes = {k: getattr(requested, k) for k in CHANGEABLE_ON_RESUME if k not in ("out", "resume")}
    return dataclasses.replace(
        stored,
        **changes,
        resume=True,
        out=str(run),
        train=dataclasses.replace(
            stored.train, rollouts=max(stored.train.rollouts, requested.train.rollouts)
        ),
    )


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def _flag(dotted: str) -> str:
    """The command-line option of a dotted ExperimentConfig field, e.g. ``train.rollouts`` -> ``--rollouts``."""
    section, _, name = dotted.rpartition(".")
    cls: Any = ExperimentConfig
    if section:
        cls = type(getattr(ExperimentConfig(), section))
    label = field_label(cls, section, name)
    return label[label.index("(") + 1 : -1] if "(" in label else label


def _shown(v: Any) -> str:
    if isinstance(v, list | tuple):
        return ",".join(map(str, v))
    return "none" if v is None else str(v)


def _same_plan(plan: Any, path: Path) -> bool:
    from planning.plan import Plan, PlanError

    try:
        other = Plan.load(path)
    except PlanError:
        return False
    return other.scene == plan.scene and np.array_equal(other.states, plan.states)


def _same_plan_file(path: str, stored: Path) -> bool:
    """Whether plan file ``path`` holds the run's plan (the same file, or the same states and scene)."""
    from planning.plan import Plan, PlanError

    if Path(path).resolve() == stored.resolve():
        return True
    try:
        return _same_plan(Plan.load(path), stored)
    except PlanError:
        return False


def _resolve_plan(config: ExperimentConfig) -> Any:
    from planning.plan import Plan

    if config.plan:
        plan = Plan.load(config.plan)
        if config.task and config.task != plan.task:
            raise ConfigError(f"{config.plan}: the plan is for task {plan.task!r}, not {config.task!r}")
        if config.example and config.example != plan.scene.example.name:
            raise ConfigError(
                f"{config.plan}: the plan is for example {plan.scene.example.name!r}, not {config.example!r} "
                "(a plan fixes the start and goal: leave out --example, or plan that example)"
            )
        return plan
    if not config.task:
        raise ConfigError("give a plan file (--plan) or a task to plan for")
    from sim.scene import make_scene

    try:
        from planning import plan_scene
    except ImportError as e:
        raise ConfigError(
            f"no planner available ({e}); make a plan with `fvrs plan` and pass --plan"
        ) from None
    example = config.example or "paper"
    logger.info("planning %s example %s", config.task, example)
    return plan_scene(make_scene(config.task, example), seed=config.seed)


ProgressFn = Callable[[dict[str, StrategyProgress]], None]


def run_experiment(config: ExperimentConfig, progress: ProgressFn | None = None, poll_s: float = 1.0) -> Path:
    """Run (or resume) an experiment and return its run directory.

    ``progress`` is called about every ``poll_s`` seconds with
    :func:`read_progress`'s snapshot. Raises :class:`FvrsError` subclasses for bad
    configs, broken checkpoints (before anything is trained) and when agents fail (after
    the others have finished). The run directory is locked for the whole call: a second
    process running the same directory gets :class:`~learning.rundir.RunLockedError`.
    """
    from learning import provenance

    with contextlib.ExitStack() as held:
        run, cfg = prepare_run(config, held)
        pending = [(s, i) for s in cfg.strategies for i in range(cfg.agents) if _pending(run, cfg, s, i)]
        if cfg.resume:
            check_checkpoints(run, cfg, pending)
        session = provenance.start_session(run, cfg.device)
        try:
            _train(run, cfg, pending, progress, poll_s)
        except KeyboardInterrupt:
            provenance.end_session(run, session, interrupted=True)
            raise ExperimentInterrupted(
                f"every agent stopped at its last checkpoint; --resume --out {run} continues the run"
            ) from None
        provenance.end_session(run, session)
    return run


def _pending(run: Path, cfg: ExperimentConfig, strategy: str, index: int) -> bool:
    done = rundir.agent_dir(run, strategy, index) / rundir.DONE
    return not done.exists() or needs_more_training(rundir.read_json(done), cfg)


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped an experiment; its message says how to continue it."""


def check_checkpoints(run: Path, cfg: ExperimentConfig, agents: list[tuple[str, int]]) -> None:
    """Check the checkpoint and replay buffer of each of ``agents`` before any is resumed.

    A broken agent (a refused or unreadable checkpoint, a buffer that does not match it)
    is a :class:`~learning.checkpoint.CheckpointError` naming it; with
    ``cfg.restart_broken`` its directory is removed instead, so that it starts from
    scratch (the same seeds, so the same agent as in a fresh run) and the others continue.
    """
    from learning import checkpoint

    slack = cfg.train.checkpoint_every * cfg.train.max_rollout_steps
    broken: list[str] = []
    for s, i in agents:
        adir = rundir.agent_dir(run, s, i)
        try:
            checkpoint.check_agent(adir, slack, agent=f"agent {s} #{i}")
        except checkpoint.CheckpointError as e:
            if not cfg.restart_broken:
                broken.append(str(e))
                continue
            logger.warning("%s; restarting it from scratch (--restart-broken)", e)
            shutil.rmtree(adir)
    if broken:
        more = f" (and {len(broken) - 1} more)" if len(broken) > 1 else ""
        raise checkpoint.CheckpointError(
            f"{broken[0]}{more}; rerun with --resume --restart-broken --out {run} to restart the broken "
            "agent(s) from scratch, the others continue"
        )


def _train(
    run: Path,
    cfg: ExperimentConfig,
    pending: list[tuple[str, int]],
    progress: ProgressFn | None,
    poll_s: float,
) -> None:
    """Train the ``pending`` agents on the configured executor; raise AgentFailedError if any failed."""
    workers = cfg.workers or os.cpu_count() or 1
    logger.info("%s: %d agents to train on %d workers (%s)", run, len(pending), workers, cfg.executor)

    def poll() -> None:
        if progress is not None:
            progress(read_progress(run))

    t0 = time.perf_counter()
    if pending:
        from learning import executors

        if cfg.executor == "ray":
            failures = executors.run_ray(
                str(run), pending, workers, cfg.address, cfg.max_retries, poll, poll_s
            )
        else:
            failures = executors.run_local(str(run), pending, workers, cfg.max_retries, poll, poll_s)
    else:
        failures = {}
    poll()
    logger.info("%s: finished in %.1f s", run, time.perf_counter() - t0)
    if failures:
        (s, i), msg = next(iter(failures.items()))
        error_file = rundir.agent_dir(run, s, i) / ERROR_FILE
        see = f" (see {error_file})" if error_file.is_file() else ""
        raise AgentFailedError(
            f"{len(failures)} agent(s) failed, e.g. {s} #{i}: {msg}{see}; rerun with --resume --out {run}"
        )


class AgentFailedError(FvrsError, RuntimeError):
    """Some agents of an experiment raised an error or their workers kept dying."""
