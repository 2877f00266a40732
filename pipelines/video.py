"""Rendering test rollouts to video with SAPIEN's renderer (needs a Vulkan device)."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import cast

import numpy as np

import sim
from sim.atomic_file import atomic_path
from sim.panda_scene import PandaScene
from sim.scene import Scene

logger = logging.getLogger(__name__)

Policy = Callable[[np.ndarray], np.ndarray]


def render_rollout(
    scene: Scene | PandaScene,
    policy: Policy,
    *,
    seed: int = 0,
    max_steps: int = 300,
    stop_on_success: bool = True,
) -> tuple[list[np.ndarray], dict]:
    """Frames (H x W x 3 uint8) of one test episode of ``policy`` in ``scene``, and the last step's info.

    Raises :class:`~sim.errors.MissingDependencyError` when no Vulkan device exists.
    """
    env = sim.make_env(
        scene, terminate_on_success=stop_on_success, max_episode_steps=max_steps, render_mode="rgb_array"
    )
    obs, info = env.reset(seed=seed)
    frames = [cast(np.ndarray, env.render())]  # render_mode rgb_array: one H x W x 3 array
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        frames.append(cast(np.ndarray, env.render()))
        done = terminated or truncated
    env.close()
    return frames, info


def write_video(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: int = 10) -> Path:
    """Write frames as an H.264 MP4 (or GIF by suffix) atomically: a temporary file, then a rename."""
    import imageio.v2 as imageio

    path = Path(path)
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".gif":
            imageio.mimsave(tmp, list(frames), duration=1.0 / fps)
        else:
            imageio.mimsave(tmp, list(frames), fps=fps, codec="libx264", macro_block_size=8)
    logger.info("wrote %d frames to %s", len(frames), path)
    return path
