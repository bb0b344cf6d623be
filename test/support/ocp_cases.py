"""OCP instances near the obstacle of the paper's scenario, for the solver tests."""

import numpy as np
from p3at_nmpc.control.ocp import obstacle_slots, OcpSpec, TrackingOcp
from p3at_nmpc.control.rti import build_rti
from p3at_nmpc.numerics.fastcall import BufferedFunction
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.trajectory import Circle

#: The paper's real-robot OCP (section IV.C) with two obstacle slots.
PAPER = OcpSpec(20, 0.25, 2, (10.0, 10.0, 0.01), (10.0, 10.0), 2e5, 2, 0.0, 2.0, 2.0)


def scenario(spec: OcpSpec, obstacle_x: float, t: float = 10.0):
    """Parameters and a reference-based guess near the obstacle on the 2 m circle."""
    n = spec.horizon_steps
    r = Circle((0.0, 0.0), 2.0, 0.5)(t + spec.horizon_dt * np.arange(n + 1))
    x0 = np.array([r.x[0] + 0.05, r.y[0], r.theta[0] - 0.3])
    slots = obstacle_slots([Obstacle(obstacle_x, 0.0, 0.3, 0.1)], spec)
    p = np.concatenate([x0, np.stack([r.x, r.y, r.theta, r.v, r.w], 1).ravel(),
                        slots.ravel()])
    X = np.stack([r.x, r.y, np.unwrap(r.theta)], 1)
    X[0] = x0
    U = np.stack([r.v, r.w], 1)[:-1]
    return p, np.concatenate([X.ravel(), U.ravel(), np.zeros(spec.max_obstacles)])


def iterate_rti(ocp: TrackingOcp, p: np.ndarray, w: np.ndarray, tol: float = 1e-10):
    """Full-step Gauss-Newton SQP: the RTI applied until its step vanishes."""
    rti = BufferedFunction(build_rti(ocp))
    for _ in range(500):
        rti.args[0][:] = np.concatenate([p, w])
        rti.run()
        step = np.abs(rti.res[0] - w).max()
        w = rti.res[0].copy()
        if step < tol:
            return w
    raise AssertionError(f'the RTI did not converge (last step {step:.3g})')
