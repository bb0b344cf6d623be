# p3at launch --fleet config/fleet_circles.yaml (or p3at sim --fleet ...): three robots in one
# world whose circles cross, all three nearly at once after about 15 s; the paper's obstacle
# at (-2, 0) stands by robot3's circle. Circles of different radii at the same speed (0.5
# m/s), so that the robots' places relative to one another change: on one radius they would
# keep their distance for good. Each starts on its circle's start, (cx + R, cy) heading
# +pi/2. Every plant and controller lists the other two in world.peers (set by the launch).
robots:
  - namespace: robot1
    set: {seed: 1, trajectory.center: [1.42, -0.19], trajectory.radius: 2.5,
          initial_pose: [3.92, -0.19, 1.5707963267948966],
          initial_estimate: [3.92, -0.19, 1.5707963267948966]}
  - namespace: robot2
    set: {seed: 2, trajectory.center: [0.51, 1.33], trajectory.radius: 2.0,
          initial_pose: [2.51, 1.33, 1.5707963267948966],
          initial_estimate: [2.51, 1.33, 1.5707963267948966]}
  - namespace: robot3
    set: {seed: 3, trajectory.center: [-1.59, 1.18], trajectory.radius: 1.5,
          initial_pose: [-0.09, 1.18, 1.5707963267948966],
          initial_estimate: [-0.09, 1.18, 1.5707963267948966]}
