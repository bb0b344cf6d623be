"""The transport model of the simulation (loop/transport.py): delay, jitter, order, loss."""

import numpy as np
from p3at_nmpc.loop.transport import Link, TransportConfig
import pytest


def test_a_link_without_jitter_delays_every_message_alike():
    link = Link(0.002, 0.0, 0.0, np.random.default_rng(1))
    assert [link.arrival(t) for t in (1.0, 1.1, 1.2)] == pytest.approx([1.002, 1.102, 1.202])


def test_the_jitter_is_an_exponential_tail_and_the_order_is_kept():
    link = Link(0.001, 0.004, 0.0, np.random.default_rng(2))
    sent = np.arange(0.0, 10.0, 0.001)  # faster than the jitter: deliveries would overtake
    arrivals = np.array([link.arrival(t) for t in sent])
    assert np.all(np.diff(arrivals) >= 0.0)  # in order, as a reliable DDS reader delivers
    extra = arrivals - sent - 0.001
    assert extra.min() >= 0.0
    slow = Link(0.001, 0.004, 0.0, np.random.default_rng(2))
    spread = np.array([slow.arrival(t) - t for t in np.arange(0.0, 500.0, 0.1)]) - 0.001
    assert spread.mean() == pytest.approx(0.004, rel=0.1)


def test_a_lossy_link_drops_about_its_share():
    link = Link(0.0, 0.0, 0.2, np.random.default_rng(3))
    lost = sum(link.arrival(0.1 * k) is None for k in range(5000))
    assert lost / 5000 == pytest.approx(0.2, abs=0.02)


def test_the_defaults_are_the_measured_ones_and_on():
    config = TransportConfig()
    assert config.enabled and config.drop == 0.0 and config.controller_phase == -1.0
    assert 0.0 < config.sensors_delay < 0.01 and 0.0 < config.cmd_vel_delay < 0.01
