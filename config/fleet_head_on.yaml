# p3at launch --fleet config/fleet_head_on.yaml (or p3at sim --fleet ...): two robots on one
# line, head-on, each to the other's start (6 m at 0.5 m/s, meeting at the origin after 6 s),
# no obstacles. The symmetric encounter: robot2, ranked after robot1, keeps the wider berth
# (world.yield_margin) and gives way; both keep right.
robots:
  - namespace: robot1
    set: {seed: 1, obstacles.x: [], obstacles.y: [], obstacles.radius: [],
          trajectory.kind: waypoints, trajectory.closed: false,
          trajectory.waypoints.x: [-3.0, 0.0, 3.0], trajectory.waypoints.y: [0.0, 0.0, 0.0],
          initial_pose: [-3.0, 0.0, 0.0], initial_estimate: [-3.0, 0.0, 0.0]}
  - namespace: robot2
    set: {seed: 2, obstacles.x: [], obstacles.y: [], obstacles.radius: [],
          trajectory.kind: waypoints, trajectory.closed: false,
          trajectory.waypoints.x: [3.0, 0.0, -3.0], trajectory.waypoints.y: [0.0, 0.0, 0.0],
          initial_pose: [3.0, 0.0, 3.141592653589793],
          initial_estimate: [3.0, 0.0, 3.141592653589793]}
