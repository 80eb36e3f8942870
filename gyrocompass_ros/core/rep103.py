"""True heading <-> REP-103 ENU orientation (numpy only, no rclpy).

A heading (azimuth) is measured clockwise from true north; REP-103 yaw is measured
counter-clockwise from east about the up axis (ENU), so ``yaw = pi/2 - heading``.
Quaternions are ``(x, y, z, w)`` as in ``geometry_msgs/Quaternion``; the vehicle is
taken level (roll = pitch = 0), so only ``z`` and ``w`` are non-zero.  Every function
accepts scalars or arrays.
"""
from __future__ import annotations

import numpy as np


def heading_to_yaw(heading):
    """REP-103 yaw [rad, in (-pi, pi]] of a true heading [rad, clockwise from north]."""
    yaw = np.pi / 2 - np.asarray(heading, dtype=float)
    return np.pi - np.mod(np.pi - yaw, 2.0 * np.pi)


def yaw_to_heading(yaw):
    """True heading [rad, in [0, 2 pi)] of a REP-103 yaw [rad, counter-clockwise from east]."""
    return np.mod(np.pi / 2 - np.asarray(yaw, dtype=float), 2.0 * np.pi)


def heading_to_quaternion(heading) -> np.ndarray:
    """ENU orientation quaternion ``(x, y, z, w)`` of a level vehicle with this heading.

    Returns an array of shape ``heading.shape + (4,)``; ``w >= 0``.
    """
    half = heading_to_yaw(heading) / 2.0
    zeros = np.zeros_like(half)
    return np.stack([zeros, zeros, np.sin(half), np.cos(half)], axis=-1)


def quaternion_to_heading(q) -> np.ndarray:
    """True heading [rad, in [0, 2 pi)] of an ENU quaternion ``(x, y, z, w)`` (yaw part)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = np.moveaxis(q, -1, 0)
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw_to_heading(yaw)
