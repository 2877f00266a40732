"""``fvrs video RUN_DIR``: render a test rollout of a trained agent with SAPIEN's renderer."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipelines.options import count_value, seed_value


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "video",
        help="render a test rollout of a trained agent to MP4 (needs a Vulkan device)",
        description="Loads an agent's last checkpoint from a run directory and renders one test episode "
        "(deterministic policy, noise on, up to 300 steps or until success) with SAPIEN's renderer. "
        "Needs a Vulkan device: on a machine without a GPU, Mesa 25 lavapipe from Debian bookworm-backports "
        "(`make vulkan`).",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by fvrs run / fvrs train")
    p.add_argument(
        "--agent",
        default="best",
        help="'best' (the top-ranked agent of all strategies), 'best:STRATEGY', or 'STRATEGY/INDEX' (e.g. fv/0)",
    )
    p.add_argument("-o", "--output", required=True, help="video file to write (.mp4, or .gif)")
    p.add_argument("--seed", type=seed_value, default=0, help="seed of the test episode's noise")
    p.add_argument("--max-steps", type=count_value, default=300, help="episode length limit (control steps)")
    p.add_argument(
        "--fps", type=count_value, default=10, help="frames per second of the video (one frame per step)"
    )
    p.set_defaults(func=run)


def pick_agent(run_dir: Path, spec: str) -> tuple[str, int]:
    """The (strategy, index) that ``--agent`` names in ``run_dir``."""
    from learning.reports.results import load_results, rank_agents
    from sim.errors import ConfigError

    results = load_results(run_dir, include_running=True)
    if spec == "best" or spec.startswith("best:"):
        strategy = spec.partition(":")[2]
        if strategy and strategy not in results:
            raise ConfigError(f"{run_dir}: no strategy {strategy!r}; the run has {', '.join(results)}")
        pool = results[strategy] if strategy else [r for rs in results.values() for r in rs]
        ranked = rank_agents([r for r in pool if r.history])
        if not ranked:
            raise ConfigError(f"{run_dir}: no agent has been tested yet")
        return ranked[0].strategy, ranked[0].index
    strategy, _, index = spec.rpartition("/")
    if not strategy or not index.isdigit():
        raise ConfigError(f"--agent must be best, best:STRATEGY or STRATEGY/INDEX, got {spec!r}")
    if strategy not in results:
        raise ConfigError(f"{run_dir}: no strategy {strategy!r}; the run has {', '.join(results)}")
    return strategy, int(index)


def run(args: argparse.Namespace) -> int:
    from learning.runs import rundir
    from learning.runs.policy import load_policy
    from pipelines.video import render_rollout, write_video
    from planning import Plan
    from sim.builder import make_render_system
    from sim.errors import ConfigError

    run_dir = Path(args.run_dir)
    if not (run_dir / rundir.CONFIG).is_file():
        raise ConfigError(f"{run_dir}: not a run directory (no {rundir.CONFIG})")
    make_render_system()  # fail early, before loading anything, where no Vulkan device exists
    strategy, index = pick_agent(run_dir, args.agent)
    policy = load_policy(run_dir, strategy, index)
    scene = Plan.load(run_dir / rundir.PLAN).scene
    frames, info = render_rollout(scene, policy, seed=args.seed, max_steps=args.max_steps)
    out = write_video(frames, args.output, fps=args.fps)
    print(
        f"agent {strategy}/{index}: {len(frames) - 1} steps, final distance {info['distance']:.3f}, "
        f"success {info['is_success']}"
    )
    print(f"wrote {out}")
    return 0
