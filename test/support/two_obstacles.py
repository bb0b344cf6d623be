"""
The hybrid's second test world: a route of 12 m past two obstacles (``trajectory.kind: path``).

An S-shaped route at 0.5 m/s whose first bend runs through one obstacle (0.05 m from its
centre) and whose second passes 0.3 m from another: the DFL detours round both, the NMPC passes
both on (19)'s inflated circle.  The route is given by ``path.file`` (the controller follows
it from its first tick), so that the in-process system and the nodes over DDS run the same
thing without a planner.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

#: The route's points [m] and the obstacles (x, y, r_o) [m].
ROUTE = np.array([(0.0, 0.0), (3.0, 0.6), (6.0, 0.0), (9.0, -0.6), (12.0, 0.0)])
OBSTACLES = ((3.0, 0.55, 0.3), (9.0, -0.3, 0.3))
#: How long the route takes with its start, its two passes and its stop [s].
DURATION = 35.0
#: The metrics' transient: the robot starts on the route, at rest [s].
TRANSIENT = 2.0


def parameters(directory: Path) -> dict[str, Any]:
    """Write the route into ``directory``; return the ROS parameters of the world."""
    path = directory / 'route.csv'
    path.write_text(''.join(f'{x},{y}\n' for x, y in ROUTE))
    heading = math.atan2(*(ROUTE[1] - ROUTE[0])[::-1])
    start = [float(ROUTE[0, 0]), float(ROUTE[0, 1]), heading]
    return {'trajectory.kind': 'path', 'path.file': str(path), 'initial_pose': start,
            'initial_estimate': start, 'obstacles.x': [o[0] for o in OBSTACLES],
            'obstacles.y': [o[1] for o in OBSTACLES],
            'obstacles.radius': [o[2] for o in OBSTACLES], 'obstacles.epsilon': []}
