"""``fvrs bench panda-env``: control steps per second of the Panda envs against raw physics (also in ``bench env``).

The raw baseline replays the env's own motion on the same scene: every substep's joint drive
targets (and each step's velocity targets) built beforehand, so only the drive-target calls
and ``scene.step()`` remain, as the sphere's baseline keeps ``set_kinematic_target``. The
variants run in turn within each repeat; rates are the best of the repeats.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import sim
from pipelines.options import count_value
from sim.panda_env import PandaTabletopEnv
from sim.panda_robot import INSTALL_HINT, have_robot_files

NAME = "panda-env"
HELP = (
    "control steps/s of the Panda envs (noise on, default substeps, IK control) against raw scene.step() "
    "replaying the same joint drive targets, divided by the substeps"
)
GOAL_RATIO = 0.5  # the env >= 0.5 x raw physics / substeps


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--steps", type=count_value, default=1000, help="control steps measured per env and repeat"
    )
    p.add_argument(
        "--repeats", type=count_value, default=5, help="timings per variant, in turn (rates: the best)"
    )


# The motion the raw baseline replays: per control step, the velocity targets and each substep's position targets.
Motion = list[tuple[list[float], list[list[float]]]]


def measure_panda(env_id: str, steps: int, repeats: int) -> dict:
    """Steps/s of one Panda env: bare (``gym.make``), unwrapped, and raw physics replaying its motion; ratios."""
    env = gym.make(env_id, max_episode_steps=10**9)
    base = env.unwrapped
    if not isinstance(base, PandaTabletopEnv):
        raise TypeError(f"{env_id} is not a fvrs Panda env (got {type(base).__name__})")
    m = base.desc.control.max_step
    actions = np.random.default_rng(0).uniform(-m, m, size=(steps, 3)).astype(np.float32)
    fractions = base.desc.control.substeps
    motion = _record_motion(base, actions)

    def run_env(n: int) -> None:
        env.reset(seed=0)
        for a in actions[:n]:
            env.step(a)

    def run_unwrapped(n: int) -> None:
        base.reset(seed=0)
        for a in actions[:n]:
            base.step(a)

    fns = {"env": run_env, "unwrapped": run_unwrapped, "raw": _raw_replay(base, motion)}
    best = _best_times(fns, steps, repeats)
    rates = {name: steps / t for name, t in best.items()}
    return {
        "substeps": fractions,
        "env_steps_per_s": round(rates["env"], 1),
        "unwrapped_steps_per_s": round(rates["unwrapped"], 1),
        "raw_physics_control_steps_per_s": round(rates["raw"], 1),
        "raw_scene_steps_per_s": round(rates["raw"] * fractions, 1),
        "ratio": round(rates["env"] / rates["raw"], 3),
        "ratio_unwrapped": round(rates["unwrapped"] / rates["raw"], 3),
    }


def _record_motion(base: PandaTabletopEnv, actions: np.ndarray) -> Motion:
    """The motion to replay: each step's velocity targets and its substeps' position targets (from seed 0)."""
    fractions = base.desc.control.substeps
    step_s = base.desc.control.step_s
    base.reset(seed=0)
    motion: Motion = []
    for a in actions:
        q0 = base.commanded_joint_positions
        base.step(a)
        dq = base.commanded_joint_positions - q0
        subs = [(q0 + (k + 1) / fractions * dq).tolist() for k in range(fractions)]
        motion.append(((dq / step_s).tolist(), subs))
    return motion


def _raw_replay(base: PandaTabletopEnv, motion: Motion) -> Callable[[int], None]:
    """Raw physics replaying the first n steps of ``motion``: only the drive-target calls and ``scene.step()``."""
    p = base.physics
    set_t = [j.set_drive_target for j in p.arm_joints]
    set_v = [j.set_drive_velocity_target for j in p.arm_joints]

    def run_raw(n: int) -> None:
        base.reset(seed=0)
        scene = p.scene
        for vel, subs in motion[:n]:
            for s, v in zip(set_v, vel):
                s(v)
            for q in subs:
                for s, v in zip(set_t, q):
                    s(v)
                scene.step()

    return run_raw


def _best_times(fns: dict[str, Callable[[int], None]], steps: int, repeats: int) -> dict[str, float]:
    """The best of ``repeats`` timings (s) of ``steps`` steps of each variant, the variants in turn each repeat."""
    best = {name: float("inf") for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(steps)
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def run_panda(steps: int, repeats: int) -> dict:
    """Measure both Panda envs and print one line each; empty (with a note) without the robot files."""
    if not have_robot_files():
        print(f"Panda envs skipped: {INSTALL_HINT}")
        return {}
    results = {}
    for task, env_id in sim.PANDA_ENV_IDS.items():
        r = results[task] = measure_panda(env_id, steps, repeats)
        print(
            f"{env_id}: {r['env_steps_per_s']:.0f} control steps/s through gym.make "
            f"({r['unwrapped_steps_per_s']:.0f} unwrapped); raw physics {r['raw_scene_steps_per_s']:.0f} "
            f"scene.step()/s / {r['substeps']} substeps = {r['raw_physics_control_steps_per_s']:.0f}/s; "
            f"ratio {r['ratio']:.2f} ({r['ratio_unwrapped']:.2f} unwrapped; goal >= {GOAL_RATIO})"
        )
    return results


def run(args: argparse.Namespace) -> dict:
    results = run_panda(args.steps, args.repeats)
    return {
        "envs": results,
        "goal_ratio": GOAL_RATIO,
        "goal_met": bool(results) and all(r["ratio"] >= GOAL_RATIO for r in results.values()),
    }
