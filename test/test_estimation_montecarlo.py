"""
Monte Carlo runs of the paper's scenario: EKF consistency, MHE vs EKF, robustness.

The scenario is the paper's as ``SharedConfig`` reads it (``notes/paper-reference.md``): the
circle of radius 2 m at 0.5 m/s, landmarks at (+-4, +-4), Table I noise, the robot starting
0.3 m / 0.2 rad off the prior.  The robot is driven by the reference's (vr, wr) open loop
(``Simulation.feedforward``), so that every estimator of a seed sees the same wheels and
sensors (common random numbers) and no controller enters the comparison.  The plant
integrates once per sample (``rate`` 10 Hz): its noise is held over the sample whatever the
rate, and one RK4 step of a constant-control arc is exact to 1e-9 m.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.ekf import Ekf
from p3at_nmpc.estimation.mhe import Mhe
from p3at_nmpc.interfaces import Measurement
from p3at_nmpc.plant import PlantConfig
from p3at_nmpc.simulation import SimResult, Simulation
import pytest
from scipy.stats import chi2


DURATION = 60.0  # [s]
SETTLED = 1.0  # [s] errors and NEES are taken from here on
EKF_RUNS = 50
MHE_RUNS = 20
PLANT = PlantConfig(rate=10.0)
ESTIMATORS = {'ekf': Ekf, 'mhe': Mhe}


def _run(name: str, seed: int, duration: float = DURATION, on_step=None,
         wrap=lambda estimator: estimator) -> SimResult:
    shared = SharedConfig(seed=seed)
    sim = Simulation.feedforward(shared, estimator=lambda plant: wrap(ESTIMATORS[name](shared)),
                                 duration=duration, plant_config=PLANT)
    return sim.run(on_step)


def _nees(result: SimResult) -> np.ndarray:
    e = result.localisation_error()
    return np.einsum('ki,kij,kj->k', e, np.linalg.inv(result.P), e)


@pytest.fixture(scope='module')
def runs() -> dict[str, list[SimResult]]:
    """Run the EKF over 50 seeds and the MHE over the first 20 of them."""
    return {'ekf': [_run('ekf', seed) for seed in range(1, EKF_RUNS + 1)],
            'mhe': [_run('mhe', seed) for seed in range(1, MHE_RUNS + 1)]}


def _rms(results: list[SimResult]) -> tuple[float, float]:
    """Position [m] and heading [rad] RMS over the runs, after the start."""
    e = np.concatenate([r.localisation_error()[r.after(SETTLED)] for r in results])
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))), float(
        np.sqrt(np.mean(e[:, 2] ** 2)))


@pytest.mark.slow
def test_the_ekf_nees_lies_in_the_95_percent_chi_square_band(runs):
    results = runs['ekf']
    m = len(results)
    nees = np.array([_nees(r)[r.after(SETTLED)] for r in results]).mean(axis=0)
    lo, hi = chi2.ppf(0.025, 3 * m) / m, chi2.ppf(0.975, 3 * m) / m
    inside = np.mean((nees > lo) & (nees < hi))
    print(f'\nEKF NEES over {m} runs: mean {nees.mean():.3f}, band [{lo:.3f}, {hi:.3f}], '
          f'{100 * inside:.1f} % of the samples inside')
    assert lo < nees.mean() < hi
    assert inside >= 0.9


@pytest.mark.slow
def test_the_real_time_mhe_localises_as_well_as_the_ekf(runs):
    ekf = _rms(runs['ekf'][:MHE_RUNS])
    mhe = _rms(runs['mhe'])
    nees = np.mean([_nees(r)[r.after(SETTLED)].mean() for r in runs['mhe']])
    print(f'\nlocalisation RMS over {MHE_RUNS} seeds: EKF {1e3 * ekf[0]:.3f} mm / '
          f'{1e3 * ekf[1]:.4f} mrad, MHE (RTI) {1e3 * mhe[0]:.3f} mm / {1e3 * mhe[1]:.4f} mrad,'
          f' MHE NEES {nees:.3f}')
    assert mhe[0] <= 1.1 * ekf[0]
    assert mhe[1] <= 1.1 * ekf[1]
    assert 2.0 < nees < 4.0


def _hide_landmarks(start: float, stop: float):
    """Return an ``on_step`` that takes the landmarks out of sight during [start, stop) s."""
    def on_step(k: int, sim: Simulation) -> None:
        blind = start <= k * sim.shared.dt < stop
        sim.plant.config = dataclasses.replace(PLANT, max_range=1e-3 if blind else 0.0)
    return on_step


@pytest.mark.parametrize('name', ESTIMATORS)
def test_the_estimate_recovers_within_2_s_of_a_2_s_landmark_outage(name):
    result = _run(name, seed=3, duration=20.0, on_step=_hide_landmarks(10.0, 12.0))
    t, err = result.t, np.hypot(*result.localisation_error()[:, :2].T)
    var = result.P[:, 0, 0] + result.P[:, 1, 1]
    before, end = np.flatnonzero(t < 10.0)[-1], np.flatnonzero(t < 12.0)[-1]
    assert var[end] > 20 * var[before]
    assert np.all(np.diff(var[before:end + 1]) > 0)
    normal = err[(t >= 2.0) & (t < 10.0)].max()
    recovered = (t >= 14.0)
    assert err[recovered].max() < max(2 * normal, 0.01)
    assert np.all(err[t >= 12.0] ** 2 < 9 * var[t >= 12.0] + 1e-6)


class _Garbage:
    """An estimator proxy that also feeds every sample's time with unusable measurements."""

    GARBAGE = (
        Measurement(t=0.0),
        Measurement(t=0.0, heading=np.inf),
        Measurement(t=0.0, heading=np.nan, landmark_ids=[0, 1, 9, -1],
                    ranges=[np.nan, -2.0, 1.0, 1.0], bearings=[np.inf, 0.0, 0.0, 0.0]),
        Measurement(t=0.0, landmark_ids=[2, 2], ranges=[np.inf, np.inf],
                    bearings=[np.nan, np.nan]),
    )

    def __init__(self, estimator) -> None:
        self.estimator = estimator

    def predict(self, u_cmd, dt) -> None:
        self.estimator.predict(u_cmd, dt)

    def correct(self, z: Measurement) -> None:
        for bad in self.GARBAGE:
            self.estimator.correct(dataclasses.replace(bad, t=z.t))
        self.estimator.correct(z)
        for bad in self.GARBAGE:
            self.estimator.correct(dataclasses.replace(bad, t=z.t))

    def estimate(self):
        return self.estimator.estimate()


@pytest.mark.parametrize('name', ESTIMATORS)
def test_nan_empty_and_malformed_measurements_change_nothing(name):
    clean = _run(name, seed=5, duration=5.0)
    proxies = []
    dirty = _run(name, seed=5, duration=5.0,
                 wrap=lambda estimator: proxies.append(_Garbage(estimator)) or proxies[-1])
    assert np.all(np.isfinite(dirty.x_hat)) and np.all(np.isfinite(dirty.P))
    assert np.array_equal(dirty.x_hat, clean.x_hat)
    assert np.array_equal(dirty.P, clean.P)
    stats = proxies[0].estimator.stats
    assert stats.elements_skipped == len(clean.t) * 2 * (1 + 8 + 4)
