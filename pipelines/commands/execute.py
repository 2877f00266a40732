"""``fvrs execute RUN``: run a plan bank run's trained universal agent on a new start and goal of its task."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from pipelines.options import count_value, output_file, parse_vec, seed_value, writing_file
from sim.errors import ConfigError
from sim.panda_scene import PANDA_EXAMPLES
from sim.scene import EXAMPLES

if TYPE_CHECKING:
    from learning.runs.execute import TaskOutcome
    from sim.panda_scene import PandaScene
    from sim.scene import Scene

TASKS = (*EXAMPLES, *PANDA_EXAMPLES)


def register(sub: argparse._SubParsersAction) -> None:
    examples = {**EXAMPLES, **PANDA_EXAMPLES}
    names = "; ".join(f"{task}: {', '.join(examples[task])}" for task in TASKS)
    p = sub.add_parser(
        "execute",
        help="run a universal agent of a plan bank run (fvrs train --plans) on a new start and goal",
        description="Plans the configuration given (a named example, or the object's --start and --goal; it "
        "must lie within the task family the run's training bank was drawn from), then runs the trained "
        "universal agent on that plan: l2e agents see the plan, her agents the goal. It runs --episodes noisy "
        "episodes with the deterministic policy as the run's test episodes do (each to its end, at most the "
        "run's test steps) and prints the plan's length and planning time, the success at the episodes' end "
        "and at any time, the mean d_a and median final distance to the goal, and whether d_a is below the "
        "run's success distance (the paper's criterion). Agents of a per-plan run know only their own task: "
        "watch them with fvrs video.",
        epilog="example: fvrs execute runs/push-bank --start 0.2,-0.3 --goal 0.8,0.4 --episodes 30",
    )
    p.add_argument("run_dir", metavar="RUN", help="a plan bank run directory written by fvrs train --plans")
    p.add_argument(
        "--strategy", default="l2e", help="the strategy whose agent executes the task, as the run names it"
    )
    p.add_argument("--agent", type=seed_value, default=0, help="which agent of the strategy (0-based)")
    p.add_argument(
        "--task", choices=list(TASKS), default=None, help="the task (default: the run's; another is refused)"
    )
    p.add_argument(
        "--example",
        metavar="NAME",
        default=None,
        help=f"a named start and goal instead of coordinates ({names}); --start, --goal override its own",
    )
    p.add_argument(
        "--ee-start",
        metavar="X,Y,Z",
        help="end-effector start, world frame with the table top at z = 0 (default: the --example's, else the "
        "paper example's: -0.6,0.5,0.09 for push and pick-place)",
    )
    p.add_argument("--start", metavar="X,Y", help="the object's start on the table")
    p.add_argument("--goal", metavar="X,Y", help="the object's goal on the table")
    p.add_argument("--episodes", type=count_value, default=30, help="noisy test episodes to run")
    p.add_argument("--seed", type=seed_value, default=0, help="seed of the episodes' noise")
    p.add_argument("--plan-seed", type=seed_value, default=0, help="seed of the planner (OMPL's sampling)")
    p.add_argument(
        "--video",
        metavar="PATH",
        help="also render one episode (seeded with --seed) to this .mp4 or .gif file; needs a Vulkan device, "
        "skipped with a message where none exists",
    )
    p.set_defaults(func=run)


def _coordinates(text: str | None, n: int, option: str) -> tuple[float, ...] | None:
    return None if text is None else parse_vec(text, n, option)


def scene_from_options(args: argparse.Namespace, task: str) -> Scene | PandaScene:
    """The scene ``--example``, ``--ee-start``, ``--start`` and ``--goal`` describe for ``task``."""
    from sim.panda_scene import make_panda_scene
    from sim.scene import make_scene

    ee_start = _coordinates(args.ee_start, 3, "--ee-start")
    start = _coordinates(args.start, 2, "--start")
    goal = _coordinates(args.goal, 2, "--goal")
    if args.example is None and (start is None or goal is None):
        missing = " and ".join(o for o, v in (("--start X,Y", start), ("--goal X,Y", goal)) if v is None)
        raise ConfigError(f"give {missing} (the object's start and goal), or --example NAME")
    example = args.example or "paper"
    make = make_panda_scene if task in PANDA_EXAMPLES else make_scene
    try:
        return make(task, example, ee_start=ee_start, object_start=start, goal=goal)  # type: ignore[arg-type]
    except ConfigError as e:
        if ee_start is None and "end-effector start" in str(e):
            raise ConfigError(
                f"{e}; the end effector starts where the {example} example's does unless --ee-start X,Y,Z says "
                "otherwise"
            ) from None
        raise


def run(args: argparse.Namespace) -> int:
    from learning.runs.execute import execute_task
    from learning.runs.policy import read_bank_run_config
    from sim.errors import MissingDependencyError

    run_dir = Path(args.run_dir)
    cfg = read_bank_run_config(run_dir)
    if args.task is not None and args.task != cfg.task:
        raise ConfigError(f"--task {args.task}: the agents of {run_dir} were trained on {cfg.task}")
    scene = scene_from_options(args, cfg.task)
    video = output_file(args.video, "--video") if args.video else None
    if video is not None and not video.parent.is_dir():
        raise ConfigError(f"--video {video}: no folder {video.parent} to write it in")
    no_video = ""
    if video is not None:
        from sim.builder import make_render_system

        try:
            make_render_system()  # before the episodes: where no Vulkan device exists, say so at the end
        except MissingDependencyError as e:
            no_video = str(e)
    outcome = execute_task(
        run_dir,
        scene,
        strategy=args.strategy,
        index=args.agent,
        episodes=args.episodes,
        seed=args.seed,
        plan_seed=args.plan_seed,
    )
    for line in outcome_lines(outcome):
        print(line)
    if video is not None and no_video:
        print(f"fvrs execute: video skipped: {no_video}", file=sys.stderr)
    elif video is not None:
        print(_render(outcome, video))
    return 0


def outcome_lines(o: TaskOutcome) -> list[str]:
    """What ``fvrs execute`` prints of an outcome."""
    ex, n = o.scene.example, o.episodes
    kind = "plan-conditioned" if o.policy.family == "plan" else "goal-conditioned"
    criterion = "yes" if o.consistently_successful else "no"
    return [
        f"agent {o.policy.strategy}/{o.policy.index} of {o.run} ({o.policy.task}, {kind}), configuration "
        f"{ex.name}: end effector {_point(ex.ee_start)}, object {_point(ex.object_start)} -> goal {_point(ex.goal)}",
        f"plan: {len(o.plan)} states, planned in {o.plan_time_s:.2f} s (seed {o.plan_seed})",
        f"{n} episode(s), noise seed {o.seed}, at most {o.max_steps} steps each:",
        f"  success at the end: {o.successes}/{n} ({o.tested.success_rate:.0%}); at any time: "
        f"{o.successes_any_time}/{n} ({o.tested.success_any_rate:.0%})",
        f"  final distance to the goal: mean d_a {o.d_a:.3f} m, median {o.median_distance:.3f} m",
        f"  consistently successful (d_a < {o.success_distance:g} m, the paper's criterion): {criterion}",
    ]


def _point(v: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"


def _render(o: TaskOutcome, path: Path) -> str:
    """Render one episode of the outcome's agent on its plan to ``path``; the line to print."""
    from pipelines.video import render_rollout, write_video

    frames, info = render_rollout(
        o.plan.scene, o.policy.task_policy(o.plan), seed=o.seed, max_steps=o.max_steps, stop_on_success=False
    )
    with writing_file(path, "--video"):
        out = write_video(frames, path)
    return (
        f"wrote {out} (one episode, seed {o.seed}: {len(frames) - 1} steps, final distance "
        f"{info['distance']:.3f} m, success {info['is_success']})"
    )
