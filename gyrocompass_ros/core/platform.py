"""The gimballed inertial platform (paper eq. 1), batched along a leading run axis.

One implementation serves the simulator node (one run), offline tools and Monte Carlo
(many runs stepped at once).  Every array has shape ``(B, ...)`` where ``B`` is the
number of runs; each run has its own :class:`PlatformParams` and its own random
streams, so run ``i`` of a batch is bit-for-bit the single run with the same
parameters.

Model
-----
State per run: tilts ``alpha = (ax, ay, az)`` [rad], integrator outputs
``V = (Vx, Vy)`` [m/s] and the Gauss-Markov drift parts ``eps_tilde`` [rad/s].  In
platform axes (x to azimuth chi+90 deg, y to chi, z up)::

    ax' = -Vy/R + u_z ay - u_x + ex - (chi' - az') ay
    ay' =  Vx/R - u_z ax - u_y + ey + (chi' - az') ax
    az' =  u_y ax - u_x ay + ez + q_k          (q_k: the azimuth loop's command over step k)
    Vx' = -k_u g (ay + eps_a) - k_n ay'
    Vy' =  k_u g (ax + eps_a) + k_n ax'

with ``u_xi = -u cos(lat) sin(chi)``, ``u_eta = u cos(lat) cos(chi)``,
``u_z = u sin(lat)`` and ``(u_x, u_y)`` the same turned into platform axes by ``az``
(``u_x = u_xi cos az + u_eta sin az``, ``u_y = u_eta cos az - u_xi sin az``; eq. 1
writes their small-angle form ``u_xi + u_eta az``, ``u_eta - u_xi az``).  The
``(chi' - az')`` terms are the rotation of the
(space-fixed) tilt vector in platform axes while the platform turns about its own
vertical at ``chi' - az'`` (indexing, and its own azimuth motion under drift and the
hold loop); they vanish at rest and are what the paper's eq. 1 omits (a product of
small angles unless the platform turns).  ``chi`` is the azimuth of the reference
basis: vehicle course + the indexing angle; the platform's own azimuth is ``chi - az``
(``az`` is a counter-clockwise rotation, azimuths are clockwise).

Error sources and their models (all documented in README):

* gyro drift ``e = e_bar + e_tilde``; ``e_tilde`` is first-order Gauss-Markov,
  discretised exactly: ``e_tilde[k+1] = exp(-mu h) e_tilde[k] + sigma sqrt(1 -
  exp(-2 mu h)) w``, started from its stationary distribution and held over a step;
* accelerometer bias ``eps_a`` (same on both axes, as in the paper) and white
  measurement noise on the tilt and integrator readings;
* azimuth channel: the platform is held to the vehicle by a *digital* first-order loop
  on the angle sensor, with time constant ``tau``: at each sample ``k`` it reads the
  sensor (the reading that is published, noise included), and over the step that
  follows turns the platform at the constant rate that removes ``1 - exp(-h / tau)``
  of the reading's offset from the nominal angle ``e_k``:
  ``q_k = e_k (1 - exp(-h / tau)) / h`` (``az`` grows by ``e_k (1 - exp(-h/tau))``).
  So the platform's motion between two readings is a known function of the first,
  whatever the vehicle does between them, and an alignment that knows ``tau`` and
  ``h`` follows it exactly (``core.estimators``); a continuous loop would leave the
  motion between samples unknown, and a swing of a few samples per period (or one
  aliased to it) misread.  The vehicle swing ``psi = psi0 + A sin(2 pi t / T +
  phase)`` reaches the platform through the loop: about ``A / sqrt(1 + (2 pi tau /
  T)^2)`` of it for a well-sampled swing (1 deg, 8 s, tau = 30 s: 0.042 deg, 24x
  smaller); the azimuth drift ``ez`` leaves a bounded offset ``ez tau`` (0.0025 deg
  for 0.3 deg/h).  With ``azimuth_free`` no loop holds it: the platform keeps its
  azimuth in space, sees none of the vehicle swing, and drifts at ``ez`` (``az`` grows
  without bound);
* 180 deg indexing at the gimbal slew rate, over a whole number of steps
  (:func:`turn_steps`); the angle sensor + servo stop the turn at a true angle
  ``180 deg + delta``, ``delta`` uniform in +-``indexing_error``, while the sensor
  reads the nominal angle.  The start position has such an error too (drawn at reset):
  the platform was indexed there before the alignment began.  The gimbal reading
  carries white noise; its reported
  rate is that of the step that ends at the sample (so a sample says whether the
  platform turned since the previous one).

Integration is classical RK4 with step ``h`` (the drift held over the step), split into
sub-steps of at most :data:`MAX_SUBSTEP_ROTATION` of platform rotation where the platform
turns fast (a turn at a fast slew, the loop taking out a large offset): one RK4 step
rotates the tilt by a polynomial of the angle, 7 % short at 90 deg per step, which put
the simulated truth itself degrees off after a 90 deg/s turn at a 1 s step.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import compiled
from .compiled import kernel
from .params import PlatformParams
from .units import ARCMIN, DEG, EARTH_RADIUS, EARTH_RATE, GRAVITY

# the largest platform rotation one RK4 (sub-)step integrates [rad]: RK4's rotation is then
# exact to ~1e-10 of the tilt
MAX_SUBSTEP_ROTATION = 2.0 * DEG
# normals drawn per run and step: 3 drift, 2 tilt, 2 velocity, 1 gimbal
_N_NOISE = 8
_BLOCK = 256


@dataclass
class Sample:
    """Readings of all runs at one instant; arrays have a leading run axis."""
    t: float                       # simulation time [s]
    tilt: np.ndarray               # (B, 2) accelerometer angles [rad]
    velocity: np.ndarray           # (B, 2) integrator outputs [m/s]
    gimbal_angle: np.ndarray       # (B,) angle-sensor reading, platform vs vehicle [rad]
    gimbal_rate: np.ndarray        # (B,) rate of the noise-free reading [rad/s]
    turning: np.ndarray            # (B,) bool, the platform turned since the last sample
    # truth (for evaluation; an estimator never reads these)
    vehicle_heading: np.ndarray    # (B,) true vehicle heading, clockwise from north [rad]
    platform_azimuth: np.ndarray   # (B,) true azimuth of the platform y axis [rad]
    drift: np.ndarray              # (B, 3) true gyro drift, platform axes [rad/s]
    alpha: np.ndarray              # (B, 3) true tilts [rad]
    true_velocity: np.ndarray      # (B, 2) integrator outputs without noise [m/s]


def _stack(runs: Sequence[PlatformParams], name: str) -> np.ndarray:
    return np.array([getattr(p, name) for p in runs], dtype=float)


class PlatformModel:
    """Batched simulator of the platform; ``PlatformModel(params)`` is a single run.

    Parameters
    ----------
    runs : PlatformParams or sequence of PlatformParams
        One parameter set per run.  All runs share the step ``step_s``.
    """

    def __init__(self, runs: PlatformParams | Sequence[PlatformParams]):
        if isinstance(runs, PlatformParams):
            runs = [runs]
        self.runs = tuple(runs)
        if not self.runs:
            raise ValueError('PlatformModel needs at least one run')
        steps = {p.step_s for p in self.runs}
        if len(steps) != 1:
            raise ValueError(f'all runs of a batch must share step_s, got {sorted(steps)}')
        self.h = steps.pop()
        self.B = len(self.runs)
        r = self.runs
        lat = _stack(r, 'latitude_deg') * DEG
        self.u_N = EARTH_RATE * np.cos(lat)
        self.u_z = EARTH_RATE * np.sin(lat)
        self.R = EARTH_RADIUS
        self.g = GRAVITY
        self.k_u = _stack(r, 'k_u')
        self.k_n = _stack(r, 'k_n_m_s')
        self.psi0 = _stack(r, 'vehicle_heading_deg') * DEG
        self.eps_bar = np.stack([_stack(r, f'drift_{a}_deg_h') for a in 'xyz'], axis=1) * DEG / 3600.0
        self.eps_a = _stack(r, 'accel_bias_g')
        self.sigma_gm = _stack(r, 'random_drift_sigma_deg_h') * DEG / 3600.0
        self.mu = _stack(r, 'random_drift_mu_per_s')
        self.gm_phi = np.exp(-self.mu * self.h)
        self.gm_q = self.sigma_gm * np.sqrt(1.0 - self.gm_phi ** 2)
        self.noise_std = np.stack([
            _stack(r, 'tilt_noise_rad'), _stack(r, 'tilt_noise_rad'),
            _stack(r, 'velocity_noise_m_s'), _stack(r, 'velocity_noise_m_s'),
            _stack(r, 'gimbal_noise_arcmin') * ARCMIN], axis=1)
        self.alpha0 = np.stack([_stack(r, 'initial_tilt_x_deg'), _stack(r, 'initial_tilt_y_deg'),
                                _stack(r, 'initial_azimuth_error_deg')], axis=1) * DEG
        # the vehicle swing, and the digital azimuth loop: the share of the reading's
        # offset it removes per step (a free platform is not held: it sees none of the swing)
        self.swing_A = _stack(r, 'swing_amplitude_deg') * DEG
        self.swing_w = 2.0 * np.pi / _stack(r, 'swing_period_s')
        self.swing_phase = _stack(r, 'swing_phase_deg') * DEG
        # a scripted heading change: the vehicle turns by change_deg from change_t0 at change_rate
        self.change = _stack(r, 'heading_change_deg') * DEG
        self.change_t0 = _stack(r, 'heading_change_time_s')
        self.change_dur = np.abs(self.change) / (_stack(r, 'heading_change_rate_deg_s') * DEG)
        free = np.array([p.azimuth_free for p in r], bool)
        self.loop_gain = np.where(free, 0.0, azimuth_loop_gain(_stack(r, 'azimuth_stabilisation_tau_s'),
                                                               self.h))
        self.turn_duration = np.array([turn_steps(p.slew_rate_deg_s, p.step_s) * p.step_s for p in r])
        self.index_err = _stack(r, 'indexing_error_arcmin') * ARCMIN
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Restart every run from t = 0 with its seeds (identical replay)."""
        self.k = 0
        self.t = 0.0
        seqs = [np.random.SeedSequence(p.seed).spawn(3) for p in self.runs]
        self._noise_rng = [np.random.default_rng(s[0]) for s in seqs]
        self._event_rng = [np.random.default_rng(s[1]) for s in seqs]
        init_rng = [np.random.default_rng(s[2]) for s in seqs]
        self.y = np.zeros((self.B, 5))
        self.y[:, :3] = self.alpha0
        self.loop_rate = np.zeros(self.B)    # the azimuth loop's rate q over the step ending now
        self.eps_tilde = self.sigma_gm[:, None] * np.array(
            [g.standard_normal(3) for g in init_rng])
        # indexing: true angle ramps from idx_from to idx_to starting at idx_t0
        self.position = np.zeros(self.B, dtype=int)
        self.idx_from = np.zeros(self.B)
        self.idx_to = np.zeros(self.B)
        self.idx_t0 = np.full(self.B, -np.inf)
        self.err_from = np.zeros(self.B)     # sensor error (true - reading) before the turn
        self.err_to = np.zeros(self.B)       # ... and after it
        # the start position has its own angle-sensor + servo error, as every later one:
        # the platform was indexed there before the alignment began
        for i, g in enumerate(self._event_rng):
            self.err_from[i] = self.err_to[i] = self.idx_from[i] = self.idx_to[i] = \
                self.index_err[i] * g.uniform(-1.0, 1.0)
        self._noise = np.empty((self.B, 0, _N_NOISE))
        self._noise_k = 0
        self._w = None

    # ------------------------------------------------------------------ azimuth
    def _index_angle(self, t, interval_mid=None):
        """True indexing angle at time t, the turn rate and the turn progress in [0, 1].

        A turn lasts a whole number of steps (``turn_steps``) at the constant rate
        ``(180 deg + delta) / duration``, starting at a step boundary; the rate is that
        of the step whose midpoint is ``interval_mid`` (default: the step ending at t),
        so RK4 never straddles the start or the end of a turn.
        """
        span = self.idx_to - self.idx_from
        dur = self.turn_duration
        progress = np.clip((t - self.idx_t0) / dur, 0.0, 1.0)
        mid = t - self.h / 2 if interval_mid is None else interval_mid
        ramp = (mid > self.idx_t0) & (mid < self.idx_t0 + dur)
        rate = np.where(ramp, span / dur, 0.0)
        return self.idx_from + span * progress, rate, progress

    def _swing(self, t):
        """Vehicle swing ``psi - psi0`` and its rate (the scripted heading change included)."""
        wt = self.swing_w * t + self.swing_phase
        done, rate = _heading_change_numpy(t, self.change, self.change_t0, self.change_dur)
        return self.swing_A * np.sin(wt) + done, self.swing_A * self.swing_w * np.cos(wt) + rate

    def _basis(self, t, interval_mid=None):
        """Azimuth chi of the reference basis and its rate at time t."""
        idx, idx_rate, _ = self._index_angle(t, interval_mid)
        return self.psi0 + idx, idx_rate

    def _loop_command(self, w) -> np.ndarray:
        """The azimuth loop's rate ``q`` (into ``az'``) over the step from now, from the
        reading it takes now (noise ``w``): the reading's offset from the nominal angle,
        ``-az - swing + noise``, times the loop's gain, over the step."""
        veh, _ = self._swing(self.t)
        offset = -self.y[:, 2] - veh + self.noise_std[:, 4] * w[:, 7]
        return self.loop_gain * offset / self.h

    # ------------------------------------------------------------------ dynamics
    def earth_rate(self, t: float, interval_mid=None):
        """``(u_xi, u_eta, chi_rate)`` of the reference basis at time t, each (B,)."""
        chi, chi_rate = self._basis(t, interval_mid)
        return -self.u_N * np.sin(chi), self.u_N * np.cos(chi), chi_rate

    def derivative(self, t: float, y: np.ndarray, eps: np.ndarray, interval_mid=None,
                   basis=None, loop_rate=0.0) -> np.ndarray:
        """Right-hand side of eq. 1 for state ``y = [ax, ay, az, Vx, Vy]`` (B, 5).

        ``basis`` may pass ``earth_rate(t, interval_mid)`` already computed; ``loop_rate``
        is the azimuth loop's ``q`` over the step.
        """
        u_xi, u_eta, chi_rate = basis if basis is not None else self.earth_rate(t, interval_mid)
        ax, ay, az, vx, vy = y.T
        # the Earth rate in platform axes: the basis components turned by az (exactly;
        # eq. 1 has the small-angle form u_xi + u_eta az, u_eta - u_xi az)
        c, s = np.cos(az), np.sin(az)
        u_x = u_xi * c + u_eta * s
        u_y = u_eta * c - u_xi * s
        daz = u_y * ax - u_x * ay + eps[:, 2] + loop_rate
        turn = chi_rate - daz                  # the platform's own azimuth rate
        dax = -vy / self.R + self.u_z * ay - u_x + eps[:, 0] - turn * ay
        day = vx / self.R - self.u_z * ax - u_y + eps[:, 1] + turn * ax
        dvx = -self.k_u * self.g * (ay + self.eps_a) - self.k_n * day
        dvy = self.k_u * self.g * (ax + self.eps_a) + self.k_n * dax
        return np.stack([dax, day, daz, dvx, dvy], axis=1)

    def _next_noise(self) -> np.ndarray:
        """Standard normals for this step, (B, 8); each run draws from its own stream."""
        if self._noise_k >= self._noise.shape[1]:
            self._noise = np.stack([g.standard_normal((_BLOCK, _N_NOISE)) for g in self._noise_rng])
            self._noise_k = 0
        w = self._noise[:, self._noise_k]
        self._noise_k += 1
        return w

    def step(self, n: int = 1) -> None:
        """Advance all runs by ``n`` steps of ``h`` (RK4, drift held over a step).

        With numba the step is one compiled loop over the runs (:func:`_rk4_kernel`, the
        same arithmetic as :meth:`derivative` in the same order; equal to the numpy
        step to rounding of sin/cos, ~1e-16); without it, :meth:`_step_numpy`.
        """
        if not compiled.enabled():
            return self._step_numpy(n)
        h = self.h
        c = self._kernel_constants()
        for _ in range(n):
            w = self._current_noise()
            t = self.t
            _rk4_kernel(self.y, self.eps_tilde, w, t, t + h / 2, h, self._substeps(w), self.R, self.g, c,
                        self.noise_std, self.idx_from, self.idx_to, self.idx_t0, self.loop_rate)
            self._w = None
            self.k += 1
            self.t = self.k * h

    def _kernel_constants(self) -> np.ndarray:
        """Per-run constants of the compiled step, (B, 19), in :func:`_rk4_kernel`'s order."""
        c = getattr(self, '_kc', None)
        if c is None:
            c = self._kc = np.ascontiguousarray(np.column_stack([
                self.u_N, self.u_z, self.k_u, self.k_n, self.psi0, self.eps_bar, self.eps_a, self.loop_gain,
                self.swing_A, self.swing_w, self.swing_phase, self.turn_duration, self.gm_phi, self.gm_q,
                self.change, self.change_t0, self.change_dur]))
        self.y = np.ascontiguousarray(self.y)
        self.eps_tilde = np.ascontiguousarray(self.eps_tilde)
        return c

    def _substeps(self, w) -> int:
        """RK4 sub-steps for the coming step: its largest rotation over
        :data:`MAX_SUBSTEP_ROTATION` (1 at rest and in slow turns)."""
        _, idx_rate, _ = self._index_angle(self.t + self.h, self.t + self.h / 2)
        rotation = float(np.max(np.abs(idx_rate) + np.abs(self._loop_command(w)), initial=0.0)) * self.h
        return max(1, int(np.ceil(rotation / MAX_SUBSTEP_ROTATION)))

    def _step_numpy(self, n: int = 1) -> None:
        """The RK4 step in numpy over the run axis (the reference of the compiled step)."""
        h = self.h
        for _ in range(n):
            w = self._current_noise()
            eps = self.eps_bar + self.eps_tilde
            t, y = self.t, self.y
            q = self._loop_command(w)
            mid = t + h / 2                         # the step's midpoint sets the turn rate
            m = self._substeps(w)
            hs = h / m
            for i in range(m):
                ts = t + i * hs
                ms = ts + hs / 2
                at_mid = self.earth_rate(ms, mid)                   # shared by stages 2 and 3
                k1 = self.derivative(ts, y, eps, basis=self.earth_rate(ts, mid), loop_rate=q)
                k2 = self.derivative(ms, y + hs / 2 * k1, eps, basis=at_mid, loop_rate=q)
                k3 = self.derivative(ms, y + hs / 2 * k2, eps, basis=at_mid, loop_rate=q)
                k4 = self.derivative(ts + hs, y + hs * k3, eps, basis=self.earth_rate(ts + hs, mid),
                                     loop_rate=q)
                y = y + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            self.y = y
            self.loop_rate = q
            self.eps_tilde = self.gm_phi[:, None] * self.eps_tilde + self.gm_q[:, None] * w[:, :3]
            self._w = None
            self.k += 1
            self.t = self.k * h

    def _current_noise(self) -> np.ndarray:
        """The normals of the current step (drawn once, shared by sample() and step())."""
        if self._w is None:
            self._w = self._next_noise()
        return self._w

    # ------------------------------------------------------------------ indexing
    def command_index(self, mask=None) -> np.ndarray:
        """Start a 180 deg turn in the runs selected by ``mask`` (default: all).

        Position 0 -> 1 turns +180 deg (clockwise seen from above), 1 -> 0 turns back.
        Runs already turning ignore the command.  Returns the mask of runs that started.
        """
        mask = np.ones(self.B, bool) if mask is None else np.asarray(mask, bool)
        _, _, progress = self._index_angle(self.t)
        start = mask & (progress >= 1.0)
        for i in np.flatnonzero(start):
            delta = self.index_err[i] * self._event_rng[i].uniform(-1.0, 1.0)
            nominal = np.pi if self.position[i] == 0 else 0.0
            self.idx_from[i] = self.idx_to[i]
            self.err_from[i] = self.err_to[i]
            self.idx_to[i] = nominal + delta
            self.err_to[i] = delta
            self.idx_t0[i] = self.t
            self.position[i] = 1 - self.position[i]
        return start

    def turning(self) -> np.ndarray:
        return self._index_angle(self.t)[2] < 1.0

    # ------------------------------------------------------------------ readings
    def sample(self) -> Sample:
        """Readings (with noise) and truth at the current time ``t``."""
        if not compiled.enabled():
            return self._sample_numpy()
        w = self._current_noise()
        B = self.B
        c = self._kernel_constants()
        out = dict(tilt=np.empty((B, 2)), velocity=np.empty((B, 2)), gimbal_angle=np.empty(B),
                   gimbal_rate=np.empty(B), turning=np.empty(B, bool), vehicle_heading=np.empty(B),
                   platform_azimuth=np.empty(B), drift=np.empty((B, 3)), alpha=np.empty((B, 3)),
                   true_velocity=np.empty((B, 2)))
        _sample_kernel(self.y, self.eps_tilde, w, self.t, self.t - self.h / 2, c, self.noise_std,
                       self.idx_from, self.idx_to, self.idx_t0, self.err_from, self.err_to, self.loop_rate,
                       *out.values())
        return Sample(t=self.t, **out)

    def _sample_numpy(self) -> Sample:
        """The readings in numpy over the run axis (the reference of the compiled sample)."""
        w = self._current_noise()
        t = self.t
        std = self.noise_std
        alpha = self.y[:, :3]
        vel = self.y[:, 3:5]
        idx, idx_rate, progress = self._index_angle(t)
        veh, veh_rate = self._swing(t)
        chi_p = self.psi0 + idx - alpha[:, 2]
        psi = self.psi0 + veh
        sensor_err = self.err_from + (self.err_to - self.err_from) * progress
        gimbal_true = chi_p - psi
        return Sample(
            t=t,
            tilt=alpha[:, :2] + self.eps_a[:, None] + std[:, 0:2] * w[:, 3:5],
            velocity=vel + std[:, 2:4] * w[:, 5:7],
            gimbal_angle=gimbal_true - sensor_err + std[:, 4] * w[:, 7],
            gimbal_rate=idx_rate - self.loop_rate - veh_rate,
            turning=idx_rate != 0.0,
            vehicle_heading=psi,
            platform_azimuth=chi_p,
            drift=self.eps_bar + self.eps_tilde,
            alpha=alpha.copy(),
            true_velocity=vel.copy(),
        )

    # ------------------------------------------------------------------ closed forms
    def steady_velocity(self, chi=None) -> np.ndarray:
        """Steady-state integrator outputs ``(R(u_eta - ey), R(ex - u_xi))`` (B, 2).

        Uses the systematic drifts and the basis azimuth ``chi`` (default: now).
        """
        chi = self._basis(self.t)[0] if chi is None else chi
        u_xi = -self.u_N * np.sin(chi)
        u_eta = self.u_N * np.cos(chi)
        return np.stack([self.R * (u_eta - self.eps_bar[:, 1]),
                         self.R * (self.eps_bar[:, 0] - u_xi)], axis=1)


def _heading_change_py(t, change, t0, duration):
    """The scripted heading change done by ``t`` [rad] and its rate then [rad/s] (0, 0: none), one run."""
    if change == 0.0 or t <= t0:
        return 0.0, 0.0
    if t >= t0 + duration:
        return change, 0.0
    return change * ((t - t0) / duration), change / duration


def _heading_change_numpy(t, change, t0, duration):
    """:func:`_heading_change_py` over the run axis (its reference)."""
    some = change != 0.0
    dur = np.where(some, duration, 1.0)
    with np.errstate(over='ignore', divide='ignore'):     # a change of 1e-300 deg: done at once
        done = np.where(some, change * np.clip((t - t0) / dur, 0.0, 1.0), 0.0)
        rate = np.where(some & (t > t0) & (t < t0 + dur), change / dur, 0.0)
    return done, rate


_heading_change = kernel(reference=_heading_change_numpy)(_heading_change_py)


def _rk4_kernel_py(y, eps_tilde, w, t, mid, h, m, R, g, c, std, idx_from, idx_to, idx_t0, loop_rate):
    """One step of every run, in ``m`` RK4 sub-steps, in place: ``y`` (B, 5), ``eps_tilde``
    (B, 3), ``loop_rate`` (B,).

    Per run, exactly the arithmetic of ``PlatformModel.earth_rate``/``derivative``,
    ``_loop_command`` and ``_step_numpy`` in the same order (no fast-math, so no
    reassociation or fused multiply-adds; the basis's sine and cosine are taken once when
    the stages share its azimuth, at rest); ``c`` holds the run's constants
    (``_kernel_constants``), ``std`` the noise levels.
    """
    B = y.shape[0]
    k = np.empty((4, 5))
    for b in range(B):
        u_N, u_z, k_u, k_n, psi0 = c[b, 0], c[b, 1], c[b, 2], c[b, 3], c[b, 4]
        e0, e1, e2 = c[b, 5] + eps_tilde[b, 0], c[b, 6] + eps_tilde[b, 1], c[b, 7] + eps_tilde[b, 2]
        eps_a, gain = c[b, 8], c[b, 9]
        amp, sw, phase, dur = c[b, 10], c[b, 11], c[b, 12], c[b, 13]
        done, _ = _heading_change(t, c[b, 16], c[b, 17], c[b, 18])
        q = gain * (-y[b, 2] - (amp * np.sin(sw * t + phase) + done) + std[b, 4] * w[b, 7]) / h
        loop_rate[b] = q
        span = idx_to[b] - idx_from[b]
        t0 = idx_t0[b]
        ramp = (mid > t0) and (mid < t0 + dur)
        idx_rate = span / dur if ramp else 0.0
        u_xi = u_eta = chi_rate = chi_prev = 0.0
        hs = h / m
        for i_sub in range(m):
            ts = t + i_sub * hs
            for s in range(4):
                if s != 2:                         # stages 2 and 3 share the midpoint's basis
                    tau = ts if s == 0 else (ts + hs / 2 if s == 1 else ts + hs)
                    # basis azimuth and rate at tau (turn rate of the step's midpoint)
                    prog = (tau - t0) / dur
                    prog = 0.0 if prog < 0.0 else (1.0 if prog > 1.0 else prog)
                    chi = psi0 + (idx_from[b] + span * prog)
                    chi_rate = idx_rate
                    if (i_sub == 0 and s == 0) or chi != chi_prev:   # at rest the basis stays
                        u_xi = -u_N * np.sin(chi)
                        u_eta = u_N * np.cos(chi)
                        chi_prev = chi
                if s == 0:
                    ax, ay, az, vx, vy = y[b, 0], y[b, 1], y[b, 2], y[b, 3], y[b, 4]
                else:
                    f = hs if s == 3 else hs / 2
                    ax = y[b, 0] + f * k[s - 1, 0]
                    ay = y[b, 1] + f * k[s - 1, 1]
                    az = y[b, 2] + f * k[s - 1, 2]
                    vx = y[b, 3] + f * k[s - 1, 3]
                    vy = y[b, 4] + f * k[s - 1, 4]
                ca, sa = np.cos(az), np.sin(az)
                u_x = u_xi * ca + u_eta * sa
                u_y = u_eta * ca - u_xi * sa
                daz = u_y * ax - u_x * ay + e2 + q
                turn = chi_rate - daz
                dax = -vy / R + u_z * ay - u_x + e0 - turn * ay
                day = vx / R - u_z * ax - u_y + e1 + turn * ax
                k[s, 0] = dax
                k[s, 1] = day
                k[s, 2] = daz
                k[s, 3] = -k_u * g * (ay + eps_a) - k_n * day
                k[s, 4] = k_u * g * (ax + eps_a) + k_n * dax
            for i in range(5):
                y[b, i] = y[b, i] + hs / 6.0 * (k[0, i] + 2 * k[1, i] + 2 * k[2, i] + k[3, i])
        for i in range(3):
            eps_tilde[b, i] = c[b, 14] * eps_tilde[b, i] + c[b, 15] * w[b, i]


_rk4_kernel = kernel(reference=PlatformModel._step_numpy)(_rk4_kernel_py)


def _sample_kernel_py(y, eps_tilde, w, t, mid, c, std, idx_from, idx_to, idx_t0, err_from, err_to, loop_rate,
                      tilt, velocity, gimbal_angle, gimbal_rate, turning, vehicle_heading, platform_azimuth,
                      drift, alpha, true_velocity):
    """Readings and truth of every run at ``t`` into the output arrays (``_sample_numpy``'s arithmetic)."""
    for b in range(y.shape[0]):
        psi0, eps_a = c[b, 4], c[b, 8]
        amp, sw, phase, dur = c[b, 10], c[b, 11], c[b, 12], c[b, 13]
        span = idx_to[b] - idx_from[b]
        t0 = idx_t0[b]
        prog = (t - t0) / dur
        prog = 0.0 if prog < 0.0 else (1.0 if prog > 1.0 else prog)
        ramp = (mid > t0) and (mid < t0 + dur)
        idx_rate = span / dur if ramp else 0.0
        idx = idx_from[b] + span * prog
        wt = sw * t + phase
        done, rate = _heading_change(t, c[b, 16], c[b, 17], c[b, 18])
        veh = amp * np.sin(wt) + done
        veh_rate = amp * sw * np.cos(wt) + rate
        chi_p = psi0 + idx - y[b, 2]
        psi = psi0 + veh
        sensor_err = err_from[b] + (err_to[b] - err_from[b]) * prog
        tilt[b, 0] = y[b, 0] + eps_a + std[b, 0] * w[b, 3]
        tilt[b, 1] = y[b, 1] + eps_a + std[b, 1] * w[b, 4]
        velocity[b, 0] = y[b, 3] + std[b, 2] * w[b, 5]
        velocity[b, 1] = y[b, 4] + std[b, 3] * w[b, 6]
        gimbal_angle[b] = (chi_p - psi) - sensor_err + std[b, 4] * w[b, 7]
        gimbal_rate[b] = idx_rate - loop_rate[b] - veh_rate
        turning[b] = idx_rate != 0.0
        vehicle_heading[b] = psi
        platform_azimuth[b] = chi_p
        for i in range(3):
            drift[b, i] = c[b, 5 + i] + eps_tilde[b, i]
            alpha[b, i] = y[b, i]
        true_velocity[b, 0] = y[b, 3]
        true_velocity[b, 1] = y[b, 4]


_sample_kernel = kernel(reference=PlatformModel._sample_numpy)(_sample_kernel_py)


def azimuth_loop_gain(tau_s, step_s: float):
    """Share of the reading's offset the digital azimuth loop removes per step: ``1 - exp(-h / tau)``
    (a first-order loop of time constant ``tau``, stable for any step)."""
    return -np.expm1(-step_s / np.asarray(tau_s, float))


def loop_motion(w_prev, w_now, dt: float, h: float, w_before=None, dt_before: float | None = None):
    """The digital azimuth loop's motion over ``dt`` from a reading to the next one received [rad].

    After each reading the loop turns the platform at that reading's rate ``w`` for one
    step ``h``: between consecutive readings the motion is ``w_prev dt``, exactly.  Across
    a gap the rates of the unseen readings (``h`` apart) are interpolated by the parabola
    through the last three received readings' (``w_before`` ``dt_before`` before the
    previous one), or the line through the two without a third.  That guess is only as
    good as the swing is slow beside the gap; its doubt is the caller's (the rate's
    recent bound over the unseen time, ``dt - h``).
    """
    n = max(1, int(round(dt / h)))
    if n == 1:
        return w_prev * dt
    motion = w_prev * h
    for j in range(1, n):
        x = j * h
        seg = h if j < n - 1 else dt - (n - 1) * h
        if w_before is None or not dt_before:
            w = w_prev + (w_now - w_prev) * (x / dt)
        else:
            b = dt_before
            w = (w_before * (x * (x - dt) / (b * (b + dt)))
                 + w_prev * ((x + b) * (x - dt) / (-b * dt))
                 + w_now * ((x + b) * x / ((dt + b) * dt)))
        motion = motion + w * seg
    return motion


def turn_steps(slew_rate_deg_s: float, step_s: float) -> int:
    """Number of steps a 180 deg turn takes at (at most) the slew rate."""
    return max(1, int(np.ceil(180.0 / (slew_rate_deg_s * step_s) - 1e-9)))


def correction_rate(velocity: np.ndarray, radius: float = EARTH_RADIUS) -> np.ndarray:
    """Horizontal correction rates (Vx/R, -Vy/R) applied to the gyros [1/s]."""
    v = np.asarray(velocity)
    return np.stack([v[..., 0] / radius, -v[..., 1] / radius], axis=-1)
