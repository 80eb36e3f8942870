"""The parked strapdown IMU, batched over runs: true rates and specific force, then errors.

Each run (a :class:`~.params.StrapdownParams`) is a vehicle parked at a latitude and
height, with its IMU mounted at a fixed rotation to it.  Its attitude to NED (ZYX: roll,
pitch, heading) is the mean plus the sway (one sine per axis), the gusts (three sines
per axis of random frequency and phase) and the rotations about the vertical (a smooth
``s - sin(2 pi s) / (2 pi)`` profile each), all analytic, so the true body rate and
specific force are exact at any time (DESIGN.md §8)::

    w_ib^b = C_bn w_ie^n + w_nb^b,      f^b = C_bn [0, 0, -g]

(``g``: WGS84 normal gravity at the run's latitude and height; the IMU sits at the
centre of the sway, so it does not move).  Readings are rates at the sample times, or
increments over each sample interval (3-point Gauss-Legendre on the exact rate: 1e-14
of an increment); then the sensor errors of the grade::

    gyro  = (I + S_g + M_g) w + b_g + b_gm(t) + ARW noise
    accel = f + b_a + VRW noise

with a turn-on bias ``b`` per axis, a first-order Gauss-Markov bias instability
``b_gm`` (discretised exactly every ``GM_EVERY`` samples, held between), scale factors ``S`` (diagonal) and
misalignments ``M`` (off-diagonal), each drawn from the run's seed.  Run ``i`` of a batch
is the same run alone (its draws and noise come from its own generators).

The samples come in blocks (:meth:`StrapdownModel.block`), the unit the estimators
consume (:class:`~.imu.ImuBlock`): one compiled loop over runs and samples.
"""
from __future__ import annotations

import numpy as np

from ..compiled import kernel

from ..units import DEG, EARTH_RATE
from .earth import normal_gravity
from .imu import ImuBlock
from .params import StrapdownParams, mount_matrix, sensor_si

N_GUST = 3                     # sines per axis
GM_EVERY = 10                  # the Gauss-Markov bias steps every 10 samples, held between
NOISE_AHEAD = 630 * 32         # normals drawn per run at a time (32 blocks of 1 s at 100 Hz)

# packed per-run parameters of the truth kernel
(_LAT, _G, _WN, _WD, _R0, _P0, _Y0, _AMP, _OMG, _PHS, _GAMP, _GOMG, _GPHS, _CBV, _ROT) = (
    0, 1, 2, 3, 4, 5, 6, 7, 10, 13, 16, 25, 34, 43, 52)
_NPRM = 58


def _pack(p: StrapdownParams, draws: np.random.Generator, earth_rate: float) -> np.ndarray:
    lat = p.latitude_deg * DEG
    v = np.zeros(_NPRM)
    v[_LAT] = lat
    v[_G] = normal_gravity(lat, p.height_m)
    v[_WN], v[_WD] = earth_rate * np.cos(lat), -earth_rate * np.sin(lat)
    v[_R0], v[_P0], v[_Y0] = p.vehicle_roll_deg * DEG, p.vehicle_pitch_deg * DEG, p.vehicle_heading_deg * DEG
    v[_AMP:_AMP + 3] = np.array([p.sway_roll_deg, p.sway_pitch_deg, p.sway_yaw_deg]) * DEG
    periods = np.array([p.sway_roll_period_s, p.sway_pitch_period_s, p.sway_yaw_period_s])
    v[_OMG:_OMG + 3] = 2 * np.pi / periods
    v[_PHS:_PHS + 3] = draws.uniform(0.0, 2 * np.pi, 3)
    v[_GAMP:_GAMP + 9] = p.gust_sigma_deg * DEG * np.sqrt(2.0 / N_GUST)
    v[_GOMG:_GOMG + 9] = 2 * np.pi * draws.uniform(0.1 * p.gust_max_hz, p.gust_max_hz, 9)
    v[_GPHS:_GPHS + 9] = draws.uniform(0.0, 2 * np.pi, 9)
    v[_CBV:_CBV + 9] = mount_matrix(p).T.ravel()
    v[_ROT:_ROT + 6] = (p.rotation_count, p.rotation_time_s, p.rotation_period_s, p.rotation_angle_deg * DEG,
                        p.rotation_duration_s, 1.0 if p.rotation_alternate else 0.0)
    return v


def _rotation_py(t, v):
    """The rotations about the vertical at ``t``: ``(angle, rate)`` [rad, rad/s]."""
    count, t1, period = v[_ROT], v[_ROT + 1], v[_ROT + 2]
    angle, dur, alt = v[_ROT + 3], v[_ROT + 4], v[_ROT + 5]
    if count <= 0 or t <= t1:
        return 0.0, 0.0
    j = int((t - t1) / period)
    if j > count - 1:
        j = int(count - 1)
    done = float(j % 2) if alt > 0.5 else float(j)
    sign = -1.0 if (alt > 0.5 and j % 2 == 1) else 1.0
    s = (t - (t1 + j * period)) / dur
    if s >= 1.0:
        return (done + sign) * angle, 0.0
    return (done * angle + sign * angle * (s - np.sin(2 * np.pi * s) / (2 * np.pi)),
            sign * angle / dur * (1.0 - np.cos(2 * np.pi * s)))


def _attitude_py(v, r, p, y, dr, dp, dy, w, f):
    """``w_ib^b``, ``f^b`` into ``w``, ``f`` from the vehicle's Euler angles and their rates."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    # columns of C_nv = Rz(y) Ry(p) Rx(r) (rows of C_vn): only rows 0 and 2 of C_nv are needed
    c00, c01, c02 = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    c20, c21, c22 = -sp, cp * sr, cp * cr
    wn, wd, g = v[_WN], v[_WD], v[_G]
    w0 = c00 * wn + c20 * wd + dr - dy * sp           # C_vn w_ie^n + w_nv^v (ZYX Euler rates)
    w1 = c01 * wn + c21 * wd + dp * cr + dy * sr * cp
    w2 = c02 * wn + c22 * wd - dp * sr + dy * cr * cp
    f0, f1, f2 = -c20 * g, -c21 * g, -c22 * g
    for i in range(3):                                # to the IMU axes: C_bv
        w[i] = v[_CBV + 3 * i] * w0 + v[_CBV + 3 * i + 1] * w1 + v[_CBV + 3 * i + 2] * w2
        f[i] = v[_CBV + 3 * i] * f0 + v[_CBV + 3 * i + 1] * f1 + v[_CBV + 3 * i + 2] * f2


def _truth_py(t, v, w, f):
    """True ``w_ib^b`` and ``f^b`` of one run (packed ``v``) at time ``t`` into ``w``, ``f`` (3,);
    returns the vehicle heading [rad] (unwrapped)."""
    ang = np.zeros(3)
    rate = np.zeros(3)
    for i in range(3):
        ph = v[_OMG + i] * t + v[_PHS + i]
        ang[i] = v[_AMP + i] * np.sin(ph)
        rate[i] = v[_AMP + i] * v[_OMG + i] * np.cos(ph)
        for k in range(3):
            j = 3 * i + k
            ph = v[_GOMG + j] * t + v[_GPHS + j]
            ang[i] += v[_GAMP + j] * np.sin(ph)
            rate[i] += v[_GAMP + j] * v[_GOMG + j] * np.cos(ph)
    rot, rot_rate = _rotation(t, v)
    y = v[_Y0] + ang[2] + rot
    _attitude(v, v[_R0] + ang[0], v[_P0] + ang[1], y, rate[0], rate[1], rate[2] + rot_rate, w, f)
    return y


def _rates_py(t, v, w_out, f_out, head_out):
    """Rates of one run at uniformly spaced ``t`` (n,): the sines advanced by their rotation per
    step (one sin/cos pair each per block, not per sample)."""
    n = t.shape[0]
    h = t[1] - t[0] if n > 1 else 1.0
    s = np.empty(12)
    c = np.empty(12)
    ds = np.empty(12)
    dc = np.empty(12)
    amp = np.empty(12)
    om = np.empty(12)
    for i in range(3):
        for k in range(4):
            j = 4 * i + k
            if k == 0:
                a, o, ph = v[_AMP + i], v[_OMG + i], v[_PHS + i]
            else:
                a, o, ph = v[_GAMP + 3 * i + k - 1], v[_GOMG + 3 * i + k - 1], v[_GPHS + 3 * i + k - 1]
            amp[j], om[j] = a, o
            s[j], c[j] = np.sin(o * t[0] + ph), np.cos(o * t[0] + ph)
            ds[j], dc[j] = np.sin(o * h), np.cos(o * h)
    w = np.empty(3)
    f = np.empty(3)
    for k in range(n):
        ang0 = ang1 = ang2 = 0.0
        rt0 = rt1 = rt2 = 0.0
        for j in range(12):
            a = amp[j] * s[j]
            r = amp[j] * om[j] * c[j]
            if j < 4:
                ang0 += a
                rt0 += r
            elif j < 8:
                ang1 += a
                rt1 += r
            else:
                ang2 += a
                rt2 += r
            sj = s[j] * dc[j] + c[j] * ds[j]
            c[j] = c[j] * dc[j] - s[j] * ds[j]
            s[j] = sj
        rot, rot_rate = _rotation(t[k], v)
        y = v[_Y0] + ang2 + rot
        _attitude(v, v[_R0] + ang0, v[_P0] + ang1, y, rt0, rt1, rt2 + rot_rate, w, f)
        head_out[k] = y
        for i in range(3):
            w_out[k, i] = w[i]
            f_out[k, i] = f[i]


def _block_py(t, h, increments, prm, w_out, f_out, head_out):
    """Truth of every run (rows of ``prm``) at the sample times ``t`` (n,): rates, or with
    ``increments`` their integrals over ``(t - h, t]`` by 3-point Gauss-Legendre quadrature
    (error ``h^7 w^(6) / 2016000``: 1e-14 of an increment in a 2-Hz gust)."""
    B, n = w_out.shape[0], t.shape[0]
    w1, f1, wq, fq = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    xq = (-np.sqrt(0.6), 0.0, np.sqrt(0.6))
    wts = (5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0)
    for b in range(B):
        v = prm[b]
        if not increments:
            _rates(t, v, w_out[b], f_out[b], head_out[b])
            continue
        for k in range(n):
            head_out[b, k] = _truth(t[k], v, w1, f1)
            if increments:
                for i in range(3):
                    w_out[b, k, i] = 0.0
                    f_out[b, k, i] = 0.0
                for j in range(3):
                    _truth(t[k] - 0.5 * h + 0.5 * h * xq[j], v, wq, fq)
                    for i in range(3):
                        w_out[b, k, i] += h * wts[j] * wq[i]
                        f_out[b, k, i] += h * wts[j] * fq[i]


def _errors_py(w, f, noise, gm_noise, gm, phi, err, scale_w, scale_f, h, increments, k0):
    """In place: the sensor errors on ``w``, ``f`` (B, n, 3); ``noise`` (B, n, 6) standard normal
    (gyro white, accel white), ``gm_noise`` (B, m, 3) the Gauss-Markov driving noise of the
    samples ``k0 + k`` that are multiples of ``GM_EVERY``; ``gm`` (B, 3) the Gauss-Markov state,
    advanced; ``err`` (B, 18): the transform I + S + M (9), gyro bias (3), accel bias (3), GM sigma."""
    B, n = w.shape[0], w.shape[1]
    x = np.empty(3)
    for b in range(B):
        e = err[b]
        q = e[15] * np.sqrt(1.0 - phi * phi)
        m = 0
        for k in range(n):
            if (k0 + k) % GM_EVERY == 0:
                for i in range(3):
                    gm[b, i] = phi * gm[b, i] + q * gm_noise[b, m, i]
                m += 1
            for i in range(3):
                x[i] = e[3 * i] * w[b, k, 0] + e[3 * i + 1] * w[b, k, 1] + e[3 * i + 2] * w[b, k, 2]
            for i in range(3):
                bias = e[9 + i] + gm[b, i]
                abias = e[12 + i]
                if increments:
                    bias *= h
                    abias *= h
                w[b, k, i] = x[i] + bias + scale_w * noise[b, k, i]
                f[b, k, i] = f[b, k, i] + abias + scale_f * noise[b, k, 3 + i]


# compiled (core.compiled): these loops are the implementation
_rotation = kernel()(_rotation_py)
_attitude = kernel()(_attitude_py)
_truth = kernel()(_truth_py)
_rates = kernel()(_rates_py)
_block = kernel()(_block_py)
_errors = kernel()(_errors_py)


class StrapdownModel:
    """A batch of parked strapdown IMUs (one :class:`StrapdownParams` per run).

    The runs share the sample rate and output type.  ``earth_rate`` may be set for a
    comparison with another simulator's Earth model.

    Attributes
    ----------
    h : float
        Sample interval [s].
    k : int
        Index of the next sample (at ``k h``).
    bias : ndarray (B, 3)
        Each run's turn-on gyro bias [rad/s] (the Gauss-Markov part is ``gm``).
    accel_bias : ndarray (B, 3) [m/s^2]
    gm : ndarray (B, 3)
        The Gauss-Markov gyro bias now [rad/s].
    """

    def __init__(self, runs, earth_rate: float = EARTH_RATE, errors: bool = True):
        runs = [runs] if isinstance(runs, StrapdownParams) else list(runs)
        if len({(r.sample_rate_hz, r.imu_output) for r in runs}) != 1:
            raise ValueError('the runs of a batch share sample_rate_hz and imu_output')
        self.runs = runs
        self.B = len(runs)
        self.h = 1.0 / runs[0].sample_rate_hz
        self.increments = runs[0].imu_output == 'increment'
        self.k = 0
        self.errors = errors
        prm, err, gm, self._noise = [], [], [], []
        for r in runs:
            draws = np.random.default_rng(np.random.SeedSequence(r.seed, spawn_key=(0,)))
            s = sensor_si(r)
            T = np.eye(3) + np.diag(draws.standard_normal(3) * s['scale_factor'])
            off = ~np.eye(3, dtype=bool)
            T[off] += draws.standard_normal(6) * s['misalignment']
            e = np.zeros(18)
            e[:9] = T.ravel()
            e[9:12] = draws.standard_normal(3) * s['gyro_bias']
            e[12:15] = draws.standard_normal(3) * s['accel_bias']
            e[15] = s['gm_sigma']
            gm.append(draws.standard_normal(3) * s['gm_sigma'])       # stationary start
            prm.append(_pack(r, draws, earth_rate))
            err.append(e)
            self._noise.append(np.random.default_rng(np.random.SeedSequence(r.seed, spawn_key=(1,))))
        self.prm = np.array(prm)
        self._buf, self._pos = None, 0
        self.err = np.array(err)
        self.gm = np.array(gm)
        s0 = sensor_si(runs[0])
        self.phi = float(np.exp(-GM_EVERY * self.h / s0['gm_tau']))
        self.arw = np.array([sensor_si(r)['arw'] for r in runs])
        self.vrw = np.array([sensor_si(r)['vrw'] for r in runs])
        if not (np.all(self.arw == self.arw[0]) and np.all(self.vrw == self.vrw[0])
                and all(sensor_si(r)['gm_tau'] == s0['gm_tau'] for r in runs)):
            raise ValueError('the runs of a batch share the noise levels (ARW, VRW, bias correlation time)')

    @property
    def bias(self) -> np.ndarray:
        return self.err[:, 9:12].copy()

    @property
    def accel_bias(self) -> np.ndarray:
        return self.err[:, 12:15].copy()

    def _draw(self, count: int) -> np.ndarray:
        """The next ``count`` standard normals of every run's own stream (B, count), drawn ahead in
        large calls (a generator's stream is the same however it is cut)."""
        if self._buf is None or self._pos + count > self._buf.shape[1]:
            left = 0 if self._buf is None else self._buf.shape[1] - self._pos
            buf = np.empty((self.B, left + max(count, NOISE_AHEAD)))
            if left:
                buf[:, :left] = self._buf[:, self._pos:]
            for b, g in enumerate(self._noise):
                g.standard_normal(out=buf[b, left:])
            self._buf, self._pos = buf, 0
        out = self._buf[:, self._pos:self._pos + count]
        self._pos += count
        return np.ascontiguousarray(out)

    def truth_heading(self, t) -> np.ndarray:
        """The vehicle heading [rad, 0..2 pi) of every run at times ``t`` (n,) -> (B, n)."""
        t = np.atleast_1d(np.asarray(t, float))
        w, f, y = np.empty(3), np.empty(3), np.empty((self.B, t.size))
        for b in range(self.B):
            for k in range(t.size):
                y[b, k] = _truth(float(t[k]), self.prm[b], w, f)
        return np.mod(y, 2 * np.pi)

    def block(self, n: int) -> ImuBlock:
        """The next ``n`` samples of every run (and the truth)."""
        t = (self.k + np.arange(n)) * self.h
        self.k += n
        w, f, y = np.empty((self.B, n, 3)), np.empty((self.B, n, 3)), np.empty((self.B, n))
        _block(t, self.h, self.increments, self.prm, w, f, y)
        if self.errors:
            k0 = self.k - n
            m = len(range(-k0 % GM_EVERY, n, GM_EVERY))
            z = self._draw(6 * n + 3 * m)
            noise = z[:, :6 * n].reshape(self.B, n, 6)
            gm_noise = np.ascontiguousarray(z[:, 6 * n:].reshape(self.B, m, 3))
            h = self.h
            sw = self.arw[0] * (np.sqrt(h) if self.increments else 1.0 / np.sqrt(h))
            sf = self.vrw[0] * (np.sqrt(h) if self.increments else 1.0 / np.sqrt(h))
            _errors(w, f, noise, gm_noise, self.gm, self.phi, self.err, sw, sf, h, self.increments, k0)
        y = np.mod(y, 2 * np.pi)
        return ImuBlock(t=t, gyro=w, accel=f, increments=self.increments, vehicle_heading=y[:, -1].copy(),
                        truth_heading=y)

    # ------------------------------------------------------------------ a commanded rotation
    def rotating(self, t: float | None = None) -> np.ndarray:
        """Whether each run is in a rotation at ``t`` (the next sample's time by default), (B,)."""
        t = self.k * self.h if t is None else float(t)
        out = np.zeros(self.B, bool)
        for b in range(self.B):
            count, t1, period, _, dur, _ = self.prm[b, _ROT:_ROT + 6]
            if count <= 0 or t <= t1:
                continue
            j = min(int((t - t1) / period), int(count) - 1)
            out[b] = (t - (t1 + j * period)) / dur < 1.0
        return out

    def command_rotation(self, angle_rad: float | None = None, t: float | None = None) -> bool:
        """Start a rotation about the vertical at ``t`` (the next sample's time by default), as a
        turntable does when told to: ``angle_rad`` (default: the run's ``rotation_angle_deg``,
        every other command turning back if ``rotation_alternate``) at its
        ``rotation_rate_deg_s`` peak, with the profile of the scheduled rotations.  The rotations
        done so far become part of the mean heading, and the schedule becomes this one rotation
        (the same truth kernels run it).  Refused (False) while a rotation is under way."""
        t = self.k * self.h if t is None else float(t)
        if self.rotating(t).any():
            return False
        self._commanded = getattr(self, '_commanded', 0)
        for b, r in enumerate(self.runs):
            v = self.prm[b]
            done, _ = _rotation(t, v)
            angle = r.rotation_angle_deg * DEG if angle_rad is None else float(angle_rad)
            if angle_rad is None and r.rotation_alternate and self._commanded % 2 == 1:
                angle = -angle
            v[_Y0] += done
            v[_ROT:_ROT + 6] = (1.0, t, 86400.0, angle, 2.0 * abs(angle) / (r.rotation_rate_deg_s * DEG), 0.0)
        self._commanded += 1
        return True

    def total_bias(self) -> np.ndarray:
        """The gyro bias now (turn-on + Gauss-Markov) [rad/s], (B, 3)."""
        return self.err[:, 9:12] + self.gm
