"""``fvrs plan-check``: validate a plan file (or a plan bank), print its summary, optionally replay a plan in
the simulator."""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan-check",
        help="validate a plan file (or a plan bank) and print its summary",
        description="Loads and validates a plan file (schema, layout, finite states, step limit, start, goal "
        "region) and prints its summary; given a plan bank (`fvrs plan-bank`), validates every plan in it and "
        "prints the bank's summary (configurations, plan lengths, failures). --replay executes the plan's end-effector displacements open-loop in "
        "the SAPIEN env with noise off (a Panda plan's through the env's IK control) and reports the object's "
        "final distance to the goal; it exits with code 1 when the object misses the goal region (2 for an "
        "invalid file).",
    )
    p.add_argument("file", help="the plan file or plan bank (.npz)")
    p.add_argument("--replay", action="store_true", help="replay open-loop in the noise-free simulator")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learning.agents.ddpg_config import DDPGConfig
    from planning.bank import is_bank_file
    from planning.plan import Plan
    from planning.summary import summary_lines
    from shaping.theory import fv_bound_line

    if is_bank_file(args.file):
        return _check_bank(args)
    plan = Plan.load(args.file)
    print(f"{args.file}: valid plan")
    for line in [*summary_lines(plan), fv_bound_line(plan, gamma=DDPGConfig().gamma)]:
        print(line)
    if args.replay:
        from planning.replay import replay_open_loop

        r = replay_open_loop(plan)
        print(
            f"open-loop replay (noise off): final object distance to goal {r.final_distance:.4f}, "
            f"success {r.success}, largest object deviation from the plan {r.max_object_deviation:.4f}"
            + (
                ""
                if r.max_joint_deviation is None
                else f", largest joint deviation {r.max_joint_deviation:.4f} rad (the env's IK control)"
            )
        )
        if not r.success:
            print(
                f"fvrs plan-check: {args.file}: the open-loop replay misses the goal (final distance "
                f"{r.final_distance:.4f} >= tolerance {plan.scene.goal_tolerance:g})",
                file=sys.stderr,
            )
            return 1
    return 0


def _check_bank(args: argparse.Namespace) -> int:
    from planning.bank import PlanBank
    from sim.errors import ConfigError

    if args.replay:
        raise ConfigError(
            f"--replay: {args.file} is a plan bank; --replay replays one plan file (`fvrs plan` writes one)"
        )
    bank = PlanBank.load(args.file)
    print(f"{args.file}: valid plan bank ({len(bank.plans)} plans)")
    for line in bank.summary_lines():
        print(line)
    return 0
