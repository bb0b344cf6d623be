"""
The NMPC's warm start: shifting the previous plan in time and committing it to a side.

Both act on a plan ``X`` (N + 1, 3) of poses at the shooting nodes ``k h`` and ``U`` (N, 2)
of controls held over each interval (rows are nodes; numpy, no CasADi).

Shift.  Without it the robot stops for good in front of an obstacle on its path
(``docs/background.md``): the unshifted plan is a solution of the previous sample's
problem, one interval behind.  The control period ``tau`` need not equal ``h``, so the plan
is re-sampled at ``tau + k h``: poses by linear interpolation between nodes, controls as the
average of the old zero-order hold over each new interval (the exact average, a blend of two
neighbours).  Beyond the horizon the last interval is extrapolated at its own pace
(:class:`PlanShift`).

Commitment.  With a short horizon (the paper's T_H = 1 s) the plan meets an obstacle on the
path only when it is already close, and the constraint (19) linearised dead ahead is a
half-plane facing the robot: braking is the local optimum (a stall).  Committing moves the
warm-start nodes that head into the obstacle to one side before the linearisation: a node
within ``r_o (1 + eps) + margin`` of the centre whose heading points within 45 degrees of it
is put on the circle of that radius, beside the obstacle on the committed side, at the same
distance along its heading, and turned along the circle.  Moving a node's position alone
changes only where (19) is linearised (the unicycle's linearisation depends on the heading
only, and the position error enters the cost quadratically); turning it re-linearises the
dynamics about a heading that goes round.  So the QP sees a tilted half-plane and a model
that turns, and steers round instead of braking.  The side is chosen when an obstacle is
first met (the side of the centre the node's heading passes, right when dead ahead) and
kept until the whole plan is clear of the obstacle's commit radius by ``margin`` again, so
successive samples never disagree.
"""

from __future__ import annotations

import numpy as np

__all__ = ['PlanShift', 'SideCommitment', 'COMMIT_HALF_ANGLE']

#: Nodes whose heading points within this angle of an obstacle's centre are committed [rad].
COMMIT_HALF_ANGLE = np.radians(45.0)


class PlanShift:
    """
    Re-sample a plan made at ``t`` at the nodes ``t + tau + k h`` (see module text).

    For a given ``tau`` the re-sampling is linear in the plan: ``X' = S_x X``,
    ``U' = S_u U``, and each matrix is affine in the fraction ``f`` of an interval that
    ``tau`` holds beyond its whole intervals: ``S = S_0 + f S_1``.  ``S_0`` and ``S_1`` are
    kept for the last number of whole intervals, so that a shift costs two blends and two
    small products whatever ``tau`` is: a node's control period jitters with its timer, and
    rebuilding the matrices for every new ``tau`` cost more than the rest of the shift.
    """

    def __init__(self, n: int, h: float) -> None:
        """Prepare for plans of ``n`` intervals of ``h`` [s]."""
        self.n = n
        self.h = h
        self._steps: int | None = None

    def _matrices(self, steps: int) -> None:
        """Build ``S_0`` and ``S_1`` of both matrices for ``steps`` whole intervals."""
        n = self.n
        # Extensions by one node / interval: x_{n+1} = 2 x_n - x_{n-1}, u_n = u_{n-1}.
        ex = np.vstack([np.eye(n + 1), np.zeros(n + 1)])
        ex[n + 1, n] = 2.0
        if n > 0:
            ex[n + 1, n - 1] = -1.0
        eu = np.vstack([np.eye(n), np.eye(n)[-1:]])
        k = np.arange(n + 1) + steps
        beyond = np.maximum(k - n, 0)[:, None]
        low = ex[np.minimum(k, n)]
        self._x0 = low + beyond * (ex[n + 1] - ex[n])
        self._x1 = ex[np.minimum(k + 1, n + 1)] - low
        i = np.minimum(np.arange(n) + steps, n)
        self._u0 = eu[i]
        self._u1 = eu[np.minimum(i + 1, n)] - eu[i]
        self._steps = steps

    def __call__(self, X: np.ndarray, U: np.ndarray, tau: float) -> None:
        """Shift ``X`` (n + 1, 3) and ``U`` (n, 2) by ``tau`` [s] in place."""
        steps = int(np.floor(tau / self.h))
        frac = tau / self.h - steps
        if steps != self._steps:
            self._matrices(steps)
        X[:] = (self._x0 + frac * self._x1) @ X
        U[:] = (self._u0 + frac * self._u1) @ U


class SideCommitment:
    """Commit warm-start nodes that head into an obstacle to one side (see module text)."""

    def __init__(self, margin: float) -> None:
        """``margin`` [m] beyond the inflated radius (0: off)."""
        self.sides: dict[int, float] = {}
        self._radii = np.zeros(0)
        self._cx = self._cy = np.zeros((0, 0))  # (nodes 1..N, obstacles): centres then
        self.margin = margin

    @property
    def margin(self) -> float:
        """Return the commit distance beyond ``r_o (1 + eps)`` [m]; 0: off."""
        return self._margin

    @margin.setter
    def margin(self, value: float) -> None:
        self._margin = float(value)
        self._near2 = (self._radii + 2.0 * self._margin) ** 2

    def set_obstacles(self, slots: np.ndarray) -> None:
        """
        Take the obstacle slots of the OCP (:func:`~.ocp.obstacle_slots`); forget sides.

        The active ones count, each with its centre at the nodes' times (every other
        half-node of the slot).
        """
        active = slots[slots[:, 1] > 0.5]
        self._radii = active[:, 0]
        centres = active[:, 2:].reshape(len(active), (slots.shape[1] - 2) // 2, 2)[:, 2::2]
        self._cx, self._cy = centres[..., 0].T, centres[..., 1].T
        self.margin = self._margin
        self.reset()

    def reset(self) -> None:
        """Forget every side chosen so far."""
        self.sides.clear()

    def apply(self, X: np.ndarray) -> int:
        """
        Commit the nodes ``X[1:]`` in place; return the number of nodes moved.

        Sides are kept by obstacle (active slot order) while any node stays within
        ``r_o (1 + eps) + 2 margin`` of it.  A moving obstacle is taken where it is at each
        node's time (``X`` has the slots' N + 1 nodes).
        """
        if self._margin <= 0.0 or not len(self._radii):
            return 0
        cx, cy = self._cx, self._cy  # (nodes, obstacles)
        dx = X[1:, 0:1] - cx
        dy = X[1:, 1:2] - cy
        d2 = dx * dx + dy * dy
        near = d2.min(axis=0) < self._near2
        for j in list(self.sides):
            if not near[j]:
                del self.sides[j]
        if not near.any():
            return 0
        moved = 0
        heading = np.stack([np.cos(X[1:, 2]), np.sin(X[1:, 2])], axis=1)
        for j in np.flatnonzero(near):
            radius = self._radii[j]
            r_commit = radius + self._margin
            centre = np.column_stack([cx[:, j], cy[:, j]])
            q = np.column_stack([dx[:, j], dy[:, j]])  # X[1:, :2] - centre
            dist = np.sqrt(d2[:, j])
            along = q[:, 0] * heading[:, 0] + q[:, 1] * heading[:, 1]
            hit = (dist < r_commit) & (-along > np.cos(COMMIT_HALF_ANGLE) * dist)
            if not hit.any():
                continue
            if j not in self.sides:
                first = np.argmax(hit)
                cross = heading[first, 0] * q[first, 1] - heading[first, 1] * q[first, 0]
                # cross > 0: the centre lies right of the heading -> pass on the left (+1).
                self.sides[j] = 1.0 if cross > 0.0 else -1.0
            side = self.sides[j]
            d = heading[hit]
            lateral = side * np.stack([-d[:, 1], d[:, 0]], axis=1)
            a = along[hit][:, None]
            b = np.sqrt(np.maximum(r_commit ** 2 - a ** 2, 0.0))
            X[1:, :2][hit] = centre[hit] + a * d + b * lateral
            tangent = (b * d - a * lateral) / r_commit
            turn = np.arctan2(tangent[:, 1], tangent[:, 0]) - X[1:, 2][hit]
            X[1:, 2][hit] += np.arctan2(np.sin(turn), np.cos(turn))
            moved += int(hit.sum())
        return moved
