# robot_localization (3.x, ekf_node) fusing the gyrocompass heading `alignment/heading`.
#
#   ros2 run robot_localization ekf_node --ros-args --params-file \
#       $(ros2 pkg prefix gyrocompass_ros)/share/gyrocompass_ros/config/ekf_heading.yaml
#
# Parameter names as robot_localization 3.6 declares them (src/ros_filter.cpp; the list
# is kept in test/test_ekf_heading.py).  The section is the ekf_node's own node name,
# not `/**`, so our nodes never see these keys.  The numbers assume our default heading
# period: one heading per step_s = 0.5 s of simulation time (config/paper.yaml and
# config/default.yaml); scale sensor_timeout and frequency with step_s.
#
# What the heading promises (README "Fusing the heading"): yaw variance pi^2 until the
# alignment is aligned (unaligned_sigma_deg = 180), then its sigma^2 (~(0.03 deg)^2 in
# the paper case); after a restart pi^2 again until re-aligned.  A pi^2 measurement
# carries no information, so the filter keeps what it had; an aligned one is believed.
ekf_filter_node:
  ros__parameters:
    # Our stamps are simulation time (the simulator's /clock); on a robot with the real
    # platform, false.
    use_sim_time: true
    # One output per heading: the heading comes every step_s = 0.5 s of (sim) time.
    frequency: 2.0
    # robot_localization predicts without a measurement once sensor_timeout passed since
    # the last one; its default is 1/frequency, shorter than or equal to our period, which
    # gave pure predictions (5 of 475 outputs, 0.34 deg off, sigma 11.5 deg, with the
    # default process noise).  Two heading periods: one late or lost heading is no gap.
    sensor_timeout: 1.0
    # The vehicle is parked while it gyrocompasses; roll, pitch, z are not ours.
    two_d_mode: true
    # A /clock jump back (sim/reset, a bag played again) restarts the filter, as our
    # alignment node restarts.
    reset_on_time_jump: true
    # Frames: the heading is the orientation of base_link in a local world frame.
    map_frame: map
    odom_frame: odom
    base_link_frame: base_link
    world_frame: odom
    # With wheel odometry also publishing odom -> base_link, set this false on one of them.
    publish_tf: true
    print_diagnostics: true

    # imu0 = alignment/heading (sensor_msgs/Imu): absolute yaw only.
    imu0: alignment/heading
    # x, y, z, roll, pitch, yaw, vx, vy, vz, vroll, vpitch, vyaw, ax, ay, az.  Only yaw:
    # roll/pitch are not measured (our roll_pitch_sigma_deg is a placeholder) and the
    # message marks angular velocity and acceleration as not provided (covariance[0] = -1).
    imu0_config: [false, false, false,
                  false, false, true,
                  false, false, false,
                  false, false, false,
                  false, false, false]
    # The heading is absolute (true north): neither differentiated nor made relative to
    # its first value (relative would throw away the very thing gyrocompassing found).
    imu0_differential: false
    imu0_relative: false
    imu0_remove_gravitational_acceleration: false
    # No Mahalanobis gate (the default, the maximum double): our covariance is honest,
    # and a gate would reject the first aligned heading against a filter that had only
    # the pi^2 unaligned ones.
    imu0_queue_size: 10

    # Process noise [state units^2 per second of prediction; robot_localization scales it
    # by the interval].  The defaults (yaw 0.06 rad^2/s, vyaw 0.02) forget a good heading
    # within seconds (sigma 14 deg after 1 s) once ours becomes unsure (a restart).
    # Here yaw random walk 1e-8 rad^2/s (sigma growth 0.0057 deg/sqrt(s): an aligned
    # 0.03 deg becomes 0.056 deg after a 60 s re-alignment) and a near-still yaw rate
    # (1e-12 (rad/s)^2/s, its share after 60 s: 0.015 deg): a parked vehicle.  The
    # residual vehicle swing is then averaged (time constant ~ sqrt(R/q) = 5 s); a moving
    # vehicle fuses a gyro's yaw rate as imu1 (vyaw) and raises the vyaw noise.
    # Diagonal form: 15 values.
    process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 1.0e-8,
                               0.025, 0.025, 0.04, 0.01, 0.01, 1.0e-12,
                               0.01, 0.01, 0.015]
    # Initial yaw variance pi^2, as our heading before it is aligned: nothing is known.
    initial_estimate_covariance: [1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 9.8696044,
                                  1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9,
                                  1.0e-9, 1.0e-9, 1.0e-9]
