"""The shared machinery of the Panda tasks: a Franka Panda, driven through IK, moving an object on a table.

Tasks (``sim.panda_push``, ``sim.panda_pick_place``) subclass :class:`PandaTabletopEnv` and
override the same hooks as the sphere tasks' ``TabletopEnv``: ``_after_substep`` (grasping),
``_ee_low_z`` (workspace floor) and ``_extra_obs`` (the grasp flag).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import gymnasium as gym
import numpy as np
import sapien

from sim.errors import ConfigError, InvalidActionError
from sim.layout import EE, GRASP, OBJ_POS, OBJ_QUAT
from sim.panda_builder import build_panda_physics_scene
from sim.panda_layout import joints_slice, panda_layout
from sim.panda_robot import ArmKinematics
from sim.panda_scene import PandaScene, make_panda_scene

logger = logging.getLogger(__name__)

_SETTLE_STEPS = 20  # physics steps that let the object (and the arm) come to rest before the start is stored
_OBS_BOUND = 10.0  # observation bound of object positions; an object beyond it has long left the table
_EE_OBS_MARGIN = 0.1  # m beyond the workspace the measured end effector may be observed (tracking, contacts)
_JOINT_OBS_MARGIN = 0.1  # rad beyond the joint limits (PhysX limits are soft by a little)
# An end-effector start the IK reaches no closer than this (m, rad) is out of the arm's reach.
_START_TOLERANCE = 1e-4


def check_displacement(action: Any, max_step: float) -> tuple[float, float, float]:
    """The action clipped to [-max_step, max_step]^3, as floats; InvalidActionError for a wrong shape
    or non-finite values (the sphere tasks' rule, ``TabletopEnv``)."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidActionError(f"action must be 3 numbers, got {action!r}") from None
    if a.shape != (3,):
        raise InvalidActionError(f"action must have shape (3,), got shape {a.shape}")
    x, y, z = a.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise InvalidActionError(f"action must be finite, got {[x, y, z]}")
    m = max_step
    return min(max(x, -m), m), min(max(y, -m), m), min(max(z, -m), m)


class PandaTabletopEnv(gym.Env):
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
    with ``info["truncation_reason"]`` if the object leaves the table or the physics yields
    non-finite values. Bad actions (wrong shape, NaN, inf) raise ``InvalidActionError`` (a
    ``ValueError``) and nothing is stepped.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    task: str = ""
    _q_cmd: np.ndarray  # the joint targets at the end of the last step (rad)
    _target: tuple[float, float, float]  # the commanded end-effector position (world frame, m)

    def __init__(
        self,
        example: str | None = "paper",
        *,
        ee_start: tuple[float, float, float] | None = None,
        object_start: tuple[float, float] | None = None,
        goal: tuple[float, float] | None = None,
        noise_p: float | None = None,
        substeps: int | None = None,
        terminate_on_success: bool = False,
        scene: PandaScene | dict | None = None,
        render_mode: str | None = None,
    ) -> None:
        if scene is None:
            scene = make_panda_scene(
                self.task,
                example if (ee_start is None or object_start is None or goal is None) else None,
                ee_start=ee_start,
                object_start=object_start,
                goal=goal,
                noise_p=noise_p,
                substeps=substeps,
            )
        elif isinstance(scene, dict):
            scene = PandaScene.from_dict(scene)
        if scene.task != self.task:
            raise ValueError(f"scene is for task {scene.task!r}, this env is {self.task!r}")
        self.desc: PandaScene = scene
        self.terminate_on_success = bool(terminate_on_success)
        self.render_mode = render_mode
        self.state_names = panda_layout(self.task)

        c, arm = scene.control, scene.arm
        self._max_step = float(c.max_step)
        self._step_s = float(c.step_s)
        self._fractions = [(k + 1) / c.substeps for k in range(c.substeps)]
        self._ws_low, self._ws_high = scene.workspace.low, scene.workspace.high
        self._max_lag = float(arm.max_lag)
        self._base_xy = (float(arm.base_xyz[0]), float(arm.base_xyz[1]))
        self._max_reach = float(arm.max_reach)
        self._goal = scene.goal_position
        self._half_table = scene.table.half_size[:2]
        self._joints = joints_slice(self.task)

        self.kinematics = ArmKinematics(arm.base_xyz, arm.ik_damping, arm.joint_margin, arm.ik_iterations)
        start = self.kinematics.solve(np.asarray(scene.example.ee_start, dtype=np.float64))
        if start.position_error > _START_TOLERANCE or start.rotation_error > _START_TOLERANCE:
            raise ConfigError(
                f"end-effector start {scene.example.ee_start} is out of the arm's reach with the hand pointing down "
                f"(the IK ends {start.position_error:.3f} m and {start.rotation_error:.3f} rad from it)"
            )
        self.start_q: np.ndarray = start.q

        self.action_space = gym.spaces.Box(-self._max_step, self._max_step, shape=(3,), dtype=np.float32)
        n = len(self.state_names)
        low, high = np.full(n, -_OBS_BOUND, dtype=np.float32), np.full(n, _OBS_BOUND, dtype=np.float32)
        low[EE] = np.asarray(self._ws_low) - _EE_OBS_MARGIN
        high[EE] = np.asarray(self._ws_high) + _EE_OBS_MARGIN
        low[OBJ_QUAT], high[OBJ_QUAT] = -1.0, 1.0
        if self.task == "panda-pick-place":
            low[GRASP], high[GRASP] = 0.0, 1.0
        low[self._joints] = self.kinematics.model.lowerPositionLimit - _JOINT_OBS_MARGIN
        high[self._joints] = self.kinematics.model.upperPositionLimit + _JOINT_OBS_MARGIN
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high

        self.physics = build_panda_physics_scene(scene, renderer=render_mode == "rgb_array")
        p = self.physics
        # Bound setters, called once per joint and substep: the step loop's hot path.
        self._set_targets = [j.set_drive_target for j in p.arm_joints]
        self._set_velocities = [j.set_drive_velocity_target for j in p.arm_joints]
        finger = scene.start_finger_position
        p.robot.set_qpos(np.concatenate([self.start_q, [finger, finger]]))
        p.robot.set_qvel(np.zeros(p.robot.dof))
        self._hold(self.start_q)
        for j in p.finger_joints:
            j.set_drive_target(finger)
            j.set_drive_velocity_target(0.0)
        for _ in range(_SETTLE_STEPS):
            p.scene.step()
        self._start_physics = p.scene.physx_system.pack()
        self._reset_controller()
        self._reset_task_state()
        self._last_obs = self._observe()
        self.start_state: np.ndarray = np.array(self._last_obs, dtype=np.float32)
        self._camera: Any = None

    # -- hooks for tasks -------------------------------------------------
    def _reset_task_state(self) -> None:
        """Reset per-episode task state (e.g. the grasp)."""

    def _ee_low_z(self) -> float:
        """Lowest allowed end-effector target z at this moment."""
        return float(self._ws_low[2])

    def _after_substep(self) -> None:
        """Called before every physics substep (e.g. to detect a grasp)."""

    def _extra_obs(self) -> list[float]:
        """Task coordinates between the 10-D base state and the joints."""
        return []

    # -- Gymnasium API ---------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Restore the fixed start state (arm at its start, object settled); ``seed`` seeds the noise."""
        super().reset(seed=seed)
        p = self.physics
        p.obj_body.set_kinematic(False)
        p.scene.physx_system.unpack(self._start_physics)
        self._hold(self.start_q)
        finger = self.desc.start_finger_position
        for j in p.finger_joints:
            j.set_drive_target(finger)
        self._reset_controller()
        self._reset_task_state()
        obs = self._observe()
        self._last_obs = obs
        return self._clip(obs), self._info(obs, noise=False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        ax, ay, az = check_displacement(action, self._max_step)
        noise = self.desc.noise_p > 0.0 and self.np_random.random() < self.desc.noise_p
        if noise:
            ax, ay, az = self.np_random.uniform(-self._max_step, self._max_step, size=3).tolist()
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

        obs = self._observe()
        info = self._info(obs, noise=noise)
        truncated = False
        if not all(map(math.isfinite, obs)):
            obs, truncated = self._last_obs, True
            info["truncation_reason"] = "physics returned non-finite values"
            logger.warning("physics returned non-finite values; episode truncated")
        elif self._object_left_table(obs):
            truncated = True
            info["truncation_reason"] = "object left the table"
        self._last_obs = obs
        reward = 1.0 if info["is_success"] else 0.0
        terminated = bool(self.terminate_on_success and info["is_success"])
        return self._clip(obs), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB frame (H x W x 3, uint8) with ``render_mode="rgb_array"``; needs a Vulkan device."""
        if self.render_mode != "rgb_array":
            return None
        if self._camera is None:
            self._camera = _add_camera(self.physics.scene)
        self.physics.scene.update_render()
        self._camera.take_picture()
        rgba = self._camera.get_picture("Color")
        return (np.clip(rgba[..., :3], 0, 1) * 255).astype(np.uint8)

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

    def _clip(self, obs: list[float]) -> np.ndarray:
        # Only a safeguard: the bounds lie beyond what the arm and a tabled object reach.
        return np.clip(np.array(obs, dtype=np.float32), self._obs_low, self._obs_high)

    def _info(self, obs: list[float], noise: bool) -> dict:
        d = math.dist(obs[OBJ_POS], self._goal)
        return {"distance": d, "is_success": d < self.desc.goal_tolerance, "noise": bool(noise)}

    def _object_left_table(self, obs: list[float]) -> bool:
        x, y, z = obs[OBJ_POS]
        return bool(z < -0.05 or abs(x) > self._half_table[0] or abs(y) > self._half_table[1])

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

    def object_distance(self) -> float:
        """Current 3-D distance of the object's centre to the goal."""
        return float(math.dist(self.physics.obj.pose.p, self._goal))

    @property
    def goal(self) -> np.ndarray:
        """3-D goal of the object's centre (world frame)."""
        return np.array(self._goal)

    def close(self) -> None:
        self._camera = None


def _add_camera(scene: sapien.Scene):
    scene.set_ambient_light([0.5, 0.5, 0.5])
    scene.add_directional_light([0.3, 0.3, -1.0], [0.8, 0.8, 0.8])
    cam = scene.add_camera("camera", 480, 360, 1.0, 0.02, 10.0)
    # Looking at the arm and the table from the +x, -y side, above (the arm stands at -x).
    eye, at = np.array([1.0, -1.2, 0.9]), np.array([-0.15, 0.0, 0.15])
    fwd = (at - eye) / np.linalg.norm(at - eye)
    left = np.cross([0.0, 0.0, 1.0], fwd)
    left /= np.linalg.norm(left)
    up = np.cross(fwd, left)
    mat = np.eye(4)
    mat[:3, :3] = np.stack([fwd, left, up], axis=1)
    mat[:3, 3] = eye
    cam.entity.set_pose(sapien.Pose(mat))
    return cam
