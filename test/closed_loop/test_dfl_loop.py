"""The DFL (24) in the loop of the nodes: convergence, its detour (Fig. 2), sensor silence."""

import dataclasses

import numpy as np
from p3at_nmpc.config import SharedConfig
from p3at_nmpc.control.dfl import DflConfig, DflController
from p3at_nmpc.loop.control_loop import ControlLoopConfig
from p3at_nmpc.loop.simulation import Simulation
from p3at_nmpc.obstacles import Obstacle
from p3at_nmpc.plant import PlantConfig
import pytest

NO_OBSTACLES = {'obstacles_x': (), 'obstacles_y': (), 'obstacles_radius': ()}


def run(shared: SharedConfig, duration: float = 40.0, config: DflConfig = DflConfig(),
        loop: ControlLoopConfig = ControlLoopConfig(), on_step=None):
    """Run the DFL on the true state in the loop of the nodes; return the result and sim."""
    sim = Simulation(shared, DflController.from_shared(config, shared), duration=duration,
                     loop_config=loop)
    return sim.run(on_step), sim


@pytest.mark.parametrize('kind', ['circle', 'figure_eight'])
def test_converges_from_an_initial_offset(kind):
    # 0.3 m and 0.2 rad off, Table I actuator noise: RMS over t >= 10 s below 3 cm.
    pose = (2.3, 0.0, 1.7708) if kind == 'circle' else (0.3, 0.0, 0.985)
    shared = SharedConfig(trajectory_kind=kind, initial_pose=pose, **NO_OBSTACLES)
    result, _ = run(shared)
    error = result.tracking_error()
    assert error[0] > 0.25
    assert np.sqrt(np.mean(error[result.after(10.0)] ** 2)) < 0.03
    assert result.u[:, 0].min() >= 0.0 and result.u[:, 0].max() <= 2.0
    assert np.abs(result.u[:, 1]).max() <= 2.0


@pytest.mark.parametrize('dt, seed, tolerance', [(0.1, 1, 0.05), (0.1, 2, 0.05),
                                                 (0.1, 3, 0.05), (0.25, 1, 0.1)])
def test_the_detour_keeps_clearance_d1_minus_tolerance(dt, seed, tolerance):
    # Obstacle r 0.3 at (-2, 0) on the circle; d1 = 0.2.  The lightly damped law (damping
    # ratio 0.29) undershoots the detour circle by some centimetres.
    shared = SharedConfig(dt=dt, seed=seed)
    result, sim = run(shared)
    assert result.collisions == 0
    assert result.clearance.min() >= DflConfig().detour_d1 - tolerance
    assert sim.loop.safety_interventions == 0  # the detour alone keeps the robot off
    assert result.tracking_error()[(result.t > 20.0) & (result.t < 30.0)].max() < 0.1


def test_a_detour_closer_than_the_back_off_runs_on_the_inflated_circle():
    # d1 = 0 would put the detour on the obstacle's surface, inside the inflated obstacle
    # that the safety check keeps the robot out of: it runs on r_o (1 + eps) instead.
    result, sim = run(SharedConfig(), config=DflConfig(detour_d1=0.0))
    assert result.collisions == 0
    assert result.clearance.min() > 0.0


#: An obstacle on the circle that the reference reaches 3.6 s after the start.
AHEAD = Obstacle(2.0 * np.cos(0.9), 2.0 * np.sin(0.9), 0.3, 0.1)


def _states(count: int, seed: int = 7) -> list[tuple[float, float, float]]:
    """Start poses 0.55-1.1 m from AHEAD's centre, any heading: off the reference."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        angle, distance = rng.uniform(-np.pi, np.pi), rng.uniform(0.55, 1.1)
        out.append((AHEAD.x + distance * np.cos(angle), AHEAD.y + distance * np.sin(angle),
                    rng.uniform(-np.pi, np.pi)))
    return out


@pytest.mark.parametrize('pose', _states(12))
def test_a_robot_off_its_reference_near_an_obstacle_is_not_steered_into_it(pose):
    # The detour is placed from the robot's state (and every command passes the safety
    # check): from anywhere near the obstacle, heading anywhere, the robot goes round it.
    shared = SharedConfig(initial_pose=pose, obstacles_x=(AHEAD.x,), obstacles_y=(AHEAD.y,),
                          obstacles_radius=(AHEAD.radius,), seed=3)
    result, _ = run(shared, duration=12.0)
    assert result.collisions == 0
    assert result.clearance.min() > 0.0
    # The detour alone (no safety check) keeps it out too: it is planned from the robot.
    alone, sim = run(shared, duration=12.0, loop=ControlLoopConfig(safety_lookahead=0.0))
    assert alone.collisions == 0, f'clearance {alone.clearance.min():.3f} m'
    assert sim.loop.safety_interventions == 0


def test_the_reference_waits_while_the_sensors_are_silent():
    # No sample for 2 s: the loop holds the robot (no fresh odometry) and its trajectory
    # clock stands still, so the robot resumes at the reference speed where it stopped.
    shared = SharedConfig(**NO_OBSTACLES)

    def silence(k: int, sim: Simulation) -> None:
        sim.plant.config = dataclasses.replace(PlantConfig(), sensors_enabled=not 50 <= k < 70)

    result, sim = run(shared, duration=15.0, on_step=silence)
    stopped = (result.t > 5.7) & (result.t < 6.9)
    assert np.all(result.u[stopped] == 0.0)
    after = result.t > 8.0
    assert result.tracking_error()[after].max() < 0.1  # it continues where it stopped
    assert result.u[after, 0].max() < 0.6
    assert sim.loop.clock.held > 1.5
