"""Tests of the circular obstacles, their clearance and the avoidance constraint (18)-(19)."""

import casadi as ca
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.obstacles import (clearance, constraint_19, Obstacle, obstacles_from_config,
                                 on_path, penetration)
import pytest


def test_clearance_is_distance_to_the_surface():
    # |(4, 6) - (1, 2)| = 5 (a 3-4-5 triangle), minus the radius 0.5.
    assert float(clearance(np.array([4.0, 6.0]), (Obstacle(1.0, 2.0, 0.5),))) == \
        pytest.approx(4.5)


def test_clearance_takes_the_nearest_obstacle():
    obstacles = (Obstacle(0.0, 0.0, 1.0), Obstacle(10.0, 0.0, 2.0))
    # From (7, 0): 7 - 1 = 6 to the first, 3 - 2 = 1 to the second.
    assert float(clearance(np.array([7.0, 0.0]), obstacles)) == pytest.approx(1.0)
    assert float(clearance(np.array([-3.0, 0.0]), obstacles)) == pytest.approx(2.0)


def test_clearance_is_negative_inside():
    assert float(clearance(np.array([1.0, 2.0]), (Obstacle(1.0, 2.0, 0.5),))) == \
        pytest.approx(-0.5)
    assert float(clearance(np.array([1.2, 2.0]), (Obstacle(1.0, 2.0, 0.5),))) == \
        pytest.approx(-0.3)


def test_clearance_ignores_the_back_off():
    assert float(clearance(np.array([3.0, 0.0]), (Obstacle(0.0, 0.0, 1.0, epsilon=0.5),))) == \
        pytest.approx(2.0)


def test_clearance_without_obstacles_is_infinite_per_point():
    result = clearance(np.zeros((4, 2)), ())
    assert result.shape == (4,)
    assert np.all(np.isinf(result))


def test_clearance_keeps_the_leading_shape():
    points = np.array([[[0.0, 3.0], [0.0, 5.0]], [[4.0, 0.0], [0.0, 0.0]]])
    result = clearance(points, (Obstacle(0.0, 0.0, 1.0),))
    assert result.shape == (2, 2)
    np.testing.assert_allclose(result, [[2.0, 4.0], [3.0, -1.0]])


def _c19(point, obstacle):
    """(19) of a point and an obstacle, through the one function."""
    return constraint_19(point[0] - obstacle.x, point[1] - obstacle.y,
                         obstacle.inflated_radius)


@settings(deadline=None)
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.01, 5.0), st.floats(0.0, 2.0),
       st.floats(-np.pi, np.pi), st.floats(0.0, 20.0))
def test_constraint_19_is_zero_on_the_inflated_circle_and_grows_outward(x, y, r, eps, a, d):
    obstacle = Obstacle(x, y, r, eps)
    direction = np.array([np.cos(a), np.sin(a)])
    on_boundary = obstacle.center + obstacle.inflated_radius * direction
    assert _c19(on_boundary, obstacle) == pytest.approx(0.0, abs=1e-9)
    point = obstacle.center + d * direction
    expected = d**2 / (r * (1 + eps))**2 - 1.0
    assert _c19(point, obstacle) == pytest.approx(expected, rel=1e-9, abs=1e-9)
    # the depth that (19) means, in metres, to the inflated radius
    depth = penetration(point, (obstacle,))[0]
    assert depth == pytest.approx(obstacle.inflated_radius - d, abs=1e-6)


def test_constraint_19_hand_values():
    obstacle = Obstacle(0.0, 0.0, 1.0, epsilon=0.1)
    # 2.2^2 / 1.1^2 - 1 = 4 - 1 = 3; at the centre -1; at the inflated radius 1.1: 0.
    assert _c19(np.array([2.2, 0.0]), obstacle) == pytest.approx(3.0)
    assert _c19(np.array([0.0, 0.0]), obstacle) == pytest.approx(-1.0)
    assert _c19(np.array([0.0, -1.1]), obstacle) == pytest.approx(0.0, abs=1e-12)
    assert obstacle.inflated_radius == pytest.approx(1.1)
    assert obstacle.backoff == pytest.approx(0.1)


def test_constraint_19_is_the_same_function_for_casadi():
    p = ca.SX.sym('p', 2)
    f = ca.Function('c19', [p], [constraint_19(p[0] - 1.0, p[1] + 2.0, 0.5)])
    for point in ([0.0, 0.0], [1.5, -2.0], [3.0, 4.0]):
        assert float(f(point)) == pytest.approx(constraint_19(point[0] - 1.0, point[1] + 2.0,
                                                              0.5))


@pytest.mark.parametrize('kwargs', [
    {'x': 0.0, 'y': 0.0, 'radius': 0.0},
    {'x': 0.0, 'y': 0.0, 'radius': -1.0},
    {'x': 0.0, 'y': 0.0, 'radius': float('nan')},
    {'x': 0.0, 'y': 0.0, 'radius': float('inf')},
    {'x': float('nan'), 'y': 0.0, 'radius': 1.0},
    {'x': 0.0, 'y': float('inf'), 'radius': 1.0},
    {'x': 0.0, 'y': 0.0, 'radius': 1.0, 'epsilon': -0.1},
    {'x': 0.0, 'y': 0.0, 'radius': 1.0, 'epsilon': float('nan')},
    {'x': 0.0, 'y': 0.0, 'radius': 1.0, 'path': ((0.0, 0.0, 0.0),)},  # one row
    {'x': 0.0, 'y': 0.0, 'radius': 1.0, 'path': ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))},
    {'x': 0.0, 'y': 0.0, 'radius': 1.0, 'path': ((0.0, 0.0, 0.0), (1.0, float('nan'), 0.0))},
])
def test_invalid_obstacles_are_rejected(kwargs):
    with pytest.raises(ValueError):
        Obstacle(**kwargs)


def test_obstacles_from_config_uses_per_obstacle_or_default_back_off():
    shared = SharedConfig(obstacles_x=(1.0, 2.0), obstacles_y=(3.0, 4.0),
                          obstacles_radius=(0.5, 0.6), obstacle_epsilon=0.2)
    assert obstacles_from_config(shared) == (Obstacle(1.0, 3.0, 0.5, 0.2),
                                             Obstacle(2.0, 4.0, 0.6, 0.2))
    shared = SharedConfig(obstacles_x=(1.0, 2.0), obstacles_y=(3.0, 4.0),
                          obstacles_radius=(0.5, 0.6), obstacles_epsilon=(0.0, 0.3))
    assert [o.epsilon for o in obstacles_from_config(shared)] == [0.0, 0.3]


def test_obstacles_from_config_with_empty_lists_is_none():
    shared = SharedConfig(obstacles_x=(), obstacles_y=(), obstacles_radius=())
    assert obstacles_from_config(shared) == ()


def test_clearance_over_time_takes_a_moving_obstacle_where_it_is_then():
    walker = Obstacle(0.0, 2.0, 0.5, vx=0.0, vy=-1.0)
    points = np.zeros((3, 2))
    np.testing.assert_allclose(clearance(points, (walker,), np.array([0.0, 1.0, 2.0])),
                               [1.5, 0.5, -0.5])
    np.testing.assert_allclose(clearance(points, (walker,)), 1.5)  # no times: as listed


def test_an_obstacle_on_a_path_is_where_the_path_puts_it_then():
    # A robot's plan: east for 1 s at 1 m/s, then north; seen at its second 0.5.
    robot = on_path([(0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (2.0, 1.0, 1.0)], 0.8, now=0.5)
    assert (robot.x, robot.y) == pytest.approx((0.5, 0.0))
    assert (robot.vx, robot.vy) == pytest.approx((1.0, 0.0), abs=1e-6)
    np.testing.assert_allclose(robot.centres(np.array([0.0, 0.5, 1.0, 2.5])),
                               [[0.5, 0.0], [1.0, 0.0], [1.0, 0.5], [1.0, 2.0]])  # on, beyond
    later = robot.moved(1.0)  # the same path, 1 s on
    assert (later.x, later.y, later.vx, later.vy) == pytest.approx((1.0, 0.5, 0.0, 1.0),
                                                                   abs=1e-6)
    assert later.moving and robot.moving
    # Clearance over time follows the path, not the velocity of now.
    points = np.array([[1.0, 0.5], [1.0, 0.5]])
    np.testing.assert_allclose(clearance(points, (robot,), np.array([0.0, 1.0])),
                               [np.hypot(0.5, 0.5) - 0.8, -0.8])
