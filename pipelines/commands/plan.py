"""``fvrs plan``: plan a scene (OMPL, CasADi, toppra in the kinematic model) and write the plan file."""

from __future__ import annotations

import argparse

from pipelines.options import add_scene_arguments, output_file, scene_from_args, seed_value, writing_file
from sim.panda_scene import PANDA_EXAMPLES
from sim.scene import EXAMPLES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="make a noise-free approximate plan for a start and goal and write it to a plan file",
        description="Plans the end effector's motions (OMPL), the contact phases (CasADi: pushes, or grasp and "
        "carry) and retimes them (toppra, at most 0.1 per axis per control step). The Panda tasks (panda-push, "
        "panda-pick-place) are planned in the arm's 7-D joint space (OMPL with the hand pointing down, CasADi "
        "contact phases mapped to joints by IK, toppra under the joint and end-effector limits, at most 0.025 per "
        "axis per step); their plan files carry the joint trajectory. Writes the plan (.npz), prints its length, "
        "the time per stage and the final object distance to the goal.",
    )
    add_scene_arguments(p, tasks=(*EXAMPLES, *PANDA_EXAMPLES))
    p.add_argument("-o", "--output", required=True, help="plan file to write (.npz)")
    p.add_argument("--seed", type=seed_value, default=0, help="seed of OMPL's sampling (default 0)")
    p.add_argument("--plot", metavar="FILE.png", help="also draw a top view of the plan (paper Fig. 2b)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learning.agents.ddpg_config import DDPGConfig
    from planning.planner import plan_scene
    from planning.summary import summary_lines
    from shaping.theory import fv_bound_line

    output = output_file(args.output, "-o")
    plot = output_file(args.plot, "--plot") if args.plot else None
    scene = scene_from_args(args)
    plan = plan_scene(scene, seed=args.seed)
    with writing_file(output, "-o"):
        out = plan.save(output)
    print(f"wrote {out}")
    for line in [*summary_lines(plan), fv_bound_line(plan, gamma=DDPGConfig().gamma)]:
        print(line)
    if plot is not None:
        from planning.plot import plot_top_view

        with writing_file(plot, "--plot"):
            print(f"wrote {plot_top_view(plan, plot)}")
    return 0
