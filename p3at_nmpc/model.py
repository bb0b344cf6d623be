"""
The P3-AT's kinematic, measurement and noise models (paper section II).

State ``x = [x, y, theta]`` (m, m, rad) in the ``odom`` frame, control ``u = [v, w]``
(m/s, rad/s).  Symbolic builders work on CasADi ``SX``/``MX`` so that the solvers can
differentiate them; the ``*_np`` twins are plain numpy for the plant's inner loop, where a
CasADi call (about 10 us) would cost more than the arithmetic.  Both are tested against each
other.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import casadi as ca
import numpy as np

__all__ = [
    'NX', 'NU',
    'wrap_angle', 'ca_wrap_angle',
    'unicycle', 'unicycle_np', 'rk4', 'rk4_np', 'discrete_dynamics',
    'error_state', 'error_state_np', 'error_dynamics', 'error_controls',
    'landmark_measurement', 'landmark_measurement_np', 'heading_measurement',
    'measurement_jacobian_np',
    'MotionNoise', 'SensorNoise',
]

NX = 3
NU = 2


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """
    Wrap an angle (or an array of angles) to the half-open interval (-pi, pi].

    Angles already in the interval are returned unchanged (so wrapping is idempotent); NaN
    stays NaN.
    """
    angle = np.asarray(angle, dtype=float)
    wrapped = np.pi - np.mod(np.pi - angle, 2.0 * np.pi)
    # np.mod may round up to 2 pi just above pi (giving -pi): fold that onto +pi.
    wrapped = np.where(wrapped <= -np.pi, np.pi, wrapped)
    wrapped = np.where((angle > -np.pi) & (angle <= np.pi), angle, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def ca_wrap_angle(angle: ca.SX | ca.MX) -> ca.SX | ca.MX:
    """Wrap a symbolic angle to [-pi, pi] smoothly enough for Newton steps (atan2 form)."""
    return ca.atan2(ca.sin(angle), ca.cos(angle))


def unicycle(x: ca.SX, u: ca.SX) -> ca.SX:
    """Right-hand side of the unicycle kinematics (1): x' = v cos th, y' = v sin th, th' = w."""
    return ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])


def unicycle_np(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Numpy twin of :func:`unicycle` (1)."""
    return np.array([u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[1]])


def rk4(rhs: Callable, x, u, dt: float, substeps: int = 1):
    """
    Integrate ``x' = rhs(x, u)`` over ``dt`` with ``substeps`` classic RK4 steps (u held).

    Works on CasADi expressions and on numpy arrays alike: ``rhs`` decides which.
    """
    h = dt / substeps
    for _ in range(substeps):
        k1 = rhs(x, u)
        k2 = rhs(x + 0.5 * h * k1, u)
        k3 = rhs(x + 0.5 * h * k2, u)
        k4 = rhs(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def rk4_np(x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """RK4 of the unicycle (1) in numpy: the plant's integrator."""
    return rk4(unicycle_np, np.asarray(x, dtype=float), np.asarray(u, dtype=float), dt,
               substeps)


@lru_cache(maxsize=None)
def discrete_dynamics(dt: float, substeps: int = 1) -> ca.Function:
    """``F(x, u) -> x+``: the RK4 discretisation of (1) as a CasADi Function (2)."""
    x = ca.SX.sym('x', NX)
    u = ca.SX.sym('u', NU)
    return ca.Function('F', [x, u], [rk4(unicycle, x, u, dt, substeps)], ['x', 'u'], ['x_next'])


def error_state(x, xr):
    """
    Return the tracking error (3) in the robot frame: ``[xe, ye, te]`` (te wrapped).

    ``x`` is the robot pose, ``xr`` the reference pose; both CasADi expressions.
    """
    dx = xr[0] - x[0]
    dy = xr[1] - x[1]
    c, s = ca.cos(x[2]), ca.sin(x[2])
    return ca.vertcat(c * dx + s * dy, -s * dx + c * dy, ca_wrap_angle(xr[2] - x[2]))


def error_state_np(x: np.ndarray, xr: np.ndarray) -> np.ndarray:
    """Numpy twin of :func:`error_state` (3); rows of ``x``/``xr`` may be stacked (..., 3)."""
    x = np.asarray(x, dtype=float)
    xr = np.asarray(xr, dtype=float)
    dx = xr[..., 0] - x[..., 0]
    dy = xr[..., 1] - x[..., 1]
    c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(xr[..., 2] - x[..., 2])],
                    axis=-1)


def error_dynamics(xe, u, ur):
    """
    Return the error dynamics (4): ``xe' = g(xe, u; ur)`` with ``ur = [vr, wr]``.

    xe' = w ye - v + vr cos te;  ye' = -w xe + vr sin te;  te' = wr - w.
    """
    return ca.vertcat(u[1] * xe[1] - u[0] + ur[0] * ca.cos(xe[2]),
                      -u[1] * xe[0] + ur[0] * ca.sin(xe[2]),
                      ur[1] - u[1])


def error_controls(xe, u, ur):
    """Return the error controls (5): ``u1e = vr cos te - v``, ``u2e = wr - w``."""
    return ca.vertcat(ur[0] * ca.cos(xe[2]) - u[0], ur[1] - u[1])


def heading_measurement(x):
    """Return the heading measurement (7): ``Z_phi = theta`` (noise-free part)."""
    return x[2]


def landmark_measurement(x, landmark):
    """
    Range and bearing (7) to a landmark at ``(xl, yl)``: ``[R, beta]``, beta wrapped.

    The bearing is measured from the heading direction: ``atan2(yl - y, xl - x) - theta``.
    """
    dx = landmark[0] - x[0]
    dy = landmark[1] - x[1]
    return ca.vertcat(ca.sqrt(dx * dx + dy * dy), ca_wrap_angle(ca.atan2(dy, dx) - x[2]))


def landmark_measurement_np(x: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Ranges and bearings (7) to every landmark; ``landmarks`` is (L, 2), result (L, 2)."""
    landmarks = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    dx = landmarks[:, 0] - x[0]
    dy = landmarks[:, 1] - x[1]
    return np.stack([np.hypot(dx, dy), wrap_angle(np.arctan2(dy, dx) - x[2])], axis=-1)


def measurement_jacobian_np(x: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """
    Jacobian H of the stacked measurement (9) ``[phi, R_1, beta_1, ..., R_L, beta_L]``.

    Returns a (1 + 2L, 3) array: the heading row, then range and bearing rows per landmark.
    """
    landmarks = np.asarray(landmarks, dtype=float).reshape(-1, 2)
    dx = landmarks[:, 0] - x[0]
    dy = landmarks[:, 1] - x[1]
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    H = np.zeros((1 + 2 * len(landmarks), NX))
    H[0, 2] = 1.0
    H[1::2, 0] = -dx / r
    H[1::2, 1] = -dy / r
    H[2::2, 0] = dy / q
    H[2::2, 1] = -dx / q
    H[2::2, 2] = -1.0
    return H


@dataclass(frozen=True)
class MotionNoise:
    """
    The actuator noise (11)-(14): real control = commanded + N(0, P(u_c)).

    ``s_v^2 = a1 v_c^2 + a2 w_c^2``, ``s_w^2 = a3 v_c^2 + a4 w_c^2``;  P = diag(s_v^2, s_w^2).
    """

    alpha: tuple[float, float, float, float] = (0.01, 0.001, 0.001, 0.01)

    def covariance(self, u_cmd: np.ndarray) -> np.ndarray:
        """P of (14) for the commanded control ``u_cmd = [v_c, w_c]``: a (2, 2) array."""
        return np.diag(self.variances(u_cmd))

    def variances(self, u_cmd: np.ndarray) -> np.ndarray:
        """Return the diagonal of P (14): ``[s_v^2, s_w^2]``."""
        a1, a2, a3, a4 = self.alpha
        v2 = float(u_cmd[0]) ** 2
        w2 = float(u_cmd[1]) ** 2
        return np.array([a1 * v2 + a2 * w2, a3 * v2 + a4 * w2])

    def covariance_ca(self, u_cmd):
        """Symbolic diagonal of P (14), for the MHE's weights."""
        a1, a2, a3, a4 = self.alpha
        v2 = u_cmd[0] ** 2
        w2 = u_cmd[1] ** 2
        return ca.vertcat(a1 * v2 + a2 * w2, a3 * v2 + a4 * w2)


@dataclass(frozen=True)
class SensorNoise:
    """The sensor noise of (7)-(10): Q = diag(s_phi^2, s_R^2, s_beta^2) (Table I)."""

    sigma_heading: float = 0.001
    sigma_range: float = 0.01
    sigma_bearing: float = 0.001

    def covariance(self, n_landmarks: int) -> np.ndarray:
        """Q of (10) for the stacked measurement (9) with ``n_landmarks`` landmarks."""
        return np.diag(self.variances(n_landmarks))

    def variances(self, n_landmarks: int) -> np.ndarray:
        """Return the diagonal of Q for ``[phi, R_1, beta_1, ..., R_L, beta_L]``."""
        pair = [self.sigma_range ** 2, self.sigma_bearing ** 2]
        return np.array([self.sigma_heading ** 2] + pair * n_landmarks)
