"""The Panda push and pick-and-place envs: robot files, Gymnasium contract, IK control, joint limits, push, grasp.

Real SAPIEN scenes with the example-robot-data Panda; skipped (with the install command) without it.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import assert_a_sunk_object_truncates
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sim
from sim.errors import ConfigError
from sim.layout import (
    COMPARED,
    EE,
    GRASP,
    IDENTITY_QUAT_WXYZ,
    OBJ_POS,
    OBJ_QUAT,
    OBJ_XY,
    PICK_PLACE_LAYOUT,
    PUSH_LAYOUT,
    compared_indices,
)
from sim.panda_layout import (
    JOINT_NAMES,
    PANDA_PICK_PLACE_LAYOUT,
    PANDA_PUSH_LAYOUT,
    joints_slice,
    panda_compared_indices,
)
from sim.panda_robot import INSTALL_HINT, ArmKinematics, have_robot_files
from sim.panda_scene import PANDA_EXAMPLES, PandaScene, make_panda_scene

pytestmark = pytest.mark.skipif(not have_robot_files(), reason=INSTALL_HINT)

PANDA_IDS = ["fvrs/PandaPush-v0", "fvrs/PandaPickPlace-v0"]
MAX_STEP = 0.025


def _drive_to(env, obs, target, max_steps=100, tol=5e-4):
    """Move the end effector to ``target`` with full-speed steps; return the last step's results."""
    out = (obs, 0.0, False, False, {})
    for _ in range(max_steps):
        d = np.asarray(target) - out[0][EE]
        if np.abs(d).max() < tol:
            break
        out = env.step(np.clip(d, -MAX_STEP, MAX_STEP).astype(np.float32))
    return out


@pytest.mark.parametrize("env_id", PANDA_IDS)
def test_panda_envs_pass_gymnasium_and_sb3_checkers(env_id):
    env = gym.make(env_id)
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize(
    "env_id,names,sphere",
    [
        ("fvrs/PandaPush-v0", PANDA_PUSH_LAYOUT, PUSH_LAYOUT),
        ("fvrs/PandaPickPlace-v0", PANDA_PICK_PLACE_LAYOUT, PICK_PLACE_LAYOUT),
    ],
)
def test_observation_is_the_sphere_layout_then_the_joints(env_id, names, sphere):
    env = gym.make(env_id)
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    desc = u.desc
    assert u.state_names == names == (*sphere, *JOINT_NAMES)
    assert obs.dtype == np.float32 and obs.shape == (len(sphere) + 7,)
    joints = joints_slice(desc.task)
    assert names[joints] == JOINT_NAMES
    # The sphere layout's slices index Panda states, and the shaping compares the same coordinates.
    assert panda_compared_indices(desc.task) == compared_indices(desc.sphere_task)
    assert tuple(names[i] for i in panda_compared_indices(desc.task)) == COMPARED[desc.sphere_task]
    np.testing.assert_allclose(obs[EE], desc.example.ee_start, atol=2e-4)
    np.testing.assert_allclose(obs[OBJ_POS], desc.object_start_position, atol=1e-3)
    np.testing.assert_allclose(obs[OBJ_QUAT], IDENTITY_QUAT_WXYZ, atol=1e-3)
    np.testing.assert_allclose(obs[joints], u.start_q, atol=2e-3)
    if "grasp" in names:
        assert obs[GRASP] == 0.0
    assert info["distance"] == pytest.approx(np.linalg.norm(obs[OBJ_POS] - desc.goal_position), abs=1e-6)


def test_sapien_and_pinocchio_agree_on_the_end_effector():
    env = gym.make("fvrs/PandaPush-v0")
    u = env.unwrapped
    robot, kin = u.physics.robot, u.kinematics
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(kin.lower, kin.upper)
        robot.set_qpos(np.concatenate([q, [0.02, 0.02]]))
        p, rot = kin.forward(q)
        pose = u.physics.ee_link.entity_pose
        np.testing.assert_allclose(pose.p, p, atol=1e-5)
        np.testing.assert_allclose(pose.to_transformation_matrix()[:3, :3], rot, atol=1e-5)


def test_robot_meshes_resolve_in_pinocchio_and_sapien():
    from planning.panda_model import PandaCollisionModel

    env = gym.make("fvrs/PandaPush-v0")
    u = env.unwrapped
    model = PandaCollisionModel(u.desc)
    names = [f"link{i}" for i in range(8)] + ["hand"]
    assert [p.rsplit("/", 1)[1] for p in model.mesh_paths] == sorted(f"{n}.stl" for n in names)
    assert all(os.path.isfile(p) for p in model.mesh_paths)
    # SAPIEN built every link's collision mesh (links 0-7 and the hand), the fingers' four boxes each.
    shapes = {link.name: len(link.collision_shapes) for link in u.physics.robot.links}
    assert all(shapes[f"panda_{n}"] == 1 for n in names)
    assert shapes["panda_leftfinger"] == shapes["panda_rightfinger"] == 4
    # The collision model's end effector is the env's, and its distances see the pads over the table.
    q = model.configuration(u.start_q, 0.0)
    np.testing.assert_allclose(model.ee_position(q), u.desc.example.ee_start, atol=1e-6)
    d = model.distances(q, u.desc.object_start_position)
    pad_half_height = 0.00925
    assert d.arm_table == pytest.approx(u.desc.example.ee_start[2] - pad_half_height, abs=1e-3)
    assert d.closest_to_table.startswith(("panda_leftfinger", "panda_rightfinger")) and d.arm_object > 0


def test_ik_moves_the_end_effector_by_the_commanded_displacement():
    env = gym.make("fvrs/PandaPush-v0", noise_p=0.0)
    obs, _ = env.reset(seed=0)
    for a in ([0.02, 0.0, 0.0], [0.0, -0.02, 0.0], [0.0, 0.0, 0.02], [-0.015, 0.015, -0.015]):
        start = obs[EE].copy()
        for _ in range(3):
            obs, *_ = env.step(np.array(a, dtype=np.float32))
        obs, *_ = env.step(np.zeros(3, dtype=np.float32))  # let the drives settle
        # Far from the joint limits and the workspace bounds, 3 steps move it by 3 actions, to 1.5 mm.
        np.testing.assert_allclose(obs[EE] - start, 3 * np.asarray(a), atol=1.5e-3)


def test_joint_targets_and_joints_stay_within_the_limits_under_random_actions():
    env = gym.make("fvrs/PandaPush-v0", noise_p=0.5, max_episode_steps=10_000)
    u = env.unwrapped
    kin = u.kinematics
    lower, upper = kin.model.lowerPositionLimit, kin.model.upperPositionLimit
    joints = joints_slice("panda-push")
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    # Long runs to the workspace's far corners, where the arm runs out of reach.
    for _ in range(60):
        a = rng.choice([-MAX_STEP, MAX_STEP], size=3)
        for _ in range(rng.integers(1, 12)):
            obs, _, _, truncated, _ = env.step(a.astype(np.float32))
            q = u.commanded_joint_positions
            assert np.all(q >= kin.lower - 1e-12) and np.all(q <= kin.upper + 1e-12)
            assert np.all(obs[joints] >= lower - 0.01) and np.all(obs[joints] <= upper + 0.01)
            if truncated:
                obs, _ = env.reset()
    # Asked for an unreachable point, one control step stays within the limits and the velocity limits.
    q0 = u.start_q
    q1 = kin.ik_step(q0, np.array([2.0, 2.0, -1.0]), 0.1)
    assert np.all(q1 >= kin.lower) and np.all(q1 <= kin.upper)
    assert np.all(np.abs(q1 - q0) <= kin.velocity_limit * 0.1 + 1e-12)


def test_a_straight_scripted_push_brings_the_box_to_the_goal():
    env = gym.make("fvrs/PandaPush-v0", example="easy", noise_p=0.0)
    obs, info = env.reset(seed=0)
    desc, goal = env.unwrapped.desc, env.unwrapped.goal
    start_distance = info["distance"]
    rx, _ = desc.push_reach
    (bx, by), h = obs[OBJ_XY], desc.push_height
    obs, *_ = _drive_to(env, obs, [bx - rx - 0.02, by, h])
    assert np.linalg.norm(obs[OBJ_POS] - desc.object_start_position) < 1e-3  # not touched yet
    obs, _, _, _, info = _drive_to(env, obs, [goal[0] - rx, by, h])
    assert info["distance"] < start_distance - 0.2
    assert info["is_success"] and abs(obs[OBJ_POS][1]) < 5e-3 and abs(obs[OBJ_POS][2] - 0.025) < 1e-3


def test_two_scripted_pushes_bring_the_box_to_the_goal_on_the_paper_example():
    env = gym.make("fvrs/PandaPush-v0", example="paper", noise_p=0.0)
    obs, _ = env.reset(seed=0)
    desc, goal = env.unwrapped.desc, env.unwrapped.goal
    (rx, ry), h = desc.push_reach, desc.push_height
    (bx, by), z_over = obs[OBJ_XY], 0.08
    for wp in [
        (bx - rx - 0.02, by + 0.2, 0.06),
        (bx - rx - 0.02, by, 0.06),
        (bx - rx - 0.02, by, h),
        (goal[0] - rx, by, h),
    ]:
        obs, _, _, _, info = _drive_to(env, obs, wp)
    assert abs(obs[OBJ_POS][0] - goal[0]) < 0.01
    bx, by = obs[OBJ_XY]
    for wp in [
        (obs[EE][0] - 0.02, by, z_over),
        (bx, by - ry - 0.02, z_over),
        (bx, by - ry - 0.02, h),
        (bx, goal[1] - ry, h),
    ]:
        obs, _, _, _, info = _drive_to(env, obs, wp)
    assert info["is_success"]


def test_grasp_flag_rises_when_the_fingers_close_on_the_disk_and_the_disk_is_carried():
    env = gym.make("fvrs/PandaPickPlace-v0", noise_p=0.0, terminate_on_success=True)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    disk, goal = obs[OBJ_XY].copy(), u.goal
    fingers = u.physics.robot.get_qpos()[7:]
    np.testing.assert_allclose(fingers, 0.04, atol=1e-3)  # open
    obs, *_ = _drive_to(env, obs, [disk[0], disk[1], 0.1])
    obs, *_ = _drive_to(env, obs, [disk[0], disk[1], 0.045])
    assert obs[GRASP] == 0.0 and not u.grasped
    obs, *_ = _drive_to(env, obs, [disk[0], disk[1], 0.025], max_steps=3)
    assert obs[GRASP] == 1.0 and u.grasped
    obs, *_ = _drive_to(env, obs, [disk[0], disk[1], 0.15])
    # The fingers closed on the disk (radius 0.025), which rose with the hand.
    np.testing.assert_allclose(u.physics.robot.get_qpos()[7:], 0.025, atol=2e-3)
    assert obs[OBJ_POS][2] > 0.1 and np.linalg.norm(obs[OBJ_XY] - disk) < 3e-3
    obs, *_ = _drive_to(env, obs, [goal[0], goal[1], 0.15])
    obs, reward, terminated, truncated, info = _drive_to(env, obs, [goal[0], goal[1], 0.0])
    assert reward == 1.0 and info["is_success"] and terminated and not truncated and obs[GRASP] == 1.0
    assert obs[OBJ_POS][2] == pytest.approx(u.desc.object.rest_z, abs=1e-3)


def test_the_arm_tracks_its_target_and_flings_no_disk_in_a_noisy_random_walk_to_the_disk():
    # Within arm.max_reach (0.74 m); at 0.8 m the stretched-out arm fell 7.4 cm behind its target
    # with nothing in its way and flung the held disk at 0.79 m/s.
    env = gym.make("fvrs/PandaPickPlace-v0", noise_p=0.1)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    hand_speed = np.sqrt(3) * MAX_STEP / u.desc.control.step_s  # 0.43 m/s
    rng = np.random.default_rng(0)
    for _ in range(300):
        d = obs[OBJ_POS] - obs[EE] + rng.normal(0, 0.05, 3)
        obs, *_ = env.step(
            np.clip(0.5 * d + rng.uniform(-0.01, 0.01, 3), -MAX_STEP, MAX_STEP).astype(np.float32)
        )
        assert u.desc.reach_of(*u._target[:2]) <= u.desc.arm.max_reach + 1e-9
        # (3.3 cm at most: where the open fingers come down on the disk's rim and stop)
        assert np.linalg.norm(u.ee_position - np.asarray(u._target)) < 0.05
        assert np.linalg.norm(u.physics.obj_body.linear_velocity) < 1.5 * hand_speed
    assert u.grasped


def test_no_grasp_when_the_fingers_come_down_beside_the_grasp_region():
    env = gym.make("fvrs/PandaPickPlace-v0", noise_p=0.0)
    obs, _ = env.reset(seed=0)
    x, y = obs[OBJ_XY]
    obs, *_ = _drive_to(env, obs, [x, y + 0.03, 0.1])
    obs, *_ = _drive_to(env, obs, [x, y + 0.03, 0.02], max_steps=20)
    assert obs[GRASP] == 0.0 and not env.unwrapped.grasped


@pytest.mark.parametrize("env_id", PANDA_IDS)
def test_same_seed_gives_same_rollout_and_other_seed_differs(env_id):
    env = gym.make(env_id, noise_p=0.5)
    acts = np.random.default_rng(123).uniform(-MAX_STEP, MAX_STEP, size=(40, 3)).astype(np.float32)

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        return np.stack([obs] + [env.step(a)[0] for a in acts])

    a, b, c = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(a, b)  # reset restores the physics and the controller exactly
    assert not np.array_equal(a, c)


def test_noise_replaces_a_fraction_p_of_steps():
    env = gym.make("fvrs/PandaPush-v0", noise_p=0.1, max_episode_steps=10_000)
    env.reset(seed=3)
    n = 600
    noisy = sum(env.step(np.zeros(3, dtype=np.float32))[4]["noise"] for _ in range(n))
    assert abs(noisy / n - 0.1) < 0.04  # Binomial(600, 0.1): sd 0.012


@pytest.mark.parametrize("env_id", PANDA_IDS)
@pytest.mark.parametrize("bad", [[0.01, 0.0], [np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], "abc", None])
def test_bad_actions_raise_without_stepping(env_id, bad):
    env = gym.make(env_id)
    env.reset(seed=0)
    before = env.unwrapped.physics.scene.physx_system.pack()
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    assert env.unwrapped.physics.scene.physx_system.pack() == before


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"object_start": (0.38, 0.0)}, "off the table"),
        ({"goal": (0.3, 0.0)}, "outside the workspace"),
        ({"ee_start": (-0.12, -0.1, 0.03)}, "into the object"),
        ({"ee_start": (0.0, 0.0, 0.5)}, "outside the workspace"),
        ({"ee_start": (0.25, 0.3, 0.015)}, "beyond its reach arm.max_reach"),
        ({"goal": (0.24, 0.29)}, "within arm.max_reach"),
        ({"noise_p": 1.5}, "noise"),
        ({"example": "nope"}, "expected one of paper, easy, hard"),
    ],
)
def test_invalid_start_or_goal_gives_a_clear_error(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        gym.make("fvrs/PandaPush-v0", **kwargs)


def test_custom_start_and_goal_and_make_env_from_a_scene():
    scene = make_panda_scene(
        "panda-push", ee_start=(-0.15, 0.05, 0.05), object_start=(0.0, 0.05), goal=(0.1, -0.1)
    )
    assert scene.example.name == "custom"
    env = sim.make_env(scene)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[EE], (-0.15, 0.05, 0.05), atol=2e-4)
    np.testing.assert_allclose(obs[OBJ_XY], (0.0, 0.05), atol=1e-3)
    with pytest.raises(ConfigError, match="without an example, give goal"):
        make_panda_scene("panda-pick-place", None, ee_start=(0.0, 0.0, 0.1), object_start=(0.0, 0.1))


@pytest.mark.parametrize("env_id", PANDA_IDS)
def test_an_object_below_the_table_top_truncates_with_its_own_reason(env_id):
    # Where tunnelling would leave it: under the table, its centre within the table's extent.
    env = gym.make(env_id, noise_p=0.0)
    env.reset(seed=0)
    assert_a_sunk_object_truncates(env)


def test_panda_scene_round_trips_through_a_dict():
    for task in ("panda-push", "panda-pick-place"):
        scene = make_panda_scene(task, "paper", substeps=9)
        assert PandaScene.from_dict(scene.to_dict()) == scene
    bad = make_panda_scene("panda-push").to_dict()
    bad["arm"]["stiffness"] = -1.0
    with pytest.raises(ConfigError, match="arm.stiffness"):
        PandaScene.from_dict(bad)
    wide = make_panda_scene("panda-pick-place").to_dict()
    wide["object"]["radius"] = 0.035
    with pytest.raises(ConfigError, match="disk would not fit"):
        PandaScene.from_dict(wide)


def test_every_example_starts_reachable_and_its_object_and_goal_can_be_reached_at_push_height():
    for task, examples in PANDA_EXAMPLES.items():
        for name in examples:
            scene = make_panda_scene(task, name)
            kin = ArmKinematics(scene.arm.base_xyz, scene.arm.ik_damping, scene.arm.joint_margin)
            h = scene.push_height if task == "panda-push" else scene.object.rest_z + 0.005
            rx, ry = scene.push_reach
            points = [scene.example.ee_start]
            for x, y in (scene.example.object_start, scene.example.goal):
                points += [(x, y, h), (x - rx, y, h), (x, y - ry, h)]
            for p in points:
                r = kin.solve(np.asarray(p))
                assert r.position_error < 1e-4 and r.rotation_error < 1e-4, (task, name, p, r)


def test_bench_measures_the_panda_envs_against_raw_physics():
    from pipelines.benchmarks.panda_env import measure_panda

    r = measure_panda("fvrs/PandaPush-v0", steps=30, repeats=1)
    assert r["substeps"] == 10 and r["env_steps_per_s"] > 0 and 0 < r["ratio"]
    assert r["raw_scene_steps_per_s"] == pytest.approx(10 * r["raw_physics_control_steps_per_s"], rel=1e-3)


@pytest.mark.slow  # the renderer's first frame compiles its shaders (seconds)
def test_rendering_shows_the_arm_or_is_a_clear_error_without_a_device():
    from sim.builder import make_render_system
    from sim.errors import MissingDependencyError

    try:
        make_render_system()
    except MissingDependencyError:
        with pytest.raises(MissingDependencyError, match="Vulkan"):
            gym.make("fvrs/PandaPush-v0", render_mode="rgb_array")
        return
    env = gym.make("fvrs/PandaPush-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (360, 480, 3) and frame.std() > 5
