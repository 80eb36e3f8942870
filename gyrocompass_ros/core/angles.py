"""Angle conventions: wrapping, and headings in degrees (numpy only, no rclpy).

The REP-103 conversions (heading <-> ENU yaw and quaternion) are in
:mod:`gyrocompass_ros.core.rep103`.
"""
from __future__ import annotations

import math

import numpy as np


def heading_deg(heading_rad: float) -> float:
    """Degrees clockwise from true north in [0, 360) (rounding never gives 360)."""
    deg = math.degrees(heading_rad) % 360.0
    return 0.0 if deg >= 360.0 else deg


def wrap_pi(angle):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
