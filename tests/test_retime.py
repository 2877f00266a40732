"""The retimer every robot shares (``planning.retime.PathRetimer``): its pieces, its ends and its trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from planning.retime import PathRetimer, Retimer, Trajectory
from sim.scene import Control

STEP = Control().max_step


def test_the_sphere_retimer_is_the_shared_one_on_its_positions():
    r = Retimer(Control())
    assert isinstance(r, PathRetimer)
    path = np.array([[0.0, 0.0, 0.1], [0.5, 0.0, 0.1], [0.5, 0.4, 0.1]])
    traj = r.trajectory(path, path)
    assert np.array_equal(traj.joints, traj.points) and np.array_equal(r.retime(path), traj.points)
    assert np.array_equal(traj.points[0], path[0]) and np.array_equal(traj.points[-1], path[-1])
    assert np.abs(np.diff(traj.points, axis=0)).max() <= STEP + 1e-9
    # It stops at the corner: the corner is a sample, and the speed there is zero.
    corner = np.flatnonzero(np.all(traj.points == path[1], axis=1))
    assert len(corner) == 1 and np.all(traj.velocities[[0, corner[0], -1]] == 0.0)


def test_the_path_ends_exactly_at_its_last_point_even_next_to_the_one_before():
    path = np.array([[0.0, 0.0, 0.1], [0.3, 0.0, 0.1], [0.3 + 1e-13, 0.0, 0.1]])
    out = Retimer(Control()).retime(path)
    assert np.array_equal(out[-1], path[-1])


def test_a_short_two_point_piece_is_one_step():
    path = np.array([[0.0, 0.0, 0.1], [0.05, -0.02, 0.1]])
    assert np.array_equal(Retimer(Control()).retime(path), path)


def test_trajectories_select_and_concatenate_on_their_shared_samples():
    a = Trajectory(np.arange(6.0).reshape(3, 2), np.zeros((3, 2)), np.arange(9.0).reshape(3, 3))
    b = Trajectory(
        a.joints[-1:] + np.array([[0.0], [1.0]]), np.ones((2, 2)), a.points[-1:] + np.array([[0.0], [1.0]])
    )
    both = Trajectory.concatenate([a, b])
    assert (
        len(both) == 4
        and np.array_equal(both.joints[:3], a.joints)
        and np.array_equal(both.points[3], b.points[1])
    )
    assert np.array_equal(
        both.select(np.array([True, False, False, True])).velocities, [[0.0, 0.0], [1.0, 1.0]]
    )


@pytest.mark.parametrize("n", [1, 3])
def test_a_path_of_one_distinct_point_is_one_sample_at_rest(n):
    path = np.tile([0.2, 0.1, 0.3], (n, 1))
    traj = Retimer(Control()).trajectory(path, path)
    assert len(traj) == 1 and np.array_equal(traj.points[0], path[0]) and not traj.velocities.any()
