"""The warm start (warmstart.py): the plan shifted in time, and committed to a side."""

import numpy as np
from p3at_nmpc.control.ocp import obstacle_slots, OcpSpec
from p3at_nmpc.control.warmstart import PlanShift, SideCommitment
from p3at_nmpc.obstacles import Obstacle, on_path
import pytest

#: Plans of three intervals of 0.25 s, two obstacle slots.
SPEC = OcpSpec(3, 0.25, 1, (1.0, 1.0, 1.0), (1.0, 1.0), 1.0, 2, 0.0, 1.0, 1.0)


def _slots(*obstacles: Obstacle):
    return obstacle_slots(obstacles, SPEC)


def test_shift_interpolates_the_plan_in_time():
    h = 0.25
    shift = PlanShift(4, h)
    t = h * np.arange(5)
    X = np.column_stack([1.0 + 0.5 * t, -0.2 * t, 0.1 * t])  # uniform motion
    U = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    for tau in (0.1, 0.25, 0.6):
        Xs, Us = X.copy(), U.copy()
        shift(Xs, Us, tau)
        np.testing.assert_allclose(Xs, np.column_stack(
            [1.0 + 0.5 * (t + tau), -0.2 * (t + tau), 0.1 * (t + tau)]), atol=1e-12)
        # Each new interval averages the old zero-order hold over [tau + k h, tau + (k+1) h].
        start = tau + h * np.arange(4)
        fine = np.linspace(0.0, 1.0, 2001)[:-1] + 0.5 / 2000
        held = U[np.minimum(((start[:, None] + h * fine) / h).astype(int), 3), 0]
        np.testing.assert_allclose(Us[:, 0], held.mean(axis=1), atol=2e-3)


def test_commitment_moves_only_nodes_heading_into_the_obstacle():
    commit = SideCommitment(margin=0.2)
    commit.set_obstacles(_slots(Obstacle(0.0, 0.0, 0.3, 0.1)))
    X = np.array([[-2.0, 0.0, 0.0],     # node 0 is never moved
                  [-0.45, 0.01, 0.0],   # heading at the centre, 0.45 m off: committed
                  [0.0, 0.4, 0.0],      # beside it, heading past it: left alone
                  [2.0, 0.0, 0.0]])     # far: left alone
    before = X.copy()
    assert commit.apply(X) == 1
    np.testing.assert_array_equal(X[[0, 2, 3]], before[[0, 2, 3]])
    # On the circle of radius 0.33 + 0.2, at the same distance along the heading, on the
    # side of the centre its heading passes (the centre lies right: pass left, y > 0).
    assert np.hypot(*X[1, :2]) == pytest.approx(0.53)
    assert X[1, 0] == pytest.approx(-0.45)
    assert X[1, 1] > 0.0
    tangent = np.array([np.cos(X[1, 2]), np.sin(X[1, 2])])
    assert tangent @ X[1, :2] == pytest.approx(0.0, abs=1e-12)  # turned along the circle
    assert tangent[0] > 0.0  # still forward


def test_a_moving_obstacle_is_committed_round_where_it_will_be():
    commit = SideCommitment(margin=0.2)
    # It stands at (0.5, 0) now and moves at -1 m/s in x: at node 2 (0.5 s) it is at (0, 0).
    commit.set_obstacles(_slots(Obstacle(0.5, 0.0, 0.3, 0.1, -1.0, 0.0)))
    X = np.array([[-2.0, 0.0, 0.0], [-1.5, 0.0, 0.0], [-0.45, 0.01, 0.0], [2.0, 0.0, 0.0]])
    assert commit.apply(X) == 1
    assert np.hypot(*X[2, :2]) == pytest.approx(0.53)  # round its centre at that time
    still = SideCommitment(margin=0.2)
    still.set_obstacles(_slots(Obstacle(0.5, 0.0, 0.3, 0.1)))
    Y = np.array([[-2.0, 0.0, 0.0], [-1.5, 0.0, 0.0], [-0.45, 0.01, 0.0], [2.0, 0.0, 0.0]])
    assert still.apply(Y) == 0  # standing at x = 0.5 it is 0.95 m from node 2: no commit


def test_a_robot_is_committed_round_where_its_plan_puts_it():
    # Another robot's plan: it stands at (0.5, 2) and reaches (0, 0) at 0.5 s, then stops.
    plan = on_path([(0.0, 0.5, 2.0), (0.5, 0.0, 0.0), (0.75, 0.0, 0.0)], 0.3, 0.1)
    commit = SideCommitment(margin=0.2)
    commit.set_obstacles(_slots(plan))
    X = np.array([[-2.0, 0.0, 0.0], [-1.5, 0.0, 0.0], [-0.45, 0.01, 0.0], [2.0, 0.0, 0.0]])
    assert commit.apply(X) == 1
    assert np.hypot(*X[2, :2]) == pytest.approx(0.53)  # round (0, 0), where it is at 0.5 s
    assert X[1, 1] == 0.0  # at 0.25 s it is still 1 m away, up the y axis: left alone
