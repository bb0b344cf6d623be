"""
Runs rebuilt from bags: every per-sample value of a known run comes back from its recording.

The bags are written with ``rosbags``' own writer (:mod:`support.run_bags`) as the nodes
publish, so that neither our writer nor our reader's author decides what a bag holds.
"""

import numpy as np
from p3at_nmpc.bag.reader import BagReadError
from p3at_nmpc.evaluation.metrics import compute_metrics, World
from p3at_nmpc.obstacles import clearance, Obstacle
from p3at_nmpc.report.bag_run import read_run, TOPICS
import pytest
from support.run_bags import (assert_same_run, marker, obstacle_markers, synthetic_run, WORLD,
                              write_bag)


def test_bag_rebuilds_the_run_exactly(tmp_path):
    run = synthetic_run()
    write_bag(tmp_path / 'bag', run)
    recorded = read_run(tmp_path / 'bag', epsilon=0.2)  # the markers carry no epsilon
    assert_same_run(recorded.run, run)
    assert (recorded.world.obstacles, recorded.world.landmarks) == (WORLD.obstacles,
                                                                    WORLD.landmarks)
    assert recorded.world.perceived == ()
    assert recorded.reported['p3at_plant']['collisions'] == '0'
    assert recorded.counts['/ground_truth/odom'] == len(run.t)
    assert set(recorded.counts) == {'/' + name.lstrip('/') for name in TOPICS.values()}


def test_namespaced_stamped_bag_with_sparse_diagnostics(tmp_path):
    run = synthetic_run()
    write_bag(tmp_path / 'bag', run, namespace='robot1', stamped=True, every=5, others=True,
              steps=False)  # recorded before controller/compute_time
    recorded = read_run(tmp_path / 'bag', namespace='/robot1')
    rebuilt = recorded.run
    for name in ('x_true', 'x_hat', 'P', 'u', 'reference', 'clearance'):
        np.testing.assert_allclose(getattr(rebuilt, name), getattr(run, name), atol=1e-12)
    reported = np.zeros(len(run.t), dtype=bool)
    reported[::5] = True
    np.testing.assert_allclose(rebuilt.solve_time[reported], run.solve_time[reported],
                               rtol=1e-12)
    assert np.isnan(rebuilt.solve_time[~reported]).all()
    assert rebuilt.status[1] == '' and 'other' not in rebuilt.status
    metrics = compute_metrics(rebuilt, recorded.world)
    assert rebuilt.step_time.size == 0 and metrics.compute_samples == len(run.t) // 5
    with pytest.raises(BagReadError, match='robot3/ground_truth/odom'):
        read_run(tmp_path / 'bag', namespace='robot3')


def test_a_switching_controller_s_modes_are_placed_where_they_switched(tmp_path):
    run = synthetic_run()
    run.mode = ['dfl'] * 37 + ['nmpc'] * 51 + ['dfl'] * (len(run.t) - 88)
    write_bag(tmp_path / 'bag', run, every=10)  # its status once a second
    rebuilt = read_run(tmp_path / 'bag').run
    assert rebuilt.mode == run.mode  # mode_since_s places each switch, not the next status


def test_run_starts_with_the_reference_and_takes_the_plant_clearance(tmp_path):
    run = synthetic_run()
    write_bag(tmp_path / 'bag', run, reference_from=7, dip=(100, -0.01))
    rebuilt = read_run(tmp_path / 'bag').run
    np.testing.assert_allclose(rebuilt.t, run.t[7:] - run.t[7], atol=1e-12)
    np.testing.assert_allclose(rebuilt.x_true, run.x_true[7:], atol=1e-12)
    assert rebuilt.clearance.min() == -0.01  # the plant saw more than the samples show
    assert np.flatnonzero(rebuilt.clearance != run.clearance[7:]).tolist() == [100 - 7]


def test_reference_out_of_phase_with_the_samples_is_interpolated(tmp_path):
    run = synthetic_run()
    run.x_true = run.reference[:, :3].copy()  # the robot exactly on its reference
    write_bag(tmp_path / 'bag', run, reference_phase=0.05)
    rebuilt = read_run(tmp_path / 'bag', epsilon=0.2).run
    # Holding the latest reference would pair each pose with one 0.05 s ahead: 2.5 cm.
    assert rebuilt.tracking_error().max() < 1e-3


def test_unstamped_commands_follow_a_simulated_clock_faster_than_the_recorder(tmp_path):
    run = synthetic_run(n=60)
    write_bag(tmp_path / 'bag', run, clock_rate=4.0)  # four simulated seconds per second
    rebuilt = read_run(tmp_path / 'bag').run
    # A Twist has no stamp: its log time, mapped onto the ground truth's stamps, puts each
    # command into its own sample; read as it is, it would land a quarter of the way along.
    np.testing.assert_allclose(rebuilt.u, run.u, atol=1e-12)
    np.testing.assert_allclose(rebuilt.t, run.t, atol=1e-12)


def test_the_world_is_what_the_markers_leave_at_the_end(tmp_path):
    run = synthetic_run(n=30)
    later = (marker('obstacles', 0, 3, 0.0, 0.0, 0.0, action=2),  # delete obstacle 0
             marker('obstacles', 5, 3, 1.0, -1.0, 0.8),
             marker('obstacles', 6, 1, 9.0, 9.0, 0.8),  # a cube: not an obstacle
             marker('landmarks', 7, 1, 2.0, 3.0, 0.2))
    write_bag(tmp_path / 'bag', run, later_markers=later)
    world = read_run(tmp_path / 'bag', epsilon=0.3).world
    assert world.obstacles == (Obstacle(1.0, -1.0, 0.4, 0.3),)
    assert world.landmarks == WORLD.landmarks + ((2.0, 3.0),)


def test_a_moving_obstacle_is_where_it_was_at_every_sample_not_where_it_ended(tmp_path):
    # A disc walks at 0.3 m/s across the circle; the bag's last markers show it at the end.
    mover = Obstacle(0.0, -3.0, 0.3, 0.2, vx=0.0, vy=0.3)
    run = synthetic_run()
    run.clearance = clearance(run.x_true[:, :2], (mover,), run.t)
    end = run.t[-1] + 0.008  # the last markers' time on the stamp clock (logged 9 ms after)
    write_bag(tmp_path / 'bag', run, World((mover,), WORLD.landmarks),
              later_markers=obstacle_markers((mover.moved(end),)))
    recorded = read_run(tmp_path / 'bag', epsilon=0.2)
    (seen,) = recorded.world.obstacles
    assert (seen.vx, seen.vy) == pytest.approx((0.0, 0.3)) and recorded.world.at > 19.0
    assert recorded.world.obstacles_at(0.0)[0].y == pytest.approx(-3.0, abs=1e-3)
    np.testing.assert_allclose(recorded.run.clearance, run.clearance, atol=1e-3)
    metrics = compute_metrics(recorded.run, recorded.world)
    assert metrics.min_clearance_m == pytest.approx(run.clearance.min(), abs=1e-3)


def test_what_the_controller_avoided_is_read_as_it_changed(tmp_path):
    run = synthetic_run(n=50)
    first = (Obstacle(-2.5, 0.1, 0.28, 0.2),)
    second = first + (Obstacle(1.0, 2.5, 0.2, 0.2, vx=-0.5),)
    write_bag(tmp_path / 'bag', run, detected=((10, first), (30, second)))
    perceived = read_run(tmp_path / 'bag', epsilon=0.2).world.perceived
    assert [round(t, 1) for t, _ in perceived] == [1.0, 3.0]
    assert perceived[0][1] == first and perceived[1][1] == second


def test_the_plant_s_collision_count_wins_over_the_samples(tmp_path):
    run = synthetic_run(n=40)
    run.collisions = 3  # the plant counted entries between samples
    write_bag(tmp_path / 'bag', run)
    assert read_run(tmp_path / 'bag').run.collisions == 3


def test_a_bag_without_ground_truth_is_a_bag_read_error(tmp_path):
    with pytest.raises(BagReadError, match='cannot read bag'):
        read_run(tmp_path / 'missing')
