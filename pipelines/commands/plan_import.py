"""``fvrs plan-import``: turn a state sequence made elsewhere into a validated plan file."""

from __future__ import annotations

import argparse

from pipelines.options import add_scene_arguments, output_file, scene_from_args, writing_file


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan-import",
        help="turn states from another planner or a demonstration (.npy/.csv) into a plan file",
        description="Reads an L x D state sequence (.npy, or .csv with an optional header of layout names), "
        "brings it into the task's state layout (full layout, or only the compared coordinates with an "
        "upright object), validates it against the scene (start, goal region, step limit) and writes a plan.",
    )
    p.add_argument("states", help="the state sequence: STATES.npy or STATES.csv")
    p.add_argument(
        "--task", required=True, choices=["push", "pick-place"], help="the task the states are for"
    )
    add_scene_arguments(p, task_positional=False)
    p.add_argument("-o", "--output", required=True, help="plan file to write (.npz)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from planning.importer import import_plan
    from sim.scene import Scene

    output = output_file(args.output, "-o")
    scene = scene_from_args(args, task=args.task)
    assert isinstance(scene, Scene), "--task offers the sphere tasks only"
    plan = import_plan(args.states, scene)
    with writing_file(output, "-o"):
        out = plan.save(output)
    print(f"wrote {out}: {len(plan)} states, {args.task}, example {scene.example.name}")
    print(f"final object distance to goal: {plan.final_distance:.4f} (tolerance {scene.goal_tolerance})")
    return 0
