"""
When the NMPC's obstacle avoidance is infeasible: the check behind the status ``infeasible``.

The slack ``S_i`` of (19) relaxes obstacle ``i`` for the whole horizon: the plan's nodes keep
``||p - p_o,i|| >= r_o,i (1 + eps_i) sqrt(1 - S_i)``.  The back-off absorbs a slack up to

    S_bar_i = 1 - 1 / (1 + eps_i)^2          (0.174 for eps = 0.1),

for which that radius is still ``r_o,i``: within it the plan may cut into the back-off but
never into the obstacle.  A larger slack lets the plan into the real obstacle.  With the
high weight ``W`` the solver takes a slack only where (19) cannot be met, so a slack beyond
``S_bar_i`` says that the solution found no way round obstacle ``i``.  For the kinematic
P3-AT this cannot be the problem itself (standing still is always feasible outside the
obstacles), but it is what the real-time iteration returns when its linearisation has no
feasible step: boxed in by overlapping obstacles, the plan runs through the ring with a slack
of about 0.55, and applying it drives the robot into an obstacle.

:meth:`AvoidanceCheck.blocked` calls avoidance infeasible, and the controller commands zero
velocity with the status ``infeasible``, when

1. some solved slack exceeds its ``S_bar_i`` (checked first, on the ``N_obs`` slacks: all
   that the check costs while avoidance is feasible), and
2. the plan takes the robot deeper into the inflated obstacles than it is now within
   ``lookahead`` seconds: at some point of the first shooting interval (the arc that the
   applied command ``u_0`` drives, sampled at 8 points, so that nothing the robot does
   before the next sample goes unchecked) or at a node ``t + k h <= t + lookahead``, the
   depth ``max_i (r_o,i (1 + eps_i) - ||p - p_o,i||)`` exceeds that of the estimate, or 0 if
   the estimate is outside every inflated obstacle.

For a robot outside every inflated obstacle, 2 says: the plan enters one.  A robot already
inside (an obstacle that appeared on it) may drive out, which is what the slack is for, even
through another obstacle's back-off, but never deeper: the depth cannot grow while the slack
is beyond the back-off, and stopping it inside would keep it in the obstacle.  (A cluster of
overlapping obstacles placed on the robot, from which every plan the RTI finds first goes
deeper, therefore leaves it stopped inside, and the node reports both errors.)

The lookahead keeps a far infeasibility from stopping the robot needlessly.  The robot can
stop within one control period (the kinematic model and ``v_min = 0``), and every sample
solves again from a new linearisation, so a plan that runs into an obstacle 4 s ahead is
re-planned many times before it matters; the robot stops only when the motion of the next
``lookahead`` seconds would use the relaxation.  The depth is measured to the inflated
radius, not the real one, so that the robot stops with the back-off still between it and
the obstacle, as the margin it was made for (estimation error, actuator noise, the loop's
latency).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np

from ..obstacles import Obstacle, penetration

__all__ = ['AvoidanceCheck', 'Blocked', 'backoff_slack', 'DEPTH_TOLERANCE',
           'RELEASE_SAMPLES', 'SLACK_TOLERANCE']

#: Feasible plans in a row before a robot stopped for infeasible avoidance moves again.
RELEASE_SAMPLES = 10

#: Slack below this beyond ``S_bar`` is solver round-off, not a relaxed constraint.
SLACK_TOLERANCE = 1e-6

#: A plan point deeper than the robot by less than this is not deeper [m].
DEPTH_TOLERANCE = 1e-3

#: Points at which the first shooting interval's arc is checked (fractions of h).
_ARC = np.arange(1, 9) / 8.0


def backoff_slack(epsilon: float) -> float:
    """Return ``S_bar = 1 - 1 / (1 + eps)^2``: the slack of (19) that the back-off absorbs."""
    return 1.0 - 1.0 / (1.0 + epsilon) ** 2


@dataclass(frozen=True)
class Blocked:
    """Why avoidance is infeasible: obstacle ``index`` needs ``slack`` > ``backoff``."""

    index: int  # in the controller's obstacle list
    obstacle: Obstacle
    slack: float
    backoff: float
    ahead: float  # when the plan enters the inflated obstacle [s from now]

    def describe(self) -> str:
        """One line for a log or a diagnostic message."""
        o = self.obstacle
        return (f'obstacle {self.index} at ({o.x:.2f}, {o.y:.2f}), r {o.radius:g} m: slack '
                f'{self.slack:.3f} beyond the {self.backoff:.3f} its back-off absorbs, and the '
                f'plan goes into the inflated obstacles {self.ahead:.2f} s ahead')


class AvoidanceCheck:
    """The infeasibility check of the module text, for plans on a grid of ``h`` seconds."""

    def __init__(self, horizon_dt: float, lookahead: float) -> None:
        """Check plans of shooting interval ``horizon_dt`` over ``lookahead`` [s]."""
        self.h = float(horizon_dt)
        self.lookahead = lookahead
        self.set_obstacles(())

    @property
    def lookahead(self) -> float:
        """Return how far ahead a relaxed plan stops the robot [s] (at least one interval)."""
        return self._lookahead

    @lookahead.setter
    def lookahead(self, value: float) -> None:
        self._lookahead = float(value)
        #: The last node checked: every node within the lookahead, node 1 at least.
        self._nodes = max(1, int(math.floor(self._lookahead / self.h + 1e-9)))

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Take the obstacles in slot order (the first ``len(obstacles)`` slots)."""
        self.obstacles = tuple(obstacles)
        self.backoff = np.array([backoff_slack(o.epsilon) for o in self.obstacles])
        #: The smallest slack that can trip the check (inf without obstacles).
        self.threshold = (float(self.backoff.min()) + SLACK_TOLERANCE if len(self.backoff)
                          else math.inf)

    def excess(self, slack: np.ndarray) -> tuple[float, int]:
        """Return the largest ``S_i - S_bar_i`` and its obstacle index (-inf, -1 if none)."""
        if not self.obstacles:
            return -math.inf, -1
        over = slack[:len(self.obstacles)] - self.backoff
        i = int(np.argmax(over))
        return float(over[i]), i

    def blocked(self, x_hat: np.ndarray, X: np.ndarray, U: np.ndarray,
                slack: np.ndarray) -> Blocked | None:
        """
        Return why avoidance is infeasible for this plan, or None (see the module text).

        ``X`` (N + 1, 3) and ``U`` (N, 2) are the solved plan, ``slack`` its slacks by slot.
        """
        n = len(self.obstacles)
        if not n or float(slack[:n].max()) <= self.threshold:
            return None
        over = slack[:n] > self.backoff + SLACK_TOLERANCE
        if not over.any():
            return None
        now = max(float(penetration(x_hat[:2], self.obstacles).max()), 0.0)
        points, times = self._checked_points(x_hat, X, U)
        depth = penetration(points, self.obstacles, times=times)  # (points, obstacles)
        deeper = depth.max(axis=1) > now + DEPTH_TOLERANCE
        if not deeper.any():
            return None
        k = int(np.argmax(deeper))
        i = int(np.argmax(depth[k]))
        if not over[i]:  # name the obstacle whose slack is beyond the back-off
            i = int(np.flatnonzero(over)[np.argmax(depth[k][over])])
        return Blocked(i, self.obstacles[i], float(slack[i]), float(self.backoff[i]),
                       float(times[k]))

    def _checked_points(self, x_hat: np.ndarray, X: np.ndarray,
                        U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the arc of ``u_0`` over the first interval and the nodes within lookahead."""
        x, y, theta = x_hat
        v, w = U[0]
        tau = self.h * _ARC
        if abs(w) > 1e-9:
            heading = theta + w * tau
            arc = np.column_stack([x + v / w * (np.sin(heading) - math.sin(theta)),
                                   y - v / w * (np.cos(heading) - math.cos(theta))])
        else:
            arc = np.column_stack([x + v * tau * math.cos(theta), y + v * tau * math.sin(theta)])
        last = min(self._nodes, len(X) - 1)
        points = np.vstack([arc, X[2:last + 1, :2]])
        times = np.concatenate([tau, self.h * np.arange(2, last + 1)])
        return points, times
