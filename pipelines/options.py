"""Command-line options shared by the commands that pick a scene (task, example or coordinates)."""

from __future__ import annotations

import argparse

from sim.scene import EXAMPLES, Scene, make_scene


def add_scene_arguments(parser: argparse.ArgumentParser, task_positional: bool = True) -> None:
    """Add TASK, --example, --ee-start, --object-start, --goal, --noise and --substeps to ``parser``."""
    if task_positional:
        parser.add_argument("task", choices=list(EXAMPLES), help="the manipulation task")
    names = sorted({n for ex in EXAMPLES.values() for n in ex})
    parser.add_argument(
        "--example",
        default=None,
        help=f"named start/goal ({', '.join(names)}; default: paper unless coordinates are given)",
    )
    parser.add_argument(
        "--ee-start", metavar="X,Y,Z", help="end-effector start (world frame, table top z = 0)"
    )
    parser.add_argument("--object-start", metavar="X,Y", help="object start on the table")
    parser.add_argument("--goal", metavar="X,Y", help="object goal on the table")
    parser.add_argument(
        "--noise", type=float, default=None, help="probability of a random step (default 0.1)"
    )
    parser.add_argument(
        "--substeps", type=int, default=None, help="physics substeps per control step (default 10)"
    )


def scene_from_args(args: argparse.Namespace, task: str | None = None) -> Scene:
    """The validated scene that the parsed scene options describe."""
    from pipelines.cli import parse_vec

    coords = {
        "ee_start": parse_vec(args.ee_start, 3, "--ee-start") if args.ee_start else None,
        "object_start": parse_vec(args.object_start, 2, "--object-start") if args.object_start else None,
        "goal": parse_vec(args.goal, 2, "--goal") if args.goal else None,
    }
    example = args.example
    if example is None and not all(v is not None for v in coords.values()):
        example = "paper"
    return make_scene(task or args.task, example, noise_p=args.noise, substeps=args.substeps, **coords)
