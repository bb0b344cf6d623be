"""
Conversions between ROS messages and the core's numpy arrays (docs/design.md, section 4).

Parsers of incoming messages raise :class:`MessageError` with a one-line reason for anything
malformed or non-finite, so that a node can count, warn (throttled) and carry on.
"""

from __future__ import annotations

import array
import math
from typing import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Quaternion, Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
from sensor_msgs.msg import Imu, LaserScan, PointCloud2, PointField

from ..interfaces import Measurement
from ..perception.laser import Scan

__all__ = [
    'MessageError', 'ODOM_FRAME', 'BASE_FRAME', 'poses_from_path', 'scan_from_msg',
    'seconds_to_stamp', 'stamp_to_seconds', 'yaw_to_quaternion', 'quaternion_to_yaw',
    'odometry_msg', 'pose_from_odometry', 'peer_state', 'heading_msg', 'parse_heading',
    'LANDMARK_FIELDS', 'landmarks_msg', 'parse_landmarks', 'measurement_from_msgs',
    'twist_msg', 'command_from_twist', 'path_msg', 'LASER_FRAME', 'scan_msg',
]

ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
#: The laser's frame, at ``sensors.scan.mount`` in ``base_link``.
LASER_FRAME = 'laser'
_NS = 1_000_000_000


class MessageError(ValueError):
    """An incoming message that cannot be used; the text says why in one line."""


def seconds_to_stamp(t: float) -> Time:
    """Return a ``builtin_interfaces/Time`` for ``t`` seconds (t >= 0)."""
    sec = int(math.floor(t))
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=sec, nanosec=nanosec)


def stamp_to_seconds(stamp: Time) -> float:
    """Return seconds of a ``builtin_interfaces/Time``."""
    return stamp.sec + stamp.nanosec * 1e-9


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Return the quaternion of a rotation by ``yaw`` about z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def quaternion_to_yaw(q: Quaternion) -> float:
    """Return the yaw of a quaternion (normalised first); :class:`MessageError` if degenerate."""
    values = (q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise MessageError('orientation is not finite')
    norm = math.sqrt(sum(v * v for v in values))
    if norm < 1e-6:
        raise MessageError('orientation quaternion has zero length')
    x, y, z, w = (v / norm for v in values)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def odometry_msg(stamp: Time, pose: np.ndarray, covariance: np.ndarray | None = None,
                 v: float = 0.0, w: float = 0.0, frame_id: str = ODOM_FRAME,
                 child_frame_id: str = BASE_FRAME) -> Odometry:
    """
    Return a ``nav_msgs/Odometry`` of a planar pose ``[x, y, theta]`` and body twist ``v, w``.

    ``covariance`` (3, 3) over (x, y, yaw) fills the matching entries of the 6x6 pose
    covariance (row-major x, y, z, rotX, rotY, rotZ); z, roll and pitch get a tiny variance.
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(pose[0])
    msg.pose.pose.position.y = float(pose[1])
    msg.pose.pose.orientation = yaw_to_quaternion(float(pose[2]))
    if covariance is not None:
        cov = np.zeros((6, 6))
        idx = np.array([0, 1, 5])
        cov[np.ix_(idx, idx)] = covariance
        cov[2, 2] = cov[3, 3] = cov[4, 4] = 1e-9
        msg.pose.covariance = cov.reshape(-1).tolist()
    msg.twist.twist.linear.x = float(v)
    msg.twist.twist.angular.z = float(w)
    return msg


def pose_from_odometry(msg: Odometry) -> tuple[np.ndarray, np.ndarray]:
    """Return the planar pose ``[x, y, theta]`` and its (3, 3) covariance from Odometry."""
    p = msg.pose.pose.position
    if not (math.isfinite(p.x) and math.isfinite(p.y)):
        raise MessageError('odometry position is not finite')
    pose = np.array([p.x, p.y, quaternion_to_yaw(msg.pose.pose.orientation)])
    cov = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
    idx = np.array([0, 1, 5])
    return pose, cov[np.ix_(idx, idx)]


def peer_state(msg: Odometry) -> tuple[np.ndarray, float, float]:
    """
    Return another robot's pose, speed and stamp [s] from its Odometry (world.peers).

    An unreadable pose comes back as NaN, for the receiver to refuse and count.
    """
    try:
        pose, _ = pose_from_odometry(msg)
    except MessageError:
        pose = np.full(3, np.nan)
    return pose, float(msg.twist.twist.linear.x), stamp_to_seconds(msg.header.stamp)


def heading_msg(stamp: Time, heading: float, sigma: float) -> Imu:
    """Return a ``sensor_msgs/Imu`` carrying only the heading (7): unused covariances marked -1."""
    msg = Imu()
    msg.header.stamp = stamp
    msg.header.frame_id = BASE_FRAME
    msg.orientation = yaw_to_quaternion(heading)
    big = 1e6  # roll and pitch are not measured: a planar robot's are zero, weakly known
    msg.orientation_covariance = [big, 0.0, 0.0, 0.0, big, 0.0, 0.0, 0.0, sigma * sigma]
    msg.angular_velocity_covariance[0] = -1.0
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def parse_heading(msg: Imu) -> float:
    """Return the heading [rad] from an Imu message; :class:`MessageError` if it has none."""
    if msg.orientation_covariance[0] == -1.0:
        raise MessageError('Imu message has no orientation (orientation_covariance[0] = -1)')
    return quaternion_to_yaw(msg.orientation)


#: The PointCloud2 layout of ``sensors/landmarks``: name, datatype, offset.
LANDMARK_FIELDS = (
    ('x', PointField.FLOAT32, 0), ('y', PointField.FLOAT32, 4), ('z', PointField.FLOAT32, 8),
    ('range', PointField.FLOAT32, 12), ('bearing', PointField.FLOAT32, 16),
    ('id', PointField.UINT32, 20),
)
_POINT_STEP = 24
_LANDMARK_DTYPE = np.dtype({'names': [f[0] for f in LANDMARK_FIELDS],
                            'formats': ['<f4'] * 5 + ['<u4'],
                            'offsets': [f[2] for f in LANDMARK_FIELDS],
                            'itemsize': _POINT_STEP})
_NUMPY_OF_POINTFIELD = {PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8',
                        PointField.UINT32: 'u4', PointField.INT32: 'i4',
                        PointField.UINT16: 'u2', PointField.INT16: 'i2',
                        PointField.UINT8: 'u1', PointField.INT8: 'i1'}


def landmarks_msg(stamp: Time, ids: Sequence[int], ranges: Sequence[float],
                  bearings: Sequence[float]) -> PointCloud2:
    """Return the ``sensors/landmarks`` PointCloud2: one point per landmark seen (section 4)."""
    n = len(ids)
    data = np.zeros(n, dtype=_LANDMARK_DTYPE)
    r = np.asarray(ranges, dtype=float)
    b = np.asarray(bearings, dtype=float)
    data['x'] = r * np.cos(b)
    data['y'] = r * np.sin(b)
    data['range'] = r
    data['bearing'] = b
    data['id'] = np.asarray(ids, dtype=np.uint32)
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = BASE_FRAME
    msg.height = 1
    msg.width = n
    msg.fields = [PointField(name=name, offset=off, datatype=dt, count=1)
                  for name, dt, off in LANDMARK_FIELDS]
    msg.is_bigendian = False
    msg.point_step = _POINT_STEP
    msg.row_step = _POINT_STEP * n
    msg.data = data.tobytes()
    msg.is_dense = True
    return msg


def scan_msg(stamp: Time, scan: Scan, scan_time: float) -> LaserScan:
    """
    Return the ``scan`` LaserScan of a :class:`~p3at_nmpc.perception.laser.Scan` (REP-117).

    ``angle_max`` is the last ray's angle; every ray of the simulated scan is taken at one
    instant (``time_increment`` 0); ``scan_time`` is the time between scans [s].
    """
    msg = LaserScan()
    msg.header.stamp = stamp
    msg.header.frame_id = LASER_FRAME
    n = len(scan.ranges)
    msg.angle_min = float(scan.angle_min)
    msg.angle_max = float(scan.angle_min + scan.angle_increment * max(n - 1, 0))
    msg.angle_increment = float(scan.angle_increment)
    msg.time_increment = 0.0
    msg.scan_time = float(scan_time)
    msg.range_min = float(scan.range_min)
    msg.range_max = float(scan.range_max)
    msg.ranges = array.array('f', np.asarray(scan.ranges, dtype=np.float32).tobytes())
    return msg


def parse_landmarks(msg: PointCloud2, n_landmarks: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """
    Return landmark ids, ranges and bearings from a ``sensors/landmarks`` PointCloud2.

    The fields are located by name, so any offsets and point step are accepted as long as
    they are consistent.  Points whose range or bearing is not finite, or whose range is not
    positive, are skipped (robot_localization's rule for NaN elements); the fourth value
    returned counts them.  Structural faults (missing fields, wrong types or sizes, an
    unknown landmark id) raise :class:`MessageError`.
    """
    if msg.is_bigendian:
        raise MessageError('big-endian PointCloud2 is not supported')
    by_name = {f.name: f for f in msg.fields}
    names, formats, offsets = [], [], []
    for name in ('range', 'bearing', 'id'):
        f = by_name.get(name)
        if f is None:
            raise MessageError(f"PointCloud2 lacks the field '{name}'")
        if f.count != 1 or f.datatype not in _NUMPY_OF_POINTFIELD:
            raise MessageError(f"PointCloud2 field '{name}' has an unsupported type")
        if name == 'id' and f.datatype in (PointField.FLOAT32, PointField.FLOAT64):
            raise MessageError("PointCloud2 field 'id' must be an integer")
        size = np.dtype(_NUMPY_OF_POINTFIELD[f.datatype]).itemsize
        if f.offset + size > msg.point_step:
            raise MessageError(f"PointCloud2 field '{name}' lies outside point_step")
        names.append(name)
        formats.append('<' + _NUMPY_OF_POINTFIELD[f.datatype])
        offsets.append(f.offset)
    n = msg.width * msg.height
    if msg.height > 1 and msg.row_step != msg.point_step * msg.width:
        raise MessageError('PointCloud2 row_step does not match point_step * width')
    if len(msg.data) != msg.point_step * n or (n and msg.point_step == 0):
        raise MessageError(f'PointCloud2 data has {len(msg.data)} bytes, expected '
                           f'{msg.point_step * n}')
    if n == 0:
        empty = np.zeros(0)
        return np.zeros(0, dtype=np.int64), empty, empty, 0
    dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                      'itemsize': msg.point_step})
    points = np.frombuffer(bytes(msg.data), dtype=dtype, count=n)
    ids = points['id'].astype(np.int64)
    if np.any(ids < 0) or np.any(ids >= n_landmarks):
        raise MessageError(f'PointCloud2 has an unknown landmark id (known: 0..{n_landmarks - 1})')
    ranges = points['range'].astype(float)
    bearings = points['bearing'].astype(float)
    good = np.isfinite(ranges) & np.isfinite(bearings) & (ranges > 0.0)
    if len(np.unique(ids[good])) != int(good.sum()):
        raise MessageError('PointCloud2 repeats a landmark id')
    return ids[good], ranges[good], bearings[good], int(n - good.sum())


def measurement_from_msgs(t: float, heading: float | None = None,
                          landmarks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                          ) -> Measurement:
    """Assemble a core :class:`Measurement` from parsed heading and/or landmark data."""
    if landmarks is None:
        return Measurement(t=t, heading=float('nan') if heading is None else heading)
    ids, ranges, bearings = landmarks
    return Measurement(t=t, heading=float('nan') if heading is None else heading,
                       landmark_ids=ids, ranges=ranges, bearings=bearings)


def twist_msg(v: float, w: float, stamped: bool, stamp: Time | None = None
              ) -> Twist | TwistStamped:
    """Return a ``cmd_vel`` message: Twist, or TwistStamped in ``base_link`` when ``stamped``."""
    twist = Twist()
    twist.linear.x = float(v)
    twist.angular.z = float(w)
    if not stamped:
        return twist
    msg = TwistStamped()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.header.frame_id = BASE_FRAME
    msg.twist = twist
    return msg


def command_from_twist(msg: Twist | TwistStamped) -> np.ndarray:
    """``[v, w]`` from a Twist or TwistStamped; :class:`MessageError` if not finite."""
    twist = msg.twist if isinstance(msg, TwistStamped) else msg
    u = np.array([twist.linear.x, twist.angular.z], dtype=float)
    if not np.all(np.isfinite(u)):
        raise MessageError(f'cmd_vel is not finite: v = {u[0]}, w = {u[1]}')
    return u


def path_msg(stamp: Time, poses: np.ndarray, frame_id: str = ODOM_FRAME,
             step: float = 0.0) -> Path:
    """Return a ``nav_msgs/Path`` of planar poses (N, 3), pose k stamped ``k step`` on."""
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    start = stamp.sec * _NS + stamp.nanosec
    for k, (x, y, th) in enumerate(np.asarray(poses, dtype=float).reshape(-1, 3)):
        ps = PoseStamped()
        if step > 0.0:
            ps.header.frame_id = frame_id
            sec, nanosec = divmod(start + int(round(k * step * _NS)), _NS)
            ps.header.stamp = Time(sec=sec, nanosec=nanosec)
        else:
            ps.header = msg.header
        ps.pose.position.x = float(x)
        ps.pose.position.y = float(y)
        ps.pose.orientation = yaw_to_quaternion(float(th))
        msg.poses.append(ps)
    return msg


def poses_from_path(msg: Path) -> tuple[np.ndarray, np.ndarray]:
    """Return a ``nav_msgs/Path``'s planar poses (n, 3) and their stamps [s] (n,)."""
    poses = np.array([[p.pose.position.x, p.pose.position.y,
                       quaternion_to_yaw(p.pose.orientation)] for p in msg.poses],
                     dtype=float).reshape(-1, 3)
    stamps = np.array([stamp_to_seconds(p.header.stamp) for p in msg.poses], dtype=float)
    return poses, stamps


def scan_from_msg(msg: LaserScan) -> Scan:
    """Return a received ``scan`` as a :class:`~p3at_nmpc.perception.laser.Scan`, unchecked."""
    return Scan(stamp_to_seconds(msg.header.stamp), np.asarray(msg.ranges, dtype=float),
                msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max,
                msg.angle_max)
