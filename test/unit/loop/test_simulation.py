"""Tests of the in-process closed loop: feed-forward tracking, result shapes, the step hook."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.interfaces import ControlInfo, Controller, Estimator, Measurement
from p3at_nmpc.loop.simulation import Feedforward, SimResult, Simulation, TrueState
from p3at_nmpc.plant import PlantConfig
from p3at_nmpc.trajectory import Circle
import pytest

CENTER, RADIUS, SPEED = (1.0, -0.5), 1.5, 0.6


def circle_world(**overrides) -> SharedConfig:
    """Build a noise-free circle scenario starting on the reference (DESIGN section 5)."""
    values = {'alpha': (0.0, 0.0, 0.0, 0.0), 'trajectory_kind': 'circle',
              'trajectory_center': CENTER, 'trajectory_radius': RADIUS,
              'trajectory_speed': SPEED,
              'initial_pose': (CENTER[0] + RADIUS, CENTER[1], np.pi / 2),
              'obstacles_x': (), 'obstacles_y': (), 'obstacles_radius': ()}
    values.update(overrides)
    return SharedConfig(**values)


def test_feedforward_without_noise_follows_the_circle():
    result = Simulation.feedforward(circle_world(), duration=20.0).run()
    assert result.tracking_error().max() < 1e-8
    heading_error = np.angle(np.exp(1j * (result.x_true[:, 2] - result.reference[:, 2])))
    assert np.abs(heading_error).max() < 1e-8
    # Against the circle of DESIGN section 5 itself, not the trajectory module.
    omega = SPEED / RADIUS
    expected = np.column_stack([CENTER[0] + RADIUS * np.cos(omega * result.t),
                                CENTER[1] + RADIUS * np.sin(omega * result.t)])
    np.testing.assert_allclose(result.x_true[:, :2], expected, atol=1e-8)
    assert result.collisions == 0


def test_feedforward_commands_the_reference_controls():
    result = Simulation.feedforward(circle_world(), duration=2.0).run()
    np.testing.assert_allclose(result.u, np.tile([SPEED, SPEED / RADIUS], (20, 1)))
    np.testing.assert_allclose(result.reference[:, 3:], result.u)


def test_feedforward_with_actuator_noise_drifts_off_the_circle():
    result = Simulation.feedforward(circle_world(alpha=(0.01, 0.001, 0.001, 0.01)),
                                    duration=20.0).run()
    assert result.tracking_error().max() > 1e-3


def test_result_arrays_have_one_row_per_sample():
    k = 37
    result = Simulation.feedforward(circle_world(dt=0.1), duration=k * 0.1).run()
    assert isinstance(result, SimResult)
    shapes = {'t': (k,), 'x_true': (k, 3), 'x_hat': (k, 3), 'P': (k, 3, 3), 'u': (k, 2),
              'reference': (k, 5), 'solve_time': (k,), 'update_time': (k,),
              'clearance': (k,), 'max_slack': (k,), 'fallback_steps': (k,)}
    for name, shape in shapes.items():
        assert getattr(result, name).shape == shape, name
    assert len(result.status) == k
    assert set(result.status) == {'ok'}
    np.testing.assert_allclose(result.t, 0.1 * np.arange(k))
    assert result.tracking_error().shape == (k,)
    assert result.localisation_error().shape == (k, 3)
    assert np.all(result.solve_time >= 0.0) and np.all(result.update_time >= 0.0)


def test_true_state_estimator_reports_the_plant_state_exactly():
    result = Simulation.feedforward(circle_world(alpha=(0.01, 0.001, 0.001, 0.01)),
                                    duration=3.0).run()
    np.testing.assert_array_equal(result.x_hat, result.x_true)
    np.testing.assert_array_equal(result.P, 0.0)
    np.testing.assert_array_equal(result.localisation_error(), 0.0)


def test_localisation_error_wraps_the_heading_into_half_open_interval():
    k = 3
    x_true = np.array([[0.0, 0.0, -3.1], [1.0, 1.0, 0.0], [0.0, 0.0, -np.pi / 2]])
    x_hat = np.array([[0.5, -0.5, 3.1], [1.0, 1.0, np.nextafter(np.pi, 4.0)],
                      [0.0, 0.0, np.pi / 2]])
    zeros = np.zeros(k)
    result = SimResult(t=zeros, x_true=x_true, x_hat=x_hat, P=np.zeros((k, 3, 3)),
                       u=np.zeros((k, 2)), reference=np.zeros((k, 5)), solve_time=zeros,
                       update_time=zeros, clearance=zeros)
    err = result.localisation_error()
    np.testing.assert_allclose(err[0], [0.5, -0.5, 6.2 - 2 * np.pi], atol=1e-12)
    assert np.all((err[:, 2] > -np.pi) & (err[:, 2] <= np.pi))
    assert err[2, 2] == pytest.approx(np.pi)
    np.testing.assert_array_equal(result.x_hat[0], [0.5, -0.5, 3.1])


def test_first_row_is_the_initial_pose():
    result = Simulation.feedforward(circle_world(), duration=0.5).run()
    np.testing.assert_array_equal(result.x_true[0], circle_world().initial_pose)


def test_on_step_is_called_before_every_sample():
    sim = Simulation.feedforward(circle_world(), duration=1.0)
    calls = []
    teleport = np.array([5.0, 5.0, 0.0])

    def on_step(k: int, s: Simulation) -> None:
        calls.append(k)
        assert s is sim
        if k == 4:
            s.plant.state = teleport.copy()

    result = sim.run(on_step=on_step)
    assert calls == list(range(10))
    np.testing.assert_array_equal(result.x_true[4], teleport)
    assert not np.allclose(result.x_true[3, :2], teleport[:2])


def test_after_masks_the_transient():
    result = Simulation.feedforward(circle_world(), duration=1.0).run()
    assert list(result.after(0.5)) == [False] * 5 + [True] * 5


class Recorder:
    """An estimator that records every call and reports a fixed estimate."""

    def __init__(self) -> None:
        """Start with an empty log."""
        self.calls = []

    def predict(self, u_cmd: np.ndarray, dt: float) -> None:
        """Log a prediction."""
        self.calls.append(('predict', tuple(u_cmd), dt))

    def correct(self, z: Measurement) -> None:
        """Log a correction."""
        self.calls.append(('correct', z.t, len(z.landmark_ids)))

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Report the origin with a unit covariance."""
        return np.zeros(3), np.eye(3)


class Constant:
    """A controller that commands a constant control and reports a status."""

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Command 0.3 m/s straight ahead."""
        return np.array([0.3, 0.0]), ControlInfo(status='fixed', max_slack=0.25,
                                                 fallback_steps=2)


def test_estimator_and_controller_are_called_in_the_documented_order():
    recorder = Recorder()
    assert isinstance(recorder, Estimator) and isinstance(Constant(), Controller)
    result = Simulation(circle_world(), Constant(), estimator=recorder, duration=0.3).run()
    assert [c[0] for c in recorder.calls] == ['correct', 'predict'] * 3
    assert [c[1] for c in recorder.calls[::2]] == pytest.approx([0.0, 0.1, 0.2])
    assert all(c[2] == 4 for c in recorder.calls[::2])
    assert recorder.calls[1] == ('predict', (0.3, 0.0), 0.1)
    np.testing.assert_array_equal(result.P, np.broadcast_to(np.eye(3), (3, 3, 3)))
    assert result.status == ['fixed'] * 3
    np.testing.assert_array_equal(result.max_slack, 0.25)
    np.testing.assert_array_equal(result.fallback_steps, 2)


def test_silent_sensors_give_empty_measurements():
    recorder = Recorder()
    Simulation(circle_world(), Constant(), estimator=recorder, duration=0.2,
               plant_config=PlantConfig(sensors_enabled=False)).run()
    assert [c[2] for c in recorder.calls[::2]] == [0, 0]


def test_estimator_factory_receives_the_plant():
    sim = Simulation(circle_world(), Feedforward(Circle(CENTER, RADIUS, SPEED)),
                     estimator=TrueState, duration=0.1)
    assert isinstance(sim.estimator, TrueState)
    assert sim.estimator.plant is sim.plant


def test_collisions_are_reported():
    world = circle_world(obstacles_x=(CENTER[0],), obstacles_y=(CENTER[1] + RADIUS,),
                         obstacles_radius=(0.2,))
    result = Simulation.feedforward(world, duration=10.0).run()
    assert result.collisions == 1
    assert result.clearance.min() < 0.0
