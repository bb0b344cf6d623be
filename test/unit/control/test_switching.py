"""The hybrid's switching rule: the gap an obstacle leaves, the hysteresis that keeps it calm."""

import math

import numpy as np
from p3at_nmpc.control.switching import DFL, ModeSwitch, NMPC, ObstacleGap, Thresholds
from p3at_nmpc.obstacles import Obstacle, on_path
from p3at_nmpc.trajectory import Circle

CIRCLE = Circle((0.0, 0.0), 2.0, 0.5)  # at (2, 0) at t = 0, 0.25 rad/s anticlockwise
START = np.array([2.0, 0.0, math.pi / 2])
#: On the circle 1 m of arc ahead of the start: the reference reaches it at t = 2 s.
AHEAD = Obstacle(2.0 * math.cos(0.5), 2.0 * math.sin(0.5), 0.3, 0.1)
RULE = Thresholds(lookahead=2.0, step=0.1, engage_distance=0.2, release_distance=0.4,
                  min_dwell=2.0)


def _gap(obstacles, pose=START, t=0.0, lookahead=2.0):
    gap = ObstacleGap(lookahead, 0.1)
    gap.set_obstacles(obstacles)
    return gap(CIRCLE, pose, t)


def test_no_obstacle_leaves_an_infinite_gap():
    assert _gap(()) == math.inf
    gap = ObstacleGap(2.0, 0.1)
    gap.set_obstacles((AHEAD,))
    gap.set_obstacles(())
    assert gap(CIRCLE, START, 0.0) == math.inf


def test_an_obstacle_matters_once_the_reference_reaches_it_within_the_lookahead():
    assert _gap((AHEAD,), lookahead=2.0) < 0.0  # the reference runs through it at 2 s
    far = _gap((AHEAD,), lookahead=1.0)  # at 1 s the reference is 0.5 m of arc short of it
    chord = 2.0 * 2.0 * math.sin(0.25 / 2.0)
    assert far == np.float64(far) and abs(far - (chord - AHEAD.inflated_radius)) < 0.01


def test_a_robot_off_its_reference_is_judged_where_it_is():
    beside = Obstacle(2.6, 0.0, 0.3, 0.1)  # 0.6 m outside the circle, beside the start
    on_reference = _gap((beside,), lookahead=0.0)
    off = _gap((beside,), pose=np.array([2.3, 0.0, math.pi / 2]), lookahead=0.0)
    assert abs(on_reference - (0.6 - 0.33)) < 1e-9
    assert abs(off - (0.3 - 0.33)) < 1e-9  # the robot 0.3 m out: inside the inflated circle


def test_a_moving_obstacle_is_taken_where_it_will_be():
    x, y = AHEAD.x + 1.5, AHEAD.y
    standing = Obstacle(x, y, 0.3, 0.1)
    coming = Obstacle(x, y, 0.3, 0.1, vx=-0.75)  # where the reference is, when it is there
    assert _gap((standing,)) > 1.0
    assert _gap((coming,)) < 0.0
    # Another robot's plan that stands still for 1 s, then comes there when the reference does.
    late = on_path([(0.0, x, y), (1.0, x, y), (2.0, x - 1.5, y)], 0.3, 0.1)
    assert _gap((late,)) < 0.0
    assert late.vx == 0.0  # its velocity now would have missed it


def test_engaging_is_immediate_releasing_needs_the_band_and_the_dwell():
    switch = ModeSwitch(RULE)
    assert not switch.update(1.0, 0.1) and switch.mode == DFL  # the first sample chooses
    assert switch.update(0.19, 0.1) and switch.mode == NMPC  # below engage_distance: at once
    assert not switch.update(0.3, 0.1)  # within the band: stays
    assert not switch.update(0.5, 0.1)  # above the band but 0.2 s in NMPC: stays
    for _ in range(17):
        assert not switch.update(0.5, 0.1)
    assert switch.update(0.5, 0.1) and switch.mode == DFL  # 2 s in NMPC
    assert not switch.update(0.3, 0.1)  # within the band: DFL stays


def test_the_first_sample_near_an_obstacle_starts_in_nmpc_and_nan_keeps_the_mode():
    switch = ModeSwitch(RULE)
    assert not switch.update(0.0, 0.1) and switch.mode == NMPC
    switch.reset()
    assert not switch.update(math.nan, 0.1) and switch.mode == DFL
    assert not switch.update(math.nan, 0.1) and switch.mode == DFL


#: The rule without hysteresis: one distance, no dwell.
BARE = Thresholds(2.0, 0.1, 0.2, 0.2, 0.0)


def _switches_per_minute(rule: Thresholds, centre: float, swing: float, seed: int = 4) -> int:
    """Count the switches over a minute of a noisy gap swinging about ``centre`` at 10 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 60.0, 0.1)
    gaps = centre + swing * np.sin(2.0 * math.pi * t / 1.3) + rng.normal(0.0, 0.04, t.size)
    switch = ModeSwitch(rule)
    return sum(switch.update(g, 0.1) for g in gaps)


def test_a_gap_hovering_near_the_switching_distance_switches_once():
    assert _switches_per_minute(RULE, 0.2, swing=0.0) <= 1
    assert _switches_per_minute(BARE, 0.2, swing=0.0) > 100


def test_a_gap_swinging_across_the_band_switches_at_most_120_over_min_dwell_a_minute():
    count = _switches_per_minute(RULE, 0.3, swing=0.15)
    assert 0 < count <= 120 / RULE.min_dwell
    assert _switches_per_minute(BARE, 0.3, swing=0.15) > 2 * count
