"""
Following a planner's path in-process: the nodes' loops, a real NMPC / DFL, the EKF.

The same route and obstacle as ``test/ros/test_paths.py`` (over DDS), run by
:func:`p3at_nmpc.app.system.simulation` from the shipped parameters: an S-shaped route of
about 7 m with an obstacle 0.05 m off one bend; the path is offered after 2 s, as a planner
would send it once the nodes are up; a second route half-way; a NaN path; an empty one.
"""

import math

import numpy as np
from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.app.system import node_values, simulation
from p3at_nmpc.evaluation.metrics import path_distance
import pytest

ROUTE = np.array([[0.0, 0.0], [1.5, 0.8], [3.0, 0.0], [4.5, -0.8], [6.0, 0.0]])
OBSTACLE = (4.5, -0.45, 0.3)  # inside the bend at (4.5, -0.8): the route passes 0.05 m off
A_MAX, DT, SPEED = 0.3, 0.1, 0.5


def poses(points):
    legs = np.diff(points, axis=0)
    yaw = np.arctan2(legs[:, 1], legs[:, 0])
    return np.column_stack([points, np.append(yaw, yaw[-1])])


def system(controller, duration, obstacle=OBSTACLE):
    x, y, r = obstacle
    overrides = ['trajectory.kind=path', 'initial_pose=[0.0, 0.0, 0.49]',
                 'initial_estimate=[0.0, 0.0, 0.49]', f'obstacles.x=[{x}]',
                 f'obstacles.y=[{y}]', f'obstacles.radius=[{r}]']
    values = node_values([default_params_file()], 'ekf', controller, overrides)
    return simulation('ekf', controller, values, duration)


def offer_at(sim, when, route, frame='odom'):
    """Return an on_step that offers ``route`` at sample time ``when``."""
    def on_step(k, sim_):
        if k == round(when / DT):
            sim_.loop.on_path(route, frame)
    return on_step


def steps(u):
    return np.abs(np.diff(u[:, 0]))


@pytest.mark.parametrize('controller', ['nmpc', 'dfl'])
def test_the_s_route_is_driven_to_its_goal_round_the_obstacle(controller):
    sim = system(controller, 30.0)
    result = sim.run(offer_at(sim, 2.0, poses(ROUTE)))
    follower = sim.loop.follower
    assert follower.state == 'goal_reached'
    final = math.hypot(*(result.x_true[-1, :2] - ROUTE[-1]))
    reached = result.t[np.flatnonzero(np.all(result.u == 0.0, axis=1) &
                                      (result.t > 5.0))[0]]
    rms = float(np.sqrt(np.mean(path_distance(result.x_true[:, :2],
                                              follower.trajectory.path(2000)[:, :2]) ** 2)))
    print(f'\n{controller}: goal after {reached:.1f} s of the route '
          f'({follower.trajectory.duration:.1f} s planned), final error {final:.3f} m, path RMS '
          f'{rms:.4f} m, min clearance {np.nanmin(result.clearance):.3f} m, largest |dv| per '
          f'step {steps(result.u).max():.3f}')
    assert final <= 0.1 + 0.02  # goal_tolerance, and what it rolls after the zero command
    assert reached <= follower.route.length / SPEED * 1.5 + 5.0
    assert sim.plant.collisions == 0 and np.nanmin(result.clearance) > 0.0
    assert rms < 0.1
    assert steps(result.u).max() <= A_MAX * DT + 0.05


@pytest.mark.parametrize('controller', ['nmpc', 'dfl'])
def test_replanning_half_way_has_no_step_and_reaches_the_new_goal(controller):
    sim = system(controller, 30.0)
    second = poses(np.array([[3.0, 0.0], [3.5, 1.0], [3.0, 2.0], [2.0, 2.5]]))
    first = offer_at(sim, 2.0, poses(ROUTE))
    replan = offer_at(sim, 9.0, second)
    result = sim.run(lambda k, s: (first(k, s), replan(k, s)))
    switch = np.flatnonzero((result.t > 8.5) & (result.t < 10.5))
    around = steps(result.u[switch]).max()
    print(f'\n{controller}: largest |dv| per step around the switch {around:.4f} m/s '
          f'(a_max dt = {A_MAX * DT:.3f})')
    assert around <= A_MAX * DT + 0.02
    assert sim.loop.follower.state == 'goal_reached'
    assert math.hypot(*(result.x_true[-1, :2] - second[-1, :2])) <= 0.12


def test_a_nan_path_is_refused_and_the_route_completed_then_an_empty_one_stops():
    sim = system('nmpc', 30.0, obstacle=(10.0, 10.0, 0.3))
    bad = poses(ROUTE)
    bad[2, 1] = np.nan
    first, nan = offer_at(sim, 2.0, poses(ROUTE)), offer_at(sim, 6.0, bad)
    result = sim.run(lambda k, s: (first(k, s), nan(k, s)))
    assert sim.loop.follower.refused == 1 and sim.loop.follower.state == 'goal_reached'
    assert math.hypot(*(result.x_true[-1, :2] - ROUTE[-1])) <= 0.12

    sim = system('nmpc', 14.0, obstacle=(10.0, 10.0, 0.3))
    first, empty = offer_at(sim, 2.0, poses(ROUTE)), offer_at(sim, 8.0, np.zeros((0, 3)))
    result = sim.run(lambda k, s: (first(k, s), empty(k, s)))
    assert sim.loop.follower.state == 'cancelled'
    after = result.t > 8.3
    assert np.all(result.u[after] == 0.0)
    assert result.x_true[-1, 0] < ROUTE[-1, 0] - 1.0  # it stopped on the way
