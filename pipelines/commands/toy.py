"""``fvrs toy``: the discrete toy example of paper Sec. 5.1 (Fig. 1): reward and Q tables, a figure, JSON."""

from __future__ import annotations

import argparse
import json

from sim.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "toy",
        help="the discrete toy example (paper Fig. 1): rewards and Q tables of no shaping, PB-RS, FV-RS",
        description="A chain MDP: start in the middle, actions left/right/grab, the flag at 'finish'. Two "
        "rollouts (always right, always left) are the only data; Q of pi(s) = right is evaluated on them for "
        "the sparse, PB-RS and FV-RS rewards. See shaping/toy.py for the exact setup.",
    )
    p.add_argument("--states", type=int, default=7, help="cells of the chain (default 7)")
    p.add_argument("--finish", type=int, default=None, help="the flag's cell (default: states - 2)")
    p.add_argument(
        "--start", type=int, default=None, help="the start cell (default: the middle, states // 2)"
    )
    p.add_argument("--episode-steps", type=int, default=4, help="steps of each rollout (default 4)")
    p.add_argument("--gamma", type=float, default=0.7, help="discount gamma = gamma~ (paper: 0.7)")
    p.add_argument("--plot", metavar="FILE.png", help="save a figure like paper Fig. 1 (b, c)")
    p.add_argument(
        "--json", action="store_true", help="print everything as one JSON object instead of tables"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from shaping.theory import check_compatible
    from shaping.toy import ACTIONS, SHAPINGS, ToyConfig, toy_mdp, toy_results

    cfg = ToyConfig(
        n_states=args.states,
        finish=args.finish,
        start=args.start,
        episode_steps=args.episode_steps,
        gamma=args.gamma,
    )
    try:
        cfg.validate()
    except ValueError as e:
        raise ConfigError(str(e)) from None
    res = toy_results(cfg)
    res["final_volume"] = {}
    for name in SHAPINGS:
        c = check_compatible(toy_mdp(cfg, "none"), toy_mdp(cfg, name))
        res["final_volume"][name] = {
            "volume": sorted(c.shaped_volume),
            "compatible_with_sparse": c.compatible,
        }
    if args.plot:
        from shaping.figures import save_png, toy_figure

        save_png(toy_figure(cfg), args.plot)
    if args.json:
        print(json.dumps(res, sort_keys=True))
        return 0
    c = res["config"]
    print(
        f"toy chain: {c['n_states']} cells, start {c['start']}, flag at {c['finish']}, gamma {c['gamma']}, "
        f"two {c['episode_steps']}-step rollouts (always right, always left)"
    )
    for key, title in (
        ("rewards", "reward R(s, a)"),
        ("q", "Q(s, a) of pi(s) = right, from the two rollouts"),
    ):
        for name in SHAPINGS:
            print(f"\n{title}, {name}:")
            print("  state " + " ".join(f"{a:>7}" for a in ACTIONS))
            for s, row in res[key][name].items():
                mark = " S" if int(s) == c["start"] else " F" if int(s) == c["finish"] else "  "
                print(f"  {s:>3}{mark} " + " ".join(f"{row[a] + 0.0:7.3f}" for a in ACTIONS))
    print("\noptimal final volume (value iteration):")
    for name, v in res["final_volume"].items():
        print(f"  {name:>4}: {v['volume']}  compatible with the sparse MDP: {v['compatible_with_sparse']}")
    if args.plot:
        print(f"\nfigure: {args.plot}")
    return 0
