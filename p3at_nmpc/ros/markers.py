"""
rviz markers of obstacles: the world's (``world/markers``) and the perceived ones.

``obstacles/detected`` draws each obstacle a controller avoids as a cylinder of its radius
and, for a moving one, an arrow of its velocity (one second's travel); every array starts
with a DELETEALL, so that obstacles that are gone disappear.
"""

from __future__ import annotations

from typing import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.duration import Duration
from visualization_msgs.msg import Marker, MarkerArray

from .conversions import ODOM_FRAME
from ..obstacles import Obstacle

__all__ = ['marker', 'obstacle_markers']


def marker(ns: str, i: int, kind: int, x: float, y: float, size: float,
           rgb: tuple[float, float, float], stamp: Time) -> Marker:
    """Return a marker of ``kind`` at ``(x, y)`` in odom, ``size`` wide, 0.5 m high."""
    m = Marker(ns=ns, id=i, type=kind, action=Marker.ADD)
    m.header.frame_id = ODOM_FRAME
    m.header.stamp = stamp
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), 0.25
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = float(size)
    m.scale.z = 0.5
    m.color.r, m.color.g, m.color.b = rgb
    m.color.a = 0.8
    m.lifetime = Duration(seconds=0).to_msg()
    return m


def obstacle_markers(obstacles: Sequence[Obstacle], stamp: Time, ns: str = 'obstacles',
                     rgb: tuple[float, float, float] = (0.8, 0.1, 0.1)) -> MarkerArray:
    """Return the cylinders of ``obstacles`` and the velocity arrows of the moving ones."""
    markers = MarkerArray()
    markers.markers.append(Marker(action=Marker.DELETEALL))
    for i, o in enumerate(obstacles):
        markers.markers.append(marker(ns, i, Marker.CYLINDER, o.x, o.y, 2.0 * o.radius, rgb,
                                      stamp))
        if o.moving:
            arrow = marker(f'{ns}/velocity', i, Marker.ARROW, 0.0, 0.0, 0.05, rgb, stamp)
            arrow.pose.position.z = 0.0
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.05, 0.1, 0.1  # shaft, head
            arrow.points = [Point(x=o.x, y=o.y, z=0.5),
                            Point(x=o.x + o.vx, y=o.y + o.vy, z=0.5)]
            markers.markers.append(arrow)
    return markers
