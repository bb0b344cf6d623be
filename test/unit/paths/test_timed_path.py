"""The speed profile and the timed route (paths/timed_path.py)."""

import numpy as np
from p3at_nmpc.paths.timed_path import ProfileLimits, speed_profile, StampedPath, TimedPath
from p3at_nmpc.trajectory import ArcSpline
import pytest

LIMITS = ProfileLimits(speed=0.5, a_max=0.3, w_limit=1.6)
S_ROUTE = np.array([[0.0, 0.0], [1.5, 0.8], [3.0, 0.0], [4.5, -0.8], [6.0, 0.0]])
ZIGZAG = np.array([[0.0, 0.0], [0.5, 0.4], [1.0, -0.4], [1.5, 0.4], [2.0, -0.4], [2.5, 0.0]])


def sampled(path, n=20_000):
    t = np.linspace(0.0, path.duration + 2.0, n)
    return t, path(t)


@pytest.mark.parametrize('v0', [0.0, 0.3, 0.5])
def test_profile_keeps_every_bound_from_v0_to_rest(v0):
    s = np.linspace(0.0, 5.0, 501)
    kappa = 2.0 * np.sin(s)  # up to 2 1/m: 0.8 m/s allowed at most where it is 0
    v = speed_profile(s, kappa, LIMITS, v0)
    assert v[0] == pytest.approx(v0) and v[-1] == 0.0
    assert np.all(v <= LIMITS.speed + 1e-12)
    assert np.all(np.abs(kappa[1:-1]) * v[1:-1] <= LIMITS.w_limit + 1e-9)
    assert np.all(np.abs(np.diff(v ** 2)) <= 2 * LIMITS.a_max * np.diff(s) + 1e-9)
    assert v[250] > 0.1  # and it moves where it may


def test_a_start_faster_than_the_curve_allows_keeps_its_speed():
    s = np.linspace(0.0, 2.0, 201)
    v = speed_profile(s, np.full(201, 10.0), LIMITS, v0=0.5)  # 0.16 m/s allowed
    assert v[0] == 0.5 and v[1] == pytest.approx(LIMITS.w_limit / 10.0)


@pytest.mark.parametrize('points', [S_ROUTE, ZIGZAG], ids=['s_route', 'zigzag'])
def test_the_timed_route_keeps_speed_turn_rate_and_acceleration(points):
    path = TimedPath(ArcSpline(points), LIMITS)
    t, r = sampled(path)
    accel = np.diff(r.v) / np.diff(t)
    print(f'\nmax v {r.v.max():.4f} m/s, |wr| {np.abs(r.w).max():.4f} rad/s, '
          f'|dv/dt| {np.abs(accel).max():.4f} m/s^2, {path.duration:.2f} s for '
          f'{path.length:.2f} m')
    assert r.v.max() <= LIMITS.speed * 1.0001
    assert np.abs(r.w).max() <= LIMITS.w_limit * 1.005  # between the profile's grid points
    assert np.abs(accel).max() <= LIMITS.a_max * 1.001
    assert path.duration >= path.length / LIMITS.speed
    np.testing.assert_allclose([r.x[0], r.y[0]], points[0], atol=1e-9)
    np.testing.assert_allclose([r.x[-1], r.y[-1]], points[-1], atol=1e-9)
    assert r.v[0] == 0.0 and r.v[-1] == 0.0 and r.w[-1] == 0.0


def test_the_zigzag_is_slowed_where_it_turns_and_only_there():
    path = TimedPath(ArcSpline(ZIGZAG), ProfileLimits(0.5, 2.0, 1.0))
    kappa = np.abs(path.spline.curvature(path.s))
    tight, straight = kappa > 4.0, kappa < 0.5
    assert tight.any() and straight.any()
    assert np.all(path.v[tight] <= 1.0 / 4.0 + 1e-9)
    assert path.v[straight][5:-5].max() == pytest.approx(0.5)


def test_the_reference_is_the_derivative_of_its_position():
    path = TimedPath(ArcSpline(S_ROUTE), LIMITS, v0=0.2)
    t = np.linspace(0.5, path.duration - 0.5, 400)
    h = 1e-5
    r, r1, r0 = path(t), path(t + h), path(t - h)
    np.testing.assert_allclose(r.dx, (r1.x - r0.x) / (2 * h), atol=1e-5)
    np.testing.assert_allclose(r.dy, (r1.y - r0.y) / (2 * h), atol=1e-5)
    np.testing.assert_allclose(r.ddx, (r1.dx - r0.dx) / (2 * h), atol=2e-3)
    heading = np.arctan2(r.dy, r.dx)
    np.testing.assert_allclose(np.cos(r.theta - heading), 1.0, atol=1e-9)
    assert path(0.0).v == pytest.approx(0.2)


def test_remaining_and_nearest_time_along_the_route():
    path = TimedPath(ArcSpline(S_ROUTE), LIMITS)
    assert path.remaining(0.0) == pytest.approx(path.length)
    assert path.remaining(path.duration + 5.0) == 0.0
    t = 0.6 * path.duration
    r = path(t)
    assert path.nearest_time(np.array([r.x, r.y]), 0.0) == pytest.approx(t, abs=0.03)
    poses = path.path(50)
    assert poses.shape == (50, 3)
    np.testing.assert_allclose(poses[-1, :2], S_ROUTE[-1], atol=1e-9)


def test_a_stamped_route_keeps_its_schedule():
    spline = ArcSpline(S_ROUTE)
    times = np.array([0.0, 4.0, 9.0, 12.0, 20.0])
    path = StampedPath(spline, times)
    r = path(times)
    np.testing.assert_allclose(np.column_stack([r.x, r.y]), S_ROUTE, atol=1e-6)
    assert path.duration == 20.0 and path(25.0).v == 0.0
    with pytest.raises(ValueError, match='increase'):
        StampedPath(spline, np.array([0.0, 4.0, 4.0, 12.0, 20.0]))


def test_limits_that_leave_no_motion_are_refused():
    with pytest.raises(ValueError, match='positive'):
        ProfileLimits(0.5, 0.0, 1.0)
