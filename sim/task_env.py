"""What every fvrs tabletop env shares, the sphere's (``sim.tabletop_env``) and the Panda's (``sim.panda_env``).

:class:`TaskEnv` holds the contract the two end effectors share: a scene from a named example or
explicit coordinates, the 3-D displacement action and its checks, the noisy steps, the sparse
reward, the success and truncation rules, reset to a stored start and rendering. How the end
effector moves (``_move``), what is built and settled at the start (``_set_up``, ``_build_physics``,
``_settle_start``, ``_restore_start``) and what is observed (``_observe``, ``_bound_observation``)
are the end effector's; tasks add their hooks (``_reset_task_state``, ``_ee_low_z``,
``_after_substep``, ``_extra_obs``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np
import sapien

from sim.errors import InvalidActionError
from sim.layout import OBJ_POS, OBJ_QUAT
from sim.scene import OBS_BOUND

if TYPE_CHECKING:
    from sim.builder import PhysicsScene
    from sim.panda_builder import PandaPhysicsScene
    from sim.panda_scene import PandaScene
    from sim.scene import Scene

SETTLE_STEPS = (
    20  # physics steps that let the object (and an arm) come to rest before the start state is stored
)
# Why an episode was truncated, info["truncation_reason"]. An object whose centre lies below the table top
# while over the table has sunk (at least half of it) through the table: a physics failure, told apart from
# an object pushed off the table's edge (whose centre leaves the table's extent before it can fall).
LEFT_TABLE = "object left the table"
BELOW_TABLE = "object sank below the table top"
NON_FINITE = "physics returned non-finite values"


def check_displacement(action: Any, max_step: float) -> tuple[float, float, float]:
    """The action clipped to [-max_step, max_step]^3, as floats; InvalidActionError for a wrong shape
    or non-finite values (the rule of every fvrs env)."""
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


class TaskEnv(gym.Env):
    """A noisy tabletop manipulation task in SAPIEN 3: the part its end effectors share.

    Action: the end effector's 3-D displacement for one control step, float32 in
    [-max_step, max_step]^3 (clipped); bad actions (wrong shape, NaN, inf) raise
    ``InvalidActionError`` (a ``ValueError``) and nothing is stepped. With probability
    ``noise_p`` the displacement is replaced by a uniformly random one drawn from
    ``self.np_random``.

    Reward: 1.0 when the object's centre lies within ``goal_tolerance`` of the goal (3-D),
    else 0.0. ``info`` has ``distance``, ``is_success`` and ``noise`` (whether the step's
    action was replaced). Episodes are truncated, with ``info["truncation_reason"]``, if the
    physics yields non-finite values (:data:`NON_FINITE`), the object sinks below the table top
    while over the table (:data:`BELOW_TABLE`, and ``info["object_below_table"]`` is True) or it
    leaves the table (:data:`LEFT_TABLE`).
    """

    task: str = ""
    desc: Scene | PandaScene
    physics: PhysicsScene | PandaPhysicsScene
    # Per end effector: the scene type, the logger and the camera (eye, looked-at point, near, far).
    _scene_type: ClassVar[type[Scene] | type[PandaScene]]
    # The scene of a task from a named example and/or explicit coordinates (``sim.scene.make_scene``'s
    # keywords: ee_start, object_start, goal, noise_p, substeps, step_s).
    _make_scene: ClassVar[Callable[..., Scene | PandaScene]]
    _logger: ClassVar[logging.Logger]
    _camera_view: ClassVar[tuple[tuple[float, float, float], tuple[float, float, float], float, float]]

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
        scene: Scene | PandaScene | dict | None = None,
        render_mode: str | None = None,
    ) -> None:
        if scene is None:
            scene = self._make_scene(
                self.task,
                example if (ee_start is None or object_start is None or goal is None) else None,
                ee_start=ee_start,
                object_start=object_start,
                goal=goal,
                noise_p=noise_p,
                substeps=substeps,
            )
        elif isinstance(scene, dict):
            scene = self._scene_type.from_dict(scene)
        if scene.task != self.task:
            raise ValueError(f"scene is for task {scene.task!r}, this env is {self.task!r}")
        # A scene built by hand (or with dataclasses.replace) is checked here, as make_scene and from_dict
        # check theirs: out-of-range physics settings would let the objects sink through the table.
        scene.validate()
        self.desc = scene
        self.terminate_on_success = bool(terminate_on_success)
        self.render_mode = render_mode
        self.state_names = self._layout(self.task)

        c = scene.control
        self._max_step = float(c.max_step)
        self._fractions = [(k + 1) / c.substeps for k in range(c.substeps)]
        # Plain tuples: the step loop reads them as floats (see step()).
        self._ws_low, self._ws_high = scene.workspace.low, scene.workspace.high
        self._goal = scene.goal_position
        self._half_table = scene.table.half_size[:2]
        self._set_up()

        self.action_space = gym.spaces.Box(-self._max_step, self._max_step, shape=(3,), dtype=np.float32)
        n = len(self.state_names)
        low, high = np.full(n, -OBS_BOUND, dtype=np.float32), np.full(n, OBS_BOUND, dtype=np.float32)
        low[OBJ_QUAT], high[OBJ_QUAT] = -1.0, 1.0
        self._bound_observation(low, high)
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self._obs_low, self._obs_high = low, high

        self.physics = self._build_physics(renderer=render_mode == "rgb_array")
        self._settle_start()
        self._start_physics = self.physics.scene.physx_system.pack()
        self._reset_task_state()
        self._last_obs = self._observe()
        self.start_state: np.ndarray = np.array(self._last_obs, dtype=np.float32)
        self._camera: Any = None

    # -- hooks for end effectors -----------------------------------------
    @staticmethod
    def _layout(task: str) -> tuple[str, ...]:
        """The state coordinates' names of ``task``."""
        raise NotImplementedError

    def _set_up(self) -> None:
        """Set the end effector's own attributes from ``self.desc`` (before the spaces and the physics)."""

    def _bound_observation(self, low: np.ndarray, high: np.ndarray) -> None:
        """Set the observation bounds of the end effector's and the task's coordinates, in place."""

    def _build_physics(self, renderer: bool) -> PhysicsScene | PandaPhysicsScene:
        """The SAPIEN scene of ``self.desc``."""
        raise NotImplementedError

    def _settle_start(self) -> None:
        """Put the end effector at its start and let the physics come to rest (then the start is stored)."""

    def _restore_start(self) -> None:
        """Put the end effector back at its start after the stored physics state is restored."""

    def _move(self, ax: float, ay: float, az: float) -> None:
        """Move the end effector by the (clipped, maybe noisy) displacement over the physics substeps."""
        raise NotImplementedError

    def _observe(self) -> list[float]:
        """The state (``self.state_names``) as plain floats."""
        raise NotImplementedError

    def _output(self, obs: list[float], truncated: bool) -> np.ndarray:
        """The observation returned for ``obs``: float32, within the observation bounds."""
        return np.clip(np.array(obs, dtype=np.float32), self._obs_low, self._obs_high)

    # -- hooks for tasks -------------------------------------------------
    def _reset_task_state(self) -> None:
        """Reset per-episode task state (e.g. the grasp)."""

    def _ee_low_z(self) -> float:
        """Lowest allowed end-effector (target) z at this moment."""
        return float(self._ws_low[2])

    def _after_substep(self) -> None:
        """Called at every physics substep, before the physics steps (e.g. to detect a grasp)."""

    def _extra_obs(self) -> list[float]:
        """Task coordinates after the 10-D base state (the grasp flag)."""
        return []

    # -- Gymnasium API ---------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Restore the fixed start state (end effector at its start, object settled); ``seed`` seeds the noise."""
        super().reset(seed=seed)
        self.physics.obj_body.set_kinematic(False)
        self.physics.scene.physx_system.unpack(self._start_physics)
        self._restore_start()
        self._reset_task_state()
        obs = self._observe()
        self._last_obs = obs
        return self._output(obs, False), self._info(obs, noise=False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        ax, ay, az = check_displacement(action, self._max_step)
        noise = self.desc.noise_p > 0.0 and self.np_random.random() < self.desc.noise_p
        if noise:
            ax, ay, az = self.np_random.uniform(-self._max_step, self._max_step, size=3).tolist()
        self._move(ax, ay, az)

        obs = self._observe()
        info = self._info(obs, noise=noise)
        truncated = False
        if not all(map(math.isfinite, obs)):
            obs, truncated = self._last_obs, True
            info["truncation_reason"] = NON_FINITE
            self._logger.warning("physics returned non-finite values; episode truncated")
        elif self._object_below_table(obs):
            truncated = True
            info["truncation_reason"] = BELOW_TABLE
            info["object_below_table"] = True
            self._logger.warning("the object sank below the table top at %s; episode truncated", obs[OBJ_POS])
        elif self._object_left_table(obs):
            truncated = True
            info["truncation_reason"] = LEFT_TABLE
        self._last_obs = obs
        reward = 1.0 if info["is_success"] else 0.0
        terminated = bool(self.terminate_on_success and info["is_success"])
        return self._output(obs, truncated), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB frame (H x W x 3, uint8) with ``render_mode="rgb_array"``; needs a Vulkan device."""
        if self.render_mode != "rgb_array":
            return None
        if self._camera is None:
            self._camera = add_camera(self.physics.scene, *self._camera_view)
        self.physics.scene.update_render()
        self._camera.take_picture()
        rgba = self._camera.get_picture("Color")
        return (np.clip(rgba[..., :3], 0, 1) * 255).astype(np.uint8)

    # -- helpers ---------------------------------------------------------
    def _info(self, obs: list[float], noise: bool) -> dict:
        d = math.dist(obs[OBJ_POS], self._goal)
        return {"distance": d, "is_success": d < self.desc.goal_tolerance, "noise": bool(noise)}

    def _object_below_table(self, obs: list[float]) -> bool:
        """Whether the object's centre lies below the table top (z = 0) within the table's extent."""
        x, y, z = obs[OBJ_POS]
        return bool(z < 0.0 and abs(x) < self._half_table[0] and abs(y) < self._half_table[1])

    def _object_left_table(self, obs: list[float]) -> bool:
        x, y, z = obs[OBJ_POS]
        return bool(z < -0.05 or abs(x) > self._half_table[0] or abs(y) > self._half_table[1])

    def object_distance(self) -> float:
        """Current 3-D distance of the object's centre to the goal."""
        return float(math.dist(self.physics.obj.pose.p, self._goal))

    @property
    def goal(self) -> np.ndarray:
        """3-D goal of the object's centre (world frame)."""
        return np.array(self._goal)

    def close(self) -> None:
        self._camera = None


def add_camera(
    scene: sapien.Scene,
    eye: tuple[float, float, float],
    at: tuple[float, float, float],
    near: float,
    far: float,
) -> sapien.render.RenderCameraComponent:
    """A 480 x 360 camera at ``eye`` looking at ``at`` (world frame, m), with lights; clipping at ``near``, ``far`` (m)."""
    scene.set_ambient_light([0.5, 0.5, 0.5])
    scene.add_directional_light([0.3, 0.3, -1.0], [0.8, 0.8, 0.8])
    cam = scene.add_camera("camera", 480, 360, 1.0, near, far)
    eye_, at_ = np.array(eye), np.array(at)
    fwd = (at_ - eye_) / np.linalg.norm(at_ - eye_)
    left = np.cross([0.0, 0.0, 1.0], fwd)
    left /= np.linalg.norm(left)
    up = np.cross(fwd, left)
    mat = np.eye(4)
    mat[:3, :3] = np.stack([fwd, left, up], axis=1)
    mat[:3, 3] = eye_
    cam.entity.set_pose(sapien.Pose(mat))
    return cam
