"""Checking a planner's path (paths/route.py)."""

import math

import numpy as np
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.paths.route import check_route, obstacles_crossed, PathRefused
from p3at_nmpc.trajectory import ArcSpline
import pytest

POSES = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.3], [2.0, 0.0, -0.3], [3.0, 0.0, 0.0]])


def test_a_good_path_becomes_its_route():
    route = check_route(POSES, 'odom')
    np.testing.assert_array_equal(route.points, POSES[:, :2])
    np.testing.assert_array_equal(route.goal, POSES[-1])
    assert route.times is None
    assert route.length == pytest.approx(2 * math.hypot(1.0, 0.5) + 1.0)


def test_an_empty_path_cancels():
    assert check_route(np.zeros((0, 3)), 'odom') is None
    assert check_route(np.zeros((0, 3)), 'map') is None  # no poses: nothing to transform


@pytest.mark.parametrize('poses, frame, words', [
    (POSES, 'map', "frame 'map' is not the odometry frame 'odom'"),
    (POSES, '', "frame '' is not the odometry frame"),
    (np.where(np.arange(12).reshape(4, 3) == 4, np.nan, POSES), 'odom', 'pose 1 is not finite'),
    (np.where(np.arange(12).reshape(4, 3) == 9, np.inf, POSES), 'odom', 'pose 3 is not finite'),
    (POSES[:1], 'odom', 'one pose is not a route'),
    (POSES[[0, 1, 1, 2]], 'odom', 'poses 1 and 2 repeat one place'),
    (POSES * [1e5, 1, 1], 'odom', 'outside the world'),
], ids=['frame', 'no_frame', 'nan', 'inf', 'one_pose', 'repeated', 'outside'])
def test_bad_paths_are_refused_in_one_line(poses, frame, words):
    with pytest.raises(PathRefused, match=words) as err:
        check_route(poses, frame)
    assert '\n' not in str(err.value)


def test_the_limits_on_size_and_length():
    line = np.column_stack([np.arange(20.0), np.zeros(20), np.zeros(20)])
    with pytest.raises(PathRefused, match='20 poses exceed path.max_poses = 10'):
        check_route(line, 'odom', max_poses=10)
    with pytest.raises(PathRefused, match='19.0 m long, beyond path.max_length = 10'):
        check_route(line, 'odom', max_length=10.0)
    assert check_route(line, 'odom', max_poses=20, max_length=19.0) is not None


def test_stamps_when_used_must_increase():
    route = check_route(POSES, 'odom', np.array([5.0, 6.0, 8.0, 9.5]))
    np.testing.assert_array_equal(route.times, [0.0, 1.0, 3.0, 4.5])
    with pytest.raises(PathRefused, match='stamps must increase'):
        check_route(POSES, 'odom', np.array([5.0, 6.0, 6.0, 9.5]))


def test_the_obstacles_a_route_goes_through():
    spline = ArcSpline(POSES[:, :2])
    on_it = Obstacle(2.0, 0.0, 0.2)
    near = Obstacle(1.0, 1.0, 0.3)  # the route passes 0.5 m below its centre
    assert obstacles_crossed(spline, (near, on_it)) == [1]
    assert obstacles_crossed(spline, ()) == []
