"""``fvrs scripted-push``: a scripted push rollout that reports the box's path and whether it reached the goal.

A check of the push env and an example's geometry without any learning (a few seconds). It
was ``fvrs demo``, which read like ``make demo`` (the end-to-end run) but is not it.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

import numpy as np

from pipelines.options import add_scene_arguments, count_value, scene_from_args, seed_value
from sim.layout import EE, OBJ_XY

if TYPE_CHECKING:
    from sim.panda_scene import PandaScene
    from sim.scene import Scene


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scripted-push",
        help="a scripted (not learned) push: go behind the box, push it to the goal, report its path",
        description="A scripted (not learned) push rollout in the noisy SAPIEN env: the end effector goes "
        "around the box and pushes it along x, then along y. Prints the box's path and success; a few "
        "seconds. A check of the env and an example's geometry, not `make demo` (the end-to-end job).",
    )
    add_scene_arguments(p, task_positional=False, tasks=("push",))
    p.add_argument("--seed", type=seed_value, default=0, help="seed of the env's noise")
    p.add_argument("--steps", type=count_value, default=300, help="episode length (control steps)")
    p.set_defaults(func=run, task="push")


def scripted_push_waypoints(scene: Scene | PandaScene) -> list[np.ndarray]:
    """Waypoints of a two-push script (x first, then y) for an axis-aligned box."""
    (bx, by), (gx, gy) = scene.example.object_start, scene.example.goal
    z = 0.09
    hx, hy = scene.push_reach
    sx = 1.0 if gx >= bx else -1.0
    sy = 1.0 if gy >= by else -1.0
    lift = 0.35
    pts = [
        np.array([scene.example.ee_start[0], scene.example.ee_start[1], lift]),
        np.array([bx - sx * (hx + 0.05), by, lift]),
        np.array([bx - sx * (hx + 0.05), by, z]),
        np.array([gx - sx * hx, by, z]),
        np.array([gx - sx * hx, by, lift]),
        np.array([gx, by - sy * (hy + 0.05), lift]),
        np.array([gx, by - sy * (hy + 0.05), z]),
        np.array([gx, gy - sy * hy, z]),
    ]
    return pts


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import sim

    scene = scene_from_args(args, task="push")
    env = gym.make(sim.ENV_IDS["push"], scene=scene, terminate_on_success=True, max_episode_steps=args.steps)
    obs, info = env.reset(seed=args.seed)
    waypoints = scripted_push_waypoints(scene)
    path = [obs[OBJ_XY].copy()]
    k, t = 0, 0
    done = False
    while not done:
        target = waypoints[k]
        if np.abs(target - obs[EE]).max() < 1e-3 and k < len(waypoints) - 1:
            k += 1
            continue
        obs, _, terminated, truncated, info = env.step(np.clip(target - obs[EE], -0.1, 0.1))
        t += 1
        if t % 10 == 0:
            path.append(obs[OBJ_XY].copy())
        done = terminated or truncated
    path.append(obs[OBJ_XY].copy())
    print(f"scripted push, example {scene.example.name}, noise p = {scene.noise_p}, seed {args.seed}")
    print("box path (x, y) every 10 steps:")
    print("  " + " -> ".join(f"({x:+.2f}, {y:+.2f})" for x, y in path))
    print(f"steps: {t}; final distance to goal: {info['distance']:.3f}; success: {info['is_success']}")
    return 0
