"""The path follower's states, routes and goals (loop/path_follower.py)."""

import math

import numpy as np
from p3at_nmpc.loop.path_follower import (CANCELLED, FOLLOWING, GOAL_REACHED, JOIN,
                                          PathFollower, PathLimits, WAITING)
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.paths.timed_path import ProfileLimits
import pytest

PROFILE = ProfileLimits(0.5, 0.3, 1.6)
ROUTE = np.array([[0.0, 0.0, 0.0], [1.0, 0.6, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, math.pi / 2]])
ORIGIN = np.zeros(3)


def follower(**limits):
    return PathFollower(PathLimits(PROFILE, **limits))


def started(f, poses=ROUTE, pose=ORIGIN, reference=None, speed=0.0, obstacles=()):
    assert f.offer(poses, 'odom') is None and f.pending
    assert f.start(reference, pose, speed, obstacles) is None
    return f.trajectory


def test_it_waits_until_a_path_is_offered_then_starts_at_the_next_tick():
    f = follower()
    assert f.state == WAITING and not f.pending and f.trajectory is None
    path = started(f)
    assert f.state == FOLLOWING and not f.pending and f.received == 1
    r = path(0.0)
    assert [float(r.x), float(r.y), float(r.v)] == pytest.approx([0.0, 0.0, 0.0])
    np.testing.assert_allclose(path.path(2)[-1, :2], ROUTE[-1, :2], atol=1e-9)


def test_a_robot_away_from_the_path_is_the_route_start_and_poses_near_it_are_skipped():
    f = follower()
    path = started(f, pose=np.array([-1.0, 0.0, 0.0]), speed=0.3)
    r = path(0.0)
    assert [float(r.x), float(r.y), float(r.v)] == pytest.approx([-1.0, 0.0, 0.3])
    f2 = follower()
    near = ROUTE.copy()
    near[0, :2] = [0.5 * JOIN, 0.0]  # the planner's first pose: where the robot is
    started(f2, near)
    assert len(f2.trajectory.spline.knots) == len(ROUTE)  # the start replaced it


def test_replanning_starts_at_the_reference_with_its_heading_and_speed():
    f = follower()
    old = started(f)
    t = 0.5 * old.duration
    r = old(t)
    reference = np.array([r.x, r.y, r.theta, r.v])
    x, y = float(r.x), float(r.y)
    new_route = np.array([[x, y, 0.0], [x + 1.0, y - 1.5, 0.0], [x + 2.0, y - 3.0, 0.0]])
    new = started(f, new_route, reference=reference)
    n = new(0.0)
    assert [float(n.x), float(n.y), float(n.v)] == pytest.approx([x, y, float(r.v)], abs=1e-9)
    assert math.cos(n.theta - r.theta) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(new.path(2)[-1, :2], new_route[-1, :2], atol=1e-9)


def test_the_goal_needs_the_robot_near_it_and_the_reference_at_its_end():
    f = follower(goal_tolerance=0.1)
    path = started(f)
    goal = ROUTE[-1]
    assert not f.check_goal(goal, 0.0)  # the reference is at the start
    assert not f.check_goal(goal + [0.15, 0.0, 0.0], path.duration)
    assert f.distance_to_goal(goal + [0.05, 0.0, 0.0]) == pytest.approx(0.05)
    assert f.check_goal(goal + [0.05, 0.0, 0.0], path.duration) and f.state == GOAL_REACHED
    assert not f.check_goal(goal, path.duration)  # reached once


def test_with_a_yaw_tolerance_the_heading_counts_and_the_route_arrives_with_it():
    f = follower(goal_yaw_tolerance=0.2)
    path = started(f)
    end = path(path.duration + 1.0)
    assert end.theta == pytest.approx(math.pi / 2, abs=1e-6)
    assert not f.check_goal(ROUTE[-1] - [0.0, 0.0, 0.3], path.duration)
    assert f.check_goal(ROUTE[-1] - [0.0, 0.0, 0.1], path.duration)


def test_an_empty_path_cancels_and_a_refused_one_keeps_the_route():
    f = follower()
    path = started(f)
    bad = ROUTE.copy()
    bad[2, 0] = np.nan
    assert 'not finite' in f.offer(bad, 'odom')
    assert f.refused == 1 and not f.pending and f.trajectory is path and f.state == FOLLOWING
    assert 'frame' in f.offer(ROUTE, 'map') and f.refused == 2
    assert f.offer(np.zeros((0, 3)), 'odom') is None and f.pending
    assert f.start(None, ORIGIN, 0.0, ()) is None
    assert f.state == CANCELLED and f.trajectory is None and f.route is None
    assert f.distance_to_goal(ORIGIN) == math.inf


def test_one_message_through_two_readers_counts_once():
    f = follower()
    assert f.offer(ROUTE, 'odom', stamp=12.5) is None
    assert f.offer(ROUTE, 'odom', stamp=12.5) is None
    assert f.received == 1
    assert f.offer(ROUTE, 'odom', stamp=13.0) is None and f.received == 2


def test_the_obstacles_the_route_crosses_are_kept_for_the_warning():
    f = follower()
    started(f, obstacles=(Obstacle(2.0, 0.0, 0.2), Obstacle(9.0, 9.0, 0.2)))
    assert f.crossed == [0]


def test_stamped_routes_keep_their_schedule():
    f = follower(use_stamps=True)
    assert f.offer(ROUTE, 'odom', np.array([0.0, 2.0, 4.0, 6.0])) is None
    assert f.start(None, ORIGIN, 0.0, ()) is None
    assert f.trajectory.duration == pytest.approx(6.0, abs=0.01)
    assert 'stamps must increase' in f.offer(ROUTE, 'odom', np.array([0.0, 2.0, 2.0, 6.0]))
