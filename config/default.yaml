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
    azimuth_stabilisation_tau_s: 30.0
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
    # duration_s is also an alignment parameter: set the simulator's in the launch
    # file or with -p (0 = run forever).
