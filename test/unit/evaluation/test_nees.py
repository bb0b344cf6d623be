"""
The chi-square NEES test: it passes consistent errors and fails a covariance wrong by two.

The errors are drawn with a known covariance, independent or correlated in time (an AR(1)
process, as an estimate's error persists), so that each verdict is known beforehand.
"""

import math

import numpy as np
from p3at_nmpc.evaluation.nees import effective_samples, nees_bounds, nees_test
import pytest


def _nees_series(rng, samples: int, scale: float = 1.0, rho: float = 0.0) -> np.ndarray:
    """NEES of 3-d unit-covariance errors (AR(1) with ``rho``) against ``scale`` I."""
    e = np.empty((samples, 3))
    e[0] = rng.standard_normal(3)
    for k in range(1, samples):
        e[k] = rho * e[k - 1] + math.sqrt(1.0 - rho * rho) * rng.standard_normal(3)
    return np.sum(e * e, axis=1) / scale


def _test(runs):
    return nees_test([r.mean() for r in runs], [effective_samples(r) for r in runs],
                     [len(r) for r in runs])


def test_the_bounds_are_the_chi_square_quantiles_of_the_samples():
    low, high = nees_bounds(100.0)
    assert low == pytest.approx(2.5391, abs=1e-4) and high == pytest.approx(3.4987, abs=1e-4)
    wide, _ = nees_bounds(10.0)
    assert wide < low  # fewer samples, wider bounds
    assert all(math.isnan(b) for b in nees_bounds(0.0))


def test_independent_samples_count_fully_and_correlated_ones_less():
    rng = np.random.default_rng(1)
    assert effective_samples(_nees_series(rng, 2000)) == pytest.approx(2000, rel=0.15)
    # AR(1) errors with rho 0.9: NEES correlation rho^2, tau = (1 + 0.81) / (1 - 0.81) = 9.5
    correlated = effective_samples(_nees_series(rng, 4000, rho=0.9))
    assert 4000 / 14 < correlated < 4000 / 6
    assert effective_samples(np.zeros(0)) == 0.0 and effective_samples(np.ones(5)) == 5.0


@pytest.mark.parametrize('rho', [0.0, 0.9])
def test_a_consistent_estimator_passes_at_the_chosen_confidence(rho):
    rng = np.random.default_rng(2)
    verdicts = [_test([_nees_series(rng, 500, rho=rho) for _ in range(3)]).verdict
                for _ in range(40)]
    assert verdicts.count('consistent') >= 34  # 95 %: about 38 of 40


@pytest.mark.parametrize('rho', [0.0, 0.9])
def test_a_covariance_too_small_or_too_large_by_a_factor_below_two_fails(rho):
    rng = np.random.default_rng(3)
    optimistic = _test([_nees_series(rng, 500, scale=0.55, rho=rho) for _ in range(2)])
    pessimistic = _test([_nees_series(rng, 500, scale=1.8, rho=rho) for _ in range(2)])
    assert optimistic.verdict == 'optimistic', optimistic.describe()
    assert pessimistic.verdict == 'pessimistic', pessimistic.describe()
    assert 1.5 < pessimistic.mean < optimistic.mean < 6.0  # what the old 1.5-6 check passed


def test_seeds_that_differ_as_a_whole_widen_the_bounds_their_own_series_would_set():
    rng = np.random.default_rng(4)
    # each run's covariance off by its own factor (mean 1): consistent over the seeds, but
    # a run's series cannot see it
    runs = [_nees_series(rng, 500) * rng.lognormal(0.0, 0.15) for _ in range(12)]
    within = sum(effective_samples(r) for r in runs)
    result = _test(runs)
    assert result.effective < 0.5 * within  # the spread of the runs' means counts
    assert result.verdict == 'consistent', result.describe()
    assert result.mean > nees_bounds(within)[1]  # the runs' own counts: 'optimistic'


def test_runs_pool_every_sample_bounds_by_the_effective_ones_and_empty_runs_are_left_out():
    result = nees_test([2.0, 4.0, math.nan], [100.0, 300.0, 0.0], [100, 900, 0])
    assert result.mean == pytest.approx(3.8) and result.effective == 400.0
    assert result.samples == 1000 and result.describe().endswith('optimistic')
    assert nees_test([2.0, 4.0], [100.0, 300.0]).mean == pytest.approx(3.5)  # no counts
    assert nees_test([math.nan], [0.0]).verdict == 'n/a'
