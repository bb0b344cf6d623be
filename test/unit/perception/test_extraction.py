"""
Tests of obstacle extraction from one scan: cleaning, refusals, clusters, circles, phantoms.

The scans come from the test's own ray caster (:mod:`support.ray_caster`: the LMS200, 361
rays over 180 deg, 0.01 m range noise).  ``pytest -s`` prints the accuracy per radius and
range, the false positives of the long runs and what the fuzzing reached.
"""

from __future__ import annotations

from collections import Counter
import math
import os

from hypothesis import given, HealthCheck, seed, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.perception.config import PerceptionConfig
from p3at_nmpc.perception.extraction import (clean_scan, extract, find_circles, fit_circle,
                                             MAX_RAYS, ScanRefused, segment)
import pytest
from support.ray_caster import ANGLE_MAX, cast, MOUNT, RAYS, SCAN

CONFIG = PerceptionConfig()
#: Inputs per fuzz test: small here, ``P3AT_FUZZ_BUDGET=10000`` for a deeper run.
FUZZ_BUDGET = int(os.environ.get('P3AT_FUZZ_BUDGET', '300'))


def _laser_circle(rng: np.random.Generator, radius: float, distance: float,
                  pose: np.ndarray) -> tuple[float, float, float]:
    """Return a disc ``distance`` from the laser at a bearing that keeps it in view, in odom."""
    half = math.asin(radius / distance)
    bearing = rng.uniform(-1.0, 1.0) * (0.5 * math.pi - half - 0.05)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    laser = pose[:2] + np.array([c * MOUNT[0], s * MOUNT[0]])
    heading = pose[2] + bearing
    return (laser[0] + distance * math.cos(heading), laser[1] + distance * math.sin(heading),
            radius)


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(-5.0, 5.0), rng.uniform(-5.0, 5.0), rng.uniform(-4.0, 4.0)])


# --- cleaning -------------------------------------------------------------------------------

def test_clean_scan_keeps_valid_returns_and_counts_the_rest_by_kind():
    ranges = [1.0, math.nan, 2.0, 0.01, -math.inf, 3.0, math.inf, 9.0, 8.0, 0.05, 5e-324]
    returns = clean_scan(ranges, angle_min=-1.0, angle_increment=0.1, range_min=0.05,
                         range_max=8.0)
    np.testing.assert_array_equal(returns.index, [0, 2, 5, 8, 9])
    np.testing.assert_allclose(returns.angles, [-1.0, -0.8, -0.5, -0.2, -0.1])
    np.testing.assert_array_equal(returns.ranges, [1.0, 2.0, 3.0, 8.0, 0.05])
    assert (returns.nan, returns.too_close, returns.no_return, returns.far) == (1, 3, 2, 0)
    # A NaN between 0 and 2 is bridged; 0.01 and -inf, inf and 9 block; nothing between 8 and 9.
    np.testing.assert_array_equal(returns.blocked, [False, True, True, False])


def test_returns_beyond_the_usable_range_are_far_and_block():
    returns = clean_scan([1.0, 7.0, 1.1], -0.1, 0.1, 0.05, 8.0, usable_range=6.0)
    assert returns.far == 1
    np.testing.assert_array_equal(returns.blocked, [True])


def test_an_empty_scan_is_no_obstacle():
    assert extract([], robot_pose=(0, 0, 0), **SCAN) == []


def _scan(**changes):
    fields = {'ranges': np.full(RAYS, 2.0), **SCAN, 'angle_max': ANGLE_MAX}
    fields.update(changes)
    return fields


@pytest.mark.parametrize('changes, words', [
    ({'angle_increment': math.nan}, 'angle_increment is not finite'),
    ({'angle_increment': math.inf}, 'angle_increment is not finite'),
    ({'angle_increment': 0.0}, 'angle_increment 0 rad is below'),
    ({'angle_increment': -0.0087}, 'is below'),
    ({'angle_increment': 5e-324}, 'is below'),
    ({'angle_increment': 'x'}, 'angle_increment is not a number'),
    ({'angle_min': math.nan}, 'angle_min is not finite'),
    ({'angle_min': -math.inf}, 'angle_min is not finite'),
    ({'angle_min': 7.0}, 'outside'),
    ({'angle_max': math.nan}, 'angle_max is not finite'),
    ({'range_min': -0.1}, 'range interval'),
    ({'range_min': 8.0}, 'range interval'),
    ({'range_min': 9.0}, 'range interval'),
    ({'range_max': math.inf}, 'range_max is not finite'),
    ({'range_max': math.nan}, 'range_max is not finite'),
    ({'ranges': np.full(RAYS + 2, 2.0)}, '363 rays, but'),
    ({'ranges': np.full(RAYS - 2, 2.0)}, '359 rays, but'),
    ({'angle_max': 0.25 * math.pi}, 'makes 271'),
    ({'angle_max': -1.7e308}, 'makes too many'),
    ({'ranges': np.full(MAX_RAYS + 1, 2.0), 'angle_increment': 1e-5, 'angle_max': None},
     'more than 10000'),
    ({'ranges': np.full(800, 2.0), 'angle_max': None}, 'more than a full turn'),
    ({'ranges': np.ones((19, 19))}, 'flat list'),
    ({'ranges': ['a', 'b']}, 'ranges are not numbers'),
    ({'ranges': None}, 'flat list'),
])
def test_bad_scan_geometry_is_refused_in_one_line(changes, words):
    with pytest.raises(ScanRefused, match=words) as error:
        clean_scan(**_scan(**changes))
    assert '\n' not in str(error.value)


@pytest.mark.parametrize('n', [RAYS - 1, RAYS, RAYS + 1])
def test_a_ray_more_or_less_than_angle_max_says_is_accepted(n):
    assert clean_scan(**_scan(ranges=np.full(n, 2.0))).ranges.size == n


@pytest.mark.parametrize('pose, mount', [((math.nan, 0, 0), MOUNT), ((0, 0), MOUNT),
                                         ((1e5, 0, 0), MOUNT), ((0, 0, 0), (0, 0, math.inf)),
                                         ((0, 0, 0), 'abc')])
def test_a_bad_pose_or_mount_is_refused(pose, mount):
    with pytest.raises(ScanRefused) as error:
        extract(np.full(RAYS, 2.0), robot_pose=pose, mount=mount, **SCAN)
    assert '\n' not in str(error.value)


# --- clusters -------------------------------------------------------------------------------

def test_segments_split_at_a_range_jump_and_at_free_space_but_bridge_a_nan():
    ranges = np.array([2.0, 2.0, 2.0, math.nan, 2.0, 2.0, 3.0, 3.0, math.inf, 3.0, 3.0])
    returns = clean_scan(ranges, 0.0, math.radians(0.5), 0.05, 8.0)
    clusters = segment(returns, CONFIG)
    assert [returns.index[c].tolist() for c in clusters] == [[0, 1, 2, 4, 5], [6, 7], [9, 10]]


def test_the_breakpoint_threshold_grows_with_range():
    # Consecutive returns 0.5 deg apart on a surface seen head-on at range r are r dphi apart:
    # kept together at 8 m, but a 0.1 m step between them splits them at 1 m, not at 6 m.
    def pieces(r0: float, step: float) -> int:
        returns = clean_scan([r0, r0 + step], 0.0, math.radians(0.5), 0.05, 8.0)
        return len(segment(returns, CONFIG))
    assert pieces(8.0, 0.0) == 1
    assert pieces(1.0, 0.1) == 2
    assert pieces(6.0, 0.1) == 1


# --- circles --------------------------------------------------------------------------------

def test_the_fit_is_exact_on_a_noise_free_arc():
    t = np.linspace(2.0, 4.0, 30)
    points = np.column_stack([1.5 + 0.4 * np.cos(t), -2.0 + 0.4 * np.sin(t)])
    centre, radius, ssr, ssr_line = fit_circle(points)
    np.testing.assert_allclose(centre, [1.5, -2.0], atol=1e-9)
    assert radius == pytest.approx(0.4, abs=1e-9)
    assert ssr < 1e-18 < ssr_line


def test_degenerate_points_give_no_fit():
    assert fit_circle(np.ones((5, 2))) is None
    assert fit_circle(np.full((5, 2), 5e-324)) is None
    assert fit_circle(np.column_stack([np.arange(6.0), 0.5 * np.arange(6.0)])) is None


def _accuracy(radius: float, distance: float, scans: int, rng: np.random.Generator
              ) -> tuple[float, np.ndarray, np.ndarray]:
    """Return the detection rate, centre errors and radius errors over noisy scans."""
    centre_errors, radius_errors = [], []
    for _ in range(scans):
        pose = _random_pose(rng)
        disc = _laser_circle(rng, radius, distance, pose)
        found = extract(cast(pose, [disc], rng=rng), robot_pose=pose, **SCAN)
        assert len(found) <= 1
        if found:
            centre_errors.append(math.hypot(*(found[0].centre - disc[:2])))
            radius_errors.append(found[0].radius - radius)
    return len(centre_errors) / scans, np.array(centre_errors), np.array(radius_errors)


@pytest.mark.parametrize('radius', [0.15, 0.3, 0.6])
def test_circles_are_found_within_centimetres_from_one_to_six_metres(radius):
    """
    Check the error of one scan's circle over 100 scans per range.

    Centre error below 2 cm on average, at most 4 cm up to 4 m and 6 cm beyond; radius error
    below 1 cm on average and 4 cm at most; found in every scan, but a 0.15 m disc (5 or 6
    returns beyond 4 m, the wall test refuses the flattest) in 90 % at 4 to 5 m, 75 % at 6 m.
    """
    rng = np.random.default_rng(int(radius * 100))
    for distance in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        rate, ce, re = _accuracy(radius, distance, 100, rng)
        print(f'\nr {radius:.2f} m at {distance:.0f} m: found {100 * rate:3.0f} %, centre '
              f'error mean {100 * ce.mean():.2f} max {100 * ce.max():.2f} cm, radius error '
              f'mean {100 * re.mean():+.2f} max {100 * np.abs(re).max():.2f} cm', end='')
        small = radius < 0.2
        assert rate >= (0.75 if small and distance > 5.0 else
                        0.9 if small and distance > 3.0 else 1.0)
        assert ce.mean() < 0.02 and ce.max() < (0.06 if distance > 4.0 else 0.04)
        assert abs(re.mean()) < 0.01 and np.abs(re).max() < 0.04


@pytest.mark.parametrize('distance', [2.0, 4.0])
def test_two_close_discs_are_two_obstacles(distance):
    # Two 0.2 m discs side by side, 0.1 m of free space between their surfaces.
    rng = np.random.default_rng(7)
    discs = [(0.16 + distance, 0.25, 0.2), (0.16 + distance, -0.25, 0.2)]
    for _ in range(50):
        found = extract(cast((0, 0, 0), discs, rng=rng), robot_pose=(0, 0, 0), **SCAN)
        assert len(found) == 2
        for disc in discs:
            error = min(math.hypot(*(f.centre - disc[:2])) for f in found)
            assert error < 0.05


def test_a_disc_partly_hidden_behind_another_is_still_found():
    rng = np.random.default_rng(8)
    discs = [(2.16, 0.0, 0.2), (3.66, 0.45, 0.3)]
    for _ in range(50):
        found = extract(cast((0, 0, 0), discs, rng=rng), robot_pose=(0, 0, 0), **SCAN)
        assert len(found) == 2
        for disc in discs:
            assert min(math.hypot(*(f.centre - disc[:2])) for f in found) < 0.05


@pytest.mark.parametrize('wall', [(3.0, -5.0, 3.0, 5.0), (0.5, 0.5, 6.0, 2.0),
                                  (1.0, -0.3, 1.0, 0.3)])
def test_a_wall_gives_no_circle(wall):
    counts: Counter = Counter()
    found = extract(cast((0, 0, 0), walls=[wall]), robot_pose=(0, 0, 0), counts=counts,
                    **SCAN)
    assert found == [] and counts['wall'] >= 1


def test_the_inside_of_a_ring_is_in_front_and_gives_no_circle():
    # The laser 0.3 m from the centre of a 1 m ring, inside it: a concave arc.
    angles = SCAN['angle_min'] + SCAN['angle_increment'] * np.arange(RAYS)
    ranges = 0.3 * np.cos(angles) + np.sqrt(1.0 - (0.3 * np.sin(angles)) ** 2)
    ranges[[0, -1]] = math.inf  # off the scan's edges, which cut a cluster short
    counts: Counter = Counter()
    assert find_circles(clean_scan(ranges, **SCAN), CONFIG, counts) == []
    assert counts['in_front'] == 1


def test_a_large_box_corner_is_refused_by_the_residual():
    # Two 0.7 m faces meeting 2 m ahead: neither a line nor a circle within 3 cm RMS.
    walls = [(2.0, 0.0, 2.7, 0.7), (2.0, 0.0, 2.7, -0.7)]
    counts: Counter = Counter()
    assert extract(cast((0, 0, 0), walls=walls, mount=(0, 0, 0)), robot_pose=(0, 0, 0),
                   mount=(0, 0, 0), counts=counts, **SCAN) == []
    assert counts['residual'] == 1


def test_an_arc_split_by_a_missing_return_is_joined_into_one_circle():
    rng = np.random.default_rng(14)
    ranges = cast((0, 0, 0), [(2.16, 0.0, 0.5)], rng=rng)
    ranges[RAYS // 2] = math.inf  # the middle ray saw nothing: two clusters
    counts: Counter = Counter()
    (circle,) = extract(ranges, robot_pose=(0, 0, 0), counts=counts, **SCAN)
    assert counts['joined'] == 1 and circle.n_points == np.isfinite(ranges).sum()
    assert math.hypot(*(circle.centre - [2.16, 0.0])) < 0.02
    assert circle.radius == pytest.approx(0.5, abs=0.02)


def test_free_space_gives_nothing():
    counts: Counter = Counter()
    ranges = cast((0, 0, 0))
    for _ in range(5000):
        assert extract(ranges, robot_pose=(0, 0, 0), counts=counts, **SCAN) == []
    assert counts['no_return'] == 5000 * RAYS


def test_no_false_obstacle_over_five_thousand_scans_of_walls():
    """A wall in every scan: long, short, near, far, head-on, grazing; none is a circle."""
    rng = np.random.default_rng(9)
    counts: Counter = Counter()
    false = 0
    for _ in range(5000):
        normal = rng.uniform(-math.pi, math.pi)
        n = np.array([math.cos(normal), math.sin(normal)])
        t = np.array([-n[1], n[0]])
        foot = rng.uniform(0.3, 7.5) * n + rng.uniform(-3.0, 3.0) * t
        half = rng.choice([rng.uniform(0.15, 1.0), 20.0])
        a, b = foot - half * t, foot + half * t
        false += len(extract(cast((0, 0, 0), walls=[(*a, *b)], rng=rng), robot_pose=(0, 0, 0),
                             counts=counts, **SCAN))
    print(f'\n5000 wall scans: {false} false obstacles; refused clusters and circles '
          f'{ {k: v for k, v in counts.items() if k not in ("no_return", "nan")} }')
    assert false == 0


def test_an_arc_cut_by_the_edge_of_the_view_is_not_fitted():
    # A 0.3 m disc 1.5 m away, half of it beyond the scan's last ray (90 deg).
    rng = np.random.default_rng(5)
    at_laser = np.array([-MOUNT[0], 0.0, 0.0])  # the robot's pose that puts the laser at 0
    cut = cast(at_laser, [(0.0, 1.5, 0.3)], rng=rng)
    counts: Counter = Counter()
    assert find_circles(clean_scan(cut, **SCAN), CONFIG, counts) == []
    assert counts['at_edge'] == 1
    inside = cast(at_laser, [(0.6, 1.5, 0.3)], rng=rng)  # the same disc, wholly in view
    (circle,) = find_circles(clean_scan(inside, **SCAN), CONFIG)
    assert abs(circle.radius - 0.3) < 0.03


def test_a_circle_around_the_laser_is_a_phantom_and_dropped():
    # The laser 0.95 m from the centre of a 1 m circle, inside it, sees the arc by its side
    # (rays 60..89.5 deg, noise-free): a good circle, but the robot cannot be inside an
    # obstacle.
    angles = SCAN['angle_min'] + SCAN['angle_increment'] * np.arange(RAYS)
    d, radius = 0.95, 1.0
    ranges = d * np.cos(angles) + np.sqrt(radius ** 2 - (d * np.sin(angles)) ** 2)
    ranges[angles < math.radians(60.0)] = math.inf
    ranges[-1] = math.inf  # off the scan's edge, which cuts a cluster short
    counts: Counter = Counter()
    assert find_circles(clean_scan(ranges, **SCAN), CONFIG)  # the fit itself passes
    assert extract(ranges, robot_pose=(1, 2, 0.5), counts=counts, **SCAN) == []
    assert counts['on_robot'] == 1


# --- fuzz -----------------------------------------------------------------------------------

NASTY = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 1e-300,
                         1e308, -1e308, 1.7976931348623157e308, 3.4e38, 1e-6, 0.05, 8.0])
ANY_FLOAT = st.one_of(NASTY, st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 10))


@st.composite
def _scans(draw: st.DrawFn) -> dict:
    """Draw a plausible LMS200 scan with a few values and fields made nasty, or any floats."""
    if draw(st.integers(0, 2)):  # two in three plausible
        rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
        discs = [(rng.uniform(-1, 8), rng.uniform(-6, 6), rng.uniform(0.05, 1.5))
                 for _ in range(draw(st.integers(0, 4)))]
        ranges = cast((0, 0, 0), discs, rng=rng)
        for k in draw(st.lists(st.integers(0, RAYS - 1), max_size=30)):
            ranges[k] = draw(ANY_FLOAT)
        fields = {'ranges': ranges, **SCAN, 'angle_max': ANGLE_MAX}
        if draw(st.booleans()):  # a field or two made nasty
            for name in draw(st.sets(st.sampled_from(sorted(set(fields) - {'ranges'})),
                                     min_size=1, max_size=2)):
                fields[name] = draw(ANY_FLOAT)
    else:
        fields = {'ranges': draw(st.lists(ANY_FLOAT, max_size=400)),
                  'angle_min': draw(st.one_of(ANY_FLOAT, st.floats(-3.2, 3.2))),
                  'angle_increment': draw(st.one_of(ANY_FLOAT, st.floats(1e-4, 0.1))),
                  'range_min': draw(st.one_of(ANY_FLOAT, st.floats(0.0, 1.0))),
                  'range_max': draw(st.one_of(ANY_FLOAT, st.floats(1.0, 100.0))),
                  'angle_max': draw(st.one_of(st.none(), ANY_FLOAT))}
    near = st.floats(-1e4, 1e4)
    fields['robot_pose'] = draw(st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(near, near, near),
                                          st.tuples(ANY_FLOAT, ANY_FLOAT, ANY_FLOAT)))
    fields['mount'] = draw(st.one_of(st.just(MOUNT), st.tuples(near, near, near),
                                     st.tuples(ANY_FLOAT, ANY_FLOAT, ANY_FLOAT)))
    return fields


REACHED: Counter = Counter()


@seed(10)
@settings(max_examples=FUZZ_BUDGET, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(_scans())
def test_fuzz_extract_refuses_or_finds_nothing_on_the_robot(fields):
    scan = {k: v for k, v in fields.items() if k not in ('robot_pose', 'mount')}
    try:
        returns = clean_scan(**scan)
    except ScanRefused as error:
        assert '\n' not in str(error)
    else:  # every ray kept or counted once; what is kept lies within the range interval
        kept = returns.ranges
        assert kept.size + returns.nan + returns.too_close + returns.no_return == \
            len(scan['ranges'])
        assert np.all((kept >= float(scan['range_min'])) & (kept <= float(scan['range_max'])))
        assert np.all(np.isfinite(returns.angles))
    counts: Counter = Counter()
    try:
        found = extract(**fields, counts=counts)
    except ScanRefused as error:
        assert '\n' not in str(error)
        REACHED['refused'] += 1
        return
    REACHED['read'] += 1
    REACHED['circles'] += len(found)
    pose = np.asarray(fields['robot_pose'], dtype=float)
    mount = np.asarray(fields['mount'], dtype=float)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    laser = pose[:2] + [c * mount[0] - s * mount[1], s * mount[0] + c * mount[1]]
    for circle in found:
        assert np.all(np.isfinite(circle.centre)) and circle.radius > 0.0
        assert math.hypot(*(circle.centre - pose[:2])) > circle.radius
        assert math.hypot(*(circle.centre - laser)) > circle.radius


def test_fuzz_reached_every_outcome():
    print(f'\nfuzz ({FUZZ_BUDGET} examples): {dict(REACHED)}')
    if REACHED:  # run after the fuzz test (in file order), not alone
        assert REACHED['refused'] and REACHED['read'] and REACHED['circles']
