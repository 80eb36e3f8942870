# A sensible starting point for a robot (or a live demo): real time, a mid-grade
# platform, small initial tilts.  Copy it, set latitude_deg to your site, and pass it
# with --params-file.  Same names as config/paper.yaml (the paper's headline case);
# `/**` applies to every node, so the alignment node reads the same design data.
/**:
  ros__parameters:
    # --- site and scenario -----------------------------------------------------
    latitude_deg: 45.0                 # PLACEHOLDER: your latitude; |lat| < 89 deg
    vehicle_heading_deg: 30.0          # simulated true course, clockwise from north
    initial_tilt_x_deg: 0.5            # a robot parked on near-level ground
    initial_tilt_y_deg: 0.5
    initial_azimuth_error_deg: 0.0
    # --- gyros (mid-grade: tens of times better than the paper's 3 deg/h) --------
    drift_x_deg_h: 0.1
    drift_y_deg_h: 0.1
    drift_z_deg_h: 0.05                # uncompensated azimuth drift
    random_drift_sigma_deg_h: 0.005
    random_drift_mu_per_s: 0.01        # 100 s correlation time
    # --- accelerometers and the levelling loop (the paper's design gains) -------
    accel_bias_g: 1.0e-5
    k_u: 250.0
    k_n_m_s: 200000.0
    tilt_noise_rad: 1.0e-6
    velocity_noise_m_s: 0.1
    # --- vehicle motion and the azimuth gimbal -----------------------------------
    swing_amplitude_deg: 0.2           # idling engine / wind on a parked robot
    swing_period_s: 5.0
    swing_phase_deg: 0.0               # phase of the swing at t = 0
    heading_change_deg: 0.0            # a scripted change of the vehicle heading (0: none: parked)
    heading_change_time_s: 300.0       # when it begins [s]
    heading_change_rate_deg_s: 5.0     # its rate [deg/s]
    azimuth_stabilisation_tau_s: 30.0
    azimuth_free: false                # true: no loop holds the platform to the vehicle
    indexing_error_arcmin: 3.5         # angle sensor + servo of the 180 deg turn
    gimbal_noise_arcmin: 0.1
    slew_rate_deg_s: 10.0
    # --- timing (read-only while running) ----------------------------------------
    step_s: 0.5
    seed: 1
    # --- simulator node ------------------------------------------------------------
    real_time_factor: 1.0              # wall-clock pace; raise it for quick demos
    publish_clock: true                # other nodes run with use_sim_time: true
    wait_for_subscribers: 0
    qos_depth: 2000
    wait_settle_s: 1.0                 # with wait_for_subscribers: the wall time for which ... [s]
    # --- alignment node (the simulator ignores these; duration_s is not here: it is
    # the simulator's stop time and the alignment's deadline, give each with -p) -----
    method: kalman_two_position        # alignment method
    kalman_variant: consistent         # single-position Kalman model: 'consistent'
    position1_time_s: 540.0            # double: time in position 1 [s]
    position2_time_s: 340.0            # double: time in position 2 after the turn ends [s]
    window_s: 30.0                     # double: averaging window at the end of each position [s]
    index_time_s: 40.0                 # kalman_two_position: time of the first 180 deg turn [s]
    index_count: 1                     # kalman_two_position: turns (more than 1: multi-position)
    index_period_s: 180.0              # kalman_two_position: from one turn's start to the next [s]
    tilt_sigma_rad: 0.0                # Kalman: std of the tilt measurement it assumes [rad]
    velocity_sigma_m_s: 0.0            # Kalman: std of the velocity measurement it assumes [m/s]
    drift_prior_deg_h: 3.0             # Kalman: prior std of the systematic x/y drifts [deg/h]
    accel_bias_prior_g: 0.0001         # two-position Kalman: prior std of the accelerometer ... [g]
    azimuth_drift_deg_h: 0.3           # uncompensated azimuth drift allowed for [deg/h]
    azimuth_jitter_deg: 0.03           # RMS platform azimuth jitter the estimator cannot see [deg]
    vehicle_wander_deg_rt_h: 0.0       # random walk of the vehicle's mean heading [deg/sqrt(h)]; 0: parked
    parked_window_s: 30.0              # gimbal readings averaged over windows this long (parked model) [s]
    aligned_sigma_deg: 0.1             # phase becomes aligned once the heading sigma is ... [deg]
    innovation_gate: 5.0               # Kalman: a measurement whose innovation exceeds this ...
    monitor_window_s: 30.0             # Kalman: sliding window of the normalised-innovation ... [s]
    monitor_restart_s: 60.0            # Kalman: an inconsistency that lasts this long ... [s]
    max_gap_s: 10.0                    # a gap between samples longer than this restarts the ... [s]
    double_estimate: fit               # double: each position's steady integrator output ...
    frame_id: base_link                # frame_id of alignment/heading
    stale_timeout_s: 5.0               # a sensor topic is stale after this much time of its ... [s]
    stale_wall_timeout_s: 5.0          # a sensor topic is stale after this much wall-clock ... [s]
    hold_wall_s: 0.25                  # a complete sample is used once every topic moves past it, or after this quiet [s]
    max_future_s: 2.0                  # on sim time, a message stamped more than this ahead ... [s]
    diagnostics_period_s: 1.0          # period of /diagnostics in node-clock time [s]
    roll_pitch_sigma_deg: 1.0          # sigma given to roll and pitch in alignment/heading [deg]
    unaligned_sigma_deg: 180.0         # yaw sigma given in alignment/heading until the ... [deg]
    index_retry_s: 5.0                 # a refused or unreachable platform/index is tried ... [s]
    index_reply_timeout_s: 2.0         # a platform/index call without a reply after this ... [s]
    index_attempts: 3                  # platform/index calls before the turn is given up
    sensor_frame_id: platform          # frame_id the tilt and velocity messages must carry
