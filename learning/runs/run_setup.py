"""Run preparation: create a run directory or reopen one to resume, and check what a resume may change.

:func:`prepare_run` resolves the plan (a file, or planning the task's example) and the
settings left to the plan's task (the shaping width sigma, the success distance), writes
the run directory's ``config.json`` and ``plan.npz`` and takes its lock; on resume it
reads the stored config, applies the changes :func:`resumed_config` allows, and
:func:`check_checkpoints` checks every agent to continue before any is trained.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from learning.agents.ddpg_config import ARM_SCALE_SETTINGS
from learning.config.files import option_name
from learning.runs import rundir
from learning.runs.experiment_config import HASHED_FILES, ExperimentConfig, read_run_config
from learning.runs.resources import check_resources
from sim import PANDA_ENV_IDS
from sim.errors import ConfigError

logger = logging.getLogger(__name__)


def prepare_run(config: ExperimentConfig, held: contextlib.ExitStack) -> tuple[Path, ExperimentConfig]:
    """Create (or, with ``resume``, reopen) the run directory; return it and the config to run.

    The run directory's lock (:func:`learning.runs.rundir.locked`) is entered on ``held``: the
    caller holds it until ``held`` closes. ``config.json`` stores the plan and the run
    directory relative to itself (``plan.npz``, ``.``), so a moved run still reads.
    """
    if config.out:
        _check_out_name(config.out)
    if config.resume:
        return _reopen_run(config, held)
    config.validate()  # again: fields may have been assigned since the config was built
    check_resources(config)
    if config.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError("--device cuda: torch sees no CUDA device on this machine")
    if config.out:
        rundir.check_new_run_dir(config.out)
    if config.plans:
        return _prepare_universal_run(config, held)
    plan = _resolve_plan(config)
    run = Path(config.out) if config.out else Path("runs") / rundir.new_run_name(plan.task)
    with _new_run(run, held):
        if not (run / rundir.PLAN).exists() or not _same_plan(plan, run / rundir.PLAN):
            plan.save(run / rundir.PLAN)
        # The settings left to the task (the shaping width, the success distance) as config.json records them.
        resolved = dataclasses.replace(
            config,
            plan=str(run / rundir.PLAN),
            task=plan.task,
            example=plan.scene.example.name,
            out=str(run),
        ).for_task(plan.task)
        rundir.atomic_write_json(run / rundir.CONFIG, _stored_dict(resolved))
    return run, resolved


@contextlib.contextmanager
def _new_run(run: Path, held: contextlib.ExitStack) -> Iterator[None]:
    """Create run directory ``run`` and hold its lock on ``held`` while the body writes it (refused if it
    holds a run, before and after the lock: another process may have written one while we waited)."""
    if (run / rundir.CONFIG).exists():
        raise ConfigError(f"{run}: already holds a run; use --resume to continue it or another --out")
    with rundir.writing(run):
        run.mkdir(parents=True, exist_ok=True)
        rundir.check_no_links(run)
        held.enter_context(rundir.locked(run))
        if (run / rundir.CONFIG).exists():  # written while we waited for the directory
            raise ConfigError(f"{run}: already holds a run; use --resume to continue it or another --out")
        yield


TEST_BANK_CONFIGS = 100  # configurations of the held-out bank a universal run makes when none is given
TEST_BANK_SEED_OFFSET = 1  # its seed: the training bank's + this


def _reopen_run(config: ExperimentConfig, held: contextlib.ExitStack) -> tuple[Path, ExperimentConfig]:
    """:func:`prepare_run` with ``resume``: the run in ``config.out``, checked, locked, its budget extended."""
    if not config.out:
        raise ConfigError("--resume needs --out RUN_DIR")
    run = Path(config.out)
    if not (run / rundir.CONFIG).is_file():
        raise ConfigError(f"{run}: not a run directory to resume (no {rundir.CONFIG})")
    rundir.check_no_links(run)
    stored = read_run_config(run)
    resumed = resumed_config(stored, config, run)
    check_plan_hash(run)
    check_resources(resumed)
    with rundir.writing(run):
        held.enter_context(rundir.locked(run))
        if resumed.train.rollouts != stored.train.rollouts:
            logger.info("%s: rollout budget extended to %d", run, resumed.train.rollouts)
            rundir.atomic_write_json(run / rundir.CONFIG, _stored_dict(resumed))
    return run, resumed


def _prepare_universal_run(
    config: ExperimentConfig, held: contextlib.ExitStack
) -> tuple[Path, ExperimentConfig]:
    """:func:`prepare_run` of a run on a plan bank (``--plans``): the run directory holds both banks."""
    from planning.bank import PlanBank

    bank = PlanBank.load(config.plans)
    if config.task and config.task != bank.task:
        raise ConfigError(f"{config.plans}: the bank is for task {bank.task!r}, not {config.task!r}")
    dataclasses.replace(config, task=bank.task).validate()  # the checks that need the task
    if not bank.plans:
        raise ConfigError(f"{config.plans}: the bank holds no planned configuration")
    test = PlanBank.load(config.test_plans) if config.test_plans else None
    if test is not None:
        _check_test_bank(config.test_plans, test, bank)
    run = Path(config.out) if config.out else Path("runs") / rundir.new_run_name(f"{bank.task}-plans")
    with _new_run(run, held):
        bank.save(run / rundir.PLANS)
        if test is None:
            test = _make_test_bank(bank, config.workers)
        test.save(run / rundir.TEST_PLANS)
        # A test is one noisy episode of every held-out configuration; agents train to the budget (their
        # success on the held-out configurations against transitions is the result).
        evaluation = dataclasses.replace(config.eval, episodes=len(test.plans), halt_on_success=False)
        resolved = dataclasses.replace(
            config,
            plans=str(run / rundir.PLANS),
            test_plans=str(run / rundir.TEST_PLANS),
            task=bank.task,
            out=str(run),
            eval=evaluation,
        ).for_task(bank.task)
        rundir.atomic_write_json(run / rundir.CONFIG, _stored_dict(resolved))
    return run, resolved


def _check_test_bank(path: str, test: Any, bank: Any) -> None:
    """Refuse a held-out bank of another task, without a plan, or drawn with the training bank's seed."""
    if test.task != bank.task:
        raise ConfigError(
            f"{path}: the test bank is for task {test.task!r}, the training bank for {bank.task!r}"
        )
    if not test.plans:
        raise ConfigError(f"{path}: the test bank holds no planned configuration")
    if test.family is not None and bank.family is not None and test.seed == bank.seed:
        raise ConfigError(
            f"{path}: the test bank was drawn with the training bank's seed {bank.seed}, so it holds the training "
            "configurations; make it with another --seed"
        )


def _make_test_bank(bank: Any, workers: int) -> Any:
    from planning.bank import make_bank

    seed = bank.seed + TEST_BANK_SEED_OFFSET
    logger.info(
        "planning the held-out test bank: %d configurations of %s, seed %d",
        TEST_BANK_CONFIGS,
        bank.task,
        seed,
    )
    return make_bank(bank.task, TEST_BANK_CONFIGS, seed, workers=workers or None)


def _stored_dict(config: ExperimentConfig) -> dict[str, Any]:
    """``config`` as ``config.json`` holds it: the plan (or the plan banks) and the run directory relative to
    the run, and the SHA-256 of each of those files (:func:`check_plan_hash`)."""
    run = Path(config.out)
    fixed: dict[str, Any] = {"out": ".", "resume": False, "restart_broken": False}
    if config.plans:
        fixed |= {"plans": rundir.PLANS, "test_plans": rundir.TEST_PLANS}
    else:
        fixed["plan"] = rundir.PLAN
    hashes = {key: _sha256(run / name) for key, name in HASHED_FILES.items() if (run / name).is_file()}
    return config.to_dict() | fixed | hashes


def _sha256(path: Path) -> str:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def check_plan_hash(run: Path) -> None:
    """Refuse a run whose ``plan.npz`` (a universal run: ``plans.npz``, ``test_plans.npz``) is not the file
    its agents were trained on (config.json's hash).

    Runs written before fvrs recorded the hash pass.
    """
    stored = rundir.read_json(run / rundir.CONFIG)
    for key, name in HASHED_FILES.items():
        recorded = stored.get(key)
        if recorded is None:
            continue
        path = run / name
        if not path.is_file():
            raise ConfigError(f"{run}: {name} is missing; the run's agents were trained on it")
        found = _sha256(path)
        if found != recorded:
            raise ConfigError(
                f"{run}: {name} is not the {'plan' if name == rundir.PLAN else 'plan bank'} this run was "
                f"trained on (SHA-256 {found[:12]}..., "
                f"{rundir.CONFIG} records {str(recorded)[:12]}...); put the run's own file back, or train "
                "the new one in a new run"
            )


def _check_out_name(out: str) -> None:
    """Refuse a run directory name that the run's files could not record (not valid UTF-8)."""
    try:
        out.encode("utf-8")
    except UnicodeEncodeError:
        shown = out.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
        raise ConfigError(
            f"--out {shown}: the name is not valid UTF-8, which config.json and the reports cannot record; "
            "choose a UTF-8 name"
        ) from None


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

# Settings whose default is the task's (ExperimentConfig.for_task); None in a requested config means "as stored".
LEFT_TO_THE_TASK = (
    "shaping.sigma",
    "eval.success_distance",
    *(f"ddpg.{name}" for name in ARM_SCALE_SETTINGS),
)


def resumed_config(stored: ExperimentConfig, requested: ExperimentConfig, run: Path) -> ExperimentConfig:
    """The config a resume of ``run`` runs: ``stored`` with ``requested``'s changes that are safe.

    Safe are the execution settings (:data:`CHANGEABLE_ON_RESUME`) and a larger
    ``train.rollouts``, which extends the run (agents that stopped at the old budget
    continue from their checkpoints). Empty ``plan``, ``task`` and ``example`` mean "as
    stored", and so do the settings left to the task (:data:`LEFT_TO_THE_TASK` ``None``: the
    stored config holds the value its run used). Any other difference is a ConfigError naming the options, what the run has
    and what was asked, so that nothing given is ignored silently.
    """
    have, want = _flat(stored.to_dict()), _flat(requested.to_dict())
    refused = []
    for key, value in want.items():
        if key in CHANGEABLE_ON_RESUME or value == have.get(key):
            continue
        if key in ("plan", "plans", "test_plans", "task", "example") and value == "":
            continue
        if key in LEFT_TO_THE_TASK and value is None:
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
    return option_name(cls, section, name) or dotted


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
    from sim.panda_scene import make_panda_scene
    from sim.scene import make_scene

    make = make_panda_scene if config.task in PANDA_ENV_IDS else make_scene
    try:
        from planning import plan_scene
    except ImportError as e:
        raise ConfigError(
            f"no planner available ({e}); make a plan with `fvrs plan` and pass --plan"
        ) from None
    example = config.example or "paper"
    logger.info("planning %s example %s", config.task, example)
    return plan_scene(make(config.task, example), seed=config.seed)


def check_checkpoints(run: Path, cfg: ExperimentConfig, agents: list[tuple[str, int]]) -> None:
    """Check the checkpoint and replay buffer of each of ``agents`` before any is resumed.

    A broken agent (a refused or unreadable checkpoint, a buffer that does not match it)
    is a :class:`~learning.runs.checkpoint.CheckpointError` naming it; with
    ``cfg.restart_broken`` its directory is removed instead, so that it starts from
    scratch (the same seeds, so the same agent as in a fresh run) and the others continue.
    """
    from learning.runs import checkpoint
    from learning.runs.strategies import parse_strategy

    broken: list[str] = []
    for s, i in agents:
        adir = rundir.agent_dir(run, s, i)
        strat = parse_strategy(s, cfg.shaping, cfg.plan_replay)
        rows = 1 + (strat.her_k if strat.mode in ("her", "l2e") and strat.plan_replay != "none" else 0)
        slack = cfg.train.checkpoint_every * cfg.train.max_rollout_steps * rows
        try:
            identity = rundir.agent_identity(s, i, cfg.seed)
            checkpoint.check_agent(adir, slack, agent=f"agent {s} #{i}", identity=identity)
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
