"""
Obstacles nobody told the controller about, in-process: the plant's laser, the nodes' loops.

The plant knows the world; the controller knows no obstacle (its own ``obstacles.*`` empty)
and finds them in ``scan`` (``obstacles.from_scan``).  Against the run in which it knows
them: the paper's circle past its obstacle, for NMPC and DFL; then a person-sized disc
crossing the robot's way at walking speed, which only perception can see coming.
"""

from p3at_nmpc.app.params import default_params_file
from p3at_nmpc.app.system import node_values, simulation
from p3at_nmpc.evaluation.metrics import compute_metrics
from p3at_nmpc.report.figures import World
import pytest

DURATION = 40.0
UNKNOWN = ['obstacles.x=[]', 'obstacles.y=[]', 'obstacles.radius=[]']
#: The plant's laser on, the controller's perception on (the defaults, said explicitly).
SCANNING = ['sensors.scan.enabled=true', 'obstacles.from_scan=true']
#: Perceived obstacles cost the NMPC at most this much path RMS over known ones [m].
RMS_ALLOWANCE = 0.05


def run(controller, overrides=(), controller_overrides=(), seed=1):
    node = f'{controller}_controller'
    values = node_values([default_params_file()], 'ekf', controller,
                         SCANNING + list(overrides) + [f'seed={seed}'] +
                         [f'{node}:{o}' for o in controller_overrides])
    sim = simulation('ekf', controller, values, DURATION)
    result = sim.run()
    return sim, result, compute_metrics(result, World.from_config(sim.shared))


@pytest.mark.parametrize('controller', ['nmpc', 'dfl'])
def test_the_paper_s_obstacle_perceived_only_is_passed_as_when_known(controller):
    _, _, known = run(controller)
    sim, _, perceived = run(controller, controller_overrides=UNKNOWN)
    values = sim.loop.status().values
    print(f'\n{controller}: path RMS known {known.path_rms_m:.4f} / perceived '
          f'{perceived.path_rms_m:.4f} m, min clearance {known.min_clearance_m:.4f} / '
          f'{perceived.min_clearance_m:.4f} m, scans {values["scans_used"]}, extraction '
          f'{values["extraction_time_ms_max"]:.2f} ms max')
    assert sim.plant.collisions == 0 and perceived.min_clearance_m > 0.0
    assert perceived.path_rms_m <= known.path_rms_m + RMS_ALLOWANCE
    assert values['scans_used'] >= 0.9 * DURATION * sim.plant_loop.laser.rate
    assert sim.loop.perception.known == ()  # it knew nothing


def test_a_person_crossing_at_walking_speed_is_avoided_where_it_will_be(tmp_path):
    # A straight 10 m route at 0.5 m/s from the origin; a 0.25 m disc walks down the line
    # x = 4 at 1.0 m/s, crossing the route when the robot gets there (after about 8.5 s).
    route = tmp_path / 'route.yaml'
    route.write_text('poses: [[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]\n')
    crossing = ['obstacles.x=[4.0]', 'obstacles.y=[8.5]', 'obstacles.radius=[0.25]',
                'obstacles.velocity.x=[0.0]', 'obstacles.velocity.y=[-1.0]',
                'initial_pose=[0.0, 0.0, 0.0]', 'initial_estimate=[0.0, 0.0, 0.0]',
                'trajectory.kind=path', f'path.file="{route}"']
    sim, _, metrics = run('nmpc', crossing)
    blind, _, _ = run('nmpc', crossing, ['obstacles.from_scan=false'])
    print(f'\nnmpc: least clearance to the walking disc {sim.plant.min_clearance:.3f} m '
          f'(blind: {blind.plant.min_clearance:.3f} m, {blind.plant.collisions} collisions), '
          f'collisions {sim.plant.collisions}, path RMS {metrics.path_rms_m:.4f} m, goal '
          f'{sim.loop.follower.state}')
    assert sim.plant.collisions == 0 and sim.plant.min_clearance > 0.0
    assert blind.plant.collisions > 0  # it was on a collision course
    assert sim.loop.follower.state == 'goal_reached'
