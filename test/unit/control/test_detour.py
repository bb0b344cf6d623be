"""The DFL's detour (Fig. 2), planned from the robot's state: where it starts, goes and ends."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.control.detour import (_exit_time, needs_detour, plan_detour, plan_rejoin,
                                      segment_distance)
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.trajectory import Circle
import pytest

CIRCLE = Circle((0.0, 0.0), 2.0, 0.5)
OBSTACLE = Obstacle(-2.0, 0.0, 0.3, 0.1)  # on the circle, met at t = 4 pi s
D1, D2 = 0.2, 0.5
R_INNER, R_OUTER = 0.3 + D1, 0.3 + D1 + D2


def nominal(times):
    r = CIRCLE(times)
    return np.stack([r.x, r.y], axis=-1), np.stack([r.dx, r.dy], axis=-1)


def at(t):
    (p,), (v,) = nominal(np.array([t]))
    return p, v


def entry_time():
    """When the nominal enters the zone before the obstacle (bisection)."""
    lo, hi = 3 * np.pi, 4 * np.pi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = np.hypot(*(at(mid)[0] - OBSTACLE.center)) < R_OUTER
        lo, hi = (lo, mid) if inside else (mid, hi)
    return hi


def sampled(detour, n=2001):
    times = np.linspace(detour.t1, detour.t2, n)
    return np.array([detour.point(t)[0] for t in times])


def test_from_a_robot_on_the_nominal_it_runs_round_r_o_plus_d1_and_rejoins_on_time():
    t0 = entry_time() + 1e-6
    p, v = at(t0)
    detour = plan_detour(OBSTACLE, p, v, nominal, t0, D1, D2, 0.5)
    # It starts at the robot with its velocity (no kick) ...
    start, start_v, _ = detour.point(t0)
    np.testing.assert_allclose(start, p, atol=1e-9)
    np.testing.assert_allclose(start_v, v, atol=1e-6)
    # ... and ends on the nominal where it leaves the zone, symmetric about t = 4 pi.
    assert detour.t1 + detour.t2 == pytest.approx(8 * np.pi, abs=1e-3)
    end, end_v, _ = detour.point(detour.t2)
    np.testing.assert_allclose(end, at(detour.t2)[0], atol=1e-8)
    np.testing.assert_allclose(end_v, at(detour.t2)[1], atol=1e-6)
    rho = np.hypot(*(sampled(detour) - OBSTACLE.center).T)
    assert rho.min() >= R_INNER - 1e-9
    assert rho.min() < R_INNER + 1e-9  # it does follow the circle r_o + d1
    # The nominal runs through the centre heading -y: the detour passes on the right of the
    # robot's way, the -x side (anticlockwise about the centre).
    assert sampled(detour)[:, 0].min() < -2.0 - R_INNER + 0.01


@pytest.mark.parametrize('offset', [-0.35, 0.35])
def test_from_a_robot_off_the_nominal_the_path_keeps_d1_from_the_surface(offset):
    # The robot is 0.35 m inside or outside the circle, in the zone, heading along the
    # nominal: the detour starts where it is and never comes inside r_o + d1.
    t0 = 4 * np.pi - 1.0
    p, v = at(t0)
    robot = p * (1.0 + offset / 2.0)
    detour = plan_detour(OBSTACLE, robot, v, nominal, t0, D1, D2, 0.5)
    np.testing.assert_allclose(detour.point(t0)[0], robot, atol=1e-9)
    rho = np.hypot(*(sampled(detour) - OBSTACLE.center).T)
    assert rho.min() >= R_INNER - 1e-9
    end = detour.point(detour.t2)[0]
    np.testing.assert_allclose(end, at(detour.t2)[0], atol=1e-8)


def test_a_lagging_robot_is_taken_round_not_through_and_rejoins_further_on():
    # The nominal is already past the obstacle (just outside the zone, moving away); the
    # robot lags behind it on the far side: the segment between them crosses the obstacle.
    t = 4 * np.pi + 2.2
    robot = np.array([-2.05, 0.75])
    velocity = np.array([0.0, -0.5])
    target = at(t)[0]
    assert segment_distance(robot, target, OBSTACLE.center) < OBSTACLE.radius
    assert needs_detour(OBSTACLE, robot, target, nominal, t, D1, D2, 0.5)
    detour = plan_detour(OBSTACLE, robot, velocity, nominal, t, D1, D2, 0.5)
    assert detour.t2 > t + 1.0  # stretched: it cannot be driven by then at 0.5 m/s
    points = sampled(detour)
    assert np.hypot(*(points - OBSTACLE.center).T).min() >= R_INNER - 1e-9
    np.testing.assert_allclose(points[-1], at(detour.t2)[0], atol=1e-8)
    length = np.sum(np.hypot(*np.diff(points, axis=0).T))
    assert length / (detour.t2 - detour.t1) < 0.5 * 1.6  # at most 1.5 x the speed asked


def test_needs_detour_only_for_an_obstacle_in_the_robot_s_way():
    t = 4 * np.pi - 1.0
    p, _ = at(t)
    # Outside the zone: never.
    assert not needs_detour(OBSTACLE, p + [-3.0, 0.0], p, nominal, t, D1, D2, 0.5)
    # On the nominal, which runs into the obstacle ahead: yes.
    near = at(4 * np.pi - 1.5)[0]
    assert needs_detour(OBSTACLE, near, near, nominal, 4 * np.pi - 1.5, D1, D2, 0.5)
    # An obstacle 0.8 m outside the circle, with the robot on the nominal in its zone: the
    # nominal stays clear by d1 and nothing stands between robot and target.
    far = Obstacle(-2.8, 0.0, 0.3, 0.1)
    q = at(4 * np.pi)[0]
    assert np.hypot(*(q - far.center)) < R_OUTER
    assert not needs_detour(far, q, q, nominal, 4 * np.pi, D1, D2, 0.5)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-0.3, 0.3), st.floats(-1.0, 1.0))
def test_detour_derivatives_are_consistent(s, offset, turn):
    t0 = 4 * np.pi - 1.0
    p, v = at(t0)
    c, n = np.cos(turn), np.sin(turn)
    velocity = np.array([c * v[0] - n * v[1], n * v[0] + c * v[1]])
    detour = plan_detour(OBSTACLE, p * (1.0 + offset / 2.0), velocity, nominal, t0, D1, D2,
                         0.5)
    h = 1e-5
    t = min(max(detour.t1 + s * (detour.t2 - detour.t1), detour.t1 + h), detour.t2 - h)
    (p_minus, v_minus, a_minus), (_, v_mid, a), (p_plus, v_plus, a_plus) = (
        detour.point(t - h), detour.point(t), detour.point(t + h))
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v_mid, atol=1e-5)
    # The acceleration is piecewise smooth (it jumps where a ramp meets the circle): the
    # difference quotient of the velocity lies between its values on either side.
    quotient = (v_plus - v_minus) / (2 * h)
    sides = np.stack([a_minus, a, a_plus])
    assert np.all(quotient >= sides.min(axis=0) - 1e-3)
    assert np.all(quotient <= sides.max(axis=0) + 1e-3)


def test_a_rejoin_runs_from_the_robot_state_to_the_nominal_state():
    def nominal(times):
        return (np.column_stack([0.5 * times, np.zeros_like(times)]),
                np.column_stack([np.full_like(times, 0.5), np.zeros_like(times)]))

    rejoin = plan_rejoin(np.array([0.0, -0.3]), np.array([0.4, 0.1]), nominal, 1.0, 2.0)
    p, v, _ = rejoin.point(1.0)
    np.testing.assert_allclose(np.concatenate([p, v]), [0.0, -0.3, 0.4, 0.1], atol=1e-12)
    p, v, _ = rejoin.point(3.0)
    np.testing.assert_allclose(np.concatenate([p, v]), [1.5, 0.0, 0.5, 0.0], atol=1e-12)
    # Halfway the acceleration is what the cubic needs (finite differences of the position).
    h = 1e-4
    p0, p1, p2 = (rejoin.point(2.0 + d)[0] for d in (-h, 0.0, h))
    np.testing.assert_allclose(rejoin.point(2.0)[2], (p2 - 2 * p1 + p0) / h ** 2, atol=1e-5)
    np.testing.assert_allclose(rejoin.point(5.0)[0], [1.5, 0.0])  # held at the end


def _exit_by_bisection(nominal, center, r_outer, t, max_duration, resolution):
    """Return the exit time as the whole grid and 40 bisections give it (the reference)."""
    times = t + np.arange(0.0, max_duration + resolution, resolution)
    dist = np.hypot(*(nominal(times)[0] - center).T)
    away = np.append(np.diff(dist) >= 0.0, True)
    k = int(np.flatnonzero((dist >= r_outer) & away)[0])
    if k == 0 or dist[k - 1] >= r_outer:
        return float(times[k])
    lo, hi = float(times[k - 1]), float(times[k])
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if float(np.hypot(*(nominal(np.array([mid]))[0][0] - center))) < r_outer:
            lo = mid
        else:
            hi = mid
    return hi


@pytest.mark.parametrize('t, r_outer', [(0.0, 1.0), (5.0, 1.0), (11.0, 0.8), (12.6, 1.2),
                                        (3.0, 0.3)])
def test_the_windowed_exit_search_finds_the_whole_grid_s_exit(t, r_outer):
    circle = Circle((0.0, 0.0), 2.0, 0.5)

    def nominal(times):
        r = circle(times)
        return np.stack([r.x, r.y], axis=-1), np.stack([r.dx, r.dy], axis=-1)

    center = np.array([-2.0, 0.0])  # on the circle, passed at 4 pi s (and 12 pi s ...)
    found = _exit_time(nominal, center, r_outer, t, 120.0, 0.02)
    assert abs(found - _exit_by_bisection(nominal, center, r_outer, t, 120.0, 0.02)) < 1e-6
    assert _exit_time(nominal, np.array([0.0, 0.0]), 3.0, t, 30.0, 0.02) is None  # never out
