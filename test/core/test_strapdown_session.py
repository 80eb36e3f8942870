"""The strapdown session without ROS (``core/strapdown/session.py``): the wire form against
rclpy's, the vectorised input gate against the message-by-message one, a commanded rotation of
the model, the REP-103 orientation, and a live driver's quirks -- each with a clear status and
never a heading off by more than 4 of its sigmas."""
import math

import numpy as np
import pytest

from gyrocompass_ros.core.alignment_status import ERROR, OK, WARN
from gyrocompass_ros.core.strapdown.imu import ImuGate
from gyrocompass_ros.core.strapdown.model import StrapdownModel
from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from gyrocompass_ros.core.strapdown.rotations import euler_to_dcm
from gyrocompass_ros.core.strapdown.session import (ImuInputParams, StrapdownSession, rep103_quaternion)
from gyrocompass_ros.core.strapdown.wire import decode_imu, encode_imu
from gyrocompass_ros.core.units import DEG

RATE = 200.0


def stream(p: StrapdownParams, seconds: float, chunk: int = 100, command_at=None):
    """The model's readings in chunks: ``(stamps_ns, gyro, accel, truth heading at the end)``."""
    model = StrapdownModel(p)
    for _ in range(int(round(seconds * p.sample_rate_hz / chunk))):
        if command_at is not None and abs(model.k * model.h - command_at) < 0.5 * model.h * chunk:
            model.command_rotation()
        blk = model.block(chunk)
        yield np.round(blk.t * 1e9).astype(np.int64), blk.gyro[0], blk.accel[0], blk.truth_heading[0]


def run(session, chunks, frame='imu_link', mutate=None, cov=None):
    """Feed ``chunks`` through the wire form; returns ``[(estimate, truth heading)]``."""
    out = []
    for k, (stamps, w, f, truth) in enumerate(chunks):
        if mutate is not None:
            stamps, w, f = mutate(k, stamps.copy(), w.copy(), f.copy())
        msgs = encode_imu(stamps, frame(k) if callable(frame) else frame, w, f,
                          *(cov if cov is not None else (np.eye(3) * 1e-8, np.eye(3) * 1e-6)))
        for e in session.offer(decode_imu(msgs)):
            out.append((e, truth[-1]))
    return out


def errors_in_sigma(pairs):
    return np.array([abs(math.remainder(e.heading - truth, 2 * math.pi)) / e.sigma for e, truth in pairs])


def make(**input_options):
    ap = StrapdownAlignmentParams(sample_rate_hz=RATE)
    return StrapdownSession(ap, ImuInputParams(input='imu', **input_options))


# ------------------------------------------------------------------ the wire form
def test_wire_form_is_rclpys():
    pytest.importorskip('rclpy')
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu

    rng = np.random.default_rng(5)
    stamps = np.array([0, 1, 1_999_999_999, 5 * 10**9 + 7, 2**40])
    for frame in ('imu_link', '', 'a', 'abcdefg', 'abcdefgh'):          # every padding
        w, f = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
        for k, data in enumerate(encode_imu(stamps, frame, w, f, np.arange(9.0), -np.arange(9.0))):
            msg = deserialize_message(data, Imu)
            assert msg.header.frame_id == frame
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamps[k]
            assert (msg.angular_velocity.x, msg.linear_acceleration.z) == (w[k, 0], f[k, 2])
            assert msg.orientation_covariance[0] == -1.0 and msg.orientation.w == 1.0
            assert list(msg.angular_velocity_covariance) == list(range(9))
        back = decode_imu([serialize_message(deserialize_message(d, Imu)) for d in
                           encode_imu(stamps, frame, w, f)] + [b'\x00\x01\x00\x00short'])
        assert back.malformed == 1 and back.frame_id == [frame] * 5
        assert np.array_equal(back.stamp_ns, stamps) and np.array_equal(back.gyro, w)
        assert np.array_equal(back.accel, f)


def test_uniform_and_mixed_batches_decode_alike():
    """A driver's stream (one frame: read as whole arrays) and a mixed one (read one by one) give
    the same values; a frame that changes inside a batch is kept per message."""
    rng = np.random.default_rng(8)
    stamps = np.arange(6) * 5_000_000
    w, f = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    one = decode_imu(encode_imu(stamps, 'imu_link', w, f))
    mixed = decode_imu(encode_imu(stamps[:3], 'imu_link', w[:3], f[:3])
                       + encode_imu(stamps[3:], 'imu_linj', w[3:], f[3:]))
    assert one.frame_id == ['imu_link'] * 6 and mixed.frame_id == ['imu_link'] * 3 + ['imu_linj'] * 3
    assert np.array_equal(one.values, mixed.values) and np.array_equal(one.stamp_ns, mixed.stamp_ns)


def test_vectorised_gate_is_the_message_by_message_gate():
    """offer_many gives offer's blocks and counts, on a stream with every kind of bad reading."""
    rng = np.random.default_rng(2)
    n = 2000
    stamps = np.cumsum(rng.choice([5_000_000, 5_000_000, 5_000_000, 0, -3_000_000, 20_000_000], n))
    w, f = rng.normal(size=(n, 3)) * 1e-3, rng.normal(size=(n, 3)) + [0, 0, -9.8]
    w[rng.integers(0, n, 20), 1] = np.nan
    f[rng.integers(0, n, 20), 2] = 1e3
    frame_ok = rng.random(n) > 0.02
    one, many = ImuGate(RATE, 1.0, 'imu_link'), ImuGate(RATE, 1.0, 'imu_link')
    frames = ['imu_link' if ok else 'x' for ok in frame_ok]
    blocks_one = [b for k in range(n) if (b := one.offer(int(stamps[k]), frames[k], w[k], f[k])) is not None]
    blocks_many = []
    for a in range(0, n, 137):
        blocks_many += many.offer_many(stamps[a:a + 137], frame_ok[a:a + 137], w[a:a + 137], f[a:a + 137])
    assert one.rejected == many.rejected and one.gaps == many.gaps and one.fed == many.fed
    assert set(one.rejected) == {'nonfinite', 'implausible', 'frame', 'duplicate', 'out_of_order'}
    assert len(blocks_one) == len(blocks_many) > 5
    for a, b in zip(blocks_one, blocks_many):
        assert np.array_equal(a.t, b.t) and np.array_equal(a.gyro, b.gyro)
        assert np.array_equal(a.accel, b.accel)


# ------------------------------------------------------------------ model, orientation
def test_commanded_rotation_turns_the_model_by_its_angle_and_is_refused_meanwhile():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, rotation_rate_deg_s=30.0, seed=4)
    model = StrapdownModel(p)
    model.block(2000)
    before = model.truth_heading([model.k * model.h])[0, 0]
    assert model.command_rotation()
    model.block(400)
    assert model.rotating().all() and not model.command_rotation()
    model.block(int(12.0 * RATE))
    assert not model.rotating().any()
    after = model.truth_heading([model.k * model.h])[0, 0]
    # the sway's yaw (0.02 deg + gusts) aside, the heading moved by the rotation's 180 deg
    assert abs(math.remainder(after - before - math.pi, 2 * math.pi)) < 0.1 * DEG
    assert model.command_rotation()                  # the next one turns back
    model.block(int(13.0 * RATE))
    back = model.truth_heading([model.k * model.h])[0, 0]
    assert abs(math.remainder(back - before, 2 * math.pi)) < 0.1 * DEG


def test_rep103_orientation_of_a_tilted_vehicle():
    """ENU quaternion of a vehicle at heading 30 deg, roll 2 deg, pitch -3 deg (NED, FRD)."""
    q = rep103_quaternion(euler_to_dcm(2 * DEG, -3 * DEG, 30 * DEG))
    x, y, z, w = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(2 * (w * y - z * x))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    # FLU: roll the same, pitch the other sign (nose up is negative about y left), yaw = 90 - heading
    assert roll == pytest.approx(2 * DEG, abs=1e-12)
    assert pitch == pytest.approx(3 * DEG, abs=1e-12)
    assert yaw == pytest.approx(60 * DEG, abs=1e-12)


# ------------------------------------------------------------------ the session
@pytest.fixture(scope='module')
def aligned_run():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)
    s = make()
    pairs = run(s, stream(p, 150.0, command_at=60.0))
    return s, pairs


def test_aligns_within_its_sigma_with_roll_and_pitch(aligned_run):
    s, pairs = aligned_run
    level, message, values = s.status()
    assert level == OK and s.result == 'aligned', message
    assert errors_in_sigma(pairs).max() < 4.0
    last = pairs[-1][0]
    assert math.degrees(last.sigma) < 0.1
    # the mean attitude is roll 0.5 deg, pitch -1 deg; the sway (0.05 deg) and gusts move it
    assert abs(math.degrees(last.roll) - 0.5) < 0.15 and abs(math.degrees(last.pitch) + 1.0) < 0.15
    assert 0 < last.roll_sigma < 0.01 * DEG
    assert values['rotations_seen'] == '1' and values['parked'] == 'yes'
    assert values['gyro_covariance'] == 'given'


def test_covariance_fields_of_zeros_or_minus_one_are_said_and_not_used():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)
    for cov, kind in (((np.zeros((3, 3)), np.zeros((3, 3))), 'unknown (all zero)'),
                      ((-np.eye(3), -np.eye(3)), 'not provided (-1)')):
        s = make()
        pairs = run(s, stream(p, 150.0, command_at=60.0), cov=cov)
        values = s.status()[2]
        assert values['gyro_covariance'] == kind and values['accel_covariance'] == kind
        assert s.result == 'aligned' and errors_in_sigma(pairs).max() < 4.0


def test_repeated_and_backward_stamps_are_rejected_and_said():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)

    def repeat(k, stamps, w, f):
        if k % 7 == 3:
            stamps[10:20] = stamps[9]                      # ten repeats
            stamps[50] = stamps[40]                        # one going back
        return stamps, w, f
    s = make()
    pairs = run(s, stream(p, 150.0, command_at=60.0), mutate=repeat)
    level, message, values = s.status()
    assert int(values['rejected_duplicate']) > 100 and int(values['rejected_out_of_order']) > 10
    assert level == WARN and 'degraded' in message, message
    assert errors_in_sigma(pairs).max() < 4.0


def test_a_rate_that_changes_restarts_at_the_measured_rate():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)

    def halve(k, stamps, w, f):                          # from 30 s every other sample is lost
        if k >= 60:
            keep = slice(k % 2, None, 2)
            return stamps[keep], w[keep], f[keep]
        return stamps, w, f
    s = make()
    pairs = run(s, stream(p, 120.0), mutate=halve)
    assert s.ap.sample_rate_hz == pytest.approx(100.0)
    assert any('rate changed from 200 Hz to 100.0 Hz' in line for _, line in s.events)
    assert s.restarts == 1 and errors_in_sigma(pairs).max() < 4.0


def test_a_rate_outside_the_schema_stops_with_an_error():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)

    def tenth(k, stamps, w, f):
        return (stamps[::20], w[::20], f[::20]) if k >= 40 else (stamps, w, f)
    s = make()
    pairs = run(s, stream(p, 60.0), mutate=tenth)
    level, message, _ = s.status()
    assert level == ERROR and 'outside' in message
    late = [e for e, _ in pairs if e.stamp_ns > 25e9]
    assert late and all(math.degrees(e.sigma) >= 180.0 for e in late)


def test_a_frame_that_does_not_match_is_an_error():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)
    s = make()
    assert run(s, stream(p, 20.0), frame='imu') == []
    level, message, values = s.status()
    assert level == ERROR and "frame 'imu' does not match imu_frame_id 'imu_link'" in message
    assert values['wrong_frame'] == 'imu'


def test_a_vehicle_that_drives_off_gets_no_heading_until_parked_again():
    """At 100 s the vehicle accelerates at 0.5 m/s^2 for 4 s, then stands again from 110 s."""
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)

    def drive(k, stamps, w, f):
        t = stamps * 1e-9
        a = np.where((t >= 100.0) & (t < 104.0), 0.5, np.where((t >= 106.0) & (t < 110.0), -0.5, 0.0))
        f[:, 0] += a                                       # forward, in the IMU's axes (no mounting)
        return stamps, w, f
    s = make()
    pairs = run(s, stream(p, 200.0, command_at=60.0), mutate=drive)
    stamps = np.array([e.stamp_ns * 1e-9 for e, _ in pairs])
    moving = [(e, tr) for e, tr in pairs if 100.5 < e.stamp_ns * 1e-9 < 120.0]
    assert moving and all(math.degrees(e.sigma) >= 180.0 and not e.aligned for e, _ in moving)
    assert errors_in_sigma(pairs).max() < 4.0
    assert any('not parked' in line for _, line in s.events)
    assert s.moving is False and s.restarts >= 1 and stamps.max() > 199.0


def test_drive_off_status_while_moving():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=0, seed=11)

    def drive(k, stamps, w, f):
        f[:, 0] += np.where(stamps * 1e-9 >= 30.0, 0.5, 0.0)     # still accelerating at the end
        return stamps, w, f
    s = make()
    run(s, stream(p, 40.0), mutate=drive)
    level, message, values = s.status()
    assert level == ERROR and message.startswith('not parked') and values['parked'] == 'no'
    assert values['phase'] == 'not parked' and s.rotation_due() is None


def test_the_rotation_plan_asks_at_its_times_and_sees_the_turn():
    p = StrapdownParams(sample_rate_hz=RATE, rotation_count=1, rotation_time_s=60.0, seed=11)
    s = make(rotation_count=1, rotation_time_s=60.0)
    chunks = stream(p, 100.0)
    due = []
    for k, chunk in enumerate(chunks):
        run(s, [chunk])
        j = s.rotation_due()
        if j is not None:
            due.append((k, j))
            s.plan.state[j] = 'asked'                      # no turntable: the user turns (the schedule does)
    assert due and due[0][1] == 0 and abs(due[0][0] * 0.5 - 60.0) <= 1.5
    assert s.plan.state == ['seen'] and s.status()[2]['rotation'] == 'all 1 seen'
