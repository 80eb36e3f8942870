# Strapdown gyrocompassing, navigation grade (FOG): a parked vehicle at 45 deg, one 180 deg
# rotation at 60 s.  Read by the strapdown model and estimators (core/strapdown/params.py):
# the same names describe the IMU to both.  Rates in deg/h, noise densities in deg/sqrt(h)
# and m/s/sqrt(h), biases in deg/h and micro-g.
/**:
  ros__parameters:
    input: imu              # the alignment node aligns the IMU on imu/data_raw (not the platform)
    latitude_deg: 45.0
    height_m: 0.0
    gyro_bias_deg_h: 0.005
    gyro_arw_deg_rt_h: 0.002
    gyro_bias_instability_deg_h: 0.001
    gyro_bias_tau_s: 300.0
    gyro_scale_factor_ppm: 5.0
    gyro_misalignment_urad: 5.0
    accel_bias_ug: 25.0
    accel_vrw_m_s_rt_h: 0.003
    sample_rate_hz: 100.0
    rotation_count: 1
    rotation_time_s: 60.0
    rotation_angle_deg: 180.0
    rotation_rate_deg_s: 20.0
    coarse_time_s: 60.0
    filter_step_s: 1.0
    aligned_sigma_deg: 0.1
    duration_s: 900.0
