"""
Recorded runs for the report tests: a synthetic run and the bag its nodes would record.

The bags are written with ``rosbags``' own writer and serializer (not ours), from a synthetic
run whose every value is known, as the nodes would publish it (docs/design.md, section 4).
"""

from __future__ import annotations

import math

import numpy as np
from p3at_nmpc.evaluation.metrics import World
from p3at_nmpc.loop.simulation import SimResult
from p3at_nmpc.obstacles import clearance, Obstacle
from p3at_nmpc.trajectory import Circle
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
T0 = 1_700_000_000 * 10**9
DT = 0.1
MS = 1_000_000
WORLD = World((Obstacle(-2.6, 0.0, 0.3, 0.2),), ((4.0, 4.0), (-4.0, 4.0), (0.0, -4.0)))
PNG = b'\x89PNG\r\n\x1a\n'


CIRCLE = Circle((0.0, 0.0), 2.0, 0.5)


def synthetic_run(n: int = 200, seed: int = 3) -> SimResult:
    """Return a run on a 2 m circle with noisy truth, estimate, commands and timings."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    ref = CIRCLE(t)
    reference = np.column_stack([ref.pose(), ref.controls()])
    x_true = reference[:, :3] + rng.normal(0.0, [0.05, 0.05, 0.02], (n, 3))
    x_true[:, 2] = np.angle(np.exp(1j * x_true[:, 2]))
    x_hat = x_true + rng.normal(0.0, [0.003, 0.003, 0.0005], (n, 3))
    x_hat[:, 2] = np.angle(np.exp(1j * x_hat[:, 2]))
    a = rng.normal(0.0, 0.01, (n, 3, 3))
    P = a @ np.swapaxes(a, 1, 2) + 1e-6 * np.eye(3)
    return SimResult(
        t=t, x_true=x_true, x_hat=x_hat, P=P, u=reference[:, 3:] + rng.normal(0, 0.01, (n, 2)),
        reference=reference, solve_time=rng.uniform(2e-4, 3e-3, n),
        update_time=rng.uniform(1e-5, 1e-4, n),
        clearance=clearance(x_true[:, :2], WORLD.obstacles),
        status=[rng.choice(['ok', 'fallback']) for _ in range(n)],
        max_slack=rng.uniform(0.0, 0.01, n), fallback_steps=rng.integers(0, 3, n), collisions=0,
        step_t=t.copy(), step_time=rng.uniform(2e-4, 3e-3, n))


def stamp(ns: int):
    """Return a builtin_interfaces/Time of ``ns`` nanoseconds."""
    return T['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def header(ns: int, frame: str = 'odom'):
    """Return a std_msgs/Header."""
    return T['std_msgs/msg/Header'](stamp=stamp(ns), frame_id=frame)


def vector(x: float = 0.0, y: float = 0.0, z: float = 0.0):
    """Return a geometry_msgs/Vector3."""
    return T['geometry_msgs/msg/Vector3'](x=x, y=y, z=z)


def pose(x: float, y: float, yaw: float):
    """Return a geometry_msgs/Pose of a planar pose."""
    return T['geometry_msgs/msg/Pose'](
        position=T['geometry_msgs/msg/Point'](x=x, y=y, z=0.0),
        orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(0.5 * yaw),
                                                      w=math.cos(0.5 * yaw)))


def twist(v: float, w: float):
    """Return a geometry_msgs/Twist."""
    return T['geometry_msgs/msg/Twist'](linear=vector(v), angular=vector(z=w))


def odometry(ns: int, x: np.ndarray, cov: np.ndarray | None = None, v: float = 0.0,
             w: float = 0.0):
    """Return a nav_msgs/Odometry with the (x, y, yaw) covariance at entries 0, 1, 5."""
    full = np.zeros((6, 6))
    if cov is not None:
        full[np.ix_([0, 1, 5], [0, 1, 5])] = cov
    return T['nav_msgs/msg/Odometry'](
        header=header(ns), child_frame_id='base_link',
        pose=T['geometry_msgs/msg/PoseWithCovariance'](pose=pose(*x), covariance=full.ravel()),
        twist=T['geometry_msgs/msg/TwistWithCovariance'](twist=twist(v, w),
                                                         covariance=np.zeros(36)))


def marker(ns: str, i: int, kind: int, x: float, y: float, size: float, action: int = 0,
           points: tuple = ()):
    """Return a visualization_msgs/Marker (``points``: (x, y) pairs, as an arrow's ends)."""
    return T['visualization_msgs/msg/Marker'](
        header=header(T0), ns=ns, id=i, type=kind, action=action, pose=pose(x, y, 0.0),
        scale=vector(size, size, 0.5),
        color=T['std_msgs/msg/ColorRGBA'](r=1.0, g=0.0, b=0.0, a=1.0),
        lifetime=T['builtin_interfaces/msg/Duration'](sec=0, nanosec=0), frame_locked=False,
        points=[T['geometry_msgs/msg/Point'](x=x, y=y, z=0.5) for x, y in points],
        colors=[], texture_resource='',
        texture=T['sensor_msgs/msg/CompressedImage'](header=header(0), format='',
                                                     data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text='', mesh_resource='',
        mesh_file=T['visualization_msgs/msg/MeshFile'](filename='', data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def status(name: str, fqn: str, values: dict[str, float | str]):
    """Return a diagnostic_msgs/DiagnosticStatus with values written as plain decimals."""
    return T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=0, name=name, message='running', hardware_id=fqn,
        values=[T['diagnostic_msgs/msg/KeyValue'](key=k, value=v if isinstance(v, str)
                                                  else repr(float(v)))
                for k, v in values.items()])


def obstacle_markers(obstacles, ns: str = 'obstacles') -> list:
    """Return a DELETEALL and the cylinders of ``obstacles``, arrows for the moving ones."""
    markers = [marker('', 0, 0, 0.0, 0.0, 1.0, action=3)]
    for i, o in enumerate(obstacles):
        markers.append(marker(ns, i, 3, o.x, o.y, 2.0 * o.radius))
        if o.moving:
            markers.append(marker(f'{ns}/velocity', i, 0, 0.0, 0.0, 0.05,
                                  points=((o.x, o.y), (o.x + o.vx, o.y + o.vy))))
    return markers


def write_bag(path, run: SimResult, world: World = WORLD, namespace: str = '',
              stamped: bool = False, every: int = 1, reference_from: int = 0,
              others: bool = False, dip: tuple[int, float] | None = None,
              reference_phase: float = 0.0, later_markers: tuple = (),
              clock_rate: float = 1.0, steps: bool = True, detected: tuple = ()) -> None:
    """
    Record ``run`` as the nodes publish it.

    ``every``: diagnostics every so many steps; ``reference_from``: the controller starts at
    that sample; ``others``: add statuses of a robot2; ``dip``: (k, clearance) the plant
    reports from sample k on, as if it had come that close between two samples;
    ``reference_phase``: the controller's timer runs this many seconds after each sample (the
    reference it publishes is the synthetic run's circle at that time); ``later_markers``:
    a second marker array, sent after the last sample; ``clock_rate``: simulated seconds per
    second of the recorder's clock (the log times); ``steps``: record ``controller/compute_time``
    at every step (``run.step_t``, ``run.step_time``), else only the diagnostics' figures;
    ``detected``: ``(k, obstacles)``, what the controller avoids from sample k on, on
    ``obstacles/detected``.
    """
    prefix = f'/{namespace}' if namespace else ''
    cmd_type = 'geometry_msgs/msg/TwistStamped' if stamped else 'geometry_msgs/msg/Twist'
    types = {f'{prefix}/ground_truth/odom': 'nav_msgs/msg/Odometry',
             f'{prefix}/odometry/filtered': 'nav_msgs/msg/Odometry',
             f'{prefix}/reference/current': 'nav_msgs/msg/Odometry',
             f'{prefix}/cmd_vel': cmd_type,
             f'{prefix}/world/markers': 'visualization_msgs/msg/MarkerArray',
             f'{prefix}/obstacles/detected': 'visualization_msgs/msg/MarkerArray',
             f'{prefix}/controller/compute_time': 'std_msgs/msg/Float64',
             '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}
    records = []  # (log time, topic, message)
    markers = obstacle_markers(world.obstacles)
    markers += [marker('landmarks', i, 1, x, y, 0.2) for i, (x, y) in enumerate(world.landmarks)]
    records.append((T0, f'{prefix}/world/markers',
                    T['visualization_msgs/msg/MarkerArray'](markers=markers)))
    for t, seconds in zip(run.step_t if steps else (), run.step_time):
        # no header: its log time, 1 ms after the step as the ground truth's is after its
        # stamp, maps onto the step's time
        records.append((T0 + int(round(t * 1e9)) + 1 * MS, f'{prefix}/controller/compute_time',
                        T['std_msgs/msg/Float64'](data=seconds)))
    lowest = math.inf
    since = 0
    for k, t in enumerate(run.t):
        ns = T0 + int(round(t * 1e9))
        if run.mode and (k == 0 or run.mode[k] != run.mode[k - 1]):
            since = ns + 3 * MS  # the controller's tick of the sample
        records.append((ns + 1 * MS, f'{prefix}/ground_truth/odom', odometry(ns, run.x_true[k])))
        records.append((ns + 2 * MS, f'{prefix}/odometry/filtered',
                        odometry(ns, run.x_hat[k], run.P[k])))
        if k >= reference_from:
            # reference/current is stamped with the time it refers to (the reference is
            # interpolated at the ground-truth stamps).
            shifted = int(round(reference_phase * 1e9))
            ref = run.reference[k] if not shifted else np.concatenate(
                [CIRCLE(t + reference_phase).pose(), CIRCLE(t + reference_phase).controls()])
            records.append((ns + shifted + 4 * MS, f'{prefix}/reference/current',
                            odometry(ns + shifted, ref[:3], None, *ref[3:])))
            cmd = twist(*run.u[k])
            if stamped:
                cmd = T['geometry_msgs/msg/TwistStamped'](header=header(ns + 3 * MS), twist=cmd)
            records.append((ns + 4 * MS, f'{prefix}/cmd_vel', cmd))
        lowest = min(lowest, run.clearance[k], dip[1] if dip and k >= dip[0] else math.inf)
        if k % every:
            continue
        fqn = f'{prefix}/' if namespace else '/'
        modes = {'mode': run.mode[k], 'mode_since_s': since * 1e-9} if run.mode else {}
        statuses = [
            status('nmpc_controller', fqn + 'nmpc_controller', {
                'solve_time_ms': 1e3 * run.solve_time[k], 'max_slack': run.max_slack[k],
                'fallback_steps': str(run.fallback_steps[k]), 'status': run.status[k],
                'deadline_misses': '0', **modes}),
            status('ekf_estimator', fqn + 'ekf_estimator',
                   {'update_time_ms': 1e3 * run.update_time[k]}),
            status('p3at_plant', fqn + 'p3at_plant', {
                'collisions': str(run.collisions),
                'min_clearance_m': lowest})]
        if others:
            statuses.append(status('nmpc_controller', '/robot2/nmpc_controller',
                                   {'solve_time_ms': 99.0, 'status': 'other'}))
        records.append((ns + 6 * MS, '/diagnostics', T['diagnostic_msgs/msg/DiagnosticArray'](
            header=header(ns + 5 * MS, ''), status=statuses)))
    for k, obstacles in detected:
        records.append((T0 + int(round(run.t[k] * 1e9)) + 7 * MS, f'{prefix}/obstacles/detected',
                        T['visualization_msgs/msg/MarkerArray'](
                            markers=obstacle_markers(obstacles, 'obstacles/detected'))))
    if later_markers:
        records.append((T0 + int(round(run.t[-1] * 1e9)) + 9 * MS, f'{prefix}/world/markers',
                        T['visualization_msgs/msg/MarkerArray'](markers=list(later_markers))))
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=STORE)
                       for topic, msgtype in types.items()}
        for log, topic, msg in sorted(records, key=lambda r: r[0]):
            writer.write(connections[topic], T0 + int(round((log - T0) / clock_rate)),
                         STORE.serialize_cdr(msg, types[topic]))


def assert_same_run(rebuilt: SimResult, run: SimResult) -> None:
    """Assert that every per-sample value of two runs agrees (to rounding)."""
    for name in ('t', 'x_true', 'x_hat', 'P', 'u', 'reference', 'solve_time', 'update_time',
                 'clearance', 'max_slack', 'step_t', 'step_time'):
        np.testing.assert_allclose(getattr(rebuilt, name), getattr(run, name), rtol=1e-12,
                                   atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(rebuilt.fallback_steps, run.fallback_steps)
    assert rebuilt.status == run.status
    assert rebuilt.mode == (run.mode or [''] * len(run.t))
    assert rebuilt.collisions == run.collisions
