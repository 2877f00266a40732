"""fvrs/PickPlace-v0: pick up a disk and put it down at a goal (paper App. A.4, Fig. 6)."""

from __future__ import annotations

import numpy as np
import sapien

from sim.goal_env import GoalConditionedEnv
from sim.tabletop_env import TabletopEnv


class PickPlaceEnv(TabletopEnv):
    """Pick up a disk (radius 0.2, height 0.1) and put it down at the goal.

    **Task**: grasp the disk from above in its grasp region, carry it, put it down
    within 0.1 of the goal. **Randomisation**: none at reset; noisy steps as in push.
    **Success**: 3-D distance of the disk centre to the goal (resting on the table)
    < 0.1, so the disk must be put down.

    Grasp ("sticky contact"): after every physics substep, if the end effector is
    within ``grasp.radius_xy`` of the disk's axis and 0 < ee_z - disk_z <
    ``grasp.max_dz``, the disk attaches (the end effector resting on the disk's top, which
    stops its descent, is inside that region): it becomes kinematic and follows the end
    effector at the offset it had at the grasp, upright, from then on. There is no
    release; the flag stays 1 until reset. While the disk is held, the end
    effector cannot go lower than the height that puts the disk on the table.

    State (11-D, ``sim.layout.PICK_PLACE_LAYOUT``): the push state for the disk,
    then the grasp flag (0 or 1).
    """

    task = "pick-place"

    def _reset_task_state(self) -> None:
        self._grasped = False
        self._offset = (0.0, 0.0, 0.0)
        self._held_pose = sapien.Pose()

    def _object_held(self) -> bool:
        return self._grasped

    def _ee_low_z(self) -> float:
        low = float(self._ws_low[2])
        if self._grasped:
            return max(low, self.desc.object.rest_z + float(self._offset[2]))
        return low

    def _after_substep(self) -> None:
        if self._grasped:
            (x, y, z), (ox, oy, oz) = self._ee, self._offset
            self._held_pose.set_p([x - ox, y - oy, z - oz])
            self.physics.obj_body.set_kinematic_target(self._held_pose)
            return
        ee = np.asarray(self._ee)
        g = self.desc.grasp
        assert g is not None, "make_scene gives every pick-place scene a grasp region"
        p = self.physics.obj.pose.p
        if g.contains(ee[0] - p[0], ee[1] - p[1], ee[2] - p[2]):
            self._grasped = True
            self._offset = tuple((ee - np.asarray(p, dtype=np.float64)).tolist())
            body = self.physics.obj_body
            body.set_linear_velocity([0.0, 0.0, 0.0])
            body.set_angular_velocity([0.0, 0.0, 0.0])
            body.set_kinematic(True)
            # Upright from now on: the authors reset the orientation at the grasp, too.
            self.physics.obj.set_pose(sapien.Pose(p))
            body.set_kinematic_target(sapien.Pose(p))

    def _extra_obs(self) -> list[float]:
        return [1.0 if self._grasped else 0.0]

    @property
    def grasped(self) -> bool:
        """Whether the disk is attached to the end effector."""
        return self._grasped


class PickPlaceGoalEnv(GoalConditionedEnv, PickPlaceEnv):
    """``fvrs/PickPlaceGoal-v0``: :class:`PickPlaceEnv` with a goal-conditioned Dict observation and ``compute_reward``
    (:class:`~sim.goal_env.GoalConditionedEnv`)."""
