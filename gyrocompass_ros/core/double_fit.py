"""Transient-aware estimates for double gyrocompassing, batched along a run axis.

Double gyrocompassing needs, in each of its two positions, the *steady* level of the
integrator outputs ``V`` -- the forcing ``f = ebar - u`` (drift less Earth rate in
platform axes) that the levelling loop balances.  The paper averages ``V`` over the last
30 s of each position; with its gains the loop decays at only ``k_n / 2R = 0.0157 1/s``,
so the window mean still carries the transient (p95 0.16 deg in 15 min).

:class:`PositionFit` instead fits the loop's *known* response to all of a position's
readings: the consistent model of eq. 2 (``core.kalman_model.state_matrix``; the loop's
frequency and damping follow from ``k_u``, ``k_n``, ``R``, ``g``), started from the first
readings, with ``f`` unknown and the Gauss-Markov drift as the coloured noise that it
is.  The fit is computed recursively: a Kalman filter over the position with a diffuse
prior on ``f`` *is* the generalised least-squares fit of the loop response, weighted
by the white reading noise and the Gauss-Markov drift's covariance, and its covariance
is the fit's.  Only the loop's own modes are fitted (the four loop states start at the
measured readings), which keeps the noise amplification of a free fit away.

The platform is not still in azimuth: the azimuth loop (time constant ``tau``) makes it
follow the vehicle's swing with a residual of a few hundredths of a degree.  That motion
rotates the residual tilt (early on, 2 deg of it), and through ``k_n`` it shakes ``V`` by
metres per second; :class:`SwingTracker` takes it from the gimbal reading (the digital
loop turns the platform after each reading at ``w = -(reading - command) (1 -
exp(-h / tau)) / h``, ``core.platform``) and the fit rotates its tilt
estimate by the platform's own azimuth rate, as the simulator does (``core.platform``:
the tilt turns at ``chi' - az'``): ``w`` less what the loop balances, the tilt's
coupling into the azimuth channel ``u_eta ax - u_xi ay`` (from the fit's own tilt and
Earth-rate estimates) and the azimuth drift ``e_z`` (a state of the fit, prior as the
two-position filter's; the slow mean of ``w`` would leak the swing).  A free platform
(``azimuth_free``) has no loop: it turns by the coupling and the drift alone.  The same tracker gives the
platform's current swing residual, by which the heading is referred to the platform's
azimuth *now* rather than to its mean over the fits.

The turn is linearised in the states it depends on (``e_z``, the tilt and Earth rate of
the coupling), as in an extended filter, so once the platform moves each run has its own
covariance (``P`` is ``(B, n, n)``; ``(1, n, n)``, shared, before).  Time is
taken from the stamps: each step propagates over the real interval since the previous
sample (missing samples only widen the fit's covariance).
"""
from __future__ import annotations

import numpy as np

from . import kalman_batch as kb
from . import kalman_model as km
from . import compiled
from . import linalg as la
from .compiled import kernel
from .kalman_batch import _update_kernel
from .params import AlignmentParams
from .platform import azimuth_loop_gain, loop_motion
from .angles import wrap_pi
from .units import DEG, EARTH_RATE

N = km.N_STATE
I_U = slice(4, 6)
FIT_DENSE_ROWS = 4          # rows of F that mix states (tilt, velocity) and of D_tilt F that are not zero
SWING_MEAN_S = 100.0        # the azimuth loop's slow mean (its drift balance) is taken over this
# f = ebar - u in terms of the states u_xi, u_eta, ebar_x, ebar_y (4..7)
_C_F = np.zeros((2, N))
_C_F[0, 4], _C_F[0, 6] = -1.0, 1.0
_C_F[1, 5], _C_F[1, 7] = -1.0, 1.0


def _runs(a, shape) -> np.ndarray:
    """``a`` as a C-contiguous float array of ``shape`` (broadcast only when it must be: a
    kernel's argument, without ``np.broadcast_to``'s cost every sample)."""
    a = np.asarray(a, float)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a)


class SwingTracker:
    """The platform's small azimuth motion under the azimuth loop, from the gimbal reading.

    The loop is digital (``core.platform``): after each reading it turns the platform at
    the rate ``w = -(reading - command) (1 - exp(-h / tau)) / h`` over the step, so the
    motion between two consecutive readings is the first one's ``w`` times the step,
    exactly; across a gap the loop's commands from the unseen readings are not known,
    and the parabola through the last three readings' rates stands in for them.  The platform turns at ``w``
    less the azimuth drift and tilt coupling the loop balances (subtracted by
    :meth:`PositionFit.update`).  The balanced part is the slow mean of ``w``
    (first-order, ``SWING_MEAN_S``, started at 0, the drift's prior mean).  Integrating
    ``w`` less its mean gives the platform's azimuth motion; less *its* slow mean, the
    current swing residual (zero-mean over a position).

    Attributes
    ----------
    residual : ndarray (B,)
        The platform's azimuth now relative to its slow mean [rad].
    mean_square : ndarray (B,)
        Slow mean of ``residual**2`` (what an estimate blind to the swing would suffer).
    """

    def __init__(self, tau: float, step_s: float, batch: int):
        self.tau = tau
        self.h = step_s
        self.gain = float(azimuth_loop_gain(tau, step_s)) if tau > 0 else 0.0
        self.rate_mean = np.zeros(batch)
        self.theta = np.zeros(batch)
        self.theta_mean = np.zeros(batch)
        self.mean_square = np.zeros(batch)
        self.rate_square = np.zeros(batch)
        self._w = None
        self.doubt = np.zeros(batch)  # of the last turn returned [rad] (a gap: the unseen readings' commands)
        self.unseen_var = np.zeros(batch)   # what the gaps' doubt leaves in the residual [rad^2]
        self._w_bound = np.zeros(batch)
        self._w_before = None         # the rate at the reading before the previous one, and how long before
        self._dt_before = None
        self.time = 0.0

    @property
    def residual(self) -> np.ndarray:
        return self.theta - self.theta_mean

    def _kernel(self, g, command, compute, w_prev, w, step, dt, decay, unseen, gap, a) -> None:
        """:func:`_swing_kernel` on this tracker (the running means, which it updates in place, are
        float arrays of their own from the start)."""
        bound = _runs(self._w_bound, self.theta.shape)
        self._w_bound, self.doubt = np.empty(self.theta.shape), np.empty(self.theta.shape)
        c = lambda v: np.ascontiguousarray(v, dtype=float)      # noqa: E731
        _swing_kernel(g, float(command), self.gain / self.h, compute, c(w_prev), c(w), c(step), float(dt),
                      float(decay), float(unseen), bool(gap), float(a), bound, self.doubt, self._w_bound,
                      self.unseen_var, self.rate_mean, self.theta, self.theta_mean, self.mean_square,
                      self.rate_square)
        self.time += dt

    def leakage(self) -> np.ndarray:
        """Error of ``residual`` [rad]: what the two slow means leak of the swing and their start.

        A first-order mean over ``T`` passes a swing of frequency ``omega`` with
        ``1 / (omega T)`` of its amplitude; the rate's mean leaks that into the integral
        and the integral's mean once more, so ``2 rms / (omega T)`` (``omega`` from the
        RMS of the rate over that of the residual); the start decays as ``exp(-t / T)``.
        """
        rms = np.sqrt(self.mean_square)
        omega = np.sqrt(self.rate_square) / np.maximum(rms, 1e-12)
        settle = np.exp(-self.time / SWING_MEAN_S)
        return rms * np.hypot(2.0 / np.maximum(omega * SWING_MEAN_S, 1.0), settle)

    def update(self, dt: float, gimbal_angle, command: float) -> np.ndarray:
        """Take a reading ``dt`` after the previous one; return the platform's turn over it [rad].

        The loop's own motion (:func:`core.platform.loop_motion`): the previous reading's
        rate over one step, and across a gap the unseen readings' rates interpolated.  What the loop
        balances (~1e-6 rad/s) is left in it; :meth:`PositionFit.update` takes out its
        model of it.
        """
        if self.tau <= 0:
            return np.zeros_like(self.theta)
        h = self.h
        decay, a = np.exp(-dt / 60.0), 1.0 - np.exp(-dt / SWING_MEAN_S)
        if compiled.enabled() and self._w is not None and dt > 0 and max(1, int(round(dt / h))) == 1:
            # consecutive readings (no gap): the rate, the motion and the means in one loop over the runs
            g = _runs(gimbal_angle, self.theta.shape)
            w_prev, w, step = self._w, np.empty(self.theta.shape), np.empty(self.theta.shape)
            self._kernel(g, command, True, w_prev, w, step, dt, decay, 0.0, dt > 1.5 * h, a)
            self._w_before, self._dt_before, self._w = w_prev, dt, w
            return step
        w = -wrap_pi(np.asarray(gimbal_angle, float) - command) * (self.gain / h)
        if self._w is None or dt <= 0:
            self._w = w
            self.doubt = np.zeros_like(self.theta)
            return np.zeros_like(self.theta)
        step = loop_motion(self._w, w, dt, h, self._w_before, self._dt_before)
        w_prev = self._w
        self._w_before, self._dt_before, self._w = w_prev, dt, w
        # across a gap the unseen readings' commands are a guess, off by up to the rate's
        # recent bound over the unseen time; the residual keeps that doubt until its slow
        # mean has taken it in
        unseen = max(dt - h, 0.0) if dt > 1.5 * h else 0.0
        if compiled.enabled():                   # one loop over the runs, the arithmetic below
            self._kernel(self.theta, 0.0, False, w_prev, w, step, dt, decay, unseen, dt > 1.5 * h, a)
            return step
        self._w_bound = np.maximum(np.maximum(np.abs(w_prev), np.abs(w)), self._w_bound * decay)
        self.doubt = self._w_bound * unseen if dt > 1.5 * self.h else np.zeros_like(w)
        self.unseen_var = self.unseen_var * (1.0 - a) ** 2 + self.doubt ** 2
        self.rate_mean += (w_prev - self.rate_mean) * a
        self.theta += step - self.rate_mean * dt
        self.theta_mean += (self.theta - self.theta_mean) * a
        self.mean_square += (self.residual ** 2 - self.mean_square) * a
        self.rate_square += ((w_prev - self.rate_mean) ** 2 - self.rate_square) * a
        self.time += dt
        return step


class PositionFit:
    """The levelling loop's response fitted to one position's readings (recursive GLS).

    State: the 10 of eq. 2 (``core.kalman_model``, consistent), then (after the turn)
    the previous position's ``f1``, then the azimuth drift ``e_z``.  In one position only
    ``f = ebar - u`` is observable (rank 8); that is all double gyrocompassing needs.

    Parameters
    ----------
    p : AlignmentParams
    batch : int
    previous : PositionFit, optional
        The fit of the position before the turn.  Its forcing ``f1`` rides along as two
        constant states, jointly with the Gauss-Markov drift it ended with (carried over
        the turn by its own dynamics) and its azimuth drift (the same gyro's): the drift
        is continuous across the turn, so the two positions' errors are correlated, and
        this fit knows by how much (and
        refines ``f1`` through it).
    """

    def __init__(self, p: AlignmentParams, batch: int, previous: 'PositionFit | None' = None):
        self.p = p
        self.B = batch
        self.previous = previous
        n = N + (2 if previous is not None else 0) + 1
        self.n_state = n
        self.i_ez = n - 1               # the azimuth drift, constant (a state, as in km's two-position model)
        self._C_F = np.zeros((2, n))
        self._C_F[:, :N] = _C_F
        # d u / d x of earth_rate(): the u states in one position, (f1 - f) / 2 after the turn
        self._J_u = -self._C_F.copy()
        if previous is not None:
            self._J_u[:, N:N + 2] = np.eye(2)
            self._J_u /= 2.0
        self.A = np.zeros((n, n))
        self.A[:N, :N] = km.state_matrix(p, 'consistent')
        # the random drift is the only process noise: the azimuth is held by its loop
        self.Qc = np.zeros((n, n))
        self.Qc[:N, :N] = km.process_noise_density(p.replace(azimuth_drift_deg_h=0.0, drift_z_deg_h=0.0), N)
        D = np.zeros((n, n))
        D[:N, :N] = km.rotation_derivative(p.k_n_m_s, N)
        D[I_U] = 0.0                    # the swing turns the tilt (and V through k_n); u's
        self.D_tilt = D                 # turn is zero-mean and referred to at the end
        self.Rm = km.measurement_noise(p)
        self._r = np.ascontiguousarray(np.diag(self.Rm))
        if previous is None:
            self._J_u[:] = 0.0
            self._J_u[0, 4] = self._J_u[1, 5] = 1.0
        self._cache: dict = {}
        # steady loop states for given (u, ebar): x_loop = M x[4:10] (with etil = 0)
        All, Alc = self.A[:4, :4], self.A[:4, 4:N]
        self.M = -np.linalg.solve(All, Alc)
        self.M[:, 4:6] = 0.0
        self.x = None
        self.P = None
        self.t = None
        self.t_start = None
        self.n = 0

    def _transition(self, dt: float):
        """``(F, Q, DF, na)`` over ``dt``: ``DF = D_tilt F`` (the change per radian of turn) and
        ``na``, the rows of ``F`` and ``DF`` below which ``F`` is diagonal and ``DF`` zero (what
        :func:`_fit_step_kernel` multiplies densely; -1: not so structured)."""
        key = int(round(float(dt) * 1e6))          # microseconds
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            F, Q = km.discretise(self.A, self.Qc, dt)
            DF = la.matmul(self.D_tilt, F)
            moving = np.flatnonzero(np.any(DF != 0.0, axis=1))
            na = max(kb.active_rows(F), int(moving[-1]) + 1 if moving.size else 0)
            if not np.all(np.isfinite(F)):
                na = -1
            self._cache[key] = (F, Q, DF, na)
        return self._cache[key]

    def start(self, t: float, tilt, velocity) -> None:
        p = self.p
        drift = p.drift_prior_deg_h * DEG / 3600.0
        gm = p.random_drift_sigma_deg_h * DEG / 3600.0
        u_n = EARTH_RATE * np.cos(p.latitude_deg * DEG)
        sd = [10 * p.tilt_sigma] * 2 + [10 * p.velocity_sigma] * 2 + [2 * u_n] * 2 \
            + [max(drift, 2 * u_n)] * 2 + [max(gm, 1e-12)] * 2
        self.x = np.zeros((self.B, self.n_state))
        self.x[:, 0:2] = tilt
        self.x[:, 2:4] = velocity
        ez = max(p.azimuth_drift_deg_h, abs(p.drift_z_deg_h), 1e-6) * DEG / 3600.0
        P0 = np.zeros((self.n_state, self.n_state))
        P0[:N, :N] = np.diag(np.square(sd))
        P0[self.i_ez, self.i_ez] = ez ** 2
        if self.previous is None:
            self.P = P0[None]
        else:
            prev = self.previous
            S = np.zeros((5, prev.n_state))   # [etil; f; e_z] of the previous fit
            S[0, 8] = S[1, 9] = S[4, prev.i_ez] = 1.0
            S[2:4] = prev._C_F
            m = la.rows(prev.x, S)
            C = la.sandwich(S, prev.P)
            phi = np.exp(-p.random_drift_mu_per_s * max(t - prev.t, 0.0))
            G = np.diag([phi, phi, 1.0, 1.0, 1.0])
            m = la.rows(m, G)
            C = la.sandwich(G, C)
            C[:, :2, :2] += np.eye(2) * gm ** 2 * (1.0 - phi ** 2)
            idx = np.array([8, 9, N, N + 1, self.i_ez])
            self.x[:, idx] = m
            self.P = np.broadcast_to(P0, (C.shape[0],) + P0.shape).copy()
            self.P[:, idx[:, None], idx[None, :]] = C
        self.t = self.t_start = t
        self.update(t, tilt, velocity, None)

    def earth_rate(self) -> np.ndarray:
        """The Earth rate in platform axes ``(u_xi, u_eta)`` per run, as well as the fit knows it.

        One position sees only ``f = ebar - u``: there the fit's own ``u`` states, whose
        covariance carries how arbitrary their split from ``ebar`` is (a fixed split such as
        ``-w f`` would hide that, and the azimuth drift would soak up its error: referred by
        that e_z, a free platform's noise-free heading was 0.007 deg off at a sigma of
        0.001 deg).  After the turn ``f - f1 = -2 u``
        (``u`` flips, the drift stays).
        """
        return la.rows(self.x, self._J_u)

    def coupling(self) -> np.ndarray:
        """``u_eta ax - u_xi ay`` per run [rad/s]: the tilt's coupling into the azimuth channel."""
        u = self.earth_rate()
        return u[:, 1] * self.x[:, 0] - u[:, 0] * self.x[:, 1]

    def update(self, t: float, tilt, velocity, turn, turn_doubt=None) -> None:
        """Propagate to ``t`` and fit the readings.

        ``turn`` [rad] per run is what the azimuth loop commanded over the interval (the
        integral of ``-(reading - command) / tau``, zero for a free platform; ``None``: no
        azimuth motion at all).  The platform turns by that less the azimuth drift ``e_z``
        (a state) and the tilt's coupling ``u_eta ax - u_xi ay`` that the loop balances
        (``az' = coupling + e_z - az / tau``; the platform's rate is ``chi' - az'``,
        ``core.platform``), and the tilt turns with it.  ``turn_doubt`` [rad] per run is
        the turn's own uncertainty (across a gap of the readings), process noise along
        the state's change per radian of turn.
        """
        if self.x is None:
            self.start(t, tilt, velocity)
            return
        dt = t - self.t
        z = np.concatenate([np.asarray(tilt, float), np.asarray(velocity, float)], axis=1)
        if dt > 0:
            F, Q, DF, na = self._transition(dt)
            if (turn is not None and compiled.enabled() and na == FIT_DENSE_ROWS
                    and self.P.shape[0] in (1, self.B)):
                # one compiled loop over the runs: the predict and the update below, the same
                # arithmetic in the same order (equal bit for bit), F's structure used
                x_out, P_out = np.empty_like(self.x), np.empty((self.B, self.n_state, self.n_state))
                doubt = _runs(np.zeros(self.B) if turn_doubt is None else turn_doubt, (self.B,))
                _fit_step_kernel(np.ascontiguousarray(self.x), np.ascontiguousarray(self.P), F, Q, DF,
                                 self._J_u, na, np.ascontiguousarray(turn, dtype=float), doubt, float(dt),
                                 self.i_ez, z, self._r, x_out, P_out)
                self.x, self.P = x_out, P_out
                self.t = t
                self.n += 1
                return
            if turn is None:
                self.x = la.rows(self.x, F)
                self.P = la.sandwich(F, self.P, Q)
            else:
                # the turn over the interval, linearised in the states it depends on (the
                # azimuth drift, and the tilt and Earth rate of the coupling), as an extended
                # filter: each run's covariance is its own from here on
                x = self.x
                u = self.earth_rate()
                angle = np.asarray(turn, float) - (self.coupling() + x[:, self.i_ez]) * dt
                grad = x[:, 0:1] * self._J_u[1] - x[:, 1:2] * self._J_u[0]
                grad[:, 0] += u[:, 1]
                grad[:, 1] -= u[:, 0]
                grad[:, self.i_ez] += 1.0
                Fb = F + angle[:, None, None] * DF
                dxda = la.rows(x, DF)                    # d x' / d angle
                J = Fb - dt * dxda[:, :, None] * grad[:, None, :]
                self.x = la.rows(x, Fb)
                self.P = la.sandwich(J, self.P, Q)
                if turn_doubt is not None and np.any(turn_doubt):
                    self.P = self.P + (np.asarray(turn_doubt, float) ** 2)[:, None, None] \
                        * dxda[:, :, None] * dxda[:, None, :]
            self.t = t
        self.x, self.P = kb.update_direct(self.x, self.P, z, self.Rm)
        self.n += 1

    # ------------------------------------------------------------------ results
    @property
    def forcing(self) -> np.ndarray:
        """``f = ebar - u`` per run, (B, 2) [rad/s]."""
        return la.rows(self.x, self._C_F)

    @property
    def forcing_cov(self) -> np.ndarray:
        """Its covariance, (B, 2, 2) (or (1, 2, 2) while the runs share one)."""
        return la.sandwich(self._C_F, self.P)

    def forcings(self):
        """``(f1, f2, cov of f2 - f1)``: the previous position's forcing (refined) and this one's."""
        S = self._C_F.copy()
        S[:, N:N + 2] = -np.eye(2)
        return self.x[:, N:N + 2], self.forcing, la.sandwich(S, self.P)

    def heading_drift_cov(self, f1, f2):
        """``(e_z, J, C)``: the azimuth drift per run, and for the vector ``(f2 - f1, e_z)``
        the Jacobian ``J`` (B, 3) of :func:`heading_from_forcing`'s azimuth (its third
        entry 0, for the caller) and the joint covariance ``C`` (B, 3, 3)."""
        S = np.zeros((3, self.n_state))
        S[:2] = self._C_F
        S[:2, N:N + 2] = -np.eye(2)
        S[2, self.i_ez] = 1.0
        C = np.broadcast_to(la.sandwich(S, self.P), (self.B, 3, 3))
        d = f2 - f1
        J = np.zeros((self.B, 3))
        J[:, :2] = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(np.sum(d ** 2, axis=1), 1e-30)[:, None]
        return self.x[:, self.i_ez].copy(), J, C

    def forcing_sum(self):
        """``(f1 + f2) / 2`` (the systematic drift) and its covariance."""
        S = self._C_F / 2
        S[:, N:N + 2] = np.eye(2) / 2
        return la.rows(self.x, S), la.sandwich(S, self.P)

    def steady_velocity(self, forcing: np.ndarray | None = None) -> np.ndarray:
        """The integrator outputs the loop settles to for the fitted (or a given) forcing, (B, 2) [m/s].

        ``u`` and ``ebar`` enter the loop only through ``f = ebar - u``, so the steady
        state is ``M_ebar f``.
        """
        f = self.forcing if forcing is None else forcing
        return la.rows(f, self.M[2:4, 2:4])


def heading_from_forcing(f1: np.ndarray, f2: np.ndarray, cov: np.ndarray):
    """Azimuth of position 1 from the two positions' forcings, and its variance.

    ``f2 - f1 = 2 u`` (position 1's Earth rate), so ``chi1 = atan2(-(f2x - f1x), f2y - f1y)``
    (the same as ``atan2(Vy1 - Vy2, Vx1 - Vx2)``); ``cov`` (2, 2) is the covariance of the
    difference, (2, 2) or per run (B, 2, 2).
    """
    d = f2 - f1
    chi1 = np.arctan2(-d[:, 0], d[:, 1])
    r2 = np.maximum(np.sum(d ** 2, axis=1), 1e-30)
    J = np.stack([-d[:, 1], d[:, 0]], axis=1) / r2[:, None]
    var = la.quadratic(J, cov)
    return chi1, var


def velocity_heading_jacobian(v1: np.ndarray, v2: np.ndarray) -> np.ndarray:
    """``d chi1 / d (V1 - V2)`` of ``chi1 = atan2(Vy1 - Vy2, Vx1 - Vx2)``, (B, 2)."""
    d = v1 - v2
    r2 = np.maximum(np.sum(d ** 2, axis=1), 1e-30)
    return np.stack([-d[:, 1], d[:, 0]], axis=1) / r2[:, None]



def _fit_step_kernel_py(x, P, F, Q, DF, J_u, na, turn, doubt, dt, i_ez, z, r, x_out, P_out):
    """:meth:`PositionFit.update`'s predict through the turn and its update, run by run, into
    ``x_out`` (B, n) and ``P_out`` (B, n, n).

    Per run the numpy path's arithmetic in its order (``la.rows``, ``la.sandwich``, the
    turn's doubt, ``kb.update_direct``: equal bit for bit for finite inputs and a
    symmetric ``P``), with the structure of the model: ``F`` is diagonal and ``DF`` zero
    from row ``na`` = :data:`FIT_DENSE_ROWS` on, so the Jacobian ``J = F + angle DF - dt
    (DF x) grad^T`` is dense in its first four rows only and ``J P J^T`` costs a third of
    the dense product.  Every entry is still summed over ``k`` ascending from 0, as a dot
    product; the four rows' sums run side by side (independent chains, which the CPU
    overlaps).  ``P`` is (1 or B, n, n), symmetric.
    """
    B, n = x.shape
    Jd = np.empty((4, n))
    W = np.empty((4, n))
    grad = np.empty(n)
    dxda = np.zeros(n)
    d = np.empty(n)
    for i in range(n):
        d[i] = F[i, i]
    for b in range(B):
        xb = x[b]
        Pb = P[0] if P.shape[0] == 1 else P[b]
        # the Earth rate (la.rows of J_u) and the coupling u_eta ax - u_xi ay
        u0 = 0.0
        u1 = 0.0
        for k in range(n):
            u0 += J_u[0, k] * xb[k]
        for k in range(n):
            u1 += J_u[1, k] * xb[k]
        coupling = u1 * xb[0] - u0 * xb[1]
        angle = turn[b] - (coupling + xb[i_ez]) * dt
        for k in range(n):
            grad[k] = xb[0] * J_u[1, k] - xb[1] * J_u[0, k]
        grad[0] += u1
        grad[1] -= u0
        grad[i_ez] += 1.0
        for i in range(4):                       # dxda = DF x (zero from row 4 on)
            acc = 0.0
            for k in range(n):
                acc += DF[i, k] * xb[k]
            dxda[i] = acc
        for i in range(n):                       # x' = Fb x, Fb = F + angle DF
            acc = 0.0
            if i < 4:
                for k in range(n):
                    acc += (F[i, k] + angle * DF[i, k]) * xb[k]
            else:
                acc = d[i] * xb[i]
            x_out[b, i] = acc
        for i in range(4):                       # the dense rows of J
            a = dt * dxda[i]
            for k in range(n):
                Jd[i, k] = (F[i, k] + angle * DF[i, k]) - a * grad[k]
        for j in range(n):                       # W = J P (its dense rows)
            W[0, j] = 0.0
            W[1, j] = 0.0
            W[2, j] = 0.0
            W[3, j] = 0.0
        for k in range(n):
            f0, f1, f2, f3 = Jd[0, k], Jd[1, k], Jd[2, k], Jd[3, k]
            for j in range(n):
                pk = Pb[k, j]
                W[0, j] += f0 * pk
                W[1, j] += f1 * pk
                W[2, j] += f2 * pk
                W[3, j] += f3 * pk
        Po = P_out[b]
        for i in range(n):                       # J P J^T + Q, lower triangle, mirrored
            a0 = 0.0
            a1 = 0.0
            a2 = 0.0
            a3 = 0.0
            if i < 4:                            # W[i] J^T: row i's four sums (j <= i used)
                for k in range(n):
                    w = W[i, k]
                    a0 += w * Jd[0, k]
                    a1 += w * Jd[1, k]
                    a2 += w * Jd[2, k]
                    a3 += w * Jd[3, k]
            else:                                # J's row i is d_i e_i: W[i] = d_i P[i]
                di = d[i]
                for k in range(n):
                    w = di * Pb[i, k]
                    a0 += w * Jd[0, k]
                    a1 += w * Jd[1, k]
                    a2 += w * Jd[2, k]
                    a3 += w * Jd[3, k]
                for j in range(4, i + 1):
                    v = (di * Pb[i, j]) * d[j] + Q[i, j]
                    Po[i, j] = v
                    Po[j, i] = v
            for j in range(min(i + 1, 4)):
                acc = a0 if j == 0 else (a1 if j == 1 else (a2 if j == 2 else a3))
                v = acc + Q[i, j]
                Po[i, j] = v
                Po[j, i] = v
        d2 = doubt[b] ** 2
        if doubt[b] != 0.0:                      # the turn's own doubt along d x / d angle
            for i in range(4):
                for j in range(4):
                    Po[i, j] = Po[i, j] + (d2 * dxda[i]) * dxda[j]
        _update_kernel(x_out[b:b + 1], P_out[b:b + 1], z[b:b + 1], r)


def _swing_kernel_py(g, command, scale, compute, w_prev, w, step, dt, decay, unseen, gap, a, w_bound, doubt,
                    w_bound_out, unseen_var, rate_mean, theta, theta_mean, mean_square, rate_square):
    """:meth:`SwingTracker.update` run by run, in place (the numpy path's arithmetic: equal bit for
    bit; ``np.maximum``'s NaN propagation kept).  With ``compute`` the loop's rate ``w`` and the
    motion ``step`` (consecutive readings: the previous rate over ``dt``) are made here from the
    gimbal reading ``g`` (``wrap_pi``'s arithmetic; numba's float ``%`` is numpy's); otherwise they
    are given.  ``w_bound`` is read, the new bound and the doubt go to ``w_bound_out`` and ``doubt``."""
    for b in range(w.shape[0]):
        if compute:
            w[b] = -(((g[b] - command) + np.pi) % (2.0 * np.pi) - np.pi) * scale
            step[b] = w_prev[b] * dt
    for b in range(w.shape[0]):
        p, c = abs(w_prev[b]), abs(w[b])
        m = p if (p >= c or p != p) else c
        q = w_bound[b] * decay
        wb = m if (m >= q or m != m) else q
        w_bound_out[b] = wb
        db = wb * unseen if gap else 0.0
        doubt[b] = db
        unseen_var[b] = unseen_var[b] * (1.0 - a) ** 2 + db ** 2
        rm = rate_mean[b] + (w_prev[b] - rate_mean[b]) * a
        rate_mean[b] = rm
        th = theta[b] + (step[b] - rm * dt)
        theta[b] = th
        tm = theta_mean[b] + (th - theta_mean[b]) * a
        theta_mean[b] = tm
        mean_square[b] = mean_square[b] + ((th - tm) ** 2 - mean_square[b]) * a
        rate_square[b] = rate_square[b] + ((w_prev[b] - rm) ** 2 - rate_square[b]) * a


# compiled (core.compiled): the fit's step and the tracker's running means as loops over the
# runs; their references are the numpy paths of PositionFit.update and SwingTracker.update
_fit_step_kernel = kernel(reference=PositionFit.update)(_fit_step_kernel_py)
_swing_kernel = kernel(reference=SwingTracker.update)(_swing_kernel_py)
