# The paper's headline case (Meleshko et al. 2007; DESIGN.md §1): these are the
# PlatformParams defaults written out.  `/**` applies to every node, so the simulator
# and the alignment node read the same latitude, loop gains, drift model and step.
# Units are in the names (deg, deg/h, arcmin, ...); floats carry a decimal point
# because ROS parameters are typed.  Simulator options (real_time_factor,
# duration_s, ...) are not set here: give them with -p or in the launch file
# (duration_s is also an alignment parameter, so it must not go under `/**`).
/**:
  ros__parameters:
    latitude_deg: 60.0
    vehicle_heading_deg: 30.0          # mean course, clockwise from true north
    initial_tilt_x_deg: 2.0
    initial_tilt_y_deg: 2.0
    initial_azimuth_error_deg: 0.0
    drift_x_deg_h: 3.0
    drift_y_deg_h: 3.0                 # the paper's Kalman case uses -3.0
    drift_z_deg_h: 0.3                 # uncompensated azimuth drift
    random_drift_sigma_deg_h: 0.01
    random_drift_mu_per_s: 0.01
    accel_bias_g: 1.0e-5
    k_u: 250.0
    k_n_m_s: 200000.0
    tilt_noise_rad: 1.0e-6
    velocity_noise_m_s: 0.1
    swing_amplitude_deg: 1.0
    swing_period_s: 8.0
    swing_phase_deg: 0.0               # phase at t = 0 (the Monte Carlo draws it per run)
    azimuth_stabilisation_tau_s: 30.0
    indexing_error_arcmin: 3.5         # angle sensor + servo
    gimbal_noise_arcmin: 0.1
    slew_rate_deg_s: 10.0
    step_s: 0.5                        # the paper's Kalman case uses 1.0
    seed: 1
