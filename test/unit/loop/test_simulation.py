"""The in-process closed loop (loop/simulation.py): events, transport, the record, the hook."""

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.estimation.common import EstimatorStats
from p3at_nmpc.interfaces import ControlInfo, Controller, Estimator, Measurement
from p3at_nmpc.loop.simulation import Feedforward, SimResult, Simulation
from p3at_nmpc.loop.transport import TransportConfig
from p3at_nmpc.plant import PlantConfig
from p3at_nmpc.trajectory import Circle, make_trajectory
import pytest

CENTER, RADIUS, SPEED = (1.0, -0.5), 1.5, 0.6
IDEAL = TransportConfig(enabled=False)


def circle_world(**overrides) -> SharedConfig:
    """Build a noise-free circle scenario starting on the reference (docs/design.md §5)."""
    values = {'alpha': (0.0, 0.0, 0.0, 0.0), 'trajectory_kind': 'circle',
              'trajectory_center': CENTER, 'trajectory_radius': RADIUS,
              'trajectory_speed': SPEED,
              'initial_pose': (CENTER[0] + RADIUS, CENTER[1], np.pi / 2),
              'obstacles_x': (), 'obstacles_y': (), 'obstacles_radius': ()}
    values.update(overrides)
    return SharedConfig(**values)


def feedforward(shared: SharedConfig, duration: float, **kwargs) -> Simulation:
    return Simulation(shared, Feedforward(make_trajectory(shared)), duration=duration, **kwargs)


def test_with_an_ideal_transport_feedforward_without_noise_follows_the_circle():
    result = feedforward(circle_world(), 20.0, transport=IDEAL).run()
    assert result.tracking_error().max() < 1e-8
    heading_error = np.angle(np.exp(1j * (result.x_true[:, 2] - result.reference[:, 2])))
    assert np.abs(heading_error).max() < 1e-8
    # Against the circle of docs/design.md section 5 itself, not the trajectory module.
    omega = SPEED / RADIUS
    expected = np.column_stack([CENTER[0] + RADIUS * np.cos(omega * result.t),
                                CENTER[1] + RADIUS * np.sin(omega * result.t)])
    np.testing.assert_allclose(result.x_true[:, :2], expected, atol=1e-8)
    assert result.collisions == 0


def test_the_transport_delays_the_loop_as_it_is_configured():
    # The reference starts when the first estimate reaches the controller, the robot moves
    # at the first tick after that, and its command reaches the plant over the cmd_vel link:
    # with fixed delays the robot lags its reference by exactly that, at the speed.
    transport = TransportConfig(sensors_delay=0.003, sensors_jitter=0.0, odometry_delay=0.001,
                                odometry_jitter=0.0, cmd_vel_delay=0.002, cmd_vel_jitter=0.0,
                                controller_phase=0.25)
    sim = feedforward(circle_world(), 10.0, transport=transport)
    result = sim.run()
    assert sim.controller_phase == pytest.approx(0.025)
    # The first estimate reaches the controller at 0.004 s (the reference starts), its first
    # tick is at 0.025 s, its command reaches the plant at 0.027 s, which applies it from its
    # tick before (0.02 s, as the node does): the robot runs 0.016 s behind the reference.
    lag = result.tracking_error()[result.after(1.0)]
    np.testing.assert_allclose(lag, SPEED * 0.016, rtol=0.02)


def test_the_controller_s_phase_is_drawn_per_run_from_the_seed():
    phases = {Simulation(circle_world(seed=s), Feedforward(Circle(CENTER, RADIUS, SPEED)),
                         duration=1.0).controller_phase for s in range(1, 6)}
    assert len(phases) == 5 and all(0.0 <= p < 0.1 for p in phases)
    again = Simulation(circle_world(seed=1), Feedforward(Circle(CENTER, RADIUS, SPEED)),
                       duration=1.0).controller_phase
    assert again in phases


def test_feedforward_commands_the_reference_controls():
    result = feedforward(circle_world(), 2.0, transport=IDEAL).run()
    np.testing.assert_allclose(result.u, np.tile([SPEED, SPEED / RADIUS], (len(result.t), 1)))
    np.testing.assert_allclose(result.reference[:, 3:], result.u)


def test_feedforward_with_actuator_noise_drifts_off_the_circle():
    result = feedforward(circle_world(alpha=(0.01, 0.001, 0.001, 0.01)), 20.0).run()
    assert result.tracking_error().max() > 1e-3


def test_the_result_has_one_row_per_sample_the_controller_spans():
    k = 37
    result = feedforward(circle_world(dt=0.1), k * 0.1, transport=IDEAL).run()
    assert isinstance(result, SimResult)
    n = len(result.t)
    assert n == k + 1  # samples 0 .. k, every one with a controller step
    shapes = {'x_true': (n, 3), 'x_hat': (n, 3), 'P': (n, 3, 3), 'u': (n, 2),
              'reference': (n, 5), 'solve_time': (n,), 'update_time': (n,),
              'clearance': (n,), 'max_slack': (n,), 'fallback_steps': (n,)}
    for name, shape in shapes.items():
        assert getattr(result, name).shape == shape, name
    assert len(result.status) == n and set(result.status) == {'ok'}
    np.testing.assert_allclose(result.t, 0.1 * np.arange(n), atol=1e-12)
    assert np.all(result.solve_time >= 0.0)


def test_without_an_estimator_the_controller_gets_the_true_state():
    result = feedforward(circle_world(alpha=(0.01, 0.001, 0.001, 0.01)), 3.0).run()
    np.testing.assert_array_equal(result.x_hat, result.x_true)
    np.testing.assert_array_equal(result.P, 0.0)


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


def test_on_step_is_called_before_every_sample():
    sim = feedforward(circle_world(), 1.0, transport=IDEAL)
    calls = []
    teleport = np.array([5.0, 5.0, 0.0])

    def on_step(k: int, s: Simulation) -> None:
        calls.append(k)
        assert s is sim
        if k == 4:
            s.plant.state = teleport.copy()

    result = sim.run(on_step=on_step)
    assert calls == list(range(11))  # the samples at 0, 0.1, ..., 1.0 s
    assert result.start == 0.0 and result.x_true[0, 0] == CENTER[0] + RADIUS
    np.testing.assert_allclose(result.x_true[4], teleport, atol=0.01)  # one tick on
    assert not np.allclose(result.x_true[3, :2], teleport[:2])


class Recorder:
    """An estimator that records every call and reports a fixed estimate."""

    def __init__(self) -> None:
        """Start with an empty log."""
        self.calls = []
        self.stats = EstimatorStats()
        self.localised = True
        self.warning = ''

    def predict(self, u_cmd: np.ndarray, dt: float) -> None:
        """Log a prediction."""
        self.calls.append(('predict', tuple(u_cmd), dt))

    def correct(self, z: Measurement) -> None:
        """Log a correction."""
        self.calls.append(('correct', z.t, len(z.landmark_ids)))

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Report the origin with a unit covariance."""
        return np.zeros(3), np.eye(3)

    def diagnostics(self) -> dict:
        """No figures of its own."""
        return {}


class Constant:
    """A controller that commands a constant control and reports a status."""

    def __init__(self) -> None:
        """Track nothing in particular: a circle, no obstacles."""
        self.trajectory = Circle(CENTER, RADIUS, SPEED)
        self.obstacles = ()

    def set_obstacles(self, obstacles) -> None:
        """Keep them (the loop's safety check reads them)."""
        self.obstacles = tuple(obstacles)

    def set_trajectory(self, trajectory) -> None:
        """Keep it (its reference is reported)."""
        self.trajectory = trajectory

    def compute(self, x_hat: np.ndarray, t: float) -> tuple[np.ndarray, ControlInfo]:
        """Command 0.3 m/s straight ahead."""
        r = self.trajectory(t)
        return np.array([0.3, 0.0]), ControlInfo(
            status='fixed', max_slack=0.25, fallback_steps=2,
            reference=np.array([r.x, r.y, r.theta, r.v, r.w], dtype=float))


def test_the_estimator_loop_corrects_each_sample_after_predicting_to_it():
    recorder = Recorder()
    assert isinstance(recorder, Estimator) and isinstance(Constant(), Controller)
    result = Simulation(circle_world(), Constant(), recorder, duration=0.45,
                        transport=IDEAL).run()
    kinds = [c[0] for c in recorder.calls]
    assert kinds == ['correct'] + ['predict', 'correct'] * 4
    assert [c[1] for c in recorder.calls if c[0] == 'correct'] == \
        pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert all(c[2] == 4 for c in recorder.calls if c[0] == 'correct')
    # The command of the tick at t_k, held until t_k+1, is what predicts sample k + 1.
    assert recorder.calls[1] == ('predict', (0.3, 0.0), pytest.approx(0.1))
    np.testing.assert_array_equal(result.P, np.broadcast_to(np.eye(3), result.P.shape))
    assert set(result.status) == {'fixed'}
    np.testing.assert_array_equal(result.max_slack, 0.25)
    np.testing.assert_array_equal(result.fallback_steps, 2)


def test_silent_sensors_give_no_estimate_and_the_loop_holds_the_robot():
    recorder = Recorder()
    sim = Simulation(circle_world(), Constant(), recorder, duration=1.0,
                     plant_config=PlantConfig(sensors_enabled=False))
    sim.run()
    assert recorder.calls == []
    assert 'no odometry yet' in sim.loop.status().message


def test_collisions_are_reported():
    world = circle_world(obstacles_x=(CENTER[0],), obstacles_y=(CENTER[1] + RADIUS,),
                         obstacles_radius=(0.2,))
    result = feedforward(world, 10.0).run()  # the feed-forward knows no obstacle
    assert result.collisions == 1
    assert result.clearance.min() < 0.0
