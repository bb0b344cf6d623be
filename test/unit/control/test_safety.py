"""The safety check of every command against (19): what it changes, and that it holds."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.safety import SafetyCheck, SCALES
from p3at_nmpc.loop.control_loop import ControlLoopConfig
from p3at_nmpc.loop.simulation import Feedforward, Simulation
from p3at_nmpc.obstacles import Obstacle, penetration
from p3at_nmpc.trajectory import make_trajectory
import pytest

OBSTACLE = Obstacle(1.0, 0.0, 0.3, 0.1)  # inflated radius 0.33, back-off 3 cm


def test_a_command_clear_of_every_obstacle_passes_unchanged():
    check = SafetyCheck(0.3, (OBSTACLE,))
    u = np.array([0.5, 0.0])
    out, change = check.check(np.array([0.0, 0.0, np.pi / 2]), u)  # driving away from it
    assert change is None and out is u


def test_a_command_into_an_obstacle_is_slowed_keeping_its_turn():
    check = SafetyCheck(0.3, (OBSTACLE,))
    pose = np.array([0.5, 0.0, 0.0])  # 0.17 m before the inflated circle, heading at it
    out, change = check.check(pose, np.array([1.0, 0.3]))
    assert change is not None and change.index == 0 and change.obstacle == OBSTACLE
    assert out[1] == 0.3 and 0.0 <= out[0] < 1.0
    assert out[0] == pytest.approx(change.scale)
    assert 0.0 < change.ahead <= 0.3
    assert 'obstacle 0' in change.describe()


def test_turning_on_the_spot_always_passes():
    check = SafetyCheck(1.0, (OBSTACLE,))
    out, _ = check.check(np.array([0.69, 0.0, 0.0]), np.array([2.0, 0.0]))
    assert out[0] == 0.0  # at the inflated circle, heading in: it may only turn


def test_off_when_the_lookahead_is_zero():
    off = SafetyCheck(0.0, (OBSTACLE,))
    out, change = off.check(np.array([0.69, 0.0, 0.0]), np.array([2.0, 0.0]))
    assert change is None and out[0] == 2.0


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.0, 3.0), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi),
       st.floats(-0.5, 2.0), st.floats(-2.0, 2.0), st.floats(0.05, 2.0))
def test_no_command_that_passes_goes_deeper_than_allowed(x, y, theta, v, w, lookahead):
    # Whatever the pose and the command, the arc of the command sent stays within the
    # tolerance of the inflated circle, or no deeper than the robot already is.
    check = SafetyCheck(lookahead, (OBSTACLE,))
    pose = np.array([x, y, theta])
    out, _ = check.check(pose, np.array([v, w]))
    assert out[1] == w and abs(out[0]) <= abs(v)
    allowed = max(float(penetration(pose[:2], (OBSTACLE,))[0]), 0.25 * OBSTACLE.backoff)
    tau = np.linspace(0.0, lookahead, 2001)[1:]
    heading = theta + w * tau
    if abs(w) > 1e-9:
        px = x + out[0] / w * (np.sin(heading) - np.sin(theta))
        py = y - out[0] / w * (np.cos(heading) - np.cos(theta))
    else:
        px, py = x + out[0] * tau * np.cos(theta), y + out[0] * tau * np.sin(theta)
    depth = penetration(np.column_stack([px, py]), (OBSTACLE,))[:, 0]
    assert depth.max() <= allowed + 1e-9


def test_the_scales_end_at_a_stop():
    assert SCALES[0] == 1.0 and SCALES[-1] == 0.0 and np.all(np.diff(SCALES) < 0)


def test_in_the_loop_it_keeps_an_open_loop_command_out_of_an_obstacle_on_the_path():
    # Feed-forward drives the reference circle blind, through the obstacle at (-2, 0); the
    # loop's check stops it at the inflated circle.  Without the check it drives in.
    shared = SharedConfig(initial_pose=(2.0, 0.0, np.pi / 2))
    results = {}
    for lookahead in (0.0, 0.3):
        controller = Feedforward(make_trajectory(shared))
        sim = Simulation(shared, controller, duration=30.0,
                         loop_config=ControlLoopConfig(safety_lookahead=lookahead))
        sim.set_obstacles(sim.plant.obstacles)
        results[lookahead] = (sim.run(), sim)
    blind, _ = results[0.0]
    checked, sim = results[0.3]
    assert blind.collisions == 1
    assert checked.collisions == 0 and checked.clearance.min() > 0.0
    assert sim.loop.safety_interventions > 0
