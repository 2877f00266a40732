"""The shared machinery of the Panda tasks: a Franka Panda, driven through IK, moving an object on a table.

Tasks (``sim.panda_push``, ``sim.panda_pick_place``) subclass :class:`PandaTabletopEnv` and
override the same hooks as the sphere tasks' ``TabletopEnv``: ``_after_substep`` (grasping),
``_ee_low_z`` (workspace floor) and ``_extra_obs`` (the grasp flag). What the arm shares with
the sphere's env (spaces, the action's checks, noise, reward, truncation, reset) is
``sim.task_env.TaskEnv``'s; ``check_displacement`` is that module's, named here too.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from sim.errors import ConfigError
from sim.layout import EE, GRASP
from sim.panda_builder import PandaPhysicsScene, build_panda_physics_scene
from sim.panda_layout import joints_slice, panda_layout
from sim.panda_robot import ArmKinematics
from sim.panda_scene import PandaScene, make_panda_scene
from sim.task_env import SETTLE_STEPS, TaskEnv, check_displacement

__all__ = ["PandaTabletopEnv", "check_displacement"]

logger = logging.getLogger(__name__)

_EE_OBS_MARGIN = 0.1  # m beyond the workspace the measured end effector may be observed (tracking, contacts)
_JOINT_OBS_MARGIN = 0.1  # rad beyond the joint limits (PhysX limits are soft by a little)
# An end-effector start the IK reaches no closer than this (m, rad) is out of the arm's reach.
_START_TOLERANCE = 1e-4


class PandaTabletopEnv(TaskEnv):
    """A noisy tabletop manipulation task for a Franka Panda in SAPIEN 3 (physics only, no renderer).

    Action: the end effector's 3-D displacement for one control step, float32 in
    [-max_step, max_step]^3 (clipped), exactly as for the sphere; with probability
    ``noise_p`` it is replaced by a uniformly random one drawn from ``self.np_random``.
    The displacement moves a commanded end-effector target (stopping at the workspace's
    bounds and at ``arm.max_reach`` from the base's axis, and leading the measured end
    effector by at most ``arm.max_lag`` at the start of the step); one damped least-squares IK step (pinocchio) turns the target, with the
    hand held pointing down, into joint targets within the joint limits; the joints' PD
    drives follow the targets, moved linearly over the physics substeps, with the matching
    velocity as feed-forward. The end effector is the point between the fingertip pads.

    Observation (``sim.panda_layout``): the measured end-effector position, the object's
    position and quaternion (w, x, y, z), the grasp flag for pick-and-place (the sphere
    task's state so far), then the 7 measured joint positions.

    Reward: 1.0 when the object's centre lies within ``goal_tolerance`` of the goal (3-D),
    else 0.0; ``info`` has ``distance``, ``is_success`` and ``noise``. Episodes are truncated
    with ``info["truncation_reason"]`` if the object leaves the table, sinks below the table top
    (``sim.task_env.BELOW_TABLE``) or the physics yields non-finite values. Bad actions (wrong
    shape, NaN, inf) raise ``InvalidActionError`` (a ``ValueError``) and nothing is stepped.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    _q_cmd: np.ndarray  # the joint targets at the end of the last step (rad)
    _target: tuple[float, float, float]  # the commanded end-effector position (world frame, m)
    desc: PandaScene
    physics: PandaPhysicsScene
    _make_scene = staticmethod(make_panda_scene)
    _scene_type = PandaScene
    _layout = staticmethod(panda_layout)
    _logger = logger
    # The arm and the table from the +x, -y side, above (the arm stands at -x).
    _camera_view = ((1.0, -1.2, 0.9), (-0.15, 0.0, 0.15), 0.02, 10.0)

    def _set_up(self) -> None:
        scene = self.desc
        c, arm = scene.control, scene.arm
        self._step_s = float(c.step_s)
        self._max_lag = float(arm.max_lag)
        self._base_xy = (float(arm.base_xyz[0]), float(arm.base_xyz[1]))
        self._max_reach = float(arm.max_reach)
        self._joints = joints_slice(self.task)

        self.kinematics = ArmKinematics(arm.base_xyz, arm.ik_damping, arm.joint_margin, arm.ik_iterations)
        start = self.kinematics.solve(np.asarray(scene.example.ee_start, dtype=np.float64))
        if start.position_error > _START_TOLERANCE or start.rotation_error > _START_TOLERANCE:
            raise ConfigError(
                f"end-effector start {scene.example.ee_start} is out of the arm's reach with the hand pointing down "
                f"(the IK ends {start.position_error:.3f} m and {start.rotation_error:.3f} rad from it)"
            )
        self.start_q: np.ndarray = start.q

    def _bound_observation(self, low: np.ndarray, high: np.ndarray) -> None:
        low[EE] = np.asarray(self._ws_low) - _EE_OBS_MARGIN
        high[EE] = np.asarray(self._ws_high) + _EE_OBS_MARGIN
        if self.task == "panda-pick-place":
            low[GRASP], high[GRASP] = 0.0, 1.0
        low[self._joints] = self.kinematics.model.lowerPositionLimit - _JOINT_OBS_MARGIN
        high[self._joints] = self.kinematics.model.upperPositionLimit + _JOINT_OBS_MARGIN

    def _build_physics(self, renderer: bool) -> PandaPhysicsScene:
        p = build_panda_physics_scene(self.desc, renderer=renderer)
        # Bound setters, called once per joint and substep: the step loop's hot path.
        self._set_targets = [j.set_drive_target for j in p.arm_joints]
        self._set_velocities = [j.set_drive_velocity_target for j in p.arm_joints]
        return p

    def _settle_start(self) -> None:
        p = self.physics
        finger = self.desc.start_finger_position
        p.robot.set_qpos(np.concatenate([self.start_q, [finger, finger]]))
        p.robot.set_qvel(np.zeros(p.robot.dof))
        self._hold(self.start_q)
        for j in p.finger_joints:
            j.set_drive_target(finger)
            j.set_drive_velocity_target(0.0)
        for _ in range(SETTLE_STEPS):
            p.scene.step()
        self._reset_controller()

    def _restore_start(self) -> None:
        self._hold(self.start_q)
        finger = self.desc.start_finger_position
        for j in self.physics.finger_joints:
            j.set_drive_target(finger)
        self._reset_controller()

    # -- the end effector's motion ---------------------------------------
    def _move(self, ax: float, ay: float, az: float) -> None:
        # The commanded target leads the measured end effector by at most max_lag: blocked by the
        # object or the table, the arm presses with a bounded force.
        mx, my, mz = self._last_obs[EE]
        tx, ty, tz = self._target
        lead = math.sqrt((tx - mx) ** 2 + (ty - my) ** 2 + (tz - mz) ** 2)
        if lead > self._max_lag:
            k = self._max_lag / lead
            tx, ty, tz = mx + k * (tx - mx), my + k * (ty - my), mz + k * (tz - mz)
        (lx, ly, lz), (hx, hy, hz) = self._ws_low, self._ws_high
        lz = max(lz, self._ee_low_z())
        tx, ty, tz = min(max(tx + ax, lx), hx), min(max(ty + ay, ly), hy), min(max(tz + az, lz), hz)
        # ... and within the arm's reach of its base's axis (the workspace's far corners are beyond it).
        (bx, by), reach = self._base_xy, self._max_reach
        r = math.hypot(tx - bx, ty - by)
        if r > reach:
            tx, ty = bx + (tx - bx) * reach / r, by + (ty - by) * reach / r
        self._target = (tx, ty, tz)

        q0 = self._q_cmd
        q1 = self.kinematics.ik_step(q0, np.array(self._target), self._step_s)
        dq = q1 - q0
        for set_v, v in zip(self._set_velocities, (dq / self._step_s).tolist()):
            set_v(v)
        scene, set_targets = self.physics.scene, self._set_targets
        for f in self._fractions:
            for set_t, v in zip(set_targets, (q0 + f * dq).tolist()):
                set_t(v)
            self._after_substep()
            scene.step()
        self._q_cmd = q1

    # -- helpers ---------------------------------------------------------
    def _hold(self, q: np.ndarray) -> None:
        """Drive targets of the arm at ``q``, at rest."""
        for set_t, set_v, v in zip(self._set_targets, self._set_velocities, q.tolist()):
            set_t(v)
            set_v(0.0)

    def _reset_controller(self) -> None:
        self._q_cmd = self.start_q.copy()
        x, y, z = self.kinematics.forward(self.start_q)[0].tolist()
        self._target = (x, y, z)

    def _observe(self) -> list[float]:
        p = self.physics
        o = p.obj.pose
        q = p.robot.get_qpos()
        return [
            *p.ee_link.entity_pose.p.tolist(),
            *o.p.tolist(),
            *o.q.tolist(),
            *self._extra_obs(),
            *q[:7].tolist(),
        ]

    @property
    def ee_position(self) -> np.ndarray:
        """The measured end-effector position (world frame, m)."""
        return np.asarray(self.physics.ee_link.entity_pose.p, dtype=np.float64)

    @property
    def joint_positions(self) -> np.ndarray:
        """The 7 measured arm joint positions (rad)."""
        return np.asarray(self.physics.robot.get_qpos()[:7], dtype=np.float64)

    @property
    def commanded_joint_positions(self) -> np.ndarray:
        """The 7 joint targets of the end of the last step (rad): within the limits less the margin."""
        return self._q_cmd.copy()
