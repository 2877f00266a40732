"""Rendering with SAPIEN's renderer: runs where a Vulkan device exists, skipped (with the reason) where none does."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import sim
from sim.builder import make_render_system
from sim.errors import MissingDependencyError
from sim.scene import make_scene

pytestmark = pytest.mark.slow  # SAPIEN renders rollouts


@functools.cache
def _vulkan_missing() -> str | None:
    try:
        make_render_system()
    except MissingDependencyError as e:
        return str(e)
    return None


def test_rendering_without_a_device_is_a_clear_error_or_frames_come():
    reason = _vulkan_missing()
    if reason is not None:
        assert "Vulkan" in reason and "lavapipe" in reason
        with pytest.raises(MissingDependencyError, match="Vulkan"):
            sim.make_env(make_scene("push", "easy"), render_mode="rgb_array")
        return
    env = sim.make_env(make_scene("push", "easy"), render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3


def test_rendered_frames_show_the_box_moving(tmp_path):
    reason = _vulkan_missing()
    if reason is not None:
        pytest.skip(f"no Vulkan device for rendering: {reason}")
    from pipelines.video import render_rollout, write_video

    frames, _ = render_rollout(make_scene("push", "easy"), lambda obs: np.array([0.1, 0.0, 0.0]), max_steps=8)
    assert len(frames) == 9
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).sum() > 0
    out = write_video(frames, tmp_path / "push.mp4")
    assert out.stat().st_size > 1000 and not list(tmp_path.glob(".*"))
