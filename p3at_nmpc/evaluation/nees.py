"""
The NEES of an estimator tested against chi-square bounds that can fail.

A consistent estimator's normalised estimation error squared ``e^T P^-1 e`` (Bar-Shalom,
Li and Kirubarajan, *Estimation with Applications to Tracking and Navigation*, section
5.4) is chi-square with ``dof`` = 3 degrees of freedom per sample.  Over ``K`` independent
samples, ``K`` times their mean is chi-square with ``dof K``, so its two-sided ``confidence``
interval is ``[chi2(a, dof K), chi2(1 - a, dof K)] / K``, ``a = (1 - confidence) / 2``.

The samples of one run are not independent: the estimate's error persists from one sample
to the next (for seconds where the landmarks are out of sight).  Bounds for independent
samples would then be too tight and fail a consistent estimator; bounds that ignore the
sample count (the old check took anything in 1.5-6 as consistent) pass a covariance twice
too optimistic.  So each run's series counts as its *effective* number of independent
samples, ``K / tau`` with ``tau = 1 + 2 sum_k rho_k`` its integrated autocorrelation time
(the sum of the autocorrelations up to the first that is not positive: Geyer's initial
positive sequence, simplified), the variance of a correlated series' mean; the runs of
several seeds (independent) add their effective samples.  The pooled mean is the mean of
every sample (weighting the runs by their effective samples instead would bias it low: a
run that strays has long-lived errors, so a large NEES and few effective samples).

A run's own series cannot show a correlation as long as the run: what makes one seed's
mean differ from another's as a whole is taken out with the run's mean.  Over 40 seeds of
the EKF (59 s each) the runs' means spread 0.43, where their effective samples (about 120
of 590) predict 0.27.  So with three seeds or more the spread of their means gives a
second count, ``2 mean^2 / (dof var)`` per run (the chi-square's variance matched), and
the smaller of the two counts sets the bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

import numpy as np
from scipy.stats import chi2

__all__ = ['NeesTest', 'effective_samples', 'nees_bounds', 'nees_test']


def effective_samples(series: np.ndarray) -> float:
    """Return ``K / tau`` of a series of ``K`` samples (module text); 0 for an empty one."""
    x = np.asarray(series, dtype=float)
    x = x[np.isfinite(x)]
    k = x.size
    if k < 2:
        return float(k)
    x = x - x.mean()
    var = float(x @ x)
    if var <= 0.0:
        return float(k)
    spectrum = np.fft.rfft(x, 2 * k)
    rho = np.fft.irfft(spectrum * np.conj(spectrum))[:k] / var
    stop = np.flatnonzero(rho[1:] <= 0.0)
    positive = rho[1:1 + (stop[0] if stop.size else k - 1)]
    return float(k / (1.0 + 2.0 * positive.sum()))


def nees_bounds(effective: float, dof: int = 3,
                confidence: float = 0.95) -> tuple[float, float]:
    """Return the two-sided ``confidence`` bounds on a mean NEES of ``effective`` samples."""
    if effective <= 0.0:
        return math.nan, math.nan
    a = 0.5 * (1.0 - confidence)
    n = dof * effective
    return float(chi2.ppf(a, n) / effective), float(chi2.ppf(1.0 - a, n) / effective)


@dataclass(frozen=True)
class NeesTest:
    """A mean NEES over runs, its chi-square bounds, and the verdict."""

    mean: float
    low: float
    high: float
    effective: float  # effective independent samples, all runs together
    samples: int  # samples, all runs together

    @property
    def verdict(self) -> str:
        """Return ``consistent``, ``optimistic`` (above: P too small) or ``pessimistic``."""
        if not math.isfinite(self.mean) or not math.isfinite(self.low):
            return 'n/a'
        if self.mean > self.high:
            return 'optimistic'
        return 'pessimistic' if self.mean < self.low else 'consistent'

    def to_dict(self) -> dict[str, Any]:
        """Return the figures and the verdict as JSON-ready values (None for NaN)."""
        def value(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None
        return {'mean': value(self.mean), 'low': value(self.low), 'high': value(self.high),
                'effective': value(self.effective), 'samples': self.samples,
                'verdict': self.verdict}

    def describe(self) -> str:
        """Return one line: mean, bounds, samples and the verdict."""
        return (f'NEES {self.mean:.3f} in [{self.low:.3f}, {self.high:.3f}] (chi-square, '
                f'{self.effective:.0f} effective of {self.samples} samples): {self.verdict}')


def nees_test(means: Sequence[float], effective: Sequence[float], samples: Sequence[int] = (),
              dof: int = 3, confidence: float = 0.95) -> NeesTest:
    """
    Test runs of one estimator: each run's mean NEES and effective samples (module text).

    The pooled mean weights each run by its ``samples`` (by its effective samples when they
    are not given); with three runs or more their spread may lower the effective count
    (module text); runs without samples (NaN mean) are left out.
    """
    m = np.asarray(means, dtype=float)
    e = np.asarray(effective, dtype=float)
    k = np.asarray(samples, dtype=float) if len(samples) else e
    keep = np.isfinite(m) & (e > 0.0) & (k > 0.0)
    total = float(e[keep].sum())
    mean = float(m[keep] @ k[keep] / k[keep].sum()) if total > 0.0 else math.nan
    runs = m[keep]
    if runs.size >= 3 and runs.var(ddof=1) > 0.0:  # the seeds' spread (module text)
        total = min(total, runs.size * 2.0 * mean * mean / (dof * float(runs.var(ddof=1))))
    low, high = nees_bounds(total, dof, confidence)
    return NeesTest(mean, low, high, total, int(k[keep].sum()) if len(samples) else 0)
