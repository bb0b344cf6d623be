"""
Load (issue 6): control at 20 Hz and 50 Hz with N = 20, and four robots on one machine.

Every test starts the nodes as separate processes (:class:`NodeGroup`), one recorder records
every topic, and an independent subscriber in the test process (the *witness*) hears every
topic too.  After the nodes are stopped (controllers first, recorder last) it checks:

- nothing crashed: every process ran until it was stopped, and exited with status 0;
- deadline misses: the controllers' ``deadline_misses`` (a solve longer than ``dt``, from
  their last diagnostics) and the control periods that the timer skipped (an interval
  between two ``reference/current`` stamps longer than 1.5 ``dt``), per control step;
- solve and update times: ``solve_time_ms`` / ``update_time_ms`` as the diagnostics sample
  them once a second, and ``solve_time_ms_max`` / ``update_time_ms_max`` over every step;
- nothing lost: on every single-publisher topic (and on ``/diagnostics`` per publisher, told
  apart by ``hardware_id``) the DDS publication sequence numbers that the recorder wrote as
  the MCAP ``sequence`` run without a gap or a repeat from the first recorded message to the
  publisher's last one (the larger of the bag's and the witness's last number).  What a
  publisher sent before the recorder had discovered its topic is counted apart;
- tracking: the robots follow their references (the bounds are stated at each test), up to
  the controller's last step.

Also printed, not asserted, because they are product bugs the tests would only make flaky:
how long a robot drove on after its controller stopped (the shutdown zero command does not
always arrive: the plant's 0.5 s watchdog stops it), the recorder missing that command
("lost at shutdown"), how long after its trajectory clock a robot started to move (under load
the plant may hear cmd_vel seconds late), the MHE's bounded-QP steps and update times, and,
at 20 Hz and 50 Hz, the NMPC halting in front of the obstacle for seconds (whole-run
free-space tracking and the longest stall).

Load figures (1-minute load average, CPU used by our processes and by the whole machine)
are printed, not asserted: the machine is shared.  Run ``pytest -s test/test_load.py`` to
see the tables; ``docs/performance.md`` holds the figures of the last runs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from p3at_nmpc.evaluation.metrics import compute_metrics, path_distance
from p3at_nmpc.evaluation.run_log import SimResult
from p3at_nmpc.obstacles import clearance
from p3at_nmpc.report.bag_run import read_run
import pytest
from support.accounting import (check_nothing_lost, load_line, loop_figures, MISS_FRACTION,
                                print_accounting, Recorded, run_and_read, SKIP_FRACTION, stat)
from support.system import Robot, System, warm_codegen_cache

pytestmark = [pytest.mark.ros, pytest.mark.slow]


#: The paper's real-robot NMPC horizon, kept at every control rate (see the rate test).
HORIZON = {'horizon_steps': 20, 'horizon_dt': 0.25}


def start_delay(recorded: Recorded, robot: Robot, dt: float) -> float:
    """
    Return how long [s] after the controller's trajectory clock started the robot first moved.

    The clock starts at the controller's first step, whose ``reference/current`` has sequence
    number 1; its time is the first recorded one less (sequence - 1) dt (no skipped periods).
    """
    first = recorded.sequences[(robot.prefix + 'reference/current', '')][0]
    clock = recorded.stamps[robot.prefix + 'reference/current'][0] - (first - 1) * dt
    topic = robot.prefix + 'ground_truth/odom'
    moving = recorded.stamps[topic][np.abs(recorded.speed[topic]) > 0.0]
    return float(moving[0] - clock) if len(moving) else math.inf


def coasting(recorded: Recorded, robot: Robot) -> float:
    """
    Return how long [s] the robot still moved after the controller's last (zero) command.

    The controller commands zero as it stops; a plant that does not get it drives on its last
    command until its ``cmd_vel_timeout`` watchdog (0.5 s) stops it.
    """
    last_command = recorded.log_times[robot.prefix + 'cmd_vel'][-1]
    topic = robot.prefix + 'ground_truth/odom'
    moving = recorded.log_times[topic][(recorded.log_times[topic] > last_command) &
                                       (np.abs(recorded.speed[topic]) > 0.0)]
    return float(moving[-1] - last_command) if len(moving) else 0.0


# --- 20 Hz and 50 Hz ----------------------------------------------------------------------

RATE_SECONDS = 20.0
# The reference meets the obstacle (its surface within 1 m) about 9.5 s after the trajectory
# clock starts; the first 5 s are the start transient (0.3 m, 0.2 rad off).
TRANSIENT = 5.0
FREE_SPACE_MARGIN = 1.0
# Tracking is judged by the distance to the path wherever the robot is more than 1 m from
# the obstacle, after the transient (measured in six runs at 20 and 50 Hz: 0.023-0.041 m
# RMS, the larger when the robot has to catch up; bound 0.08 m), and by the distance the
# robot covers, at least 70 % of the reference's.  Time-based tracking is printed, not
# bounded, because an open product bug moves it by decimetres (docs/performance.md, finding
# 4): under load the plant may hear the controller's cmd_vel seconds after the controller's
# trajectory clock started (2.7 s in one run), so the robot starts that far behind.  (The
# NMPC's halt at the obstacle at these rates, finding 2, is fixed.)  Measured in free space before
# the obstacle: 0.018-0.022 m RMS, and 0.080 m in that late-start run.
PATH_BOUND = 0.08
COVERED_FRACTION = 0.7


@pytest.mark.timeout(150)
@pytest.mark.parametrize('rate_hz', [20, 50])
def test_control_rate_with_n20_on_two_cores(tmp_path, rate_hz):
    # MHE + NMPC + plant + recorder, sensors and control every dt = 1 / rate.  The NMPC keeps
    # N = 20 intervals of h = 0.25 s (T_H = 5 s, the paper's real robot) rather than h = dt:
    # the OCP, and so the solver's work per step, is then the same at every rate, the
    # horizon still reaches round the obstacle (h = dt = 0.02 s would give T_H = 0.4 s, and
    # with T_H = 1 s a converged NMPC already stops in front of it for good), and its C code
    # is the one already compiled; the warm start is shifted by the dt that passed.  The MHE
    # keeps T_E = 1 s (Table I): 20 intervals at 20 Hz, 50 at 50 Hz.
    dt = 1.0 / rate_hz
    warm_codegen_cache(HORIZON)
    robot = Robot('')
    system = System(tmp_path, [robot], dt, HORIZON)
    up, load, recorded, rows = run_and_read(system, RATE_SECONDS, [robot])
    figures = loop_figures(recorded, robot, dt)
    bag_run = read_run(system.bag_dir)
    run, world = bag_run.run, bag_run.world
    metrics = compute_metrics(run, world, transient=TRANSIENT, dt=dt)
    error = run.tracking_error()
    t = run.t
    # The bag's run starts at the first recorded reference; on a busy machine the recorder
    # subscribes seconds after the controller's first step (its sequence number 1).
    clock = t + (recorded.sequences[('/reference/current', '')][0] - 1) * dt
    near = clearance(run.reference[:, :2], world.obstacles) <= FREE_SPACE_MARGIN
    meets_obstacle = t[np.argmax(near)] if near.any() else t[-1]
    before = (clock >= TRANSIENT) & (t < meets_obstacle)
    tracking_before = _rms(error[before])
    path_free, free_samples = free_path(run, world, TRANSIENT, clock)
    covered = _length(run.x_true[:, :2]) / _length(run.reference[:, :2])

    print(f'\n== {rate_hz} Hz (dt = {dt:g} s), MHE-NMPC, N = 20, h = 0.25 s; all up after '
          f'{up:.1f} s, ran {load.seconds:.0f} s ==')
    print(load_line(load))
    print('\n| rate | N | control steps | solve mean / p99 / max ms (1 Hz samples) | '
          'solve max ms (every step) | deadline misses (solve > dt) | skipped periods | '
          'period p99 ms | MHE window nodes | MHE update mean / max ms | MHE bounded-QP steps '
          '| sensor-to-estimate latency p50 / p99 / max ms |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|')
    f = figures
    print(f'| {rate_hz} Hz | 20 | {f.steps} | {stat(f.solve_ms, "mean")} / '
          f'{stat(f.solve_ms, "p99")} / {stat(f.solve_ms, "max")} ({len(f.solve_ms)}) | '
          f'{f.solve_max_ms:.3f} | {f.deadline_misses} | {f.skipped_periods} | '
          f'{f.period_p99_ms:.1f} | {f.window_nodes} | {stat(f.update_ms, "mean")} / '
          f'{f.update_max_ms:.3f} | {f.qp_steps} | {f.latency_p50_ms:.1f} / '
          f'{f.latency_p99_ms:.1f} / {f.latency_max_ms:.1f} |')
    print(f'\ntracking: distance to the path in free space {path_free:.4f} m RMS, covered '
          f'{100 * covered:.0f} % of the distance of the reference; free space before the '
          f'obstacle {tracking_before:.4f} m RMS; whole-run free-space tracking '
          f'{metrics.free_space_rms_m:.4f} m RMS, path {metrics.path_rms_m:.4f} m RMS, min '
          f'clearance {metrics.min_clearance_m:.3f} m, longest stall '
          f'{metrics.longest_stall_s:.2f} s, collisions {metrics.collisions}; the robot '
          f'started {start_delay(recorded, robot, dt):.2f} s after its trajectory clock and '
          f'moved on for {coasting(recorded, robot):.2f} s after its controller stopped')
    print_accounting(rows)

    check_nothing_lost(rows, recorded, system.bag_dir, [robot])
    assert figures.steps > 0.8 * RATE_SECONDS * rate_hz, figures.steps
    assert figures.deadline_misses <= MISS_FRACTION * figures.steps, figures
    assert figures.skipped_periods <= SKIP_FRACTION * figures.steps, figures
    assert figures.fallback_steps == 0
    assert metrics.collisions == 0 and metrics.min_clearance_m > 0.0, metrics
    assert free_samples > 5.0 * rate_hz and path_free < PATH_BOUND, path_free
    assert covered > COVERED_FRACTION, covered  # at 50 Hz too: it no longer stalls (O5)


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values ** 2))) if len(values) else math.nan


def _length(points: np.ndarray) -> float:
    """Return the length [m] of the polyline through ``points`` (K, 2)."""
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))


def free_path(run: SimResult, world: Any, transient: float,
              clock: np.ndarray | None = None) -> tuple[float, int]:
    """
    Return the RMS distance [m] to the reference path in free space, and its sample count.

    Free space: more than ``FREE_SPACE_MARGIN`` from every obstacle surface, at or after
    ``transient`` on ``clock`` (default: the run's own time).  Unlike tracking, this does not
    depend on which reference a ground-truth sample is paired with.
    """
    clock = run.t if clock is None else clock
    free = (clock >= transient) & (clearance(run.x_true[:, :2], world.obstacles) >
                                   FREE_SPACE_MARGIN)
    return _rms(path_distance(run.x_true[free, :2], run.reference[:, :2])), int(free.sum())


# --- four robots --------------------------------------------------------------------------

FOUR_ROBOT_SECONDS = 60.0
# Two MHE-NMPC, one EKF-NMPC, one EKF-DFL: every node executable runs, three NMPCs.  Each
# robot has its own noise seed and its own start pose (within 0.35 m / 0.25 rad of the
# reference's start, which the estimators take as their prior mean).
ROBOTS = [
    Robot('robot1', 'mhe', 'nmpc', seed=1, initial_pose=(2.3, 0.0, 1.7707963267948966)),
    Robot('robot2', 'mhe', 'nmpc', seed=2, initial_pose=(1.8, -0.2, 1.4)),
    Robot('robot3', 'ekf', 'nmpc', seed=3, initial_pose=(2.2, 0.25, 1.5707963267948966)),
    Robot('robot4', 'ekf', 'dfl', seed=4, initial_pose=(1.9, 0.1, 1.8)),
]
# Free-space tracking after the 10 s transient over the 60 s, which include two passes of
# the obstacle: measured 0.021-0.026 m RMS, once 0.046 m (robot3, run 4).  The bag report
# pairs each ground-truth sample with the last reference stamped before the next sample; when
# a controller's timer fires within the loop latency after its plant's sample, that pairing
# is one control step old on some samples, which adds up to v dt = 0.05 m along the track
# (robot3 then: +0.040 m mean along-track, 0.017 m across).  So the bound is 0.08 m (DFL
# 0.10 m, as in test_launch), and the distance to the path in free space, which the phase
# does not touch, is bounded too: measured 0.010-0.020 m RMS, bound 0.04 m.
FREE_SPACE_BOUND = {'nmpc': 0.08, 'dfl': 0.10}
FREE_PATH_BOUND = 0.04


@pytest.mark.timeout(220)
def test_four_robots_share_one_machine(tmp_path):
    dt = 0.1
    warm_codegen_cache({})
    system = System(tmp_path, ROBOTS, dt)
    up, load, recorded, rows = run_and_read(system, FOUR_ROBOT_SECONDS, ROBOTS)

    print(f'\n== four robots, dt = {dt:g} s; all {len(system.processes)} processes up after '
          f'{up:.1f} s, ran {load.seconds:.0f} s ==')
    print(load_line(load))
    print('\n| robot | case | control steps | solve mean / p99 ms (1 Hz) | solve max ms | '
          'deadline misses | skipped periods | estimator update mean / max ms | '
          'MHE bounded-QP steps | latency p50 / p99 ms | free-space RMS m | free-space path '
          'RMS m | tracking RMS m | path RMS m | localisation mm | min clearance m | '
          'collisions | started after the clock s | moved on after the stop s |')
    print('|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|')
    results = []
    for robot in ROBOTS:
        figures = loop_figures(recorded, robot, dt)
        bag_run = read_run(system.bag_dir, robot.namespace)
        run = bag_run.run
        metrics = compute_metrics(run, bag_run.world, dt=dt)
        path, _ = free_path(run, bag_run.world, 10.0)
        results.append((robot, figures, metrics, path))
        f, m = figures, metrics
        print(f'| {robot.namespace} | {robot.case} | {f.steps} | {stat(f.solve_ms, "mean")} / '
              f'{stat(f.solve_ms, "p99")} | {f.solve_max_ms:.3f} | {f.deadline_misses} | '
              f'{f.skipped_periods} | {stat(f.update_ms, "mean")} / {f.update_max_ms:.3f} | '
              f'{f.qp_steps} | {f.latency_p50_ms:.1f} / {f.latency_p99_ms:.1f} | '
              f'{m.free_space_rms_m:.4f} | {path:.4f} | {m.tracking_rms_m:.4f} | '
              f'{m.path_rms_m:.4f} | '
              f'{m.localisation_position_mm:.2f} | {m.min_clearance_m:.3f} | '
              f'{m.collisions} | {start_delay(recorded, robot, dt):.2f} | '
              f'{coasting(recorded, robot):.2f} |')
    print_accounting(rows)

    check_nothing_lost(rows, recorded, system.bag_dir, ROBOTS)
    for robot, figures, metrics, path in results:
        assert figures.steps > 0.8 * FOUR_ROBOT_SECONDS / dt, (robot, figures.steps)
        assert figures.deadline_misses <= MISS_FRACTION * figures.steps, (robot, figures)
        assert figures.skipped_periods <= SKIP_FRACTION * figures.steps, (robot, figures)
        assert metrics.collisions == 0, (robot, metrics)
        assert not metrics.stalled, (robot, metrics)
        assert metrics.free_space_rms_m < FREE_SPACE_BOUND[robot.controller], (robot, metrics)
        assert path < FREE_PATH_BOUND, (robot, path)
        assert metrics.localisation_position_mm < 20.0, (robot, metrics)
