"""fvrs/PandaPush-v0: a Franka Panda pushes a box to a goal on the table (the push task at the arm's scale)."""

from __future__ import annotations

from sim.goal_env import GoalConditionedEnv
from sim.panda_env import PandaTabletopEnv


class PandaPushEnv(PandaTabletopEnv):
    """Push a 0.1 x 0.1 x 0.05 box with the closed fingertips of a Panda.

    **Task**: move the box's centre to within 0.025 of the goal (any orientation).
    **Randomisation**: none at reset (every episode starts from the same state, as in the
    sphere task); in a fraction ``noise_p`` of steps the end effector moves randomly.
    **Success**: 3-D distance of the box centre to the goal (on the table) < 0.025.

    The fingers stay closed; at ``scene.push_height`` the pads meet the box's side and the
    rest of the hand passes over its top. State (17-D, ``sim.panda_layout.PANDA_PUSH_LAYOUT``):
    end effector xyz, box xyz, box quaternion (w, x, y, z), the 7 joint positions.
    """

    task = "panda-push"


class PandaPushGoalEnv(GoalConditionedEnv, PandaPushEnv):
    """``fvrs/PandaPushGoal-v0``: :class:`PandaPushEnv` with a goal-conditioned Dict observation and ``compute_reward``
    (:class:`~sim.goal_env.GoalConditionedEnv`)."""
