"""
What the estimators need of the robot, symbolically: dynamics (2), measurements (9), noise.

An :class:`EstimationModel` bundles the discrete dynamics ``x+ = f(x, u, dt)``, the heading
and landmark measurement functions and which measurement rows are angles (their residuals
are wrapped).  :data:`UNICYCLE` is the paper's P3-AT; tests inject a linear model, on which
the EKF and the MHE must reduce to the textbook Kalman filter.

The stacked measurement of (9) is ``[phi, R_1, beta_1, ..., R_L, beta_L]`` for the ``L``
configured landmarks.  ``locate`` and ``orient`` invert it for one sample (numpy): the
position one landmark's rows give at a known heading, and the heading that the landmarks'
rows give without one (:mod:`p3at_nmpc.estimation.consistency`).  The noise parameters
travel as one vector ``[s_phi, s_R, s_beta, a1, a2, a3, a4, floor]`` (Table I and
(11)-(14)) so that a runtime change of the noise never rebuilds a solver.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable

import casadi as ca
import numpy as np

from ..config import SharedConfig
from ..model import heading_measurement, landmark_measurement, NX, rk4, unicycle

__all__ = ['EstimationModel', 'UNICYCLE', 'linear_model', 'N_NOISE', 'noise_parameters',
           'measurement_variances', 'control_variances', 'dynamics_function',
           'measurement_function', 'landmark_positions']

#: Length of the noise parameter vector ``[s_phi, s_R, s_beta, a1, a2, a3, a4, floor]``.
N_NOISE = 8

#: A landmark closer than this to the linearisation point gives no bearing: its rows are
#: skipped (its Jacobian would be infinite).
_MIN_RANGE = 1e-6


def _always_valid(x: ca.SX, landmark: ca.SX) -> ca.SX:
    return ca.SX(1)


def _landmark_far_enough(x: ca.SX, landmark: ca.SX) -> ca.SX:
    return ca.sumsqr(landmark - x[:2]) > _MIN_RANGE ** 2


#: ``(heading, landmark (2,), rows (2,)) -> position (2,)``: where one landmark's range and
#: bearing put the robot at a known heading.
Locate = Callable[[float, np.ndarray, tuple[float, float]], np.ndarray]
#: ``(landmarks (k, 2), rows (k, 2)) -> heading``: the heading k >= 2 landmarks' rows imply.
Orient = Callable[[np.ndarray, np.ndarray], float]


def _unicycle_locate(heading: float, landmark: np.ndarray, rows: tuple[float, float]
                     ) -> np.ndarray:
    """``p = l - R [cos(phi + beta), sin(phi + beta)]`` (the inverse of (7) at phi)."""
    rng, bearing = rows
    return np.array([landmark[0] - rng * math.cos(heading + bearing),
                     landmark[1] - rng * math.sin(heading + bearing)])


def _unicycle_orient(landmarks: np.ndarray, rows: np.ndarray) -> float:
    """Return the rotation that maps the landmarks seen from the robot onto the map."""
    seen = rows[:, :1] * np.column_stack([np.cos(rows[:, 1]), np.sin(rows[:, 1])])
    seen = seen - seen.mean(axis=0)
    world = landmarks - landmarks.mean(axis=0)
    cross = np.sum(seen[:, 0] * world[:, 1] - seen[:, 1] * world[:, 0])
    return float(math.atan2(cross, np.sum(seen * world)))


@dataclass(frozen=True)
class EstimationModel:
    """
    The system seen by an estimator (symbolic CasADi builders).

    ``dynamics(x, u, dt)`` is the discrete transition (2) under a control held over ``dt``;
    ``heading(x)`` and ``landmark(x, (xl, yl))`` the measurement functions (7);
    ``wrapped`` tells, for heading, range and bearing rows, whether the residual is an angle;
    ``landmark_valid(x, (xl, yl))`` is nonzero where the landmark rows can be linearised;
    ``locate`` and ``orient`` (numpy, optional) invert the rows of one sample: without
    ``locate`` no sample fixes a pose by itself.
    """

    dynamics: Callable[[ca.SX, ca.SX, ca.SX], ca.SX]
    heading: Callable[[ca.SX], ca.SX]
    landmark: Callable[[ca.SX, ca.SX], ca.SX]
    wrapped: tuple[bool, bool, bool] = (True, False, True)
    landmark_valid: Callable[[ca.SX, ca.SX], ca.SX] = _always_valid
    locate: Locate | None = None
    orient: Orient | None = None

    def wrapped_rows(self, n_landmarks: int) -> tuple[bool, ...]:
        """Whether each row of the stacked measurement (9) is an angle."""
        return (self.wrapped[0],) + self.wrapped[1:] * n_landmarks


UNICYCLE = EstimationModel(
    dynamics=lambda x, u, dt: rk4(unicycle, x, u, dt),
    heading=heading_measurement,
    landmark=landmark_measurement,
    wrapped=(True, False, True),
    landmark_valid=_landmark_far_enough,
    locate=_unicycle_locate,
    orient=_unicycle_orient,
)


def linear_model(a: np.ndarray, b: np.ndarray) -> EstimationModel:
    """
    Return a linear system measured as (9) is laid out: there an EKF is a Kalman filter.

    ``x+ = (I + dt a) x + dt b u``; the "heading" row measures ``x[2]``, a landmark at
    ``(xl, yl)`` gives ``[x - xl, y - yl]`` (the "range" row, so keep ``x > xl``: a
    non-positive range is skipped as invalid); nothing is wrapped.
    """
    a = ca.DM(np.asarray(a, dtype=float))
    b = ca.DM(np.asarray(b, dtype=float))
    return EstimationModel(
        dynamics=lambda x, u, dt: x + dt * (a @ x + b @ u),
        heading=lambda x: x[2],
        landmark=lambda x, landmark: x[:2] - landmark,
        wrapped=(False, False, False),
        locate=lambda heading, landmark, rows: np.asarray(landmark) + np.asarray(rows))


def dynamics_function(model: EstimationModel) -> ca.Function:
    """``(x, u, dt) -> (f, G, V)``: the transition (2) and its Jacobians of (22)."""
    x = ca.SX.sym('x', NX)
    u = ca.SX.sym('u', 2)
    dt = ca.SX.sym('dt')
    f = model.dynamics(x, u, dt)
    return ca.Function('dynamics', [x, u, dt], [f, ca.jacobian(f, x), ca.jacobian(f, u)],
                       ['x', 'u', 'dt'], ['f', 'G', 'V'])


def measurement_function(model: EstimationModel, n_landmarks: int) -> ca.Function:
    """
    ``(x, landmarks) -> (h, H, valid)``: the stacked measurement (9) and its Jacobian.

    ``landmarks`` is ``[xl_1, yl_1, ..., xl_L, yl_L]``; ``valid`` has one row per
    measurement row, zero where the row cannot be linearised at ``x``.
    """
    x = ca.SX.sym('x', NX)
    lm = ca.SX.sym('landmarks', 2 * n_landmarks)
    rows = [model.heading(x)]
    valid = [ca.SX(1)]
    for i in range(n_landmarks):
        rows.append(model.landmark(x, lm[2 * i:2 * i + 2]))
        ok = model.landmark_valid(x, lm[2 * i:2 * i + 2])
        valid += [ok, ok]
    h = ca.vertcat(*rows)
    return ca.Function('measurement', [x, lm], [h, ca.jacobian(h, x), ca.vertcat(*valid)],
                       ['x', 'landmarks'], ['h', 'H', 'valid'])


def measurement_variances(noise: ca.SX, n_landmarks: int) -> ca.SX:
    """Return the diagonal of Q (10) for the stacked measurement (9), from the noise vector."""
    pair = [noise[1] ** 2, noise[2] ** 2]
    return ca.vertcat(noise[0] ** 2, *(pair * n_landmarks))


def control_variances(noise: ca.SX, u_cmd: ca.SX) -> ca.SX:
    """
    Return the diagonal of P (14) at the command, floored at ``noise[7]``.

    P vanishes with the command (a stopped P3-AT does not creep); the floor keeps P^-1 of
    the MHE's cost finite and the covariance of a standing robot positive definite.
    """
    v2 = u_cmd[0] ** 2
    w2 = u_cmd[1] ** 2
    return ca.fmax(ca.vertcat(noise[3] * v2 + noise[4] * w2, noise[5] * v2 + noise[6] * w2),
                   noise[7])


def noise_parameters(shared: SharedConfig, control_variance_floor: float) -> np.ndarray:
    """Return the noise vector ``[s_phi, s_R, s_beta, a1..a4, floor]`` of a configuration."""
    return np.array([shared.sigma_heading, shared.sigma_range, shared.sigma_bearing,
                     *shared.alpha, control_variance_floor], dtype=float)


def landmark_positions(shared: SharedConfig) -> np.ndarray:
    """Return the landmark vector ``[xl_1, yl_1, ..., xl_L, yl_L]`` of a configuration."""
    return np.column_stack([shared.landmarks_x, shared.landmarks_y]).reshape(-1)
