"""fvrs/Push-v0: push a box to a goal on the table (paper Sec. 5.2, Fig. 2)."""

from __future__ import annotations

from sim.goal_env import GoalConditionedEnv
from sim.tabletop_env import TabletopEnv


class PushEnv(TabletopEnv):
    """Push a 0.4 x 0.4 x 0.2 box with a spherical end effector.

    **Task**: move the box's centre to within 0.1 of the goal (any orientation).
    **Randomisation**: none at reset (every episode starts from the same state, as
    in the paper); in a fraction ``noise_p`` of steps the end effector moves randomly.
    **Success**: 3-D distance of the box centre to the goal (on the table) < 0.1.

    State (10-D, ``sim.layout.PUSH_LAYOUT``): end effector xyz, box xyz, box
    quaternion (w, x, y, z).
    """

    task = "push"


class PushGoalEnv(GoalConditionedEnv, PushEnv):
    """``fvrs/PushGoal-v0``: :class:`PushEnv` with a goal-conditioned Dict observation and ``compute_reward``
    (:class:`~sim.goal_env.GoalConditionedEnv`)."""
