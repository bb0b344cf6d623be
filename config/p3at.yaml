# p3at_nmpc: one parameter file for the whole system (docs/design.md, section 5).
#
# The '/**:' section is read the same way by every node; each node also reads its own
# '/**/NODE_NAME:' section ('/**/' so that a namespaced node still matches).  Values are the
# paper's: Table I for the sensors and the motion noise, and the real-robot NMPC settings of
# section IV.C.  A value outside its range stops the node at start-up with one line naming it;
# 'ros2 param describe NODE NAME' prints every parameter's meaning and range.  A YAML empty
# list ([]) reaches rclpy as "not set": the nodes read it as none.
/**:
  ros__parameters:
    # Sample time of the sensors and of control [s]. Table I: 0.1.
    dt: 0.1
    # Seed of the plant's noise generators (actuator and sensors are independent streams).
    seed: 1
    # The plant's true start [x m, y m, theta rad]: 0.3 m and 0.2 rad off the reference.
    initial_pose: [2.3, 0.0, 1.7707963267948966]
    # The estimators' prior mean [x, y, theta] (the reference's start) ...
    initial_estimate: [2.0, 0.0, 1.5707963267948966]
    # ... and the diagonal of its covariance Sigma_0 [m^2, m^2, rad^2]. Table I: 0.1 I3.
    initial_covariance: [0.1, 0.1, 0.1]

    # Landmarks the range / bearing sensor sees [m] (the paper does not give them).
    landmarks.x: [4.0, -4.0, -4.0, 4.0]
    landmarks.y: [4.0, 4.0, -4.0, -4.0]

    # Circular obstacles (18)-(19): centres and radii [m]; empty lists mean none.
    obstacles.x: [-2.0]
    obstacles.y: [0.0]
    obstacles.radius: [0.3]
    # Relative back-off eps of (19), one per obstacle, or empty for the default below.
    obstacles.epsilon: []
    obstacles.default_epsilon: 0.1
    # Obstacle velocities [m/s], one per obstacle, constant (empty: all stand). An obstacle
    # listed at (x, y) is at (x, y) + (vx, vy) t at plant time t; a runtime change of the list
    # puts the obstacles where it says at that time, and they move on from there.
    obstacles.velocity.x: []
    obstacles.velocity.y: []

    # The laser's pose on the robot, frame laser in base_link [x m, y m, yaw rad]: the plant
    # casts its rays from there, the controllers place what the scan sees from there: 0.16 m
    # ahead of the robot's centre, facing forward.
    sensors.scan.mount: [0.16, 0.0, 0.0]
    # The robot's footprint radius [m] (the circle round the P3-AT's 626 x 505 mm body): two
    # robots of a shared world collide when their centres come closer than the sum.
    robot_radius: 0.4

    # Reference trajectory (17): circle | figure_eight | waypoints | path (follow the routes
    # received on 'plan', see the controllers' goal and path parameters). The circle starts at
    # (cx + R, cy) heading +pi/2 and runs counter-clockwise; the figure-eight crosses its
    # centre at t = 0 heading +pi/4. t counts from the controller's first valid odometry.
    trajectory.kind: circle
    trajectory.center: [0.0, 0.0]
    # Circle radius; figure-eight half-size [m].
    trajectory.radius: 2.0
    # Nominal reference speed v_r [m/s].
    trajectory.speed: 0.5
    # For kind waypoints: a C2 spline through these points (at least 3), run at 'speed'.
    trajectory.waypoints.x: []
    trajectory.waypoints.y: []
    # Waypoints only: close the curve into a loop (otherwise it stops at the last point).
    trajectory.closed: true

    # Sensor noise (7)-(10), Table I: range [m], heading [rad], bearing [rad].
    noise.sigma_range: 0.01
    noise.sigma_heading: 0.001
    noise.sigma_bearing: 0.001
    # Motion noise (11)-(14), Table I: s_v^2 = a1 v^2 + a2 w^2, s_w^2 = a3 v^2 + a4 w^2.
    noise.alpha: [0.01, 0.001, 0.001, 0.01]

    # Input bounds (15)-(16) of the P3-AT [m/s, m/s, rad/s].
    limits.v_min: 0.0
    limits.v_max: 2.0
    limits.w_max: 2.0
    # The timed route of a path accelerates and brakes within this, and the hybrid's v changes
    # by at most this after a switch [m/s^2] (the P3-AT's TransAccel of 300 mm/s^2).
    limits.a_max: 0.3
    # cmd_vel type: false = geometry_msgs/Twist, true = TwistStamped (frame base_link).
    cmd_vel_stamped: false

/**/p3at_plant:
  ros__parameters:
    # Integration rate of the true state [Hz] (RK4, zero-order hold of the last command).
    rate: 100.0
    # The other robots of this world, by namespace: the plant reads their ground_truth/odom,
    # draws them into its scan and counts robot collisions. Empty: a world of its own. A peer
    # silent for peer_timeout [s] is left out. (The controllers read the same two, below.)
    world.peers: []
    world.peer_timeout: 1.0
    # No valid cmd_vel for this long stops the robot [s] (RosAria uses 0.6 s).
    cmd_vel_timeout: 0.5
    # Landmarks farther than this are not seen [m]; 0 means no limit.
    sensors.max_range: 0.0
    # Landmarks outside +-fov/2 of the heading are not seen [rad]; 2 pi sees all round.
    sensors.field_of_view: 6.283185307179586
    # Fault injection: this fraction of the landmark returns is clutter, half of it a wrong
    # range (uniform in 0 to twice the true one), half another landmark's id; 0: none.
    sensors.clutter: 0.0
    # false: the sensors fall silent (fault injection; ground truth is still published).
    sensors.enabled: true
    # The simulated laser (sensor_msgs/LaserScan on 'scan', frame laser), a SICK LMS200 in
    # millimetre mode: 180 deg at 0.5 deg (361 rays), scanned in 26.7 ms (37.5 Hz; over the
    # P3-AT's RS-232 link at 38.4 kbaud the real one delivers about 5 Hz; here 10 Hz, the
    # control rate). REP-117 ranges:
    # +inf no return within range_max, -inf a return closer than range_min (the laser inside
    # an obstacle reads -inf on every ray). false: no scans (sensors.enabled false also
    # silences it).
    sensors.scan.enabled: true
    sensors.scan.rate: 10.0
    sensors.scan.angle_min: -1.5707963267948966
    sensors.scan.angle_max: 1.5707963267948966
    sensors.scan.angle_increment: 0.008726646259971648
    # Returns closer than range_min read -inf, farther than range_max +inf [m] (LMS200 mm
    # mode: 8.191 m).
    sensors.scan.range_min: 0.05
    sensors.scan.range_max: 8.0
    # Range noise, standard deviation [m]: the LMS200's 5 mm statistical error (1 sigma),
    # widened for its +-15 mm systematic error, which a bias-free simulation cannot model
    # otherwise; Table I's s_R. Noisy returns are clipped to [range_min, range_max].
    sensors.scan.sigma: 0.01
    # Fault injection: the real [v, w] is scaled and offset (a slipping wheel).
    faults.actuator_scale: [1.0, 1.0]
    faults.actuator_bias: [0.0, 0.0]
    # Publish /clock and run on simulated time, real_time_factor times faster than the wall
    # clock (the other nodes then need use_sim_time: true). Default: real time.
    clock.publish: false
    clock.real_time_factor: 1.0
    # One commander: the topics the robot takes commands from, highest priority first (e.g.
    # [teleop/cmd_vel, cmd_vel] lets a joystick override the controller while it publishes).
    # A topic with two publishers, or flooded beyond max_rate [Hz], holds the robot (ERROR);
    # e_stop (std_msgs/Bool) true holds it until e_stop false.
    command.sources: [cmd_vel]
    command.max_rate: 500.0

/**/ekf_estimator:
  ros__parameters:
    # Innovation gate (robot_localization's rejection threshold): a heading (1 dof) or a
    # landmark's range and bearing (2 dof) farther than this Mahalanobis distance from the
    # prediction is not fused, and is counted in messages_rejected; 0: no gate.
    innovation_gate: 10.0
    # Chi-square (3 dof) gate of the estimate against the pose one sample fixes by itself,
    # checked at the first sample (a restarted node's prior) and whenever the innovation gate
    # refuses something: beyond it the estimator starts again from that pose, with the
    # covariance of the sensor noise. 99.9 %: 16.27.
    reinit_gate: 16.27
    # Floor of the motion-noise variances (14): P vanishes with the command; the floor keeps
    # the covariance of a standing robot definite [(m/s)^2, (rad/s)^2].
    control_variance_floor: 1.0e-8
    # How long a heading waits for the landmarks of its stamp, and vice versa [s]; 0 fuses
    # each message at once. The plant publishes both with one stamp per sample.
    pair_timeout: 0.05
    # A cmd_vel older than this counts as a stop, as the plant's watchdog does [s].
    cmd_vel_timeout: 0.5
    # A sample stamped more than this ahead of the node's clock is refused [s] (a sender with
    # a wrong clock): fused, it would make every later, rightly stamped sample too old.
    max_stamp_ahead: 1.0
    # A sensors/landmarks message longer than this is refused unread [bytes].
    max_message_bytes: 65536
    # The estimate is predicted with the command the robot obeys: set these as the plant's.
    command.sources: [cmd_vel]
    command.max_rate: 500.0

/**/mhe_estimator:
  ros__parameters:
    # Innovation gate as for the EKF, but wider: the MHE's soft control bounds explain an
    # actuator fault (a stuck drive reaches 13 sigma before it is detected) that the EKF can
    # only refuse; 0: no gate.
    innovation_gate: 20.0
    # As for the EKF: 99.9 % (3 dof).
    reinit_gate: 16.27
    # Estimation window T_E [s] (Table I: 1.0): N = T_E / dt intervals.
    window: 1.0
    # rti: one Gauss-Newton step per sample (real-time iteration, a Kalman smoother pass);
    # ipopt | fatrop: every window solved to convergence (a reference, slower).
    solver: rti
    # The noise's reach c: beyond u_cmd +- c sigma(14) a real control's cost grows linearly
    # (a soft bound; not the command bounds (15), which the noisy real controls may exceed).
    # Half the window beyond it reports WARN 'possible actuator fault' and adapts the noise.
    control_bound_sigmas: 5.0
    # Floor of the motion-noise variances (14), keeps P^-1 in the cost (20) finite.
    control_variance_floor: 1.0e-8
    # As for the EKF.
    pair_timeout: 0.05
    cmd_vel_timeout: 0.5
    max_stamp_ahead: 1.0
    max_message_bytes: 65536
    command.sources: [cmd_vel]
    command.max_rate: 500.0

/**/nmpc_controller:
  ros__parameters:
    # The other robots of this world (as for the plant): avoided along their
    # controller/predicted_path, at 2 robot_radius, a plan older than plan_timeout [s] being
    # stale (then constant velocity from the peer's odometry/filtered). The tie-break: a peer
    # ranked before this robot by namespace is kept yield_margin [m] farther, so the later
    # robot gives way. Every controller reads these four.
    world.peers: []
    world.peer_timeout: 1.0
    world.plan_timeout: 0.5
    world.yield_margin: 0.3
    # No odometry yet, or none for this long: command zero velocity [s]. The trajectory
    # clock starts when the first valid odometry arrives, and stands still while the
    # controller holds the robot for a fault (stale odometry, infeasible avoidance, ...).
    odom_timeout: 0.5
    # Tracking error: the estimate's distance from the nominal reference. Above the first
    # bound for tracking_error_time: WARN; above the second: ERROR and zero velocity until
    # it is back below the first [m, m, s]; 0 turns a bound off.
    tracking_error_warn: 0.5
    tracking_error_stop: 1.0
    tracking_error_time: 3.0
    # The estimate is the pose at its sensor sample, up to a control period before the
    # tick: predict it to the tick with (1) under the commands sent since (false: take it
    # as it is, and the robot runs a few cm ahead of its reference).
    latency_compensation: true
    # Safety check of every command: one whose arc would take the robot into an inflated
    # obstacle r_o (1 + eps) within this time is slowed, its turn kept [s]; 0: off.
    safety.lookahead: 0.3
    # trajectory.kind path: the goal is reached within goal_tolerance of the last pose [m]
    # (and goal_yaw_tolerance of its heading [rad], 0: any heading); a route turns at most
    # path.w_fraction of limits.w_max; longer paths are refused; pose stamps are ignored
    # unless path.use_stamps; path.file gives a first route (YAML or CSV) instead of waiting.
    goal_tolerance: 0.1
    goal_yaw_tolerance: 0.0
    path.w_fraction: 0.8
    path.max_poses: 10000
    path.max_length: 1000.0
    path.use_stamps: false
    path.file: ''
    # Obstacles found in the laser scan beside the known obstacles.* above (which may be
    # empty): returns clustered (Borges & Aldon's adaptive breakpoints), circles fitted,
    # walls and the robot itself refused, tracks kept with a constant-velocity Kalman filter
    # (ros2 param describe gives each one's meaning). from_scan false: known obstacles only.
    obstacles.from_scan: true
    obstacles.scan.max_range: 8.0
    obstacles.scan.range_sigma: 0.01
    obstacles.scan.breakpoint_lambda: 0.1745329252
    obstacles.scan.min_points: 4
    obstacles.scan.radius_min: 0.05
    obstacles.scan.radius_max: 1.2
    obstacles.scan.fit_tolerance: 0.03
    obstacles.scan.wall_sigmas: 4.5
    obstacles.scan.gate: 0.5
    obstacles.scan.min_hits: 3
    obstacles.scan.timeout: 1.0
    obstacles.scan.memory: 5.0
    obstacles.scan.accel_sigma: 1.0
    obstacles.scan.centre_sigma: 0.03
    obstacles.scan.initial_speed_sigma: 1.0
    obstacles.scan.min_speed: 0.1
    obstacles.scan.radius_window: 20
    obstacles.scan.merge_margin: 0.2
    # Prediction horizon T_H = horizon_steps * horizon_dt: the paper's real robot used
    # N = 20 intervals of 0.25 s (5 s). The shooting grid is independent of the control
    # period dt; the warm start is shifted by interpolation.
    horizon_steps: 20
    horizon_dt: 0.25
    # RK4 steps per shooting interval.
    integrator_steps: 2
    # M of (23) on the error state [xe, ye, te] (paper: diag(10, 10, 0.01)).
    state_weight: [10.0, 10.0, 0.01]
    # L of (23) on the error controls [u1e, u2e] (paper: diag(10, 10)).
    control_weight: [10.0, 10.0]
    # W of (23) on each obstacle's slack S_i of (19): high, so that S_i = 0 whenever
    # avoidance is feasible (paper: 200000).
    slack_weight: 200000.0
    # Obstacle slots of the compiled problem: up to this many obstacles without rebuilding.
    max_obstacles: 4
    # rti: one Gauss-Newton real-time iteration per sample (condensed QP, DAQP);
    # ipopt | fatrop: every sample solved to convergence (a reference, slower).
    solver: rti
    # Compile the RTI to C once (cached in ~/.cache/p3at_nmpc); false: the CasADi VM.
    codegen: true
    # After a failed solve, follow the shifted previous plan for at most this many samples,
    # then command zero velocity.
    max_fallback_steps: 5
    # Commit the warm start to one side of an obstacle on the path when the prediction comes
    # within this margin beyond r_o (1 + eps) [m]; 0 turns it off. Keeps short horizons
    # from stalling in front of an obstacle.
    commit_margin: 0.2
    # A solution whose slack exceeds what the back-off absorbs (1 - 1/(1 + eps)^2) runs into
    # the obstacle: if within this time it would take the robot into an inflated obstacle
    # (or deeper into one it is in), command zero velocity (status infeasible, ERROR) [s].
    # Farther infeasibilities are re-planned; the first shooting interval is always checked.
    avoidance_lookahead: 0.5

/**/dfl_controller:
  ros__parameters:
    # As for the NMPC [s].
    odom_timeout: 0.5
    # As for the NMPC: WARN, then ERROR and stop, when the tracking error stays above these
    # bounds for tracking_error_time [m, m, s].
    tracking_error_warn: 0.5
    tracking_error_stop: 1.0
    tracking_error_time: 3.0
    # As for the NMPC.
    latency_compensation: true
    safety.lookahead: 0.3
    goal_tolerance: 0.1
    goal_yaw_tolerance: 0.0
    path.w_fraction: 0.8
    path.max_poses: 10000
    path.max_length: 1000.0
    path.use_stamps: false
    path.file: ''
    # As for the NMPC.
    obstacles.from_scan: true
    obstacles.scan.max_range: 8.0
    obstacles.scan.range_sigma: 0.01
    obstacles.scan.breakpoint_lambda: 0.1745329252
    obstacles.scan.min_points: 4
    obstacles.scan.radius_min: 0.05
    obstacles.scan.radius_max: 1.2
    obstacles.scan.fit_tolerance: 0.03
    obstacles.scan.wall_sigmas: 4.5
    obstacles.scan.gate: 0.5
    obstacles.scan.min_hits: 3
    obstacles.scan.timeout: 1.0
    obstacles.scan.memory: 5.0
    obstacles.scan.accel_sigma: 1.0
    obstacles.scan.centre_sigma: 0.03
    obstacles.scan.initial_speed_sigma: 1.0
    obstacles.scan.min_speed: 0.1
    obstacles.scan.radius_window: 20
    obstacles.scan.merge_margin: 0.2
    # Proportional and derivative gains of (24) (paper: 1.5 and 0.7).
    kp: 1.5
    kd: 0.7
    # Lower bound on xi = v [m/s]: the guard for w = (...) / xi in (24).
    xi_min: 0.05
    # Fig. 2 detour, planned from the robot's state when it comes within r_o + d1 + d2 of an
    # obstacle in its way: round the circle of radius r_o + d1 (at least r_o (1 + eps)) [m].
    detour_d1: 0.2
    detour_d2: 0.5

/**/hybrid_controller:
  ros__parameters:
    # As for the NMPC [s].
    odom_timeout: 0.5
    # As for the NMPC: WARN, then ERROR and stop, when the tracking error stays above these
    # bounds for tracking_error_time [m, m, s].
    tracking_error_warn: 0.5
    tracking_error_stop: 1.0
    tracking_error_time: 3.0
    # As for the NMPC.
    latency_compensation: true
    safety.lookahead: 0.3
    goal_tolerance: 0.1
    goal_yaw_tolerance: 0.0
    path.w_fraction: 0.8
    path.max_poses: 10000
    path.max_length: 1000.0
    path.use_stamps: false
    path.file: ''
    # As for the NMPC.
    obstacles.from_scan: true
    obstacles.scan.max_range: 8.0
    obstacles.scan.range_sigma: 0.01
    obstacles.scan.breakpoint_lambda: 0.1745329252
    obstacles.scan.min_points: 4
    obstacles.scan.radius_min: 0.05
    obstacles.scan.radius_max: 1.2
    obstacles.scan.fit_tolerance: 0.03
    obstacles.scan.wall_sigmas: 4.5
    obstacles.scan.gate: 0.5
    obstacles.scan.min_hits: 3
    obstacles.scan.timeout: 1.0
    obstacles.scan.accel_sigma: 1.0
    obstacles.scan.centre_sigma: 0.03
    obstacles.scan.initial_speed_sigma: 1.0
    obstacles.scan.min_speed: 0.1
    obstacles.scan.radius_window: 20
    obstacles.scan.merge_margin: 0.2
    # Prediction horizon T_H = horizon_steps * horizon_dt: the paper's real robot used
    # N = 20 intervals of 0.25 s (5 s). The shooting grid is independent of the control
    # period dt; the warm start is shifted by interpolation.
    horizon_steps: 20
    horizon_dt: 0.25
    # RK4 steps per shooting interval.
    integrator_steps: 2
    # M of (23) on the error state [xe, ye, te] (paper: diag(10, 10, 0.01)).
    state_weight: [10.0, 10.0, 0.01]
    # L of (23) on the error controls [u1e, u2e] (paper: diag(10, 10)).
    control_weight: [10.0, 10.0]
    # W of (23) on each obstacle's slack S_i of (19): high, so that S_i = 0 whenever
    # avoidance is feasible (paper: 200000).
    slack_weight: 200000.0
    # Obstacle slots of the compiled problem: up to this many obstacles without rebuilding.
    max_obstacles: 4
    # rti: one Gauss-Newton real-time iteration per sample (condensed QP, DAQP);
    # ipopt | fatrop: every sample solved to convergence (a reference, slower).
    solver: rti
    # Compile the RTI to C once (cached in ~/.cache/p3at_nmpc); false: the CasADi VM.
    codegen: true
    # After a failed solve, follow the shifted previous plan for at most this many samples,
    # then command zero velocity.
    max_fallback_steps: 5
    # Commit the warm start to one side of an obstacle on the path when the prediction comes
    # within this margin beyond r_o (1 + eps) [m]; 0 turns it off. Keeps short horizons
    # from stalling in front of an obstacle.
    commit_margin: 0.2
    # A solution whose slack exceeds what the back-off absorbs (1 - 1/(1 + eps)^2) runs into
    # the obstacle: if within this time it would take the robot into an inflated obstacle
    # (or deeper into one it is in), command zero velocity (status infeasible, ERROR) [s].
    # Farther infeasibilities are re-planned; the first shooting interval is always checked.
    avoidance_lookahead: 0.5
    # As for the DFL (which runs while no obstacle matters; its detour is the fallback).
    # Proportional and derivative gains of (24) (paper: 1.5 and 0.7).
    kp: 1.5
    kd: 0.7
    # Lower bound on xi = v [m/s]: the guard for w = (...) / xi in (24).
    xi_min: 0.05
    # Fig. 2 detour, planned from the robot's state when it comes within r_o + d1 + d2 of an
    # obstacle in its way: round the circle of radius r_o + d1 (at least r_o (1 + eps)) [m].
    detour_d1: 0.2
    detour_d2: 0.5
    # The switch (docs/design.md, section 7): an obstacle matters when the reference, or the
    # robot carried along with it, comes within engage_distance of its inflated circle
    # r_o (1 + eps) within 'lookahead' seconds (within the NMPC's horizon T_H: its plan sees
    # the rest at once; engaging a whole T_H ahead made it leave the reference where the DFL
    # still tracks it, free-space RMS +20-30 %); then the NMPC runs.
    # Back to the DFL once the gap is above release_distance and the NMPC has run min_dwell
    # seconds; the DFL then first tracks a path from the robot back to its reference,
    # rejoin_time long [s, m, m, s, s].
    hybrid.lookahead: 2.0
    hybrid.engage_distance: 0.2
    hybrid.release_distance: 0.4
    hybrid.min_dwell: 2.0
    hybrid.rejoin_time: 2.0
    # Bumpless transfer: from a switch until the new controller's command is reached, v
    # changes by at most limits.a_max and w by at most this per second (the P3-AT's
    # RotAccel, 100 deg/s^2) [rad/s^2].
    hybrid.w_accel_max: 1.745

/**/p3at_recorder:
  ros__parameters:
    # Topics to record (relative names resolve in the recorder's namespace); empty: every
    # discovered topic that topic_regex selects and exclude_regex does not.
    topics: []
    # Also record topics whose absolute name matches this Python regular expression
    # (re.search); empty: all topics when 'topics' is empty.
    topic_regex: ''
    # Never record a topic this expression matches, unless it is listed in 'topics'.
    exclude_regex: /rosout|/parameter_events
    # Period of looking for new topics and publishers [s].
    discovery_period: 0.5
    # Period of writing received messages to disk [s]: a killed recorder loses at most the
    # messages of the last period (recover the rest with p3at bag-repair DIR).
    flush_period: 0.25
    # Largest size of the bag, metadata.yaml included [bytes]: beyond it the recorder stops
    # writing, closes the bag (valid) and reports ERROR, as on a full disk; 0: no limit.
    max_bag_size: 0
    # Bytes one topic's receive queue may hold (its depth: this over the largest message,
    # 1 to 100): bounds the memory under a flood of large messages. 64 MiB.
    queue_memory: 67108864
    # The bag directory ('output') is set per run: p3at launch --out, or -p output:=DIR.

# Read by p3at sim and p3at compare only (no node has this name): how the in-process
# simulation models DDS between the nodes. Each link delays a message by 'delay' plus an
# exponential extra of mean 'jitter' [s], in order; measured here over Fast DDS
# (python -m p3at_nmpc.benchmarks.transport BAG reads them off a p3at launch bag).
/**/p3at_sim:
  ros__parameters:
    # false: an ideal transport (no delay, the controller ticks right after each sample).
    transport.enabled: true
    # The plant's sample to the estimate published (transport and the estimator's update).
    transport.sensors.delay: 0.0030
    transport.sensors.jitter: 0.0022
    # The estimate to the controller.
    transport.odometry.delay: 0.0004
    transport.odometry.jitter: 0.0017
    # The controller's tick to the plant (the solve and the transport).
    transport.cmd_vel.delay: 0.0015
    transport.cmd_vel.jitter: 0.0019
    # Probability that a link loses a message.
    transport.drop: 0.0
    # The controller's ticks after the plant's samples, as a fraction of dt; -1: drawn per
    # run from the seed (the nodes start at no particular time).
    transport.controller_phase: -1.0
