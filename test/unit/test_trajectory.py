"""
Tests of the reference trajectories (17) and of the start conditions in docs/design.md, section 5.

The derivatives every trajectory reports are checked against central finite differences of
its own positions, and ``vr, wr, thr`` against (17) evaluated on those finite differences, so
that a wrong analytic derivative cannot hide behind an equally wrong formula.
"""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.trajectory import (ArcSpline, Circle, FigureEight, make_trajectory, Standstill,
                                  Trajectory, Waypoints)
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.optimize import minimize_scalar

WAYPOINTS_X = (0.0, 2.0, 3.0, 1.0, -1.0)
WAYPOINTS_Y = (0.0, 0.0, 2.0, 3.0, 1.0)

TRAJECTORIES = {
    'circle': lambda: Circle((1.0, -0.5), 1.5, 0.6),
    'figure_eight': lambda: FigureEight((-0.5, 2.0), 2.0, 0.5),
    'waypoints_closed': lambda: Waypoints(WAYPOINTS_X, WAYPOINTS_Y, 0.4, closed=True),
    'waypoints_open': lambda: Waypoints(WAYPOINTS_X, WAYPOINTS_Y, 0.4, closed=False),
}


def span(traj: Trajectory) -> float:
    """Return one period of a closed trajectory, or the driving time of an open one."""
    return traj.period if np.isfinite(traj.period) else traj.duration


def sample_times(traj: Trajectory, count: int = 400, margin: float = 0.05) -> np.ndarray:
    """Spread sample times over the trajectory (an open one is sampled before it ends)."""
    return np.linspace(margin, span(traj) - margin, count)


@pytest.fixture(params=sorted(TRAJECTORIES))
def traj(request) -> Trajectory:
    """Build each trajectory kind in turn."""
    return TRAJECTORIES[request.param]()


def test_first_derivatives_match_finite_differences(traj):
    t, h = sample_times(traj), 1e-4
    ref, plus, minus = traj(t), traj(t + h), traj(t - h)
    np.testing.assert_allclose(ref.dx, (plus.x - minus.x) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(ref.dy, (plus.y - minus.y) / (2 * h), atol=1e-6)


def test_second_derivatives_match_finite_differences(traj):
    t, h = sample_times(traj), 1e-3
    ref, plus, minus = traj(t), traj(t + h), traj(t - h)
    np.testing.assert_allclose(ref.ddx, (plus.x - 2 * ref.x + minus.x) / h**2, atol=1e-5)
    np.testing.assert_allclose(ref.ddy, (plus.y - 2 * ref.y + minus.y) / h**2, atol=1e-5)


def test_speed_heading_and_turn_rate_follow_equation_17(traj):
    t, h = sample_times(traj), 1e-4
    ref, plus, minus = traj(t), traj(t + h), traj(t - h)
    vx, vy = (plus.x - minus.x) / (2 * h), (plus.y - minus.y) / (2 * h)
    ax = (plus.x - 2 * ref.x + minus.x) / h**2
    ay = (plus.y - 2 * ref.y + minus.y) / h**2
    np.testing.assert_allclose(ref.v, np.hypot(vx, vy), atol=1e-6)
    heading_gap = np.angle(np.exp(1j * (ref.theta - np.arctan2(vy, vx))))
    np.testing.assert_allclose(heading_gap, 0.0, atol=1e-6)
    np.testing.assert_allclose(ref.w, (ay * vx - ax * vy) / (vx**2 + vy**2), atol=1e-3)
    assert np.all((ref.theta > -np.pi - 1e-12) & (ref.theta <= np.pi + 1e-12))


def test_integral_of_turn_rate_is_the_unwrapped_heading_change(traj):
    t = np.linspace(0.0, span(traj) - 1e-6, 20001)
    ref = traj(t)
    turned = cumulative_trapezoid(ref.w, t, initial=0.0)
    heading = np.unwrap(ref.theta)
    np.testing.assert_allclose(turned, heading - heading[0], atol=1e-5)


def test_pose_and_controls_stack_the_fields(traj):
    ref = traj(np.array([0.0, 1.0, 2.0]))
    np.testing.assert_array_equal(ref.pose(), np.column_stack([ref.x, ref.y, ref.theta]))
    np.testing.assert_array_equal(ref.controls(), np.column_stack([ref.v, ref.w]))
    assert traj(0.5).pose().shape == (3,)


def test_path_spans_the_whole_trajectory(traj):
    path = traj.path(samples=50)
    assert path.shape == (50, 3)
    np.testing.assert_allclose(path[0], traj(0.0).pose(), atol=1e-12)
    np.testing.assert_allclose(path[-1, :2], traj(span(traj)).pose()[:2], atol=1e-9)


# --- circle -----------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), st.floats(0.2, 20.0),
       st.floats(0.05, 2.0))
def test_circle_has_constant_analytic_controls(center, radius, speed):
    circle = Circle(center, radius, speed)
    ref = circle(np.linspace(0.0, 3.0 * circle.period, 101))
    np.testing.assert_allclose(ref.v, speed, rtol=1e-12)
    np.testing.assert_allclose(ref.w, speed / radius, rtol=1e-9)
    np.testing.assert_allclose(np.hypot(ref.x - center[0], ref.y - center[1]), radius,
                               rtol=1e-12)
    assert circle.period == pytest.approx(2.0 * np.pi * radius / speed)


def test_circle_starts_east_of_its_centre_heading_north():
    ref = Circle((1.0, -0.5), 1.5, 0.6)(0.0)
    assert (float(ref.x), float(ref.y)) == pytest.approx((2.5, -0.5))
    assert float(ref.theta) == pytest.approx(np.pi / 2)


def test_circle_runs_counter_clockwise():
    circle = Circle((0.0, 0.0), 2.0, 0.5)
    quarter = circle(circle.period / 4)
    assert (float(quarter.x), float(quarter.y)) == pytest.approx((0.0, 2.0), abs=1e-12)


# --- figure-eight -----------------------------------------------------------------------------


def test_figure_eight_crosses_its_centre_at_t0_heading_45_degrees():
    ref = FigureEight((-0.5, 2.0), 2.0, 0.5)(0.0)
    assert (float(ref.x), float(ref.y)) == pytest.approx((-0.5, 2.0))
    assert float(ref.theta) == pytest.approx(np.pi / 4)


def test_figure_eight_follows_its_definition_and_repeats():
    fig = FigureEight((-0.5, 2.0), 2.0, 0.5)
    t = np.linspace(0.0, 30.0, 301)
    big_w = 0.5 / 2.0
    ref = fig(t)
    np.testing.assert_allclose(ref.x, -0.5 + 2.0 * np.sin(big_w * t), atol=1e-12)
    np.testing.assert_allclose(ref.y, 2.0 + 2.0 * np.sin(big_w * t) * np.cos(big_w * t),
                               atol=1e-12)
    later = fig(t + fig.period)
    np.testing.assert_allclose(later.pose(), ref.pose(), atol=1e-9)


def test_figure_eight_crosses_its_centre_again_half_a_period_later():
    fig = FigureEight((0.0, 0.0), 2.0, 0.5)
    ref = fig(fig.period / 2)
    assert (float(ref.x), float(ref.y)) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert float(ref.theta) == pytest.approx(3 * np.pi / 4)


# --- waypoints --------------------------------------------------------------------------------


@pytest.mark.parametrize('closed', [True, False])
def test_waypoints_pass_through_every_point(closed):
    traj = Waypoints(WAYPOINTS_X, WAYPOINTS_Y, 0.4, closed=closed)
    t = np.linspace(0.0, traj.duration, 4001)
    ref = traj(t)
    for px, py in zip(WAYPOINTS_X, WAYPOINTS_Y):
        k = int(np.argmin(np.hypot(ref.x - px, ref.y - py)))
        lo, hi = t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)]
        best = minimize_scalar(lambda s: float(np.hypot(traj(s).x - px, traj(s).y - py)),
                               bounds=(lo, hi), method='bounded',
                               options={'xatol': 1e-10})
        assert best.fun < 1e-6, (px, py, best.fun)


@pytest.mark.parametrize('closed', [True, False])
def test_waypoints_run_at_the_nominal_speed(closed):
    traj = Waypoints(WAYPOINTS_X, WAYPOINTS_Y, 0.4, closed=closed)
    t, h = sample_times(traj, 1000), 1e-4
    plus, minus = traj(t + h), traj(t - h)
    fd_speed = np.hypot(plus.x - minus.x, plus.y - minus.y) / (2 * h)
    np.testing.assert_allclose(fd_speed, 0.4, atol=1e-6)
    np.testing.assert_allclose(traj(t).v, 0.4, atol=1e-9)


def test_waypoints_length_is_the_arc_length_of_the_curve():
    traj = Waypoints(WAYPOINTS_X, WAYPOINTS_Y, 0.4, closed=True)
    dense = traj(np.linspace(0.0, traj.duration, 200001))
    polyline = np.sum(np.hypot(np.diff(dense.x), np.diff(dense.y)))
    assert traj.length == pytest.approx(polyline, rel=1e-6)
    assert traj.duration == pytest.approx(traj.length / 0.4)


def test_closed_waypoints_repeat_and_stay_smooth_across_the_seam():
    traj = Waypoints(WAYPOINTS_X, WAYPOINTS_Y, 0.4, closed=True)
    t = np.linspace(0.0, traj.period, 57)
    np.testing.assert_allclose(traj(t + traj.period).pose(), traj(t).pose(), atol=1e-9)
    h = 1e-3
    seam, plus, minus = traj(traj.period), traj(traj.period + h), traj(traj.period - h)
    assert float(seam.dx) == pytest.approx(float(plus.x - minus.x) / (2 * h), abs=1e-5)
    assert float(seam.ddy) == pytest.approx(float(plus.y - 2 * seam.y + minus.y) / h**2,
                                            abs=1e-4)
    start = traj(0.0)
    assert (float(start.x), float(start.y)) == pytest.approx((WAYPOINTS_X[0], WAYPOINTS_Y[0]))


def test_open_waypoints_stop_at_the_last_point_holding_the_heading():
    traj = Waypoints(WAYPOINTS_X, WAYPOINTS_Y, 0.4, closed=False)
    just_before = traj(traj.duration - 1e-6)
    after = traj(np.array([traj.duration + 0.1, traj.duration + 50.0]))
    np.testing.assert_allclose(after.x, WAYPOINTS_X[-1], atol=1e-9)
    np.testing.assert_allclose(after.y, WAYPOINTS_Y[-1], atol=1e-9)
    np.testing.assert_array_equal(after.v, 0.0)
    np.testing.assert_array_equal(after.w, 0.0)
    np.testing.assert_allclose(after.theta, float(just_before.theta), atol=1e-5)
    assert traj.period == float('inf')


def test_open_trajectory_path_without_a_duration_is_refused():
    class Line(Trajectory):
        def _derivatives(self, t):
            zero = np.zeros_like(t)
            return t, zero, zero + 1.0, zero, zero, zero

    with pytest.raises(ValueError, match='duration'):
        Line().path()
    assert Line().path(samples=3, duration=2.0)[:, 0] == pytest.approx([0.0, 1.0, 2.0])


@pytest.mark.parametrize('xs, ys, match', [
    ((0.0, 1.0), (0.0, 1.0), 'at least 3'),
    ((0.0, 1.0, 1.0, 2.0), (0.0, 1.0, 1.0, 0.0), 'differ'),
])
def test_bad_waypoints_are_refused(xs, ys, match):
    with pytest.raises(ValueError, match=match):
        Waypoints(xs, ys, 0.5)


# --- factory ----------------------------------------------------------------------------------


def test_make_trajectory_builds_the_configured_kind():
    circle = make_trajectory(SharedConfig(trajectory_center=(1.0, 2.0), trajectory_radius=3.0,
                                          trajectory_speed=0.3))
    assert isinstance(circle, Circle)
    assert (circle.cx, circle.cy, circle.radius) == (1.0, 2.0, 3.0)
    assert circle.omega == pytest.approx(0.1)
    eight = make_trajectory(SharedConfig(trajectory_kind='figure_eight'))
    assert isinstance(eight, FigureEight)
    wp = make_trajectory(SharedConfig(trajectory_kind='waypoints',
                                      trajectory_waypoints_x=WAYPOINTS_X,
                                      trajectory_waypoints_y=WAYPOINTS_Y,
                                      trajectory_closed=False, trajectory_speed=0.7))
    assert isinstance(wp, Waypoints)
    assert (wp.closed, wp.speed) == (False, 0.7)


@pytest.mark.parametrize('trajectory', [Circle((1.0, -1.0), 2.0, 0.5),
                                        Standstill(np.array([1.0, 2.0, 0.3]))])
def test_positions_are_those_of_the_full_evaluation(trajectory):
    t = np.linspace(0.0, 30.0, 61)
    x, y = trajectory.positions(t)
    full = trajectory(t)
    np.testing.assert_array_equal(np.stack([x, y]), np.stack([full.x, full.y]))
    assert np.shape(trajectory.positions(2.0)[0]) == ()


def test_a_route_s_positions_and_headings_need_one_spline_evaluation_each():
    spline = ArcSpline(np.array([[0.0, 0.0], [1.5, 0.8], [3.0, 0.0]]))
    route = Waypoints([0.0, 1.5, 3.0], [0.0, 0.8, 0.0], 0.5, closed=False)
    t = np.linspace(0.0, 2.0 * route.duration, 101)  # moving, then standing at the end
    full = route(t)
    x, y = route.positions(t)
    np.testing.assert_array_equal(np.stack([x, y]), np.stack([full.x, full.y]))
    tangent = route.spline.at(route._arc(t)[0])[1]
    np.testing.assert_allclose(full.theta, np.arctan2(tangent[:, 1], tangent[:, 0]),
                               atol=1e-12)
    np.testing.assert_array_equal(spline.position(np.array([0.0, spline.length])),
                                  spline.at(np.array([0.0, spline.length]))[0])
