"""The SAPIEN push and pick-and-place envs: Gymnasium contract, physics fidelity, noise, grasp, bad input."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import assert_a_sunk_object_truncates
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sim
from sim.errors import ConfigError
from sim.layout import (
    EE,
    GRASP,
    IDENTITY_QUAT_WXYZ,
    OBJ_POS,
    OBJ_QUAT,
    OBJ_XY,
    PICK_PLACE_LAYOUT,
    PUSH_LAYOUT,
)
from sim.scene import make_scene
from sim.task_env import LEFT_TABLE

ENV_IDS = ["fvrs/Push-v0", "fvrs/PickPlace-v0"]


def _drive_to(env, obs, target, max_steps=100):
    """Move the end effector to target with full-speed steps; return the last step's results."""
    out = (obs, 0.0, False, False, {})
    for _ in range(max_steps):
        if np.abs(np.asarray(target) - out[0][EE]).max() < 1e-6:
            break
        out = env.step(np.clip(np.asarray(target) - out[0][EE], -0.1, 0.1))
    return out


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_envs_pass_gymnasium_and_sb3_checkers(env_id):
    env = gym.make(env_id)
    # Render checks need a Vulkan device, which the rendering test covers separately.
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize(
    "env_id,names", [("fvrs/Push-v0", PUSH_LAYOUT), ("fvrs/PickPlace-v0", PICK_PLACE_LAYOUT)]
)
def test_observation_follows_the_documented_layout(env_id, names):
    env = gym.make(env_id, example="paper")
    obs, info = env.reset(seed=0)
    desc = env.unwrapped.desc
    assert obs.dtype == np.float32 and obs.shape == (len(names),)
    assert env.unwrapped.state_names == names
    np.testing.assert_allclose(obs[EE], desc.example.ee_start, atol=1e-6)
    np.testing.assert_allclose(obs[OBJ_POS], desc.object_start_position, atol=1e-3)
    np.testing.assert_allclose(obs[OBJ_QUAT], IDENTITY_QUAT_WXYZ, atol=1e-3)
    if "grasp" in names:
        assert obs[GRASP] == 0.0
    assert info["distance"] == pytest.approx(
        np.linalg.norm(obs[OBJ_POS] - np.asarray(desc.goal_position)), abs=1e-6
    )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_gives_same_rollout_and_other_seed_differs(env_id):
    def rollout(seed):
        env = gym.make(env_id, noise_p=0.5)
        obs, _ = env.reset(seed=seed)
        acts = np.random.default_rng(123).uniform(-0.1, 0.1, size=(60, 3))
        return np.stack([obs] + [env.step(a)[0] for a in acts])

    a, b, c = rollout(7), rollout(7), rollout(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_reset_restores_the_fixed_start_state():
    env = gym.make("fvrs/Push-v0", example="easy")
    first, _ = env.reset(seed=0)
    for _ in range(30):
        env.step([0.1, 0.0, 0.0])
    again, _ = env.reset(seed=1)
    np.testing.assert_array_equal(first, again)


def test_straight_push_moves_box_by_push_length_and_leaves_it_at_rest():
    # End effector touching the box's -x face at mid-height, then a 1.0 push through the centre.
    # Quasi-static: the box moves with the sphere, so 1.0 of pushing moves it 1.0; we hold 1 cm
    # (PhysX contact offsets and the 10 substeps' discretisation stay well below that).
    reach = make_scene("push").push_reach[0]
    scene = make_scene(
        "push",
        ee_start=(-0.6 - reach - 0.001, 0.0, 0.1),
        object_start=(-0.6, 0.0),
        goal=(0.6, 0.0),
        noise_p=0.0,
    )
    env = sim.make_env(scene)
    obs, _ = env.reset(seed=0)
    start = obs[OBJ_POS].copy()
    for _ in range(10):
        obs, *_ = env.step([0.1, 0.0, 0.0])
    obs, *_ = env.step([-0.1, 0.0, 0.0])  # step back, out of contact
    for _ in range(3):
        obs, *_ = env.step([0.0, 0.0, 0.0])
    rest = obs[OBJ_POS].copy()
    for _ in range(3):
        obs, *_ = env.step([0.0, 0.0, 0.0])
    moved = obs[OBJ_POS] - start
    assert moved[0] == pytest.approx(1.0, abs=0.01)
    assert abs(moved[1]) < 0.01 and abs(moved[2]) < 1e-3
    assert np.abs(obs[OBJ_POS] - rest).max() < 1e-4
    assert np.linalg.norm(env.unwrapped.physics.obj_body.linear_velocity) < 1e-3


def test_default_substeps_are_converged():
    def pushed(substeps):
        scene = make_scene("push", "easy", noise_p=0.0, substeps=substeps)
        env = sim.make_env(scene)
        obs, _ = env.reset(seed=0)
        x0 = obs[OBJ_POS][0]
        for _ in range(12):
            obs, *_ = env.step([0.1, 0.0, 0.0])
        return obs[OBJ_POS][0] - x0

    default, fine = pushed(None), pushed(40)
    assert fine > 0.6
    assert default == pytest.approx(fine, rel=0.005)


def test_end_effector_never_leaves_workspace_under_random_actions():
    env = gym.make("fvrs/Push-v0", ee_start=(1.45, -1.45, 0.07), object_start=(0.0, 0.0), goal=(0.5, 0.5))
    ws = env.unwrapped.desc.workspace
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(1500):
        a = rng.choice([-0.1, 0.1], size=3) * rng.uniform(0.5, 1.0, size=3)
        obs, _, _, truncated, _ = env.step(a)
        x, y, z = obs[EE]
        assert ws.x[0] - 1e-6 <= x <= ws.x[1] + 1e-6
        assert ws.y[0] - 1e-6 <= y <= ws.y[1] + 1e-6
        assert ws.z[0] - 1e-6 <= z <= ws.z[1] + 1e-6
        if truncated:
            env.reset()


def test_noise_replaces_a_fraction_p_of_steps():
    env = gym.make("fvrs/Push-v0", example="easy", noise_p=0.1, max_episode_steps=10_000)
    obs, _ = env.reset(seed=3)
    n, noisy, off = 4000, 0, 0
    for _ in range(n):
        prev = obs[EE].copy()
        obs, _, _, _, info = env.step([0.0, 0.0, 0.0])
        noisy += info["noise"]
        off += bool(np.abs(obs[EE] - prev).max() > 0)
    # Binomial(4000, 0.1): sd 0.0047, so +-0.015 is over 3 sd.
    assert abs(noisy / n - 0.1) < 0.015
    assert off == noisy  # with zero commands, only the noisy steps move the end effector


def test_grasp_attaches_disk_carries_it_and_success_is_detected():
    env = gym.make("fvrs/PickPlace-v0", example="paper", noise_p=0.0, terminate_on_success=True)
    obs, _ = env.reset(seed=0)
    disk = obs[OBJ_XY].copy()
    goal = env.unwrapped.goal
    obs, *_ = _drive_to(env, obs, [disk[0], disk[1], 0.3])
    assert obs[GRASP] == 0.0
    obs, *_ = _drive_to(env, obs, [disk[0], disk[1], 0.1])
    assert obs[GRASP] == 1.0 and env.unwrapped.grasped
    obs, *_ = _drive_to(env, obs, [disk[0], disk[1], 0.45])
    assert obs[OBJ_POS][2] > 0.25  # lifted off the table
    obs, *_ = _drive_to(env, obs, [goal[0], goal[1], 0.45])
    np.testing.assert_allclose(obs[OBJ_XY], goal[:2], atol=1e-3)
    assert obs[GRASP] == 1.0
    obs, reward, terminated, truncated, info = _drive_to(env, obs, [goal[0], goal[1], 0.0])
    assert reward == 1.0 and info["is_success"] and terminated and not truncated
    assert obs[OBJ_POS][2] == pytest.approx(env.unwrapped.desc.object.rest_z, abs=1e-3)


def test_no_grasp_when_touching_outside_the_grasp_region():
    env = gym.make("fvrs/PickPlace-v0", example="paper", noise_p=0.0)
    obs, _ = env.reset(seed=0)
    x, y = obs[OBJ_POS][0] + 0.15, obs[OBJ_POS][1]
    obs, *_ = _drive_to(env, obs, [x, y, 0.3])
    obs, *_ = _drive_to(env, obs, [x, y, 0.16])
    assert obs[GRASP] == 0.0


def test_push_success_gives_sparse_reward_and_terminates_when_asked():
    scene = make_scene(
        "push", ee_start=(-0.3, 0.0, 0.1), object_start=(0.0, 0.0), goal=(0.3, 0.0), noise_p=0.0
    )
    for terminate in (False, True):
        env = sim.make_env(scene, terminate_on_success=terminate)
        obs, _ = env.reset(seed=0)
        rewards, term = [], False
        for _ in range(6):
            obs, r, term, _, info = env.step([0.1, 0.0, 0.0])
            assert isinstance(r, float)
            rewards.append(r)
            if info["is_success"]:
                break
        assert rewards[-1] == 1.0 and rewards[0] == 0.0 and info["is_success"]
        assert term == terminate


@pytest.mark.parametrize(
    "bad", [[0.1, 0.0], [[0.1, 0.0, 0.0]], [np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], "abc", None]
)
def test_bad_actions_raise_without_stepping(bad):
    env = gym.make("fvrs/Push-v0")
    obs, _ = env.reset(seed=0)
    before = env.unwrapped.physics.scene.physx_system.pack()
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    assert env.unwrapped.physics.scene.physx_system.pack() == before


def test_box_pushed_off_the_table_truncates_cleanly():
    scene = make_scene(
        "push", ee_start=(0.6, 0.0, 0.1), object_start=(1.0, 0.0), goal=(0.0, 0.0), noise_p=0.0
    )
    env = sim.make_env(scene)
    obs, _ = env.reset(seed=0)
    truncated = False
    for _ in range(40):
        obs, _, _, truncated, info = env.step([0.1, 0.0, 0.0])
        assert np.all(np.isfinite(obs))
        if truncated:
            break
    assert truncated and info["truncation_reason"] == LEFT_TABLE and "object_below_table" not in info


@pytest.mark.parametrize("task", ["push", "pick-place"])
def test_an_object_below_the_table_top_truncates_with_its_own_reason(task):
    # Where tunnelling leaves it: under the table, its centre within the table's extent.
    env = sim.make_env(make_scene(task, "paper", noise_p=0.0))
    env.reset(seed=0)
    assert_a_sunk_object_truncates(env)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"object_start": (1.4, 0.0)}, "off the table"),
        ({"goal": (0.0, -1.45)}, "off the table"),
        ({"ee_start": (-0.6, -0.3, 0.1)}, "overlaps"),
        ({"ee_start": (0.0, 0.0, 2.0)}, "outside the workspace"),
        ({"noise_p": 1.5}, "noise"),
    ],
)
def test_invalid_start_or_goal_gives_a_clear_error(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        gym.make("fvrs/Push-v0", **kwargs)


def test_unknown_example_names_the_choices():
    with pytest.raises(ConfigError, match="expected one of paper, easy, hard"):
        gym.make("fvrs/Push-v0", example="nope")


def test_scene_description_round_trips_through_a_dict():
    for task in ("push", "pick-place"):
        scene = make_scene(task, "paper", substeps=9)
        assert sim.Scene.from_dict(scene.to_dict()) == scene
        assert dataclasses.replace(scene, noise_p=0.0).noise_p == 0.0
