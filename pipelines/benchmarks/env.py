"""``fvrs bench env``: control steps per second of each env, bare and wrapped for shaping, against raw physics.

Every variant is timed in the same process, in turn within each repeat (bare, wrapped,
unwrapped, raw, then again); rates are the best of the repeats, and the wrapped/bare ratio
is the median of the ratios within each repeat. On a busy machine the ratios, not the
rates, are what carries over.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import sapien

import sim
from pipelines.benchmarks.panda_env import run_panda
from pipelines.options import count_value
from planning.handmade import straight_plan
from shaping.rewards import Mode
from shaping.wrapper import PlanShapingWrapper
from sim.layout import EE
from sim.tabletop_env import TabletopEnv

NAME = "env"
HELP = (
    "control steps/s of each env (noise on, default substeps), bare and through PlanShapingWrapper, "
    "against raw scene.step() on the same scene and motion, divided by the substeps"
)
# Goals: the env >= 0.5 of raw physics; wrapped for shaping, >= 0.85 of the bare env's steps/s.
GOAL_RATIO = 0.5
WRAPPED_GOAL_RATIO = 0.85


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--steps", type=count_value, default=3000, help="control steps measured per env and repeat"
    )
    p.add_argument(
        "--repeats",
        type=count_value,
        default=7,
        help="timings per variant, the variants run in turn within each repeat (rates: the best)",
    )
    p.add_argument(
        "--shaping",
        choices=("fv", "pb", "none"),
        default="fv",
        help="mode of the PlanShapingWrapper timed against the bare env (the straight plan of the paper example)",
    )


def _timings(fns: dict[str, Callable[[int], None]], n: int, repeats: int) -> dict[str, list[float]]:
    """Seconds of each function per repeat, the functions run in turn within each repeat."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(n)
            times[name].append(time.perf_counter() - t0)
    return times


def measure(env_id: str, steps: int, repeats: int, shaping: Mode = "fv") -> dict:
    """Steps/s of one registered env: bare (``gym.make``), wrapped for shaping, unwrapped, raw physics; ratios."""
    env = gym.make(env_id, max_episode_steps=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.1, 0.1, size=(steps, 3)).astype(np.float32)
    base = env.unwrapped
    if not isinstance(base, TabletopEnv):
        raise TypeError(f"{env_id} is not a fvrs tabletop env (got {type(base).__name__})")
    # The wrapped env is a second instance of the same env, so both replay the same episode.
    plan = straight_plan(base.desc)
    wrapped = PlanShapingWrapper(gym.make(env_id, max_episode_steps=10**9), plan, mode=shaping)

    def run_env(n: int) -> None:
        env.reset(seed=0)
        for a in actions[:n]:
            env.step(a)

    def run_wrapped(n: int) -> None:
        wrapped.reset(seed=0)
        for a in actions[:n]:
            wrapped.step(a)

    def run_unwrapped(n: int) -> None:
        base.reset(seed=0)
        for a in actions[:n]:
            base.step(a)

    scene, ee_body = base.physics.scene, base.physics.ee_body
    substeps = base.desc.control.substeps
    # The raw baseline replays the env's own end-effector motion (noise included), with every
    # substep's kinematic target built beforehand: only set_kinematic_target + scene.step() remain.
    base.reset(seed=0)
    targets, prev = [], base.start_state[EE].astype(np.float64)
    for a in actions:
        obs = base.step(a)[0][EE].astype(np.float64)
        targets += [sapien.Pose(prev + f * (obs - prev)) for f in base._fractions]
        prev = obs

    def run_raw(n: int) -> None:
        base.reset(seed=0)
        for pose in targets[: n * substeps]:
            ee_body.set_kinematic_target(pose)
            scene.step()

    times = _timings(
        {"env": run_env, "wrapped": run_wrapped, "unwrapped": run_unwrapped, "raw": run_raw}, steps, repeats
    )
    rates = {name: steps / min(t) for name, t in times.items()}  # best of the repeats
    env_rate, wrapped_rate, raw_rate = rates["env"], rates["wrapped"], rates["raw"]  # raw: control steps/s
    # The wrapped/bare ratio pairs the two runs of each repeat, which ran seconds apart under the same
    # load, and takes the median over repeats: steadier on a busy machine than a ratio of two bests.
    paired = float(np.median(np.divide(times["env"], times["wrapped"])))
    return {
        "substeps": substeps,
        "env_steps_per_s": round(env_rate, 1),
        "wrapped_steps_per_s": round(wrapped_rate, 1),
        "unwrapped_steps_per_s": round(rates["unwrapped"], 1),
        "raw_physics_control_steps_per_s": round(raw_rate, 1),
        "raw_scene_steps_per_s": round(raw_rate * substeps, 1),
        "ratio": round(env_rate / raw_rate, 3),
        "ratio_unwrapped": round(rates["unwrapped"] / raw_rate, 3),
        "wrapped_ratio": round(paired, 3),
        "shaping": shaping,
        "plan_length": len(plan),
    }


def run(args: argparse.Namespace) -> dict:
    results = {}
    for task, env_id in sim.ENV_IDS.items():
        r = measure(env_id, args.steps, args.repeats, args.shaping)
        results[task] = r
        print(
            f"{env_id}: {r['env_steps_per_s']:.0f} control steps/s through gym.make "
            f"({r['unwrapped_steps_per_s']:.0f} unwrapped); raw physics {r['raw_scene_steps_per_s']:.0f} "
            f"scene.step()/s / {r['substeps']} substeps = {r['raw_physics_control_steps_per_s']:.0f}/s; "
            f"ratio {r['ratio']:.2f} ({r['ratio_unwrapped']:.2f} unwrapped)"
        )
        print(
            f"{env_id} through PlanShapingWrapper ({r['shaping']}, straight plan, L = {r['plan_length']}): "
            f"{r['wrapped_steps_per_s']:.0f} control steps/s; {r['wrapped_ratio']:.3f} x the bare env's "
            "(median over repeats of the paired ratio)"
        )
    wrapped_met = all(r["wrapped_ratio"] >= WRAPPED_GOAL_RATIO for r in results.values())
    print(
        f"goal (wrapped >= {WRAPPED_GOAL_RATIO} x bare, both timed in turn in this process): "
        f"{'met' if wrapped_met else 'NOT met'}"
    )
    # The Panda envs (``fvrs bench panda-env``) step about 10x slower: at most 1000 steps, 3 repeats.
    panda = run_panda(min(args.steps, 1000), min(args.repeats, 3))
    return {
        "envs": results,
        "goal_ratio": GOAL_RATIO,
        "wrapped_goal_ratio": WRAPPED_GOAL_RATIO,
        "wrapped_goal_met": wrapped_met,
        "panda_envs": panda,
        "panda_goal_met": bool(panda) and all(r["ratio"] >= GOAL_RATIO for r in panda.values()),
    }
