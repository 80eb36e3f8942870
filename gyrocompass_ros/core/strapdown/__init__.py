"""Strapdown gyrocompassing (DESIGN.md §8): a parked strapdown IMU, batched over runs, and the
estimators that find north with it.

* :mod:`.params` -- the schemas (``StrapdownParams``: the IMU, its grade and the scenario;
  ``StrapdownAlignmentParams``: the alignment);
* :mod:`.earth`, :mod:`.rotations` -- WGS84 normal gravity, Earth rate, ZYX Euler angles;
* :mod:`.model` -- the IMU readings (rates or increments) with their errors;
* :mod:`.imu` -- ``ImuBlock`` (what the estimators consume) and ``ImuGate`` (Imu messages into blocks).
"""
