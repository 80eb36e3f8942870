"""``sensor_msgs/Imu`` in its CDR form, many messages at a time (numpy only, no rclpy).

At 200 Hz and 50x real time a node takes 10,000 IMU messages a second; building and reading
one Python message object each costs more than the rest of the node.  The simulator publishes
the serialized bytes (``Publisher.publish(bytes)``) that :func:`encode_imu` makes for a whole
block at once, and the alignment node takes them raw and reads a whole batch with
:func:`decode_imu`.  The layout is the one rclpy (rosidl's typesupport) writes, little endian
(``test/core/test_strapdown_wire.py`` checks both directions against rclpy's own
``serialize_message``/``deserialize_message``)::

    0   encapsulation (00 01 00 00: CDR, little endian)
    4   header.stamp.sec int32, header.stamp.nanosec uint32
    12  header.frame_id: uint32 length (with the NUL), the bytes, NUL
        padding to 8 (counted from byte 4)
        orientation xyzw, orientation_covariance[9], angular_velocity xyz,
        angular_velocity_covariance[9], linear_acceleration xyz,
        linear_acceleration_covariance[9]: 37 float64
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_DOUBLES = 37
ORIENTATION, ORIENTATION_COV = slice(0, 4), slice(4, 13)
GYRO, GYRO_COV = slice(13, 16), slice(16, 25)
ACCEL, ACCEL_COV = slice(25, 28), slice(28, 37)
HEADER = b'\x00\x01\x00\x00'


def _doubles_offset(frame_len: int) -> int:
    """Byte offset of the first float64 for a frame_id of ``frame_len`` bytes (no NUL)."""
    end = 16 + frame_len + 1                    # after the string and its NUL
    return 4 + (-(-(end - 4) // 8)) * 8         # aligned to 8 from the end of the encapsulation


def imu_size(frame_id: str) -> int:
    """Bytes of one serialized message with this frame."""
    return _doubles_offset(len(frame_id.encode())) + 8 * N_DOUBLES


@dataclass
class ImuBatch:
    """``n`` decoded messages.

    Attributes
    ----------
    stamp_ns : ndarray (n,) int64
    frame_id : list of str (n)
    values : ndarray (n, 37) float64, the message's doubles in order (the slices of this module)
    malformed : int, messages that were not a readable ``sensor_msgs/Imu`` (left out)
    """
    stamp_ns: np.ndarray
    frame_id: list
    values: np.ndarray
    malformed: int = 0

    def __len__(self) -> int:
        return int(self.stamp_ns.size)

    @property
    def gyro(self) -> np.ndarray:
        return self.values[:, GYRO]

    @property
    def accel(self) -> np.ndarray:
        return self.values[:, ACCEL]


def decode_imu(messages) -> ImuBatch:
    """Read serialized ``sensor_msgs/Imu`` messages (bytes each); the ones of one frame length
    are read as one array.  A message too short, of another encapsulation or with a frame
    length that does not fit is counted in ``malformed`` and left out."""
    n = len(messages)
    fast = _decode_uniform(messages)
    if fast is not None:
        return fast
    stamps = np.empty(n, np.int64)
    values = np.empty((n, N_DOUBLES))
    frames: list = []
    keep = np.zeros(n, bool)
    groups: dict[int, list[int]] = {}
    cache: dict[bytes, str] = {}
    for i, m in enumerate(messages):
        if len(m) < 16 or m[:4] != HEADER:
            frames.append('')
            continue
        length = int.from_bytes(m[12:16], 'little')
        if length < 1 or _doubles_offset(length - 1) + 8 * N_DOUBLES != len(m):
            frames.append('')
            continue
        raw = m[16:16 + length - 1]
        frame = cache.get(raw)
        if frame is None:
            frame = cache[raw] = raw.decode('utf-8', 'replace')
        frames.append(frame)
        groups.setdefault(len(m), []).append(i)
        keep[i] = True
    for size, idx in groups.items():
        buf = np.frombuffer(b''.join(messages[i] for i in idx), np.uint8).reshape(len(idx), size)
        head = buf[:, 4:12].copy().view('<i4').reshape(len(idx), 2)
        stamps[idx] = head[:, 0].astype(np.int64) * 1_000_000_000 + head[:, 1].view('<u4').astype(np.int64)
        off = size - 8 * N_DOUBLES
        values[idx] = buf[:, off:].copy().view('<f8').reshape(len(idx), N_DOUBLES)
    malformed = int(n - keep.sum())
    if malformed:
        stamps, values = stamps[keep], values[keep]
        frames = [f for f, k in zip(frames, keep) if k]
    return ImuBatch(stamps, frames, values, malformed)


def _decode_uniform(messages) -> ImuBatch | None:
    """The common case at one array operation a field: every message of one length and one frame
    (a driver's stream); None when they are not (then :func:`decode_imu` reads them one by one)."""
    n = len(messages)
    if n == 0:
        return ImuBatch(np.empty(0, np.int64), [], np.empty((0, N_DOUBLES)), 0)
    first = messages[0]
    size = len(first)
    if size < 16 or first[:4] != HEADER:
        return None
    length = int.from_bytes(first[12:16], 'little')
    if length < 1 or _doubles_offset(length - 1) + 8 * N_DOUBLES != size:
        return None
    joined = b''.join(messages)
    if len(joined) != n * size:
        return None
    buf = np.frombuffer(joined, np.uint8).reshape(n, size)
    prefix = buf[:, :16]
    head = np.frombuffer(first[:16], np.uint8)
    frame = buf[:, 16:16 + length]
    # the same encapsulation and frame length, and the same frame bytes, in every message
    if not (np.array_equal(prefix[:, :4], np.broadcast_to(head[:4], (n, 4)))
            and np.array_equal(prefix[:, 12:16], np.broadcast_to(head[12:16], (n, 4)))
            and np.array_equal(frame, np.broadcast_to(frame[0], frame.shape))):
        return None
    sec = prefix[:, 4:8].copy().view('<i4').ravel().astype(np.int64)
    nsec = prefix[:, 8:12].copy().view('<u4').ravel().astype(np.int64)
    values = buf[:, size - 8 * N_DOUBLES:].copy().view('<f8').reshape(n, N_DOUBLES)
    name = bytes(frame[0, :-1]).decode('utf-8', 'replace')
    return ImuBatch(sec * 1_000_000_000 + nsec, [name] * n, values, 0)


def encode_imu(stamp_ns, frame_id: str, gyro, accel, gyro_cov=None, accel_cov=None,
               orientation_cov0: float = -1.0) -> list[bytes]:
    """Serialized ``sensor_msgs/Imu`` of every sample: REP-145 rates [rad/s] and specific force
    [m/s^2] in ``frame_id``, no orientation (``orientation_covariance[0] = orientation_cov0``,
    -1: not provided), the covariances (9 each, row major) the same for every message."""
    stamp_ns = np.asarray(stamp_ns, np.int64)
    n = stamp_ns.size
    fb = frame_id.encode()
    off = _doubles_offset(len(fb))
    size = off + 8 * N_DOUBLES
    buf = np.zeros((n, size), np.uint8)
    buf[:, :4] = np.frombuffer(HEADER, np.uint8)
    sec, nsec = np.divmod(stamp_ns, 1_000_000_000)
    head = np.empty((n, 3), '<u4')
    head[:, 0] = sec.astype('<i4').view('<u4')
    head[:, 1] = nsec.astype('<u4')
    head[:, 2] = len(fb) + 1
    buf[:, 4:16] = head.view(np.uint8).reshape(n, 12)
    buf[:, 16:16 + len(fb)] = np.frombuffer(fb, np.uint8)
    vals = np.zeros((n, N_DOUBLES))
    vals[:, 3] = 1.0                                   # a unit quaternion, marked not provided
    vals[:, 4] = orientation_cov0
    vals[:, GYRO] = gyro
    vals[:, ACCEL] = accel
    if gyro_cov is not None:
        vals[:, GYRO_COV] = np.asarray(gyro_cov, float).ravel()
    if accel_cov is not None:
        vals[:, ACCEL_COV] = np.asarray(accel_cov, float).ravel()
    buf[:, off:] = vals.astype('<f8').view(np.uint8).reshape(n, 8 * N_DOUBLES)
    return [row.tobytes() for row in buf]
