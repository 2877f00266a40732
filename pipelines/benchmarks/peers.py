"""``fvrs bench peers``: fvrs's agents against Stable-Baselines3 TD3 and TQC (with HER, and on FV-RS), same protocol.

For one task and example it plans (as ``fvrs run`` does: ``plan_scene`` with the seed), trains
A agents of fvrs's own DDPG per strategy (``--strategies``, default ``fv``) and A agents of
each SB3 peer (``--peers``: ``td3-her``, SB3's TD3 with ``HerReplayBuffer`` on the
goal-conditioned env; ``td3-fv``, SB3's TD3 on the same plan's FV-RS reward through
``PlanShapingWrapper``; also ``td3-pb`` and ``td3-none``; and ``tqc-her-zoo``, ``td3-her-zoo``,
sb3-contrib's TQC and TD3 with HER and rl-zoo3's tuned settings for Fetch, :mod:`learning.runs.zoo`), every agent with at most N rollouts
of length uniform on 1..300, tested every E rollouts on M episodes by the same test code and
halted once consistently successful (:mod:`learning.runs.peers`). ``--fvrs-run DIR`` takes fvrs's
agents from a finished run instead, with its plan and protocol.

Writes into ``--out``: ``report.md`` (one table: rollouts to success quartiles, best d_a,
transitions and wall time per method), ``top_quartile.png``, ``success_fraction.png``,
``summary.json``, ``plan.npz``, each peer agent's result under ``peers/`` and fvrs's run
directory under ``fvrs/``. ``--resume`` continues an interrupted comparison: finished agents are
kept, fvrs's agents and each unfinished SB3 agent continue from their checkpoints (an SB3 agent's,
:class:`learning.runs.peers.PeerCheckpoint`, is written after each of its tests). ``--resume --fvrs-run
DIR`` puts another finished fvrs run of the same plan and protocol (another learner, say) in the
place of the one a comparison was started with, keeping its SB3 agents.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import os
import shlex
import time
from pathlib import Path
from typing import Any

from pipelines.benchmarks import RUN_OPTION_DEFAULTS, run_options
from pipelines.options import seed_value
from pipelines.progress import add_progress_arguments, run_with_progress

NAME = "peers"
HELP = (
    "fvrs's agents against Stable-Baselines3 TD3 + HER (SB3's defaults or rl-zoo3's tuned settings), TQC + HER "
    "(tuned) and TD3 on the FV-RS reward, same protocol and tests: "
    "one table (rollouts to success, best d_a, transitions, wall time) and one figure"
)

PEER_LABELS = {
    "td3-her": "SB3 TD3+HER",
    "td3-fv": "SB3 TD3 fv",
    "td3-pb": "SB3 TD3 pb",
    "td3-none": "SB3 TD3 none",
    "tqc-her-zoo": "SB3 TQC+HER (zoo-tuned)",
    "td3-her-zoo": "SB3 TD3+HER (zoo-tuned)",
}
# What a command line gives when --fvrs-run does not supply it.
DEFAULTS = {**RUN_OPTION_DEFAULTS, "strategies": "fv"}
# Options that must agree with --fvrs-run's run (they define the task or the tests).
PROTOCOL_OPTIONS = {
    "task": "task",
    "example": "example",
    "eval_every": "eval.every",
    "test_episodes": "eval.episodes",
    "strategies": "strategies",
}


PEERS_DEFAULT = "td3-her,td3-fv"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("task", nargs="?", choices=["push", "pick-place"], help="the task (default: push)")
    p.add_argument("--example", help="named start/goal (default: paper)")
    p.add_argument("--agents", type=int, help="agents per method (default: 4; paper: 40)")
    p.add_argument("--rollouts", type=int, help="rollout budget per agent (default: 300)")
    p.add_argument("--eval-every", type=int, help="E: test every this many rollouts (default: 20)")
    p.add_argument(
        "--test-episodes", type=int, help="M: test episodes per evaluation (default: 30, as the paper)"
    )
    p.add_argument(
        "--seed", type=seed_value, help="the one seed of planning, fvrs's agents and the peers (default: 0)"
    )
    p.add_argument(
        "--peers",
        default=PEERS_DEFAULT,
        help="comma-separated SB3 peers: td3-her, td3-fv, td3-pb, td3-none (SB3's own settings), tqc-her-zoo, "
        "td3-her-zoo (rl-zoo3's tuned Fetch settings, read from the installed rl_zoo3) (default: td3-her,td3-fv)",
    )
    p.add_argument(
        "--strategies",
        help="fvrs's strategies trained beside the peers with the same budget (default: fv; e.g. fv,pb,none)",
    )
    p.add_argument(
        "--fvrs-run",
        metavar="DIR",
        help="take fvrs's agents, plan and protocol from this finished run (fvrs run/train) instead of training "
        "them; --agents, --rollouts and --seed then default to the run's",
    )
    p.add_argument("--workers", type=int, default=0, help="agents trained in parallel (default 0: all cores)")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        metavar="INT",
        help="torch threads of each SB3 agent (default 1: one agent per core); the zoo's peers, with their "
        "minibatches of 1,024 to 2,048 rows, train faster on more; keep workers x threads within the cores",
    )
    p.add_argument(
        "--executor",
        choices=["local", "ray"],
        default="local",
        help="where fvrs's agents and the SB3 peers train: a local process pool or Ray (default: local)",
    )
    p.add_argument(
        "--address",
        default="",
        help="with --executor ray: the Ray cluster's address, every node seeing --out (default: a local Ray)",
    )
    p.add_argument(
        "--max-retries",
        type=int,
        default=3,
        help="times an agent whose worker died is restarted from its checkpoint (default: 3)",
    )
    add_progress_arguments(p)
    p.add_argument(
        "--out", help="a new or empty output directory (default: runs/peers-<task>-<example>-<time>)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the comparison in --out with the options it was started with: fvrs's agents resume "
        "from their checkpoints, finished peer agents are kept, unfinished ones continue from their checkpoint "
        "after their last test; with --fvrs-run DIR a comparison started with --fvrs-run takes fvrs's agents "
        "from another finished run of the same plan and protocol (e.g. another learner) and keeps its peers",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    from sim.errors import ConfigError

    t0 = time.perf_counter()
    if args.resume:
        args = _resumed_args(args)
    peers = _peer_methods(args.peers)
    _check_counts(args)
    _check_executor(args)
    _require_sb3()
    import numpy as np
    import torch

    from learning.runs import rundir
    from planning.plan import Plan

    torch.set_num_threads(1)  # one agent per core, as fvrs's workers
    fvrs_cfg = _read_fvrs_run(args.fvrs_run) if args.fvrs_run else None
    opts = _resolve(args, fvrs_cfg)
    _check_zoo(peers, opts["task"])
    out = (
        Path(args.out)
        if args.out
        else Path("runs") / rundir.new_run_name(f"peers-{opts['task']}-{opts['example']}")
    )
    resuming = bool(args.resume) and (out / rundir.PLAN).is_file()
    if not args.resume:
        _check_out(out)
    train, evaluation = _protocol(opts, fvrs_cfg)
    if fvrs_cfg is None:
        # Validated before planning.
        experiment = _experiment_config(opts, out, train, evaluation, args)
        # fvrs's run continues where it stopped (a run directory written before the stop).
        experiment = dataclasses.replace(experiment, resume=(out / "fvrs" / rundir.CONFIG).is_file())
        plan = Plan.load(out / rundir.PLAN) if resuming else _plan(opts, out)
    else:
        experiment = None
        plan = Plan.load(Path(args.fvrs_run) / rundir.PLAN)
        if resuming and not np.array_equal(Plan.load(out / rundir.PLAN).states, plan.states):
            raise ConfigError(
                f"--fvrs-run {args.fvrs_run}: its plan differs from the one the peers in {out} trained on"
            )
        with rundir.writing(out):
            rundir.atomic_write(out / rundir.PLAN, (Path(args.fvrs_run) / rundir.PLAN).read_bytes())
    if not args.resume or getattr(args, "replaced_fvrs_run", False):  # once every option has been checked
        with rundir.writing(out):
            rundir.atomic_write_json(
                out / OPTIONS, {"options": opts, "peers": peers, "fvrs_run": args.fvrs_run}
            )

    from learning.runs.provenance import (
        has_invocation_records,
        invocations_note,
        read_invocations,
        wall_time_s,
    )

    # a comparison resumed from before fvrs recorded its calls: their time is unknown
    unrecorded = resuming and not has_invocation_records(out / "peers")
    methods = _train_methods(args, out, opts, peers, experiment, train, evaluation)

    from learning.reports.report import outcome_line

    records = read_invocations(out / "peers")
    # this call's planning (before its record started) added to the earlier calls'
    wall = wall_time_s(records[:-1]) + time.perf_counter() - t0
    when = invocations_note(records) + ("; earlier calls not recorded, not counted" if unrecorded else "")
    paths, rows, agent_s = _write_comparison(
        out, out, plan, opts, peers, args.fvrs_run, methods, train, evaluation, wall, when
    )
    print(
        f"{plan.task} {plan.scene.example.name}: {wall:.0f} s {when}; SB3 agents' training summed: {agent_s:.0f} s"
    )
    for name, row in rows.items():
        print(outcome_line(name, row) + f", {row['median_transitions']:.0f} transitions per agent (median)")
    print(f"report: {paths['report']}")
    return {
        "task": plan.task,
        "example": plan.scene.example.name,
        "agents": opts["agents"],
        "rollouts": opts["rollouts"],
        "wall_s": round(wall, 1),
        "out": str(out),
        "report": str(paths["report"]),
        "figure": str(paths["top_quartile"]),
        "methods": rows,
    }


def _write_comparison(
    out: Path,
    report_dir: Path,
    plan: Any,
    opts: dict[str, Any],
    peers: list[str],
    fvrs_run: str | None,
    methods: dict[str, Any],
    train: Any,
    evaluation: Any,
    wall: float,
    when: str,
) -> tuple[dict[str, Path], dict[str, dict[str, Any]], float]:
    """Write the report of comparison ``out`` (its ``methods``, ``wall`` seconds counted as ``when`` says) into
    ``report_dir``; its paths, table rows and the SB3 agents' training time summed."""
    from learning.reports.peers import method_row, write_comparison
    from learning.runs.provenance import library_versions, machine

    agent_s = sum(r.wall_s for name, m in methods.items() if name in PEER_LABELS.values() for r in m.agents)
    about = {
        "task": plan.task,
        "example": plan.scene.example.name,
        "scene": _scene_line(plan),
        "command": _command(opts, peers, fvrs_run, out),
        "wall_s": round(wall, 1),
        "invocations": when,
        "peers_train_s": round(agent_s, 1),
        "protocol": {
            "every": evaluation.every,
            "episodes": evaluation.episodes,
            "max_steps": evaluation.max_steps,
            "success_distance": evaluation.for_task(plan.task).success_distance,
            "min_rollout_steps": train.min_rollout_steps,
            "max_rollout_steps": train.max_rollout_steps,
            "seed": opts["seed"],
        },
        "machine": machine(),
        "versions": {
            **library_versions(),
            "stable-baselines3": importlib.metadata.version("stable-baselines3"),
        },
    }
    paths = write_comparison(report_dir, methods, about)
    return paths, {name: method_row(m) for name, m in methods.items()}, agent_s


def write_stored_report(
    run_dir: str | Path, out_dir: str | Path | None = None, include_running: bool = True
) -> dict[str, Path]:
    """Write the report of the comparison in ``run_dir`` (``fvrs bench peers --out``) as it stands, into
    ``out_dir`` (default ``run_dir``): its finished agents and, with ``include_running``, those still
    training or stopped, fvrs's from their metrics and the SB3 ones from their checkpoints (their tests up
    to the last); ``fvrs report RUN_DIR``. Returns the written paths; a ConfigError when ``run_dir`` holds no
    comparison."""
    from learning.runs import rundir
    from learning.runs.peers import stopped_peer
    from learning.runs.provenance import invocations_note, read_invocations, wall_time_s
    from planning.plan import Plan
    from sim.errors import ConfigError

    out = Path(run_dir)
    if not (out / OPTIONS).is_file() or not (out / rundir.PLAN).is_file():
        raise ConfigError(f"{out}: not a comparison of fvrs bench peers (no {OPTIONS} and {rundir.PLAN})")
    resumed = _resumed_args(argparse.Namespace(out=str(out), fvrs_run=None, peers=PEERS_DEFAULT))
    peers = _peer_methods(resumed.peers)
    fvrs_cfg = _read_fvrs_run(resumed.fvrs_run) if resumed.fvrs_run else None
    opts = _resolve(resumed, fvrs_cfg)
    train, evaluation = _protocol(opts, fvrs_cfg)
    fvrs_dir, source = (
        (out / "fvrs", "fvrs/") if fvrs_cfg is None else (Path(resumed.fvrs_run), resumed.fvrs_run)
    )
    plan = Plan.load(out / rundir.PLAN)
    methods = _fvrs_methods(fvrs_dir, source, include_running) if (fvrs_dir / rundir.CONFIG).is_file() else {}
    for m in peers:
        agents: dict[int, tuple[dict[str, Any], bool]] = {}  # index: (result, finished)
        for i in range(opts["agents"]):
            kept = _peer_path(out, m, i, ".json")
            if kept.is_file():
                agents[i] = (_finished_peer(kept), True)
            elif include_running:
                so_far = stopped_peer(
                    m, plan, _peer_path(out, m, i, ".ckpt"), index=i, seed=opts["seed"], train=train,
                    evaluation=evaluation,
                )  # fmt: skip
                if so_far is not None:
                    agents[i] = (so_far.to_dict(), False)
        if agents:
            methods[PEER_LABELS[m]] = _peer_record(m, agents, train.rollouts)
    records = read_invocations(out / "peers")
    paths, _, _ = _write_comparison(
        out,
        Path(out_dir) if out_dir is not None else out,
        plan,
        opts,
        peers,
        resumed.fvrs_run,
        methods,
        train,
        evaluation,
        wall_time_s(records),
        invocations_note(records),
    )
    return paths


OPTIONS = Path("peers") / "options.json"  # the options a comparison was started with, for --resume
# What each call of a comparison gives anew (not stored for --resume): where it takes fvrs's agents from
# (--fvrs-run, checked against the comparison) and where and how its agents train.
CALLER_OPTIONS = "--fvrs-run, --workers, --threads, --executor, --address, --max-retries"


def _resumed_args(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` with the options stored in ``--out`` (:data:`CALLER_OPTIONS` stay the caller's); any other
    option given with ``--resume`` is a ConfigError."""
    from sim.errors import ConfigError

    if not args.out:
        raise ConfigError("--resume needs --out DIR, the comparison to continue")
    path = Path(args.out) / OPTIONS
    if not path.is_file():
        raise ConfigError(f"--out {args.out}: no comparison to resume there (no {OPTIONS})")
    given = [k for k in DEFAULTS if getattr(args, k, None) is not None]
    if args.peers != PEERS_DEFAULT:
        given.append("peers")
    if given:
        names = ", ".join("task" if k == "task" else "--" + k.replace("_", "-") for k in given)
        raise ConfigError(
            f"--resume takes every option from {path} (but {CALLER_OPTIONS}); leave out {names}"
        )
    stored = _read_json_file(path)
    try:
        fvrs_run, options, peers = stored["fvrs_run"], dict(stored["options"]), list(stored["peers"])
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(
            f"{path}: expected the comparison's options, fvrs_run and peers ({type(e).__name__}: {e})"
        ) from None
    if args.fvrs_run is not None:
        if fvrs_run is None:
            raise ConfigError(
                f"--fvrs-run with --resume: the comparison in {args.out} trained its own fvrs agents (fvrs/); "
                "it takes no other run's"
            )
        fvrs_run = args.fvrs_run  # checked against the comparison's protocol and plan in run()
    values = {k: ",".join(v) if isinstance(v, list) else v for k, v in options.items()}
    return argparse.Namespace(
        **{
            **vars(args),
            **values,
            "peers": ",".join(str(m) for m in peers),
            "fvrs_run": fvrs_run,
            "replaced_fvrs_run": fvrs_run != stored["fvrs_run"],
        }
    )


def _read_json_file(path: Path) -> Any:
    """The content of a JSON file of the comparison (plain JSON: nothing in it runs); a ConfigError naming
    it when it is unreadable or malformed."""
    from learning.runs import rundir
    from sim.errors import ConfigError

    try:
        return rundir.read_json(path)
    except (OSError, ValueError) as e:  # JSON and Unicode errors are ValueErrors
        raise ConfigError(f"{path}: unreadable or malformed JSON ({type(e).__name__}: {e})") from None


def _peer_methods(text: str) -> list[str]:
    from sim.errors import ConfigError

    methods = [m.strip() for m in text.split(",") if m.strip()]
    if not methods:
        raise ConfigError(f"--peers: expected one or more of {', '.join(PEER_LABELS)}, got {text!r}")
    for m in methods:
        if m not in PEER_LABELS:
            raise ConfigError(
                f"--peers: unknown peer {m!r}: expected one or more of {', '.join(PEER_LABELS)}"
            )
    if len(set(methods)) != len(methods):
        raise ConfigError(f"--peers: expected distinct peers, got {text!r}")
    return methods


def _check_counts(args: argparse.Namespace) -> None:
    from sim.errors import ConfigError

    for name in ("agents", "rollouts", "eval_every", "test_episodes"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise ConfigError(f"--{name.replace('_', '-')}: expected 1 or more, got {v}")


def _check_executor(args: argparse.Namespace) -> None:
    """``--workers``, ``--max-retries`` and ``--address`` (only with ``--executor ray``)."""
    from sim.errors import ConfigError

    if args.workers < 0:
        raise ConfigError(f"--workers: expected 0 (all cores) or more, got {args.workers}")
    if args.threads < 1:
        raise ConfigError(f"--threads: expected 1 or more, got {args.threads}")
    if args.max_retries < 0:
        raise ConfigError(f"--max-retries: expected 0 or more, got {args.max_retries}")
    if args.address and args.executor != "ray":
        raise ConfigError(f"--address {args.address}: a Ray cluster's address; it needs --executor ray")


def _require_sb3() -> None:
    from sim.errors import MissingDependencyError

    try:
        import learning.runs.peers  # noqa: F401 - SB3 is an optional dependency
    except ImportError as e:
        raise MissingDependencyError(
            f"fvrs bench peers needs Stable-Baselines3 ({e}): pip install -e '.[peers]'"
        ) from None


def _check_zoo(peers: list[str], task: str) -> None:
    """The zoo-tuned peers' settings and algorithms can be had (before anything trains): a one-line error
    naming what is missing otherwise."""
    from learning.runs.peers import PEER_METHODS, tqc_class
    from learning.runs.zoo import zoo_settings

    methods = [PEER_METHODS[m] for m in peers]
    if any(m.zoo for m in methods):
        zoo_settings(task)
    if any(m.algo == "tqc" for m in methods):
        tqc_class()


def _read_fvrs_run(run_dir: str) -> Any:
    from learning.reports.results import load_results
    from learning.runs import rundir
    from learning.runs.experiment_config import read_run_config
    from sim.errors import ConfigError

    run = Path(run_dir)
    if not (run / rundir.CONFIG).is_file():
        raise ConfigError(f"--fvrs-run {run}: no fvrs run there (no {rundir.CONFIG})")
    if not (run / rundir.PLAN).is_file():
        raise ConfigError(f"--fvrs-run {run}: the run has no {rundir.PLAN}")
    cfg = read_run_config(run)
    running = [
        f"{r.strategy} #{r.index}"
        for lst in load_results(run, include_running=True).values()
        for r in lst
        if not r.finished
    ]
    finished = sum(len(lst) for lst in load_results(run).values())
    if running or finished < cfg.agents * len(cfg.strategies):
        raise ConfigError(
            f"--fvrs-run {run}: {finished} of {cfg.agents * len(cfg.strategies)} agents have finished; finish the "
            f"run first (fvrs train --resume --out {run})"
        )
    return cfg


def _resolve(args: argparse.Namespace, fvrs_cfg: Any) -> dict[str, Any]:
    """The options in force: given ones, else the run's (with --fvrs-run), else the defaults."""
    from learning.config.files import split_list
    from sim.errors import ConfigError

    given = {k: getattr(args, k) for k in DEFAULTS}
    if fvrs_cfg is None:
        opts = {k: DEFAULTS[k] if v is None else v for k, v in given.items()}
        opts["strategies"] = split_list(str(opts["strategies"]))
        return opts
    run_values = run_options(fvrs_cfg)
    for name, field_name in PROTOCOL_OPTIONS.items():
        v = given[name]
        if name == "strategies" and v is not None:
            v = split_list(v)
        if v is not None and v != run_values[name]:
            label = "task" if name == "task" else "--" + name.replace("_", "-")
            raise ConfigError(
                f"{label} {_shown(v)} contradicts the {field_name} {_shown(run_values[name])} of --fvrs-run "
                f"{args.fvrs_run}: the run fixes it; leave the option out"
            )
    return {k: run_values[k] if v is None or k in PROTOCOL_OPTIONS else v for k, v in given.items()}


def _protocol(opts: dict[str, Any], fvrs_cfg: Any) -> tuple[Any, Any]:
    """The comparison's training and test settings (:class:`~learning.runs.training.TrainConfig`,
    :class:`~learning.runs.evaluation.EvalConfig`): from the resolved options ``opts``, or those of
    ``--fvrs-run``'s run (``fvrs_cfg``) with the rollout budget of ``opts``."""
    from learning.runs.evaluation import EvalConfig
    from learning.runs.training import TrainConfig

    if fvrs_cfg is None:
        return TrainConfig(rollouts=opts["rollouts"]), EvalConfig(
            every=opts["eval_every"], episodes=opts["test_episodes"]
        )
    return dataclasses.replace(fvrs_cfg.train, rollouts=opts["rollouts"]), fvrs_cfg.eval


def _shown(v: Any) -> str:
    return ",".join(v) if isinstance(v, list) else str(v)


def _command(opts: dict[str, Any], peers: list[str], fvrs_run: str | None, out: Path) -> str:
    """The command line that reruns this comparison."""
    parts = ["fvrs", "bench", "peers", opts["task"], "--example", opts["example"]]
    for name in ("agents", "rollouts", "eval_every", "test_episodes", "seed"):
        parts += ["--" + name.replace("_", "-"), str(opts[name])]
    parts += ["--peers", ",".join(peers)]
    parts += ["--fvrs-run", fvrs_run] if fvrs_run else ["--strategies", ",".join(opts["strategies"])]
    return shlex.join([*parts, "--out", str(out)])


def _check_out(out: Path) -> None:
    from sim.errors import ConfigError

    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"--out {out}: exists and is not an empty directory; give a new or empty directory")


def _experiment_config(
    opts: dict[str, Any], out: Path, train: Any, evaluation: Any, args: argparse.Namespace
) -> Any:
    from learning.runs import rundir
    from learning.runs.experiment_config import ExperimentConfig

    return ExperimentConfig(
        plan=str(out / rundir.PLAN),
        task=opts["task"],
        example=opts["example"],
        strategies=tuple(opts["strategies"]),
        agents=opts["agents"],
        seed=opts["seed"],
        out=str(out / "fvrs"),
        workers=args.workers,
        executor=args.executor,
        address=args.address,
        max_retries=args.max_retries,
        train=train,
        eval=evaluation,
    )


def _plan(opts: dict[str, Any], out: Path) -> Any:
    from learning.runs import rundir
    from planning import plan_scene
    from sim.scene import make_scene

    scene = make_scene(opts["task"], opts["example"])  # an unknown example is a ConfigError
    t0 = time.perf_counter()
    plan = plan_scene(scene, seed=opts["seed"])
    with rundir.writing(out):
        plan.save(out / rundir.PLAN)
    print(
        f"planned {opts['task']} example {opts['example']}: L = {len(plan)} states in {time.perf_counter() - t0:.2f} s, "
        f"final object distance {plan.final_distance:.4f}",
        flush=True,
    )
    return plan


def _train_methods(
    args: argparse.Namespace,
    out: Path,
    opts: dict[str, Any],
    peers: list[str],
    experiment: Any,
    train: Any,
    evaluation: Any,
) -> dict[str, Any]:
    """fvrs's agents (trained as ``experiment`` says, or taken from ``--fvrs-run`` when it is None) and the
    SB3 ``peers``, both on the executor of ``--executor``: one call of the comparison, a record of
    ``peers/invocations.json`` (the comparison's wall time is its calls' summed)."""
    from learning.runs import rundir
    from learning.runs.experiment import AgentFailedError, ExperimentInterrupted
    from learning.runs.provenance import recorded_invocation

    # fvrs train's own hint (--resume --out DIR/fvrs) would continue only fvrs's part
    hint = f"fvrs bench peers --resume --out {out} continues the comparison"
    methods = {}
    try:
        with rundir.writing(out):
            (out / "peers").mkdir(parents=True, exist_ok=True)
        with recorded_invocation(out / "peers"), _executor_connection(args, hint):
            if experiment is not None:
                print(
                    f"fvrs DDPG {','.join(experiment.strategies)}: {opts['agents']} agent(s) each, up to "
                    f"{opts['rollouts']} rollouts",
                    flush=True,
                )
                methods.update(_fvrs_methods(_train_fvrs(experiment, args), source="fvrs/"))
            else:
                methods.update(_fvrs_methods(Path(args.fvrs_run), source=str(args.fvrs_run)))
            methods.update(_train_peers(peers, out, opts, train, evaluation, args))
    except KeyboardInterrupt:
        raise ExperimentInterrupted(f"finished agents are kept; {hint}") from None
    except AgentFailedError as e:
        raise AgentFailedError(e.failures, hint) from None
    return methods


def _executor_connection(args: argparse.Namespace, hint: str) -> Any:
    """With ``--executor ray``: one Ray connection for fvrs's agents and the peers (a cluster that cannot be
    joined is a one-line error ending with ``hint``); nothing with the local pool."""
    import contextlib

    if args.executor != "ray":
        return contextlib.nullcontext()
    from learning.runs import executors

    workers = args.workers or os.cpu_count() or 1
    return executors.ray_connection(args.address, workers, f"{hint} once the cluster takes this machine")


def _train_fvrs(cfg: Any, args: argparse.Namespace) -> Path:
    from learning.reports.report import write_report

    run_dir = run_with_progress(
        cfg, show=not args.no_progress, every_s=args.progress_every, title="fvrs bench peers: fvrs's agents"
    )
    write_report(run_dir, None, include_running=False)
    return Path(run_dir)


def _fvrs_methods(run_dir: Path, source: str, include_running: bool = False) -> dict[str, Any]:
    from learning.reports.peers import MethodRecord
    from learning.reports.results import load_results
    from learning.runs.experiment_config import read_run_config

    cfg = read_run_config(run_dir)
    learner = getattr(cfg, cfg.algo)
    settings = {
        k: v for k, v in dataclasses.asdict(learner).items() if k != "device" and not isinstance(v, dict)
    }
    out = {}
    for strategy, agents in load_results(run_dir, include_running=include_running).items():
        out[f"fvrs {cfg.algo.upper()} {strategy}"] = MethodRecord(
            agents, cfg.train.rollouts, {"strategy": strategy, **settings}, source
        )
    return out


def _train_peers(
    methods: list[str], out: Path, opts: dict[str, Any], train: Any, evaluation: Any, args: argparse.Namespace
) -> dict[str, Any]:
    """Train the SB3 agents of ``methods`` that have no result in ``out`` yet, on the executor of
    ``--executor`` (:func:`learning.runs.executors.run_jobs`, as fvrs's agents); their records."""
    from learning.runs import executors
    from learning.runs.experiment import AgentFailedError
    from learning.runs.peers import checkpointed_tests

    keys = [(m, i) for i in range(opts["agents"]) for m in methods]
    workers = max(1, min(args.workers or os.cpu_count() or 1, len(keys)))
    print(f"SB3 peers {','.join(methods)}: {opts['agents']} agent(s) each on {workers} worker(s)", flush=True)
    done: dict[tuple[str, int], dict[str, Any]] = {}
    for m, i in keys:  # agents an earlier invocation of this comparison finished are kept (--resume)
        kept = _peer_path(out, m, i, ".json")
        if kept.is_file():
            done[(m, i)] = _finished_peer(kept)
    if done:
        print(f"  {len(done)} peer agent(s) already finished, kept", flush=True)
    lines = _PeerLines(out, train.rollouts)
    jobs = [_peer_job(out, key, opts, train, evaluation, args.threads) for key in keys if key not in done]
    for job in jobs:
        # a checkpoint of another format is refused before anything trains, as fvrs's agents' broken ones are
        checkpointed_tests(job.args["checkpoint_dir"])
        lines.watch(job.key)

    def finished(key: tuple[str, int], d: dict[str, Any]) -> None:
        done[key] = d
        lines.finished(key, d)

    failures = executors.run_jobs(
        jobs, args.executor, workers, args.max_retries, lines.poll, address=args.address, on_result=finished
    )
    if failures:
        (m, i), msg = next(iter(failures.items()))
        raise AgentFailedError(f"{len(failures)} peer agent(s) failed, e.g. {m} #{i}: {msg}", "")
    return {
        PEER_LABELS[m]: _peer_record(
            m, {i: (done[(m, i)], True) for i in range(opts["agents"])}, train.rollouts
        )
        for m in methods
    }


def _peer_record(method: str, agents: dict[int, tuple[dict[str, Any], bool]], rollouts: int) -> Any:
    """The report's :class:`~learning.reports.peers.MethodRecord` of peer ``method``: ``agents`` maps each
    agent's index to its result (:meth:`learning.runs.peers.PeerOutcome.to_dict`) and whether it finished;
    the settings are the last agent's."""
    from learning.reports.peers import MethodRecord
    from learning.reports.results import AgentResult

    results = [AgentResult.from_dict(PEER_LABELS[method], i, d, finished=f) for i, (d, f) in agents.items()]
    settings = agents[max(agents)][0]["settings"]
    return MethodRecord(results, rollouts, settings, f"peers/{method}/")


def _peer_path(out: Path, method: str, index: int, suffix: str) -> Path:
    """A peer agent's file in the comparison, absolute (workers and Ray nodes run elsewhere): ``.json``, its
    result; ``.ckpt``, its checkpoint directory after each test (a stop loses little)."""
    return (out / "peers" / method / f"{index:03d}{suffix}").absolute()


def _peer_job(
    out: Path, key: tuple[str, int], opts: dict[str, Any], train: Any, evaluation: Any, threads: int = 1
) -> Any:
    """The executor's job (:class:`learning.runs.executors.Job`, plain data) that trains SB3 agent ``key`` on
    ``threads`` torch threads."""
    from learning.runs import executors, rundir

    method, index = key
    result = str(_peer_path(out, method, index, ".json"))
    args = {
        "method": method,
        "index": index,
        "plan": str((out / rundir.PLAN).absolute()),
        "seed": opts["seed"],
        "train": dataclasses.asdict(train),
        "evaluation": dataclasses.asdict(evaluation),
        "checkpoint_dir": str(_peer_path(out, method, index, ".ckpt")),
        "result_file": result,
        "threads": threads,
    }
    return executors.Job(key, "peer", args, done=result)


class _PeerLines:
    """The lines printed of the SB3 agents: where each continues from its checkpoint and each of its tests
    (read from the progress files of those training, :func:`learning.runs.peers.read_peer_progress`), then
    its end. Tests not seen while an agent trained are printed when it ends."""

    def __init__(self, out: Path, budget: int) -> None:
        self.out, self.budget = out, budget
        self.watched: set[tuple[str, int]] = set()
        self.start: dict[tuple[str, int], str] = {}  # the start of each agent's progress file seen last
        self.shown: dict[tuple[str, int], int] = {}  # the rollouts of each agent's last test printed

    def watch(self, key: tuple[str, int]) -> None:
        """Follow agent ``key`` (about to be started): its progress file of an earlier call is dropped."""
        from learning.runs.peers import PROGRESS_FILE

        (_peer_path(self.out, *key, ".ckpt") / PROGRESS_FILE).unlink(missing_ok=True)
        self.watched.add(key)

    def poll(self) -> None:
        from learning.runs.peers import read_peer_progress

        for key in sorted(self.watched):
            progress = read_peer_progress(_peer_path(self.out, *key, ".ckpt"))
            if progress is None:
                continue
            if progress.start != self.start.get(key):  # started (or restarted after its worker died)
                self.start[key] = progress.start
                self.shown[key] = -1 if progress.resumed_after is None else progress.resumed_after
                if progress.resumed_after is not None:
                    best = min(
                        (d for r, d in progress.tests if r <= progress.resumed_after), default=float("nan")
                    )
                    print(
                        f"  {_label(key)}: continues from its checkpoint after {progress.resumed_after} "
                        f"rollouts (best d_a {best:.3f})",
                        flush=True,
                    )
            self._tests(key, progress.tests)

    def _tests(self, key: tuple[str, int], tests: Any) -> None:
        """One line per test, so that an SB3 agent training for half an hour shows it is alive."""
        for rollouts, d_a in tests:
            if rollouts > self.shown.get(key, -1):
                best = min(d for r, d in tests if r <= rollouts)
                print(
                    f"  {_label(key)}: rollout {rollouts}/{self.budget}, d_a {d_a:.3f} (best {best:.3f})",
                    flush=True,
                )
                self.shown[key] = rollouts

    def finished(self, key: tuple[str, int], d: dict[str, Any]) -> None:
        self.watched.discard(key)
        self._tests(key, [(h["rollouts"], h["d_a"]) for h in d["history"]])
        best = min((h["d_a"] for h in d["history"]), default=float("nan"))
        print(
            f"  {_label(key)}: {d['rollouts']} rollouts, {d['transitions']} transitions, "
            f"to success {d['rollouts_to_success'] if d['rollouts_to_success'] is not None else '-'}, "
            f"best d_a {best:.3f}, {d['wall_s']:.0f} s",
            flush=True,
        )


def _label(key: tuple[str, int]) -> str:
    return f"{PEER_LABELS[key[0]]} #{key[1]}"


def _finished_peer(path: Path) -> dict[str, Any]:
    """A finished peer agent's result (``peers/<method>/<i>.json``, plain JSON); a ConfigError naming the file
    when it is not one, with what to do."""
    from learning.reports.results import AgentResult
    from sim.errors import ConfigError

    d = _read_json_file(path)
    try:
        if not isinstance(d, dict):
            raise TypeError(f"expected a table of the agent's result, found {type(d).__name__}")
        if not isinstance(d.get("settings"), dict):
            raise TypeError(f"settings: expected a table, found {type(d.get('settings')).__name__}")
        AgentResult.from_dict("peer", 0, d)  # every field it reads is of the right kind
    except (KeyError, TypeError, ValueError) as e:
        raise ConfigError(
            f"{path}: not a finished peer agent's result ({type(e).__name__}: {e}); remove it to train the agent "
            "again"
        ) from None
    return d


def _scene_line(plan: Any) -> str:
    sc, ex = plan.scene, plan.scene.example
    obj = "box" if sc.task == "push" else "disk"

    def xyz(v: Any) -> str:
        return ", ".join(f"{x:g}" for x in v)

    return (
        f"Task **{sc.task}**, example **{ex.name}**: end effector from ({xyz(ex.ee_start)}), {obj} from "
        f"({xyz(ex.object_start)}) to the goal ({xyz(ex.goal)}) within {sc.goal_tolerance:g}; noise "
        f"{sc.noise_p:g} of the steps random. Plan: L = {len(plan)} states, final object distance "
        f"{plan.final_distance:.4f}."
    )
