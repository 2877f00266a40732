"""``fvrs bench env``: control steps per second of each env against raw SAPIEN physics."""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import sapien

import sim

NAME = "env"
HELP = (
    "control steps/s of each env (noise on, default substeps) against raw scene.step() on the same "
    "scene and motion, divided by the substeps"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=5000, help="control steps measured per env")
    p.add_argument("--repeats", type=int, default=3, help="best of this many timings")


def _best_rate(fn, n: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return n / best


def measure(env_id: str, steps: int, repeats: int) -> dict:
    """Env control steps/s, raw physics control steps/s and their ratio for one registered env."""
    env = gym.make(env_id, max_episode_steps=10**9)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.1, 0.1, size=(steps, 3)).astype(np.float32)
    base = env.unwrapped

    def run_env(n: int) -> None:
        env.reset(seed=0)
        for a in actions[:n]:
            env.step(a)

    def run_unwrapped(n: int) -> None:
        base.reset(seed=0)
        for a in actions[:n]:
            base.step(a)

    scene, ee_body = base.physics.scene, base.physics.ee_body
    substeps = base.desc.control.substeps
    # The raw baseline replays the env's own end-effector motion (noise included), with every
    # substep's kinematic target built beforehand: only set_kinematic_target + scene.step() remain.
    base.reset(seed=0)
    targets, prev = [], base.start_state[:3].astype(np.float64)
    for a in actions:
        obs = base.step(a)[0][:3].astype(np.float64)
        targets += [sapien.Pose(prev + f * (obs - prev)) for f in base._fractions]
        prev = obs

    def run_raw(n: int) -> None:
        base.reset(seed=0)
        for pose in targets[: n * substeps]:
            ee_body.set_kinematic_target(pose)
            scene.step()

    env_rate = _best_rate(run_env, steps, repeats)
    unwrapped_rate = _best_rate(run_unwrapped, steps, repeats)
    raw_rate = _best_rate(run_raw, steps, repeats)  # control steps/s: scene.step() rate / substeps
    return {
        "substeps": substeps,
        "env_steps_per_s": round(env_rate, 1),
        "unwrapped_steps_per_s": round(unwrapped_rate, 1),
        "raw_physics_control_steps_per_s": round(raw_rate, 1),
        "raw_scene_steps_per_s": round(raw_rate * substeps, 1),
        "ratio": round(env_rate / raw_rate, 3),
        "ratio_unwrapped": round(unwrapped_rate / raw_rate, 3),
    }


def run(args: argparse.Namespace) -> dict:
    results = {}
    for task, env_id in sim.ENV_IDS.items():
        r = measure(env_id, args.steps, args.repeats)
        results[task] = r
        print(
            f"{env_id}: {r['env_steps_per_s']:.0f} control steps/s through gym.make "
            f"({r['unwrapped_steps_per_s']:.0f} unwrapped); raw physics {r['raw_scene_steps_per_s']:.0f} "
            f"scene.step()/s / {r['substeps']} substeps = {r['raw_physics_control_steps_per_s']:.0f}/s; "
            f"ratio {r['ratio']:.2f} ({r['ratio_unwrapped']:.2f} unwrapped)"
        )
    return {"envs": results, "goal_ratio": 0.5}
