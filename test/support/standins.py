"""
Stand-ins for the systems a comparison runs, at a fraction of their cost.

The true state stands in for both estimators, feed-forward for both controllers (slower
for NMPC), so that two controllers give two true paths from the same noise.

The builders are module-level functions: ``run_comparison`` pickles them for its workers.
"""

from __future__ import annotations

from p3at_nmpc.config import from_values, SharedConfig
from p3at_nmpc.loop.simulation import Feedforward, Simulation
from p3at_nmpc.plant import PlantConfig
from p3at_nmpc.trajectory import make_trajectory


class SlowFeedforward(Feedforward):
    """Feedforward at 90 % of the reference controls: another controller."""

    def compute(self, x_hat, t):
        """Return 90 % of the reference controls at ``t``."""
        u, info = super().compute(x_hat, t)
        return 0.9 * u, info


def standin_builder(case, values, duration):
    """Build stand-ins: the true state, and (slow) feedforward for nmpc."""
    shared = from_values(SharedConfig, values['p3at_plant'])
    trajectory = make_trajectory(shared)
    controller = SlowFeedforward(trajectory) if case.controller == 'nmpc' else \
        Feedforward(trajectory)
    return Simulation(shared, controller, duration=duration,
                      plant_config=from_values(PlantConfig, values['p3at_plant']))


def failing_builder(case, values, duration):
    """Fail as a builder with a bad parameter would."""
    raise ValueError('no such controller')
