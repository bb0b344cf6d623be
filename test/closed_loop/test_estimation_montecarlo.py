"""
Monte Carlo runs of the paper's scenario: EKF consistency, MHE vs EKF, robustness.

Robustness: a restarted estimator whose prior is 9 sigma off, an absurd range, a kidnapped
robot and an actuator fault (``docs/reliability.md``, O1 and O3).

The scenario is the paper's as ``SharedConfig`` reads it (``docs/background.md``): the
circle of radius 2 m at 0.5 m/s, landmarks at (+-4, +-4), Table I noise, the robot starting
0.3 m / 0.2 rad off the prior.  The robot is driven by the reference's (vr, wr) open loop
(``Feedforward``), so that every estimator of a seed sees the same wheels and sensors (common
random numbers) and no controller enters the comparison.  The plant
integrates once per sample (``rate`` 10 Hz): its noise is held over the sample whatever the
rate, and one RK4 step of a constant-control arc is exact to 1e-9 m.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.consistency import LOCKOUT_SAMPLES
from p3at_nmpc.estimation.ekf import Ekf
from p3at_nmpc.estimation.mhe import ACTUATOR_FAULT, Mhe
from p3at_nmpc.evaluation.nees import effective_samples, nees_test, NeesTest
from p3at_nmpc.interfaces import Measurement
from p3at_nmpc.loop.control_loop import ControlLoopConfig
from p3at_nmpc.loop.simulation import Feedforward, SimResult, Simulation
from p3at_nmpc.loop.transport import TransportConfig
from p3at_nmpc.model import wrap_angle
from p3at_nmpc.plant import Plant, PlantConfig
from p3at_nmpc.trajectory import make_trajectory
import pytest
from scipy.stats import chi2


DURATION = 60.0  # [s]
SETTLED = 1.0  # [s] errors and NEES are taken from here on
EKF_RUNS = 50
MHE_RUNS = 20
PLANT = PlantConfig(rate=10.0)
ESTIMATORS = {'ekf': Ekf, 'mhe': Mhe}
#: The loop round the feed-forward: no tracking stop (a fault must not stop the wheels).
OPEN_LOOP = ControlLoopConfig(tracking_error_stop=0.0)
#: The estimators' statistics, not the transport's: commands reach the plant and the estimator
#: at the same instant (with the plant integrating at 10 Hz, a command delayed by the
#: modelled transport waits for the plant's next step, 0.1 s, and the estimator, which takes
#: it from its arrival, is centimetres off at the start of the run).
IDEAL = TransportConfig(enabled=False)


def _run(name: str, seed: int, duration: float = DURATION, on_step=None,
         wrap=lambda estimator: estimator) -> SimResult:
    shared = SharedConfig(seed=seed)
    sim = Simulation(shared, Feedforward(make_trajectory(shared)),
                     wrap(ESTIMATORS[name](shared)), duration=duration, plant_config=PLANT,
                     loop_config=OPEN_LOOP, transport=IDEAL)
    result = sim.run(on_step)
    stats = getattr(sim.estimator, 'stats', None)  # a proxy has none
    result.reinitialisations = stats.reinitialisations if stats else 0
    return result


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
    each = [_nees(r)[r.after(SETTLED)] for r in results]
    # (a run's samples span its references: the controller's phase makes some one sample shorter)
    nees = np.array([e[:min(map(len, each))] for e in each]).mean(axis=0)
    lo, hi = chi2.ppf(0.025, 3 * m) / m, chi2.ppf(0.975, 3 * m) / m
    inside = np.mean((nees > lo) & (nees < hi))
    print(f'\nEKF NEES over {m} runs: mean {nees.mean():.3f}, band [{lo:.3f}, {hi:.3f}], '
          f'{100 * inside:.1f} % of the samples inside')
    assert lo < nees.mean() < hi
    assert inside >= 0.9
    # the prior (0.3 m / 0.2 rad off, chi-square 1.3) passes the check against the first
    # sample: no estimator of the scenario ever starts again
    assert all(r.reinitialisations == 0 for r in results)


@pytest.mark.slow
def test_the_real_time_mhe_localises_as_well_as_the_ekf(runs):
    ekf = _rms(runs['ekf'][:MHE_RUNS])
    mhe = _rms(runs['mhe'])
    tests = {name: _nees_test(runs[name][:MHE_RUNS]) for name in ESTIMATORS}
    print(f'\nlocalisation RMS over {MHE_RUNS} seeds: EKF {1e3 * ekf[0]:.3f} mm / '
          f'{1e3 * ekf[1]:.4f} mrad, MHE (RTI) {1e3 * mhe[0]:.3f} mm / {1e3 * mhe[1]:.4f} mrad;'
          + ''.join(f'\n{name} {test.describe()}' for name, test in tests.items()))
    assert mhe[0] <= 1.1 * ekf[0]
    assert mhe[1] <= 1.1 * ekf[1]
    for name, test in tests.items():  # chi-square bounds for the runs' effective samples
        assert test.verdict == 'consistent', f'{name}: {test.describe()}'


def _nees_test(results: list[SimResult]) -> NeesTest:
    """Test the runs' NEES after the start against its chi-square bounds."""
    each = [_nees(r)[r.after(SETTLED)] for r in results]
    return nees_test([e.mean() for e in each], [effective_samples(e) for e in each],
                     [len(e) for e in each])


def _hide_landmarks(start: float, stop: float):
    """Return an ``on_step`` that takes the landmarks out of sight during [start, stop) s."""
    def on_step(k: int, sim: Simulation) -> None:
        blind = start <= k * sim.shared.dt < stop
        sim.plant.config = dataclasses.replace(PLANT, max_range=1e-3 if blind else 0.0)
    return on_step


@pytest.mark.parametrize('name', ESTIMATORS)
def test_the_estimate_recovers_within_2_s_of_a_2_s_landmark_outage(name):
    result = _run(name, seed=3, duration=20.0, on_step=_hide_landmarks(10.0, 12.0))
    t = result.t + result.start  # the simulation's clock, which the outage is set on
    err = np.hypot(*result.localisation_error()[:, :2].T)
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

    def __getattr__(self, name: str):
        return getattr(self.estimator, name)  # stats, localised, warning, ... of the real one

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
    stats = proxies[0].estimator.stats  # every sample fused came with 2 x 13 bad elements
    assert stats.elements_skipped == stats.measurements_used * 2 * (1 + 8 + 4)


# --- a restarted estimator, the gate, a kidnapped robot (O1) ----------------------------------


def _drive(seed: int, steps: int, start: int = 0, plant: Plant | None = None
           ) -> tuple[Plant, list[tuple[Measurement, np.ndarray, np.ndarray]]]:
    """
    Drive a plant by the reference open loop; return it and ``steps`` samples from ``start``.

    Each sample is ``(measurement, command after it, true pose at it)``; times count from
    ``start`` (what a node started then sees).
    """
    shared = SharedConfig(seed=seed)
    plant = plant or Plant(shared, PLANT)
    reference = make_trajectory(shared)
    samples = []
    for k in range(start + steps):
        t = k * shared.dt
        ref = reference(t)
        u = np.array([ref.v, ref.w])
        if k >= start:
            z = plant.measure(t)
            samples.append((dataclasses.replace(z, t=t - start * shared.dt), u,
                            plant.state.copy()))
        plant.step(u, shared.dt)
    return plant, samples


def _feed(estimator, samples, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Feed ``samples[start:]`` (after ``samples[start - 1]``); return errors [m], sigmas."""
    errors, sigmas = [], []
    for k in range(start, len(samples)):
        z, _, truth = samples[k]
        if k:
            estimator.predict(samples[k - 1][1], z.t - samples[k - 1][0].t)
        estimator.correct(z)
        x, cov = estimator.estimate()
        errors.append(np.hypot(*(x[:2] - truth[:2])))
        sigmas.append(math.sqrt(cov[0, 0] + cov[1, 1]))
    return np.array(errors), np.array(sigmas)


@pytest.mark.parametrize('name', ESTIMATORS)
@pytest.mark.parametrize('seed', [1, 2, 3])
def test_a_restarted_estimator_starts_from_the_pose_its_first_sample_fixes(name, seed):
    """Started 7 s into the run, the prior is 9 sigma off; the first estimate is right."""
    shared = SharedConfig(seed=seed)
    _, samples = _drive(seed, 30, start=70)
    estimator = ESTIMATORS[name](shared)
    x0, p0 = estimator.estimate()
    e0 = x0 - samples[0][2]
    e0[2] = wrap_angle(e0[2])
    assert math.sqrt(e0 @ np.linalg.solve(p0, e0)) > 8.0  # the prior is ~9 sigma off
    errors, sigmas = _feed(estimator, samples)
    print(f'\n{name} seed {seed}: first errors {np.round(1e3 * errors[:4], 1)} mm, sigmas '
          f'{np.round(1e3 * sigmas[:4], 1)} mm')
    assert estimator.stats.reinitialisations == 1
    assert errors[0] < 0.01  # a few mm: the sensors' fix, not 0.1-0.4 m
    assert 0.002 < sigmas[0] < 0.01  # the covariance of the sensor noise, not the prior's
    assert np.all(errors < 3 * sigmas + 1e-3)
    assert estimator.stats.measurements_used == len(samples)


@pytest.mark.parametrize('name', ESTIMATORS)
def test_the_gate_refuses_an_absurd_range_counts_it_and_changes_nothing_else(name):
    shared = SharedConfig(seed=4)
    _, samples = _drive(4, 40)
    gated, twin = ESTIMATORS[name](shared), ESTIMATORS[name](shared)
    _feed(gated, samples[:20])
    _feed(twin, samples[:20])
    z = samples[20][0]
    absurd = z.ranges.copy()
    absurd[1] = 1e9  # finite, and fused as it is without a gate
    for estimator, sample in ((gated, dataclasses.replace(z, ranges=absurd)),
                              (twin, dataclasses.replace(z, landmark_ids=z.landmark_ids[[0, 2, 3]],
                                                         ranges=z.ranges[[0, 2, 3]],
                                                         bearings=z.bearings[[0, 2, 3]]))):
        estimator.predict(samples[19][1], shared.dt)
        estimator.correct(sample)
    assert gated.stats.elements_gated == 1 and gated.stats.measurements_gated == 1
    assert gated.stats.reinitialisations == 0
    assert np.allclose(gated.estimate()[0], twin.estimate()[0], atol=1e-12)
    assert np.allclose(gated.estimate()[1], twin.estimate()[1], rtol=1e-9, atol=1e-15)
    # the next samples are fused as usual: the gate locks nothing out
    errors, sigmas = _feed(gated, samples, 21)
    assert gated.stats.elements_gated == 1
    assert np.all(errors < 3 * sigmas + 1e-3)


@pytest.mark.parametrize('name', ESTIMATORS)
def test_a_kidnapped_robot_is_found_again_at_the_next_sample(name):
    """Moved 1 m and 0.5 rad while the estimate was sure: the gate refuses, the rule finds it."""
    shared = SharedConfig(seed=5)
    plant, samples = _drive(5, 30)
    estimator = ESTIMATORS[name](shared)
    _feed(estimator, samples)
    plant.state = plant.state + np.array([1.0, -0.4, 0.5])
    _, later = _drive(5, 10, start=30, plant=plant)
    later = [(dataclasses.replace(z, t=z.t + 30 * shared.dt), u, x) for z, u, x in later]
    errors, sigmas = _feed(estimator, samples[-1:] + later, 1)
    assert estimator.stats.reinitialisations == 1
    assert estimator.stats.measurements_gated >= 1
    assert errors[0] < 0.01 and np.all(errors < 3 * sigmas + 1e-3)


@pytest.mark.parametrize('name', ESTIMATORS)
def test_headings_alone_refused_in_a_row_reopen_the_covariance_no_lock_out(name):
    """A sample of the heading alone fixes no pose: after a run of refusals, the gate opens."""
    shared = SharedConfig(seed=6)
    estimator = ESTIMATORS[name](shared)
    truth = np.array(shared.initial_pose)
    estimator.reset(truth + [0.0, 0.0, 1.0], np.diag([1e-6, 1e-6, 1e-8]))  # sure, and wrong
    rng = np.random.default_rng(6)
    for k in range(LOCKOUT_SAMPLES + 3):
        if k:
            estimator.predict([0.0, 0.0], shared.dt)
        estimator.correct(Measurement(t=k * shared.dt, heading=truth[2] + 1e-3 *
                                      rng.standard_normal()))
        x, cov = estimator.estimate()
        if k < LOCKOUT_SAMPLES - 1:
            assert abs(x[2] - truth[2] - 1.0) < 1e-9  # refused
    assert estimator.stats.elements_gated == LOCKOUT_SAMPLES
    assert estimator.stats.reinitialisations == 1
    assert abs(wrap_angle(x[2] - truth[2])) < 3e-3  # fused again
    assert np.all(np.linalg.eigvalsh(cov) > 0.0)


# --- an actuator fault the MHE cannot explain with its noise model (O3) -------------------------


def _actuator_fault(name: str, seed: int, scale: tuple[float, float]):
    """Run 30 s with the fault from 10 to 20 s; return the result and the warning per sample."""
    warnings = []

    def on_step(k: int, sim: Simulation) -> None:
        faulty = 10.0 <= k * sim.shared.dt < 20.0
        sim.plant.config = dataclasses.replace(PLANT, actuator_scale=scale if faulty else
                                               (1.0, 1.0))
        warnings.append(getattr(sim.estimator, 'warning', ''))
    return _run(name, seed, duration=30.0, on_step=on_step), np.array(warnings)


@pytest.mark.parametrize('seed', [1, 2])
@pytest.mark.parametrize('fault, scale', [('failing', (0.2, 1.0)), ('stuck', (0.0, 0.0))])
def test_under_an_actuator_fault_the_mhe_stays_consistent_and_says_so(fault, scale, seed):
    """Real v = 0.2 x (or 0 x) the command: no confidently wrong estimate, and a WARN."""
    ekf, _ = _actuator_fault('ekf', seed, scale)
    mhe, warnings = _actuator_fault('mhe', seed, scale)
    t = mhe.t + mhe.start  # the simulation's clock, which the fault is set on
    first = int(round(mhe.start / 0.1))
    warnings = warnings[first:first + len(t)]  # one per sample, as the rows
    err_ekf, err_mhe = (np.hypot(*r.localisation_error()[:, :2].T) for r in (ekf, mhe))
    during = (t >= 10.0) & (t < 20.0)
    settled = (t >= 11.0) & (t < 20.0)
    nees = _nees(mhe)
    raised = t[during & (warnings == ACTUATOR_FAULT)]
    print(f'\n{fault} seed {seed}: max error EKF {1e3 * err_ekf[during].max():.1f} mm, MHE '
          f'{1e3 * err_mhe[during].max():.1f} mm; MHE NEES {nees[settled].mean():.2f} (EKF '
          f'{_nees(ekf)[settled].mean():.2f}); warned {raised[0] - 10.0:.1f} s after the onset, '
          f'{100 * np.mean(warnings[settled] == ACTUATOR_FAULT):.0f} % of the time after')
    assert err_mhe[during].max() < 0.025  # not the 0.08-0.3 m of hard control bounds
    assert err_mhe[during].max() <= 1.25 * err_ekf[during].max()
    assert nees[settled].mean() < 6.0  # not hundreds: the covariance says what is known
    assert np.all(warnings[(t >= 2.0) & (t < 10.0)] == '')  # no false alarm before
    assert raised[0] < 11.0 and np.mean(warnings[settled] == ACTUATOR_FAULT) > 0.9
    assert np.all(warnings[t >= 21.0] == '')  # and it clears when the drive recovers
    assert err_mhe[t >= 22.0].max() < max(2 * err_mhe[(t >= 2.0) & (t < 10.0)].max(), 0.01)
