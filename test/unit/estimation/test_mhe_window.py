"""
The MHE's window: nodes right-aligned in views of ``p`` and ``w``, appended, split, folded.

A window of N = 3 intervals and one landmark is driven by hand; the arrival-cost update is a
recording stand-in that returns a recognisable prior, so that what the window hands it and
what it keeps can be read off directly.
"""

import math

import numpy as np
from p3at_nmpc.estimation.mhe_problem import MheLayout
from p3at_nmpc.estimation.mhe_window import MheWindow
from p3at_nmpc.interfaces import Measurement
import pytest

LAYOUT = MheLayout(3, 1)
X0 = np.array([1.0, 2.0, 0.5])
SIGMA0 = np.diag([0.1, 0.2, 0.3])


class Fold:
    """The arrival update: records its arguments, returns the next prior ``[x, vec(P)]``."""

    def __init__(self):
        """Record nothing yet."""
        self.calls = []

    def __call__(self, row, prior, node):
        """Keep copies; return a prior that says how many folds there were."""
        self.calls.append((row.copy(), prior.copy(), node.copy()))
        k = len(self.calls)
        return np.concatenate([[100.0 + k, 0.0, 0.0], np.eye(3).ravel() * k])


def _window(t0: float = 0.0):
    fold = Fold()
    return MheWindow(LAYOUT, X0, SIGMA0, t0, fold), fold


def _state(k: float) -> np.ndarray:
    return np.array([k, -k, 0.1 * k])


def test_a_new_window_is_one_node_with_the_prior_and_padding_in_front():
    win, _ = _window(t0=5.0)
    assert (win.count, win.newest, win.oldest, win.full) == (1, 3, 3, False)
    np.testing.assert_array_equal(win.prior, np.concatenate([X0, SIGMA0.ravel()]))
    assert win.t[3] == 5.0 and np.isnan(win.t[:3]).all()
    np.testing.assert_array_equal(win.rows[:, :3], np.tile(X0, (4, 1)))  # padding: F(x, u, 0)
    assert not win.dt.any() and not win.mask.any()
    assert win.w.size == LAYOUT.nw == 3 * 5 + 3


def test_the_views_write_through_to_the_problem_s_vectors():
    win, _ = _window()
    win.z[2, 1] = 7.0
    win.mask[2, 1] = 1.0
    win.u_cmd[1] = [0.4, -0.2]
    win.dt[1] = 0.1
    base = LAYOUT.header + 2 * LAYOUT.node_width
    assert win.p[base + 1] == 7.0 and win.p[base + LAYOUT.ny + 1] == 1.0
    base = LAYOUT.header + LAYOUT.node_width
    np.testing.assert_array_equal(win.p[base + 2 * LAYOUT.ny:base + 2 * LAYOUT.ny + 3],
                                  [0.4, -0.2, 0.1])
    win.rows[3, 0] = 9.0  # the newest state is the last entry of w
    assert win.w[-3] == 9.0 and win.w.base is not None


def test_appended_nodes_enter_at_the_end_with_their_interval_and_command():
    win, fold = _window()
    win.append(0.1, np.array([0.5, 0.1]), _state(1))
    win.append(0.25, np.array([0.6, 0.2]), _state(2), u=np.array([0.55, 0.15]))
    assert (win.count, win.oldest) == (3, 1)
    np.testing.assert_allclose(win.t[1:], [0.0, 0.1, 0.25])
    np.testing.assert_allclose(win.dt[1:], [0.1, 0.15, 0.0])
    np.testing.assert_array_equal(win.u_cmd[1:3], [[0.5, 0.1], [0.6, 0.2]])
    np.testing.assert_array_equal(win.rows[1:, 3:][:2], [[0.5, 0.1], [0.55, 0.15]])
    np.testing.assert_array_equal(win.rows[3, :3], _state(2))
    assert not fold.calls  # nothing left the window yet


def test_a_full_window_folds_its_oldest_node_into_the_next_one_s_arrival_cost():
    win, fold = _window()
    for k in range(1, 4):
        win.append(0.1 * k, np.array([0.5, 0.0]), _state(k))
    assert win.full and not fold.calls
    win.z[0, 0], win.mask[0, 0] = 0.7, 1.0  # the oldest node's heading
    oldest_row, oldest_node = win.rows[0].copy(), win.nodes[0].copy()
    win.append(0.4, np.array([0.3, 0.0]), _state(4))
    assert win.count == 4 and len(fold.calls) == 1
    row, prior, node = fold.calls[0]
    np.testing.assert_array_equal(row, oldest_row)
    np.testing.assert_array_equal(prior, np.concatenate([X0, SIGMA0.ravel()]))
    np.testing.assert_array_equal(node, oldest_node)
    assert win.prior[0] == 101.0  # the fold's answer is the new arrival cost
    np.testing.assert_allclose(win.t, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(win.rows[0, :3], _state(1))


def test_a_late_sample_splits_the_interval_it_falls_in():
    win, _ = _window()
    win.append(0.1, np.array([0.5, 0.1]), _state(1))
    win.append(0.2, np.array([0.6, 0.2]), _state(2))
    row = win.find(0.15, 1e-6)
    assert row is None
    new = win.split(3, 0.15, _state(9))  # between the nodes at 0.1 (row 2) and 0.2 (row 3)
    assert new == 2 and win.count == 4
    np.testing.assert_allclose(win.t, [0.0, 0.1, 0.15, 0.2])
    np.testing.assert_allclose(win.dt, [0.1, 0.05, 0.05, 0.0])
    np.testing.assert_array_equal(win.u_cmd[1], [0.6, 0.2])  # both halves keep the command
    np.testing.assert_array_equal(win.u_cmd[2], [0.6, 0.2])
    np.testing.assert_array_equal(win.rows[2, :3], _state(9))
    assert win.find(0.15 + 5e-7, 1e-6) == 2 and win.find(0.15 + 5e-6, 1e-6) is None


def test_find_looks_at_the_window_s_nodes_only():
    win, _ = _window(t0=1.0)
    win.t[0] = 0.5  # a stale time in the padding is not a node
    assert win.find(0.5, 1e-6) is None and win.find(1.0, 1e-6) == 3


def test_a_measurement_merges_into_its_node():
    win, _ = _window()
    added, skipped = win.merge(3, Measurement(t=0.0, heading=0.2, landmark_ids=[0, 5],
                                              ranges=[3.0, 1.0], bearings=[0.1, 0.1]))
    assert (added, skipped) == (3, 2)
    np.testing.assert_array_equal(win.z[3], [0.2, 3.0, 0.1])
    np.testing.assert_array_equal(win.mask[3], [1, 1, 1])


def test_headings_are_kept_near_the_cut_by_whole_turns():
    win, _ = _window()
    win.reset(np.array([0.0, 0.0, 2 * math.pi + 0.1]), SIGMA0, 0.0)
    assert win.prior[2] == pytest.approx(0.1)
    np.testing.assert_allclose(win.rows[:, 2], 0.1)
    win.append(0.1, np.zeros(2), np.array([0.0, 0.0, 0.2]))
    win.append(0.2, np.zeros(2), np.array([0.0, 0.0, 4 * math.pi]))  # a node far away...
    assert win.rows[3, 2] == pytest.approx(4 * math.pi)  # ... is the prior's business only


def test_reset_empties_the_window_to_one_node():
    win, fold = _window()
    for k in range(1, 5):
        win.append(0.1 * k, np.array([0.5, 0.0]), _state(k))
    win.reset(np.array([3.0, 3.0, 0.0]), np.eye(3), 7.0)
    assert win.count == 1 and win.t[3] == 7.0 and np.isnan(win.t[:3]).all()
    assert not win.nodes.any() and not win.rows[:, 3:].any()
    np.testing.assert_array_equal(win.prior[:3], [3.0, 3.0, 0.0])
