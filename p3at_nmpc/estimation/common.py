"""
What the EKF and the MHE share around their mathematics: inputs, time and counters.

- :func:`pack_measurement` turns a :class:`~p3at_nmpc.interfaces.Measurement` into the
  stacked vector (9) and its mask, skipping (and counting) what cannot be used: non-finite
  elements one by one (robot_localization's rule), and whole landmarks whose id is unknown
  or repeated or whose range is not positive (an impossible reading).
- :func:`checked_command` refuses a non-finite command and clips it to the bounds (15) as
  the P3-AT does, so the estimators predict with what the wheels were asked to do.
- :class:`EstimatorStats` holds the counters the nodes publish in ``/diagnostics``
  (the gate's and the re-initialisations' among them,
  :mod:`p3at_nmpc.estimation.consistency`).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..config import SharedConfig
from ..interfaces import Measurement

__all__ = ['EstimatorStats', 'pack_measurement', 'has_elements',
           'checked_command', 'initial_state', 'checked_prior', 'stamp_tolerance']


@dataclass
class EstimatorStats:
    """Counters of an estimator since its start."""

    measurements_used: int = 0  # corrections that fused at least one element
    elements_skipped: int = 0  # NaN / Inf / unknown-id / repeated elements ignored
    measurements_dropped: int = 0  # samples older than the estimator can place
    elements_gated: int = 0  # headings and landmarks refused by the innovation gate
    measurements_gated: int = 0  # samples with at least one of those
    reinitialisations: int = 0  # starts from a measured pose (or a reopened covariance)


def pack_measurement(z: Measurement, n_landmarks: int, values: np.ndarray,
                     mask: np.ndarray) -> tuple[int, int]:
    """
    Write the usable elements of ``z`` into ``values`` and set their ``mask`` to 1.

    ``values`` and ``mask`` have the layout of (9), ``[phi, R_1, beta_1, ...]``; elements
    that ``z`` does not carry are left as they are (so samples of one stamp can be merged).
    A NaN heading means "not measured"; every other unusable element is skipped.  Returns
    the number of elements newly masked in and the number skipped.
    """
    added = skipped = 0
    elements = []
    if not math.isnan(z.heading):
        elements.append((0, z.heading))
    seen = set()
    for i, rng, brg in zip(z.landmark_ids.tolist(), z.ranges.tolist(), z.bearings.tolist()):
        if not 0 <= i < n_landmarks or i in seen or rng <= 0.0:
            skipped += 2
            continue
        seen.add(i)
        elements += [(1 + 2 * i, rng), (2 + 2 * i, brg)]
    for row, value in elements:
        if not math.isfinite(value):
            skipped += 1
            continue
        added += mask[row] == 0.0
        values[row] = value
        mask[row] = 1.0
    return int(added), skipped


def has_elements(z: Measurement) -> bool:
    """Whether ``z`` carries any finite element at all (a quick test before any work)."""
    return bool(math.isfinite(z.heading) or np.isfinite(z.ranges).any()
                or np.isfinite(z.bearings).any())


def checked_command(u_cmd: np.ndarray, dt: float, shared: SharedConfig) -> np.ndarray:
    """Return the command ``[v, w]`` clipped to the bounds (15); ValueError if unusable."""
    try:
        v, w = (float(c) for c in u_cmd)
    except (TypeError, ValueError):
        raise ValueError(f'command must be two numbers [v, w], got {u_cmd!r}') from None
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f'command must be finite, got [{v}, {w}]')
    if not (math.isfinite(dt) and dt >= 0.0):
        raise ValueError(f'prediction interval must be finite and >= 0, got {dt!r}')
    return np.array([min(max(v, shared.v_min), shared.v_max),
                     min(max(w, -shared.w_max), shared.w_max)])


def initial_state(shared: SharedConfig) -> tuple[np.ndarray, np.ndarray]:
    """Return the prior mean and covariance Sigma_0 (Table I) of a configuration."""
    return (np.array(shared.initial_estimate, dtype=float),
            np.diag(np.asarray(shared.initial_covariance, dtype=float)))


def checked_prior(x0: np.ndarray, cov0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``(x0, cov0)`` as float arrays, heading wrapped; ValueError if unusable.

    ``cov0`` must be a finite, symmetric positive definite (3, 3) matrix.
    """
    x = np.array(x0, dtype=float).reshape(-1)
    cov = np.array(cov0, dtype=float)
    if x.shape != (3,) or cov.shape != (3, 3):
        raise ValueError(f'a prior is a pose (3,) and a covariance (3, 3), got {x.shape} and '
                         f'{cov.shape}')
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(cov))):
        raise ValueError('a prior must be finite')
    cov = 0.5 * (cov + cov.T)
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError('a prior covariance must be positive definite') from None
    x[2] = math.remainder(x[2], 2.0 * math.pi)
    return x, cov


def stamp_tolerance(shared: SharedConfig) -> float:
    """Two measurement times closer than this [s] are the same sample (1e-3 dt)."""
    return 1e-3 * shared.dt
