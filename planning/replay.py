"""How good is a plan: replay its end-effector displacements open-loop in the SAPIEN env, noise off.

A Panda plan is replayed the same way, through the env's own IK control: its joints are not
commanded, the env turns each end-effector displacement into joint targets as for any action.

The paper's plans are approximate (made in a noise-free model, not executable in
the noisy simulation). Replaying ours in the noise-free simulation measures how
approximate: the object's final distance to the goal, and how far the simulated
states drift from the planned ones.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

from planning.plan import Plan
from sim.layout import EE, OBJ_POS
from sim.panda_layout import JOINTS

if TYPE_CHECKING:
    from sim.task_env import TaskEnv


@dataclass(frozen=True)
class ReplayResult:
    """Outcome of an open-loop replay: ``states`` (L x D, simulated), the object's final distance to the goal
    (metres, 3-D), whether that is a success, and the largest object-position deviation from the plan; for a
    Panda plan also the largest joint deviation (rad) of the env's arm, driven through its own IK, from the
    plan's joints."""

    states: np.ndarray
    final_distance: float
    success: bool
    max_object_deviation: float
    max_joint_deviation: float | None = None


def replay_open_loop(plan: Plan, substeps: int | None = None) -> ReplayResult:
    """Execute ``plan``'s end-effector displacements p_{k+1} - p_k in the env with noise off.

    ``substeps`` overrides the scene's physics substeps per control step.
    """
    import sim  # SAPIEN is heavy; import it only when replaying

    scene = dataclasses.replace(plan.scene, noise_p=0.0)
    if substeps is not None:
        scene = dataclasses.replace(scene, control=dataclasses.replace(scene.control, substeps=int(substeps)))
    env = sim.make_env(scene, max_episode_steps=len(plan) + 1)
    task_env = cast("TaskEnv", env.unwrapped)  # every fvrs env is a TaskEnv
    try:
        obs, _ = env.reset(seed=0)
        states = [np.asarray(obs, dtype=np.float64)]
        actions = np.diff(plan.states[:, EE], axis=0)
        info = {"distance": task_env.object_distance(), "is_success": False}
        for a in actions:
            obs, _, _, truncated, info = env.step(a)
            states.append(np.asarray(obs, dtype=np.float64))
            if truncated:
                break
        distance = float(task_env.object_distance())
    finally:
        env.close()
    sim_states = np.stack(states)
    n = len(sim_states)
    deviation = float(np.linalg.norm(sim_states[:, OBJ_POS] - plan.states[:n, OBJ_POS], axis=1).max())
    joints = plan.joints
    joint_deviation = None
    if joints is not None:
        joint_deviation = float(np.abs(sim_states[:, JOINTS[plan.task]] - joints[:n]).max())
    return ReplayResult(
        states=sim_states,
        final_distance=distance,
        success=distance < plan.scene.goal_tolerance,
        max_object_deviation=deviation,
        max_joint_deviation=joint_deviation,
    )
