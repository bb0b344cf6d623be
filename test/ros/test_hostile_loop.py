"""
The loop against a frozen controller and against clouds that carry nothing (issue 16, finding 8).

Measured before: a controller frozen with SIGSTOP for 2 s made the robot sprint at 2.3 times
the reference speed after SIGCONT (the trajectory clock ran on while no tick came); a cloud of
all-NaN points, accepted, set the MHE's output rate (15 Hz instead of 10).  Both over real
processes: the closed loop of ``support.fault_loop``, disturbed from the test.
"""

from __future__ import annotations

import signal
import time

import numpy as np
from p3at_nmpc.ros.conversions import landmarks_msg
import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
from support.fault_loop import DT, NO_NOISE

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The reference's speed (config/p3at.yaml) [m/s].
SPEED = 0.5


def test_a_controller_frozen_for_two_seconds_does_not_make_the_robot_sprint(loop):
    sim = loop('ekf_node', 'dfl_node', plant=NO_NOISE, settle=6.0)
    controller = sim.nodes['controller']
    controller.signal(signal.SIGSTOP)
    frozen = time.time()
    sim.spin(2.0)
    controller.signal(signal.SIGCONT)
    thawed = time.time()
    resumed = sim.back_on_track(thawed, 8.0)
    t, _, twist = sim.truth()
    after = np.abs(twist[(t > thawed) & (t < thawed + 4.0), 0])
    still = t[(t > frozen) & np.all(twist == 0.0, axis=1)]
    print(f'\nfrozen 2 s: the robot stopped {still[0] - frozen:.2f} s after (its watchdog); '
          f'after SIGCONT at most {after.max():.2f} m/s ({after.max() / SPEED:.2f} x the '
          f'reference), on the reference again {(resumed or np.inf) - thawed:.1f} s after')
    assert len(still) and still[0] - frozen < 0.7  # the plant's watchdog stopped it
    assert after.max() < 1.3 * SPEED, 'the robot sprints after the freeze'
    assert resumed is not None
    sim.assert_healthy()


def test_clouds_that_carry_nothing_are_not_updates(loop):
    sim = loop('mhe_node', plant=NO_NOISE)
    clouds = sim.probe.publisher('sensors/landmarks', PointCloud2, qos_profile_sensor_data)
    nan = float('nan')
    start = time.time()
    sent = 0

    def flood() -> None:  # 50 Hz of well-formed clouds whose every point is NaN
        nonlocal sent
        stamp = sim.probe.messages['ground_truth/odom'][-1].header.stamp
        clouds.publish(landmarks_msg(stamp, [0, 1, 2, 3], [nan] * 4, [nan] * 4))
        sent += 1

    sim.probe.spin_for(4.0, every=flood, period=0.02)
    estimates = sim.arrivals('odometry/filtered')
    rate = np.sum(estimates > start + 0.5) / (time.time() - start - 0.5)
    print(f'\n{sent} all-NaN clouds in 4 s: odometry/filtered at {rate:.1f} Hz')
    assert sent > 100
    assert abs(rate - 1.0 / DT) < 1.5, 'the empty clouds changed the output rate'
    sim.assert_healthy()
