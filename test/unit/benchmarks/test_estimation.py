"""
``p3at bench`` estimation: every estimator on the same samples, timed, with its accuracy.

One quick run (20 s of the paper's scenario) is shared by the tests: the two converged MHEs
solve the same problem to convergence and must agree; the real-time MHE and the EKF must
localise to millimetres; the ratios must be what the module says they are.
"""

from p3at_nmpc.benchmarks.estimation import run
import pytest

RTI = 'mhe_rti (T_E 10 samples, 4 landmarks)'
IPOPT = 'mhe_ipopt (converged every sample)'
FATROP = 'mhe_fatrop (converged every sample)'
EKF = 'ekf (predict + correct)'


@pytest.fixture(scope='module')
def results():
    """Run the quick benchmark once."""
    return run(quick=True)


def test_every_estimator_is_timed_on_every_sample_after_the_warm_up(results):
    assert list(results) == [RTI, IPOPT, FATROP, EKF]
    for name, figures in results.items():
        assert figures['n'] == 200 - 5, name  # 20 s at dt = 0.1 s, five warm-up samples
        assert 0.0 < figures['p50_ms'] <= figures['p99_ms'] <= figures['max_ms'], name


def test_the_converged_mhes_agree_and_the_real_time_one_is_as_accurate(results):
    ipopt, fatrop, rti = results[IPOPT], results[FATROP], results[RTI]
    assert fatrop['rms_mm'] == pytest.approx(ipopt['rms_mm'], rel=1e-6)
    assert fatrop['rms_mrad'] == pytest.approx(ipopt['rms_mrad'], rel=1e-6)
    assert rti['rms_mm'] == pytest.approx(ipopt['rms_mm'], rel=0.05)
    for figures in results.values():
        assert figures['rms_mm'] < 10.0 and figures['rms_mrad'] < 5.0  # Table I sensors


def test_the_ratios_are_to_the_real_time_mhe(results):
    assert results[RTI]['x_rti'] == 1.0
    for figures in results.values():
        assert figures['x_rti'] == pytest.approx(figures['mean_ms'] / results[RTI]['mean_ms'])
    assert 'qp_steps' in results[RTI] and all('qp_steps' not in results[name]
                                              for name in (IPOPT, FATROP, EKF))
