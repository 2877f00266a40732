"""``fvrs plan-check``: validate a plan file (or a plan bank), print its summary, optionally replay a plan in
the simulator."""

from __future__ import annotations

import argparse
import sys

from pipelines.options import count_value, seed_value
from planning.execution import MODES


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan-check",
        help="validate a plan file (or a plan bank) and print its summary",
        description="Loads and validates a plan file (schema, layout, finite states, step limit, start, goal "
        "region) and prints its summary; given a plan bank (`fvrs plan-bank`), validates every plan in it and "
        "prints the bank's summary (configurations, plan lengths, failures). --replay executes the plan's end-effector displacements open-loop in "
        "the SAPIEN env with noise off (a Panda plan's through the env's IK control) and reports the object's "
        "final distance to the goal; it exits with code 1 when the object misses the goal region (2 for an "
        "invalid file). --execute MODE runs the plan (every plan of a bank) in noisy episodes with a controller "
        "and no learning, as the pure-planning baselines of a bank run do: closed (the end effector steered "
        "along the plan's path), open (its displacements replayed), lift (closed, then the end effector "
        "lifted clear of the box; push tasks) or replan (lift, planning again from the observed box when it "
        "strays from the plan; push), and prints the success at the episodes' end and at any time and d_a.",
    )
    p.add_argument("file", help="the plan file or plan bank (.npz)")
    p.add_argument("--replay", action="store_true", help="replay open-loop in the noise-free simulator")
    p.add_argument(
        "--execute", metavar="MODE", choices=MODES, help=f"run the plans in the noisy env: {', '.join(MODES)}"
    )
    p.add_argument(
        "--episodes",
        type=count_value,
        metavar="INT",
        help="with --execute: noisy episodes per plan (default: 30 for a plan file, 1 per configuration of a bank)",
    )
    p.add_argument(
        "--seed", type=seed_value, default=0, metavar="INT", help="with --execute: the noise's seed"
    )
    p.add_argument(
        "--noise",
        type=float,
        default=None,
        metavar="FLOAT",
        help="with --execute: the probability of a random step (default: each plan's scene's)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learning.agents.ddpg_config import DDPGConfig
    from planning.bank import is_bank_file
    from planning.plan import Plan
    from planning.summary import summary_lines
    from shaping.theory import fv_bound_line
    from sim.errors import ConfigError

    for option, value in (("--episodes", args.episodes), ("--noise", args.noise)):
        if value is not None and args.execute is None:
            raise ConfigError(f"{option}: a setting of --execute, which is not given")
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
    if args.execute:
        _execute(args, [plan], 30)
    return 0


def _execute(args: argparse.Namespace, plans: list, default_episodes: int) -> None:
    """Print what ``--execute`` measures on ``plans``: their success in noisy episodes, without learning."""
    from planning.execution import execute_plans

    episodes = default_episodes if args.episodes is None else args.episodes
    o = execute_plans(plans, args.execute, episodes_per_config=episodes, seed=args.seed, noise_p=args.noise)
    tolerance = plans[0].scene.goal_tolerance
    print(o.summary())
    print(
        f"d_a {o.d_a:.3f} m is {'below' if o.d_a < tolerance else 'not below'} the goal tolerance {tolerance:g} "
        f"(the paper's success criterion)"
    )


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
    if args.execute:
        _execute(args, bank.plans, 1)
    return 0
