"""
The loops' two interfaces, and the measurement they pass.

A measurement normalises its arrays; an estimator or a controller is whatever has the calls
and the attributes the loops use (runtime-checkable protocols, so that a stand-in missing
one is told apart).
"""

import dataclasses

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.estimation.ekf import Ekf
from p3at_nmpc.interfaces import ControlInfo, Controller, Estimator, Measurement
from p3at_nmpc.loop.simulation import Feedforward
from p3at_nmpc.trajectory import make_trajectory
import pytest


def test_a_measurement_normalises_its_arrays():
    z = Measurement(t=1, heading=1, landmark_ids=[[0, 3]], ranges=(2, 3.5),
                    bearings=np.array([[0.1], [0.2]], dtype=np.float32))
    assert z.landmark_ids.dtype == np.int64 and z.landmark_ids.tolist() == [0, 3]
    assert z.ranges.dtype == float and z.ranges.tolist() == [2.0, 3.5]
    assert z.bearings.shape == (2,) and z.bearings[1] == pytest.approx(0.2)
    assert type(z.heading) is float and z.has_heading
    with pytest.raises(dataclasses.FrozenInstanceError):
        z.heading = 2.0


def test_an_empty_measurement_has_no_heading_and_no_landmarks():
    z = Measurement(t=0.0)
    assert not z.has_heading
    assert z.landmark_ids.shape == z.ranges.shape == z.bearings.shape == (0,)
    assert not Measurement(t=0.0, heading=float('inf')).has_heading
    # two default measurements do not share their arrays
    assert Measurement(t=0.0).ranges is not z.ranges


@pytest.mark.parametrize('ids, ranges, bearings', [([0, 1], [1.0], [0.1, 0.2]),
                                                   ([0], [1.0, 2.0], [0.1, 0.2]),
                                                   ([], [], [0.1])])
def test_misaligned_landmark_arrays_are_refused(ids, ranges, bearings):
    with pytest.raises(ValueError, match='differ in length'):
        Measurement(t=0.0, landmark_ids=ids, ranges=ranges, bearings=bearings)


def test_control_info_defaults_are_fresh_per_step():
    a, b = ControlInfo(), ControlInfo()
    a.predicted = np.ones((3, 3))
    assert b.predicted.shape == (0, 3) and b.reference.shape == (5,)
    assert (b.status, b.iterations, b.fallback_steps, b.active_detour) == ('ok', 0, 0, False)


def test_the_package_s_estimators_and_controllers_have_the_interfaces():
    shared = SharedConfig()
    assert isinstance(Ekf(shared), Estimator)
    assert isinstance(DflController.from_shared(DflConfig(), shared), Controller)
    assert isinstance(Feedforward(make_trajectory(shared)), Controller)
    assert not isinstance(Ekf(shared), Controller)


class _Calls:
    """The paper's three calls of an estimator and nothing the loop asks beyond them."""

    def predict(self, u_cmd, dt):
        """Predict."""

    def correct(self, z):
        """Correct."""

    def estimate(self):
        """Estimate."""


class _Silent(_Calls):
    """The calls, counters and figures, but no warning for the node to report."""

    stats = None
    localised = True

    def diagnostics(self):
        """Report nothing."""
        return {}


class _Reporting(_Silent):
    """Everything the loop asks: the calls, counters, localised, warning and figures."""

    warning = ''


def test_an_estimator_needs_what_the_loop_asks_beyond_the_three_calls():
    assert not isinstance(_Calls(), Estimator)
    assert not isinstance(_Silent(), Estimator)
    assert isinstance(_Reporting(), Estimator)
