"""Shared helpers of the env tests (sphere and Panda scenes)."""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien

from sim.task_env import BELOW_TABLE


def assert_a_sunk_object_truncates(env: Any) -> None:
    """Hold ``env``'s object under the table top, where tunnelling leaves it, and check the step truncates
    with its own reason; ``env`` is reset and its noise off."""
    u = env.unwrapped
    x, y, _ = u.physics.obj.pose.p.tolist()
    # Held there (kinematic): the table's contact would push a dynamic object back up within the step.
    sunk = sapien.Pose([x, y, -0.03])
    u.physics.obj_body.set_kinematic(True)
    u.physics.obj.set_pose(sunk)
    u.physics.obj_body.set_kinematic_target(sunk)
    obs, _, _, truncated, info = env.step([0.0, 0.0, 0.0])
    assert truncated and info["truncation_reason"] == BELOW_TABLE and info["object_below_table"] is True
    assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
