"""Per-step timing figures: seconds in, milliseconds out, and nothing made up for no steps."""

import math

from p3at_nmpc.evaluation.timing import timing_stats
import pytest


def test_figures_are_in_milliseconds():
    stats = timing_stats([0.001, 0.002, 0.003, 0.004])
    assert stats['n'] == 4
    assert stats['mean_ms'] == pytest.approx(2.5)
    assert stats['p50_ms'] == pytest.approx(2.5)  # the median of an even count: the midpoint
    assert stats['max_ms'] == pytest.approx(4.0)
    # linear interpolation between order statistics: 1 + 0.99 * (4 - 1)
    assert stats['p99_ms'] == pytest.approx(3.97)
    assert list(stats) == ['mean_ms', 'p50_ms', 'p99_ms', 'max_ms', 'n']


def test_one_outlier_moves_the_mean_and_the_max_not_the_median():
    steps = [0.001] * 99 + [0.1]
    stats = timing_stats(steps)
    assert stats['p50_ms'] == pytest.approx(1.0)
    assert stats['max_ms'] == pytest.approx(100.0)
    assert stats['mean_ms'] == pytest.approx((99 * 1.0 + 100.0) / 100)
    assert 1.0 <= stats['p99_ms'] <= 100.0


def test_no_steps_give_nan_figures_and_a_zero_count():
    stats = timing_stats([])
    assert stats['n'] == 0
    assert all(math.isnan(stats[k]) for k in ('mean_ms', 'p50_ms', 'p99_ms', 'max_ms'))
    assert all(isinstance(v, float) for k, v in stats.items() if k != 'n')
    assert isinstance(timing_stats((0.5,))['n'], int)
