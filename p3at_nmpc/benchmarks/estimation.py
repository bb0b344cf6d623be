"""
Per-sample update times of the estimators, with the converged MHE as the baseline.

One run of the paper's scenario (``SharedConfig`` defaults: circle, four landmarks, Table I
noise, T_E = 1.0 s = 10 samples) drives every setup with the same commands and the same
measurements, sample by sample, so that all setups share the machine's load: the ratios are
what holds on a noisy machine.  A setup's time is its ``predict`` plus ``correct`` of one
sample (``time.perf_counter``); the first samples are a warm-up and not counted.

``python -m p3at_nmpc.benchmarks.estimation [--quick]`` prints the table.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from . import format_table
from ..config import SharedConfig
from ..estimation.ekf import Ekf
from ..estimation.mhe import Mhe, MheConfig
from ..evaluation.timing import timing_stats
from ..plant import Plant, PlantConfig
from ..trajectory import make_trajectory

__all__ = ['run']

_WARM_UP = 5  # samples not timed
_SETTLED = 10  # samples of the initial transient, not in the RMS
_RTI = 'mhe_rti (T_E 10 samples, 4 landmarks)'


def run(quick: bool = False) -> dict[str, dict[str, float]]:
    """
    Time the RTI MHE, the MHE solved by ipopt and by fatrop, and the EKF, in one run.

    140 s of the scenario (1400 samples), or 20 s with ``quick``.  Besides the timing figures
    each setup reports its localisation RMS (``rms_mm``, ``rms_mrad``) and its mean time as
    a multiple of the RTI MHE's (``x_rti``).
    """
    shared = SharedConfig()
    setups = {
        _RTI: Mhe(shared),
        'mhe_ipopt (converged every sample)': Mhe(shared, MheConfig(solver='ipopt')),
        'mhe_fatrop (converged every sample)': Mhe(shared, MheConfig(solver='fatrop')),
        'ekf (predict + correct)': Ekf(shared),
    }
    plant = Plant(shared, PlantConfig(rate=10.0))
    reference = make_trajectory(shared)
    steps = int(round((20.0 if quick else 140.0) / shared.dt))
    times = {name: [] for name in setups}
    errors = {name: [] for name in setups}
    u = np.zeros(2)
    for k in range(steps):
        z = plant.measure(k * shared.dt)
        for name, estimator in setups.items():
            start = time.perf_counter()
            if k:
                estimator.predict(u, shared.dt)
            estimator.correct(z)
            times[name].append(time.perf_counter() - start)
            errors[name].append(estimator.estimate()[0] - plant.state)
        ref = reference(k * shared.dt)
        u = np.array([ref.v, ref.w])
        plant.step(u, shared.dt)
    results = {name: timing_stats(times[name][_WARM_UP:]) for name in setups}
    for name, stats in results.items():
        e = np.array(errors[name][_SETTLED:])
        e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
        stats['rms_mm'] = float(1e3 * np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))
        stats['rms_mrad'] = float(1e3 * np.sqrt(np.mean(e[:, 2] ** 2)))
        stats['x_rti'] = stats['mean_ms'] / results[_RTI]['mean_ms']
    results[_RTI]['qp_steps'] = float(setups[_RTI].qp_steps)
    return results


if __name__ == '__main__':
    print(format_table(run(quick='--quick' in sys.argv[1:]), 'estimation, per sample'))
