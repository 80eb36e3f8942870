"""Units and physical constants, SI (numpy-free; no rclpy).

Multiply by a unit to get SI: ``30 * DEG`` is 30 degrees in radians, ``3 * DEG_PER_H``
a drift of 3 deg/h in rad/s.
"""
import math

DEG = math.pi / 180.0
ARCMIN = DEG / 60.0
DEG_PER_H = DEG / 3600.0
EARTH_RATE = 7.2921151e-5      # rad/s
EARTH_RADIUS = 6371000.0       # m (mean radius; the paper does not state its R)
GRAVITY = 9.80665              # m/s^2
