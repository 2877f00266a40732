"""fvrs/PandaPickPlace-v0: a Franka Panda picks up a disk and puts it down at a goal."""

from __future__ import annotations

import math

import sapien

from sim.goal_env import GoalConditionedEnv
from sim.panda_builder import set_arm_collisions
from sim.panda_env import PandaTabletopEnv
from sim.panda_robot import FINGER_OPEN
from sim.scene import DiskObject


class PandaPickPlaceEnv(PandaTabletopEnv):
    """Pick up a disk (radius 0.025, height 0.04) between the Panda's fingers and put it down at the goal.

    **Task**: bring the open fingers down around the disk, carry it, put it down within 0.025
    of the goal. **Randomisation**: none at reset; noisy steps as in push. **Success**: 3-D
    distance of the disk centre to the goal (resting on the table) < 0.025, so the disk must be
    put down.

    Grasp (the paper's sticky grasp, made visible; ``sim.panda_scene.PandaGrasp`` says why not
    a friction grasp): before every physics substep, if the end effector is within
    ``grasp.radius_xy`` of the disk's axis and ``grasp.min_dz < ee_z - disk_z < grasp.max_dz``
    (the open fingers beside the disk), the fingers close to the disk's surface and it attaches:
    it becomes kinematic, follows the end effector at the offset it had at the grasp, upright,
    and no longer collides with the arm (it is part of the hand).
    There is no release; the flag stays 1 until reset. While the disk is held, the end
    effector's target cannot go lower than the height that puts the disk on the table.

    State (18-D, ``sim.panda_layout.PANDA_PICK_PLACE_LAYOUT``): the push state for the disk,
    the grasp flag (0 or 1), then the 7 joint positions.
    """

    task = "panda-pick-place"

    def _reset_task_state(self) -> None:
        set_arm_collisions(self.physics.obj_body, True)
        self._grasped = False
        self._offset = (0.0, 0.0, 0.0)
        self._held_pose = sapien.Pose()

    def _ee_low_z(self) -> float:
        low = float(self._ws_low[2])
        if self._grasped:
            return max(low, self.desc.object.rest_z + self._offset[2])
        return low

    def _after_substep(self) -> None:
        x, y, z = self.physics.ee_link.entity_pose.p.tolist()
        if self._grasped:
            ox, oy, oz = self._offset
            self._held_pose.set_p([x - ox, y - oy, max(z - oz, self.desc.object.rest_z)])
            self.physics.obj_body.set_kinematic_target(self._held_pose)
            return
        g = self.desc.grasp
        assert g is not None, "make_panda_scene gives every pick-place scene a grasp region"
        p = self.physics.obj.pose.p.tolist()
        dx, dy, dz = x - p[0], y - p[1], z - p[2]
        if g.contains(dx, dy, dz):
            self._grasp(p, dx, dy)

    def _grasp(self, disk: list[float], dx: float, dy: float) -> None:
        self._grasped = True
        x, y, z = disk
        ee = self.physics.ee_link.entity_pose.p.tolist()
        self._offset = (ee[0] - x, ee[1] - y, ee[2] - z)
        body = self.physics.obj_body
        body.set_linear_velocity([0.0, 0.0, 0.0])
        body.set_angular_velocity([0.0, 0.0, 0.0])
        body.set_kinematic(True)
        # Held, the disk is part of the hand: it no longer collides with the fingers, which would
        # otherwise push the hand that the kinematic disk follows (and fling the arm).
        set_arm_collisions(body, False)
        # Upright from now on, as the sphere task's disk.
        self.physics.obj.set_pose(sapien.Pose(disk))
        body.set_kinematic_target(sapien.Pose(disk))
        # Each finger closes to the disk's surface on its side (the left finger moves along world -y,
        # the right along +y, with the hand held as sim.panda_robot.EE_ROTATION).
        disk_shape = self.desc.object
        assert isinstance(disk_shape, DiskObject)
        r = disk_shape.radius
        half_chord = math.sqrt(max(r * r - dx * dx, 0.0))
        left, right = self.physics.finger_joints
        left.set_drive_target(min(max(half_chord + dy, 0.0), FINGER_OPEN))
        right.set_drive_target(min(max(half_chord - dy, 0.0), FINGER_OPEN))

    def _extra_obs(self) -> list[float]:
        return [1.0 if self._grasped else 0.0]

    @property
    def grasped(self) -> bool:
        """Whether the disk is attached to the hand."""
        return self._grasped


class PandaPickPlaceGoalEnv(GoalConditionedEnv, PandaPickPlaceEnv):
    """``fvrs/PandaPickPlaceGoal-v0``: :class:`PandaPickPlaceEnv` with a goal-conditioned Dict observation and ``compute_reward``
    (:class:`~sim.goal_env.GoalConditionedEnv`)."""
