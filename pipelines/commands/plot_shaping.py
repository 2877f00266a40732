"""``fvrs plot-shaping PLAN.npz -o FILE.png``: slices of the FV-RS potential Phi_FV over the table (paper Fig. 7)."""

from __future__ import annotations

import argparse

from pipelines.config import field_help
from pipelines.options import integer_at_least, rule_value
from sim.errors import ConfigError
from sim.panda_scene import PANDA_SCALE

PAPER_EE_Z = 0.14  # m: the end effector's height in the paper's Fig. 7 slices (the sphere scene)


def register(sub: argparse._SubParsersAction) -> None:
    from learning.runs.strategies import SHAPING_RULES, ShapingConfig

    p = sub.add_parser(
        "plot-shaping",
        help="slices of Phi_FV over the table for three plan indices (paper Fig. 7)",
        description="Plot Phi_FV over the table's x-y for three plan indices i. By default (paper Fig. 7's "
        "caption) the object is fixed at its planned pose p_i and the end effector moves over the table at a "
        "fixed height; with --vary object the end effector is fixed at its planned position p_i and the "
        "object's x-y moves.",
    )
    p.add_argument("plan", help="plan file (.npz)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.png", help="where to write the PNG")
    p.add_argument(
        "--indices",
        type=int,
        nargs="+",
        default=None,
        help="plan indices (default: at 1/4, 1/2 and 3/4 of the plan)",
    )
    p.add_argument(
        "--vary", choices=("ee", "object"), default="ee", help="which position varies (default ee)"
    )
    p.add_argument(
        "--z",
        type=float,
        default=None,
        help=f"end-effector height with --vary ee, m (default: the paper's {PAPER_EE_Z:g} at the plan's scene scale, "
        f"{PAPER_EE_Z * PANDA_SCALE:g} for the Panda tasks)",
    )
    p.add_argument(  # the config field's help, check and default (the plan's task's)
        "--sigma",
        type=rule_value(SHAPING_RULES["sigma"]),
        default=None,
        help=field_help(ShapingConfig, "sigma"),
    )
    p.add_argument("--resolution", type=integer_at_least(2), default=121, help="grid points per axis")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from learning.runs.strategies import ShapingConfig
    from planning.plan import Plan
    from shaping.figures import potential_slices_figure, save_png
    from sim.panda_scene import length_scale

    plan = Plan.load(args.plan)
    sigma = ShapingConfig(sigma=args.sigma).for_task(plan.task).sigma
    assert sigma is not None  # for_task resolved it
    z = PAPER_EE_Z * length_scale(plan.task) if args.z is None else args.z
    L = len(plan)
    indices = (
        args.indices if args.indices is not None else sorted({(L - 1) // 4, (L - 1) // 2, 3 * (L - 1) // 4})
    )
    bad = [i for i in indices if not 0 <= i < L]
    if bad:
        raise ConfigError(f"--indices {bad} outside the plan's 0..{L - 1}")
    fig = potential_slices_figure(plan, indices, args.vary, z, sigma, args.resolution)
    save_png(fig, args.output)
    height = f", end effector at z {z:g}" if args.vary == "ee" else ""
    print(
        f"wrote {args.output}: Phi_FV slices at plan indices {indices} ({args.vary} varying{height}), "
        f"sigma {sigma:g}, L = {L}"
    )
    return 0
