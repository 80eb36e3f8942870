"""``analyze`` for a bag of a parked strapdown IMU: any driver's ``sensor_msgs/Imu`` recording.

The IMU topic (``--imu-topic`` when the bag has several) goes message by message through the
one input path of the strapdown estimators (:class:`~gyrocompass_ros.core.strapdown.imu.ImuGate`:
non-finite, implausible, duplicate and out-of-order readings are counted and left out), in
blocks of the filter step, to both strapdown estimators (``strapdown_coarse``,
``strapdown_kalman``: the code the Monte Carlo runs).  The site's latitude is required
(``--latitude-deg``); the sensor grade comes from ``--params-file`` (a
``config/strapdown_*.yaml``; the navigation grade's by default) and the sample rate from the
stamps.  With ``sim/truth/heading`` in the bag (the simulator's truth, REP-103) every estimate
is compared with it.

The report: per method the final heading, its sigma, whether aligned (and when), and the error
against the truth; ``--json`` prints one JSON object instead (``methods``: per method
``heading_deg``, ``sigma_deg``, ``aligned``).  The Allan deviation of the gyros and the
accelerometers (allantools, overlapping) is plotted to ``allan_deviation.png`` with the grade it
implies: the angle random walk ``N`` (the gyro's deviation at 1 s), the bias instability (the
flat floor / 0.664) and the velocity random walk, each against the grades of ``config/``.
The command's branch that prints it is ``analysis.cli.analyze.strapdown_main``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...bag import BagError, BagReader
from ...core.rep103 import quaternion_to_heading
from ...core.schema import load_yaml
from ...core.strapdown.estimators import make_strapdown
from ...core.strapdown.imu import ImuGate
from ...core.strapdown.params import RT_H, STRAPDOWN_METHODS, UG, StrapdownAlignmentParams
from ...core.units import DEG, DEG_PER_H

IMU_TYPE = 'sensor_msgs/msg/Imu'
# the grades of config/ (gyro bias instability [deg/h], ARW [deg/sqrt(h)]): the implied grade is
# the best one whose figures the IMU meets within a factor of three
GRADES = (('navigation', 0.005, 0.002), ('tactical', 1.0, 0.1), ('MEMS', 10.0, 0.3))


def imu_topics(topics: dict) -> list[str]:
    """The bag's ``sensor_msgs/Imu`` topics that are IMU readings (not a heading output or truth)."""
    return sorted(t for t, kind in topics.items() if kind == IMU_TYPE and not t.endswith('heading'))


def has_imu(path) -> bool:
    """Whether the bag holds IMU readings (and no platform sensors): the strapdown case."""
    with BagReader(path) as reader:
        kinds = {t: m.msgtype for t, m in reader.topics.items()}
    return bool(imu_topics(kinds)) and not any(t.endswith('/platform/tilt') for t in kinds)


@dataclass
class ImuRecording:
    path: Path
    topic: str
    t: np.ndarray                 # (n,) stamps [s]
    gyro: np.ndarray              # (n, 3) rad/s
    accel: np.ndarray             # (n, 3) m/s^2
    frame_id: str
    rejected: dict
    truth_t: np.ndarray | None = None
    truth_heading: np.ndarray | None = None

    @property
    def rate_hz(self) -> float:
        return 1.0 / float(np.median(np.diff(self.t))) if self.t.size > 1 else math.nan


def read_imu(path, topic: str | None = None) -> ImuRecording:
    """The IMU readings of ``topic`` (the bag's only Imu topic when omitted), checked by the gate."""
    with BagReader(path) as reader:
        kinds = {t: m.msgtype for t, m in reader.topics.items()}
        found = imu_topics(kinds)
        if topic is None:
            if len(found) != 1:
                raise BagError(f'{path}: {"no" if not found else "several"} sensor_msgs/Imu topics '
                               f'({", ".join(found) or "none"}); choose one with --imu-topic')
            topic = found[0]
        elif kinds.get(topic) != IMU_TYPE:
            raise BagError(f'{path}: no sensor_msgs/Imu topic {topic} (has {", ".join(found) or "none"})')
        truth = [t for t in kinds if t.endswith('sim/truth/heading') and kinds[t] == IMU_TYPE]
        gate = ImuGate(1000.0, 1e9)          # checks only; the blocks are cut later
        t, w, f, frame = [], [], [], ''
        tt, th = [], []
        for name, _, _, msg in reader.decoded_messages([topic] + truth[:1]):
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if name != topic:
                q = msg.orientation
                tt.append(stamp * 1e-9)
                th.append(float(quaternion_to_heading(np.array([q.x, q.y, q.z, q.w]))))
                continue
            a, v = msg.angular_velocity, msg.linear_acceleration
            before = sum(gate.rejected.values())
            gate.offer(stamp, msg.header.frame_id, (a.x, a.y, a.z), (v.x, v.y, v.z))
            if sum(gate.rejected.values()) == before:
                t.append(stamp * 1e-9)
                w.append((a.x, a.y, a.z))
                f.append((v.x, v.y, v.z))
                frame = msg.header.frame_id
    if len(t) < 2:
        raise BagError(f'{path}: fewer than two usable readings on {topic}')
    return ImuRecording(Path(path), topic, np.array(t), np.array(w), np.array(f), frame, dict(gate.rejected),
                        np.array(tt) if tt else None, np.array(th) if th else None)


def run_methods(rec: ImuRecording, ap: StrapdownAlignmentParams, methods=STRAPDOWN_METHODS) -> dict:
    """Each method over the recording: ``{method: {heading_deg, sigma_deg, aligned, ...}}``."""
    out = {}
    n = max(1, int(round(ap.filter_step_s * rec.rate_hz)))
    for m in methods:
        start = time.perf_counter()
        est = make_strapdown(ap, 1, m)
        for k in range(0, rec.t.size, n):
            est.update_sample(_block(rec, k, k + n))
        heading = float(est.platform_azimuth[0])
        sigma = float(est.azimuth_sigma[0])
        res = dict(heading_deg=math.degrees(heading) % 360.0 if math.isfinite(heading) else None,
                   sigma_deg=math.degrees(sigma), aligned=est.time_aligned is not None,
                   time_aligned_s=est.time_aligned, time_s=float(est.elapsed), restarts=est.restarts,
                   rotations=est.rotations, wall_s=time.perf_counter() - start)
        if rec.truth_heading is not None and math.isfinite(heading):
            k = int(np.argmin(np.abs(rec.truth_t - est.t)))
            res['truth_deg'] = math.degrees(rec.truth_heading[k]) % 360.0
            res['error_deg'] = math.degrees(math.remainder(heading - rec.truth_heading[k], 2 * math.pi))
        out[m] = res
    return out


def _block(rec, a, b):
    from ...core.strapdown.imu import ImuBlock
    return ImuBlock(rec.t[a:b], rec.gyro[None, a:b], rec.accel[None, a:b])


# ---------------------------------------------------------------- Allan deviation
def allan(rec: ImuRecording) -> dict:
    """Overlapping Allan deviation of each gyro and accelerometer axis (allantools) and the figures
    it implies: ARW ``N`` [deg/sqrt(h)] (gyro deviation at 1 s), gyro bias instability [deg/h]
    (floor / 0.664), VRW [m/s/sqrt(h)] and accelerometer bias instability [ug], and the grade."""
    import allantools
    rate = rec.rate_hz
    a, b = still_segment(rec)
    out = {'rate_hz': rate, 'gyro': [], 'accel': [], 'segment_s': (float(rec.t[a] - rec.t[0]),
                                                                    float(rec.t[b - 1] - rec.t[0]))}
    for key, data in (('gyro', rec.gyro[a:b]), ('accel', rec.accel[a:b])):
        for axis in range(3):
            x = data[:, axis] - np.mean(data[:, axis])
            taus, adev, _, _ = allantools.oadev(x, rate=rate, data_type='freq', taus='octave')
            keep = np.asarray(taus) <= (b - a) / rate / 5.0      # at least five averages per tau
            out[key].append((np.asarray(taus)[keep], np.asarray(adev)[keep]))
    figures = {}
    at1 = [float(np.interp(0.0, np.log(t), np.log(a))) for t, a in out['gyro']]
    figures['gyro_arw_deg_rt_h'] = float(np.exp(np.mean(at1)) / DEG * RT_H)
    figures['gyro_bias_instability_deg_h'] = float(np.mean([np.min(a) for _, a in out['gyro']]) / 0.664
                                                   / DEG_PER_H)
    at1 = [float(np.interp(0.0, np.log(t), np.log(a))) for t, a in out['accel']]
    figures['accel_vrw_m_s_rt_h'] = float(np.exp(np.mean(at1)) * RT_H)
    figures['accel_bias_instability_ug'] = float(np.mean([np.min(a) for _, a in out['accel']]) / 0.664 / UG)
    # no floor within the span (the deviation still falls at the longest tau): an upper bound only
    figures['bias_instability_is_bound'] = bool(all(np.argmin(a) == a.size - 1 for _, a in out['gyro']))
    bi = None if figures['bias_instability_is_bound'] else figures['gyro_bias_instability_deg_h']
    figures['grade'] = implied_grade(bi, figures['gyro_arw_deg_rt_h'])
    figures['span_s'] = float(rec.t[b - 1] - rec.t[a])
    out['figures'] = figures
    return out


def still_segment(rec: ImuRecording) -> tuple[int, int]:
    """The longest run of readings without a rotation (the rate within 1 deg/s of its median):
    the Allan deviation is the sensors' only where the IMU does not turn."""
    dev = np.linalg.norm(rec.gyro - np.median(rec.gyro, axis=0), axis=1)
    still = dev < 1.0 * DEG
    best, start = (0, rec.t.size), None
    best_len = -1
    for k, s in enumerate(np.append(still, False)):
        if s and start is None:
            start = k
        elif not s and start is not None:
            if k - start > best_len:
                best, best_len = (start, k), k - start
            start = None
    return best


def implied_grade(bias_instability_deg_h, arw_deg_rt_h: float) -> str:
    """The best grade of ``GRADES`` whose bias instability and ARW the IMU meets within 3x (the ARW
    alone when the recording is too short to show the bias instability's floor: ``None``)."""
    for name, bi, arw in GRADES:
        if (bias_instability_deg_h is None or bias_instability_deg_h <= 3 * bi) and arw_deg_rt_h <= 3 * arw:
            return name
    return 'below MEMS'


def plot_allan(out: Path, result: dict) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    fg = result['figures']
    for ax, key, scale, unit in ((axes[0], 'gyro', 1 / DEG_PER_H, 'deg/h'), (axes[1], 'accel', 1 / UG, 'ug')):
        for axis, (t, a) in zip('xyz', result[key]):
            ax.loglog(t, a * scale, label=axis)
        ax.set_xlabel('averaging time [s]')
        ax.set_ylabel(f'Allan deviation [{unit}]')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend()
    bound = '<= ' if fg['bias_instability_is_bound'] else ''
    axes[0].set_title(f"gyros: N {fg['gyro_arw_deg_rt_h']:.3g} deg/sqrt(h), bias instability {bound}"
                      f"{fg['gyro_bias_instability_deg_h']:.3g} deg/h -> {fg['grade']}", fontsize=9)
    axes[1].set_title(f"accelerometers: VRW {fg['accel_vrw_m_s_rt_h']:.3g} m/s/sqrt(h), bias instability "
                      f"{fg['accel_bias_instability_ug']:.3g} ug", fontsize=9)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / 'allan_deviation.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------- command line
def params_for(rec: ImuRecording, params_file: str | None, latitude_deg: float) -> StrapdownAlignmentParams:
    values = dict(load_yaml(params_file, 'alignment')) if params_file else {}
    values.update(latitude_deg=latitude_deg, sample_rate_hz=round(rec.rate_hz, 6))
    return StrapdownAlignmentParams.from_mapping(values, unknown='ignore')


def report(rec: ImuRecording, results: dict, allan_result: dict | None) -> str:
    lines = [f'bag {rec.path}: {rec.t.size} IMU readings on {rec.topic} (frame {rec.frame_id or "-"}) over '
             f'{rec.t[-1] - rec.t[0]:.1f} s at {rec.rate_hz:.1f} Hz'
             + (f"; left out: {', '.join(f'{n} {k}' for k, n in rec.rejected.items())}"
                if rec.rejected else '')]
    lines.append(f'{"method":18} {"heading":>9} {"sigma":>8} {"error":>8} {"aligned":>8}  {"at [s]":>7}')
    for m, r in results.items():
        h = '-' if r['heading_deg'] is None else f"{r['heading_deg']:9.3f}"
        e = f"{r['error_deg']:+8.3f}" if 'error_deg' in r else f'{"-":>8}'
        at = '-' if r['time_aligned_s'] is None else f"{r['time_aligned_s']:.1f}"
        lines.append(f"{m:18} {h:>9} {r['sigma_deg']:8.3f} {e} {str(r['aligned']).lower():>8}  {at:>7}")
    if allan_result:
        fg = allan_result['figures']
        lines.append(f"Allan deviation ({fg['span_s']:.0f} s): gyro N {fg['gyro_arw_deg_rt_h']:.3g} "
                     'deg/sqrt(h), '
                     f"bias instability {'<= ' if fg['bias_instability_is_bound'] else ''}"
                     f"{fg['gyro_bias_instability_deg_h']:.3g} deg/h; accelerometer VRW "
                     f"{fg['accel_vrw_m_s_rt_h']:.3g} m/s/sqrt(h), bias instability "
                     f"{fg['accel_bias_instability_ug']:.3g} ug -> {fg['grade']} grade")
    return '\n'.join(lines)


# ---------------------------------------------------------------- a bag from the model
def write_model_bag(path, p, duration_s: float, topic: str = '/imu/data', frame_id: str = 'imu_link',
                    truth: bool = True) -> Path:
    """A rosbag2 bag of the model's readings as a driver records them: ``sensor_msgs/Imu`` per
    REP-145 (rates in rad/s, specific force in m/s^2 in ``frame_id``, no orientation:
    ``orientation_covariance[0] = -1``) and, with ``truth``, ``/sim/truth/heading`` (REP-103)."""
    from ...bag import BagWriter
    from ...bag.writer import jazzy_typestore
    from ...core.rep103 import heading_to_quaternion
    from ...core.strapdown.model import StrapdownModel
    if p.imu_output != 'rate':
        raise ValueError('a sensor_msgs/Imu bag carries rates: imu_output must be rate')
    store = jazzy_typestore()
    T = store.types
    model = StrapdownModel([p])
    n = int(round(duration_s * p.sample_rate_hz)) + 1
    blk = model.block(n)
    cov = np.zeros(9)
    no = np.zeros(9)
    no[0] = -1.0
    with BagWriter(path) as writer:
        writer.add_topic(topic, IMU_TYPE)
        if truth:
            writer.add_topic('/sim/truth/heading', IMU_TYPE)
        for k in range(n):
            ns = int(round(blk.t[k] * 1e9))
            header = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=ns // 10**9,
                                                                                   nanosec=ns % 10**9),
                                              frame_id=frame_id)
            w, f = blk.gyro[0, k], blk.accel[0, k]
            msg = T['sensor_msgs/msg/Imu'](
                header=header, orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=no,
                angular_velocity=T['geometry_msgs/msg/Vector3'](x=w[0], y=w[1], z=w[2]),
                angular_velocity_covariance=cov,
                linear_acceleration=T['geometry_msgs/msg/Vector3'](x=f[0], y=f[1], z=f[2]),
                linear_acceleration_covariance=cov)
            writer.write(topic, ns, store.serialize_cdr(msg, IMU_TYPE))
            if truth and k % 10 == 0:
                q = heading_to_quaternion(blk.truth_heading[0, k])
                th = T['sensor_msgs/msg/Imu'](
                    header=T['std_msgs/msg/Header'](stamp=header.stamp, frame_id='base_link'),
                    orientation=T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3]),
                    orientation_covariance=cov,
                    angular_velocity=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    angular_velocity_covariance=no,
                    linear_acceleration=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    linear_acceleration_covariance=no)
                writer.write('/sim/truth/heading', ns, store.serialize_cdr(th, IMU_TYPE))
    return Path(path)
