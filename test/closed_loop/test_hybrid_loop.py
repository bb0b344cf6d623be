"""
The hybrid in the nodes' loops, in-process: against the DFL and the NMPC on the same seeds.

On the paper's scenario and on a route past two obstacles (:mod:`support.two_obstacles`), with
the EKF, each controller run by :func:`p3at_nmpc.app.system.simulation` from the shipped
parameters: the hybrid must not collide, must track in free space within ``FREE_SPACE`` of the
DFL, pass the obstacles within ``CLEARANCE`` of the NMPC's least clearance and run the NMPC
on at most ``NMPC_SHARE`` of the time (what its compute saving rests on; the times are
compared over DDS and by ``p3at bench``).  Over a long run every switch's command step
stays within ``limits.a_max dt`` and ``hybrid.w_accel_max dt``; a robot hovering at the
switching distance of an obstacle does not chatter.  ``pytest -s`` prints the figures.
"""

import numpy as np
from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.app.system import node_values, simulation
from p3at_nmpc.control.hybrid import HybridConfig
from p3at_nmpc.evaluation.metrics import compute_metrics, World
from p3at_nmpc.evaluation.scenarios import flat, SCENARIOS
import pytest
from support import two_obstacles
import yaml

#: Free-space tracking RMS at most this times the DFL's (the issue's 10 %).
FREE_SPACE = 1.10
#: The least clearance within this of the NMPC's [m]: both pass on (19)'s inflated circle.
CLEARANCE = 0.02
#: The share of the time the hybrid runs the NMPC at most (the rest is the DFL, a quarter to
#: a half of an RTI step): what its compute saving rests on, counted, not timed -- two means of
#: in-process runs timed one after the other on shared cores are too noisy to compare here
#: (0.35-0.71 of the NMPC's on the paper's circle across runs).  Measured: 16 % on the paper's
#: circle; a third on the route, whose two obstacles in 27 s keep the NMPC on.  The times
#: themselves are compared over DDS (test/ros/test_hybrid_node.py) and by ``p3at bench``.
NMPC_SHARE = {'paper': 0.25, 'route': 0.45}


def _overrides(scenario, extra=(), directory=None):
    if scenario == 'route':
        values = two_obstacles.parameters(directory)
    else:
        values = flat(SCENARIOS[scenario])
    return [f'{k}={yaml.safe_dump(v, default_flow_style=True).strip()}'
            for k, v in values.items()] + list(extra)


def _run(controller, scenario='paper', duration=60.0, extra=(), directory=None):
    """Run ``controller`` with the EKF; return the run, its metrics and the simulation."""
    values = node_values([default_params_file()], 'ekf', controller,
                         _overrides(scenario, extra, directory))
    if scenario == 'route':
        duration = two_obstacles.DURATION
    sim = simulation('ekf', controller, values, duration)
    run = sim.run()
    transient = two_obstacles.TRANSIENT if scenario == 'route' else 10.0
    return run, compute_metrics(run, World.from_config(sim.shared), transient=transient), sim


@pytest.mark.parametrize('scenario', ['paper', 'route'])
@pytest.mark.parametrize('seed', [1, 2, 3])
def test_the_hybrid_tracks_like_the_dfl_passes_like_the_nmpc_and_computes_less(
        tmp_path, scenario, seed):
    figures = {c: _run(c, scenario, extra=[f'seed={seed}'], directory=tmp_path)
               for c in ('dfl', 'nmpc', 'hybrid')}
    (dfl, nmpc, hybrid) = (figures[c][1] for c in ('dfl', 'nmpc', 'hybrid'))
    run, _, sim = figures['hybrid']
    values = sim.loop.status().values
    print(f'\n{scenario}, seed {seed}: | controller | path RMS | free-space RMS | min clearance | '
          'compute mean ms |')
    for c, (_, m, _) in figures.items():
        print(f'| {c} | {m.path_rms_m:.4f} | {m.free_space_rms_m:.4f} | '
              f'{m.min_clearance_m:.3f} | {m.compute_mean_ms:.3f} |')
    print(f'hybrid: {values["mode_switches"]} switches, {values["time_dfl_s"]} s DFL, '
          f'{values["time_nmpc_s"]} s NMPC')
    assert hybrid.collisions == 0 and hybrid.min_clearance_m > 0.0
    assert hybrid.free_space_rms_m <= FREE_SPACE * dfl.free_space_rms_m
    assert abs(hybrid.min_clearance_m - nmpc.min_clearance_m) <= CLEARANCE
    share = values['time_nmpc_s'] / (values['time_dfl_s'] + values['time_nmpc_s'])
    assert share <= NMPC_SHARE[scenario], share
    assert set(run.mode) == {'dfl', 'nmpc'} and values['mode_switches'] >= 2
    assert values['time_dfl_s'] > values['time_nmpc_s']


def _steps_at_switches(run):
    """Return the command's steps at the samples where the mode changes, and their times."""
    modes = np.array(run.mode)
    k = np.flatnonzero(modes[1:] != modes[:-1]) + 1
    return np.abs(run.u[k] - run.u[k - 1]), run.t[k]


def test_every_switch_of_a_long_run_keeps_the_command_within_its_rate_bounds():
    run, metrics, sim = _run('hybrid', duration=300.0)
    steps, times = _steps_at_switches(run)
    shared, config = sim.shared, sim.controller.config
    bound = np.array([shared.a_max * shared.dt, config.w_accel_max * shared.dt])
    print(f'\n{len(times)} switches in 300 s; largest step at a switch: dv {steps[:, 0].max():.4f}'
          f' m/s (bound {bound[0]:g}), dw {steps[:, 1].max():.4f} rad/s (bound {bound[1]:g}); '
          f'the limit acted on {sim.controller.limit.limited_steps} samples; safety '
          f'interventions {sim.loop.safety_interventions}')
    assert len(times) >= 20  # two per pass of the obstacle, about 12 passes
    assert np.all(steps <= bound + 1e-9), (times[np.any(steps > bound + 1e-9, axis=1)])
    assert metrics.collisions == 0


def _circling(extra=()):
    """
    Run a 0.2 m circle at 0.3 m/s (4.2 s a lap) engage_distance from an obstacle, 5 s ahead.

    The lookahead then sees the whole circle at every sample: the gap stays at the switching
    distance up to the robot's tracking error (millimetres to centimetres, with the noise).
    """
    engage = HybridConfig().engage_distance
    radius, r_o = 0.2, 0.3
    x_o = radius + engage + r_o * 1.1
    return _run('hybrid', duration=60.0, extra=[
        f'trajectory.radius={radius}', 'trajectory.speed=0.3', f'obstacles.x=[{x_o}]',
        'obstacles.y=[0.0]', f'obstacles.radius=[{r_o}]', 'initial_pose=[0.2, 0.0, 1.5708]',
        'initial_estimate=[0.2, 0.0, 1.5708]', 'hybrid.lookahead=5.0', *extra])


#: A robot hovering at the switching distance switches at most this often a minute.
HOVER_SWITCHES = 2


def test_a_robot_hovering_at_the_switching_distance_does_not_chatter():
    run, metrics, sim = _circling()
    count = sim.loop.modes.count
    bare, _, bare_sim = _circling(['hybrid.release_distance=0.2', 'hybrid.min_dwell=0.0'])
    print(f'\nhovering at the switching distance: {count} switches a minute (bound '
          f'{HOVER_SWITCHES}); without the hysteresis {bare_sim.loop.modes.count}')
    assert metrics.collisions == 0
    assert count <= HOVER_SWITCHES
    assert bare_sim.loop.modes.count > 5 * max(count, 1)
