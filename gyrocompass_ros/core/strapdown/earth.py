"""The Earth a parked strapdown IMU sees: WGS84 normal gravity and Earth rate in NED.

Normal gravity is Somigliana's closed form on the WGS84 ellipsoid with the linear
free-air correction ``1 - 2 h / a`` (the model ``pyins.earth.gravity`` uses, so that the
two simulators can be compared reading for reading); it includes the centrifugal
acceleration, so a parked IMU's specific force is ``[0, 0, -g]`` in NED.  The Earth rate
is the project's :data:`~gyrocompass_ros.core.units.EARTH_RATE` (7.2921151e-5 rad/s);
pyins uses 7.292115e-5 rad/s (1.4e-8 relative less), which callers may pass instead.
"""
from __future__ import annotations

import numpy as np

from ..units import EARTH_RATE

A_WGS84 = 6378137.0                 # m, semi-major axis
E2_WGS84 = 6.6943799901413e-3       # squared eccentricity
G_EQUATOR = 9.7803253359            # m/s^2, normal gravity at the equator
G_POLE = 9.8321849378               # m/s^2, at the pole
_K = (1.0 - E2_WGS84) ** 0.5 * G_POLE / G_EQUATOR - 1.0


def normal_gravity(latitude_rad, height_m=0.0):
    """Magnitude of normal gravity [m/s^2] at geodetic latitude and height (Somigliana,
    linear free-air correction)."""
    s2 = np.sin(latitude_rad) ** 2
    free_air = 1.0 - 2.0 * np.asarray(height_m) / A_WGS84
    return G_EQUATOR * (1.0 + _K * s2) / np.sqrt(1.0 - E2_WGS84 * s2) * free_air


def earth_rate_n(latitude_rad, rate: float = EARTH_RATE) -> np.ndarray:
    """Earth rate in NED, ``rate [cos lat, 0, -sin lat]``, shape ``lat.shape + (3,)``."""
    lat = np.asarray(latitude_rad, float)
    return np.stack([rate * np.cos(lat), np.zeros_like(lat), -rate * np.sin(lat)], axis=-1)
