"""The NMPC's infeasibility check (avoidance.py): when a relaxed plan stops the robot."""

import numpy as np
from p3at_nmpc.control.avoidance import AvoidanceCheck, backoff_slack
from p3at_nmpc.obstacles import Obstacle
import pytest

BACKOFF = backoff_slack(0.1)  # the slack that a 10 % back-off absorbs: 0.174


def test_backoff_slack_is_where_the_plan_reaches_the_real_obstacle():
    assert BACKOFF == pytest.approx(0.1736, abs=1e-4)
    # (19) with S = S_bar keeps the nodes exactly on the real radius.
    o = Obstacle(0.0, 0.0, 0.8, 0.1)
    assert o.inflated_radius * np.sqrt(1.0 - BACKOFF) == pytest.approx(o.radius)


def test_the_check_stops_a_plan_going_deeper_not_one_driving_out():
    check = AvoidanceCheck(horizon_dt=0.25, lookahead=0.5)
    check.set_obstacles([Obstacle(0.0, 0.0, 0.8, 0.1)])  # inflated radius 0.88
    slack = np.array([0.5])

    def plan(x0, v):
        t = 0.25 * np.arange(21)
        X = np.column_stack([x0[0] + v * t * np.cos(x0[2]), x0[1] + v * t * np.sin(x0[2]),
                             np.full(21, x0[2])])
        return X, np.tile([v, 0.0], (20, 1))

    outside = np.array([-1.0, 0.0, 0.0])  # 0.12 m from the inflated radius, heading in
    assert check.blocked(outside, *plan(outside, 1.0), slack) is not None
    assert check.blocked(outside, *plan(outside, 1.0), np.array([0.17])) is None  # absorbed
    away = np.array([-1.0, 0.0, np.pi])
    assert check.blocked(away, *plan(away, 1.0), slack) is None
    far = np.array([-3.0, 0.0, 0.0])  # 2.12 m out at 1 m/s: it enters after 2 s, not 0.5 s
    assert check.blocked(far, *plan(far, 1.0), slack) is None
    inside = np.array([-0.3, 0.0, np.pi])  # 0.58 m deep, driving out
    assert check.blocked(inside, *plan(inside, 1.0), slack) is None
    deeper = np.array([-0.3, 0.0, 0.0])  # driving towards the centre
    blocked = check.blocked(deeper, *plan(deeper, 1.0), slack)
    assert blocked is not None and blocked.index == 0 and blocked.ahead == pytest.approx(1 / 32)
