"""The turning model: the Kalman filter through 180 deg turns (two- and multi-position).

15 states: eq. 2's ten, the accelerometer biases ``b`` (a turn rotates the tilt but not
the body-fixed bias, so without them the ``2 b`` step at a 180 deg turn is unexplained,
~1 deg), the angle sensor's error ``delta`` in the position now (true minus reading;
prior: uniform within the indexing error), the azimuth drift ``e_z`` and, during a turn,
the error of the position left.

* **Turns.** The platform stops a turn at the nominal angle + ``delta`` while the sensor
  reads the nominal angle, and the heading subtracts it from the reading.  When a turn
  begins the old position's error moves to its own state and the new one gets a fresh
  prior; the new error is spread over the turn at its constant rate.  Every later turn of
  a multi-position schedule does the same, so two states serve any number of turns.
* **The azimuth motion.** The platform follows the azimuth loop, which turns it at
  ``-(reading - command) / tau - e_z - coupling`` (the residual of the vehicle swing seen
  in the gimbal reading, less the drift the loop balances and the tilt's coupling into
  the azimuth channel); a free platform (``azimuth_free``) turns at ``-e_z - coupling``.
  That motion rotates the tilt (stepping ``V`` through ``k_n``) and the Earth rate in
  platform axes; its uncertainty over an interval (the trapezoid's error, the reading
  noise, the unseen motion over a gap) is process noise.  The loop is digital
  (``core.platform``): after a reading it turns the platform at a rate set by that
  reading, so between consecutive readings the motion is the previous reading's rate
  times the interval, exactly.

The state-dependent terms (the rotation's effect on the state) are linearised at the
estimate, as in an extended filter.  The predict is one compiled loop over the runs
(:func:`_two_position_predict_py`); :func:`predict_numpy` beside it is its reference.
"""
from __future__ import annotations

import numpy as np

from .. import compiled
from .. import kalman_batch as kb
from .. import kalman_model as km
from ..angles import wrap_pi
from ..compiled import kernel
from ..kalman_batch import _cov_predict_rows
from ..kalman_model import I_DELTA, I_DELTA_OLD, I_EZ, N_BIAS_STATE, N_TWO_POSITION
from ..params import AlignmentParams
from ..platform import azimuth_loop_gain, loop_motion
from ..units import ARCMIN
from .base import TurnStep
from .kalman_models import KalmanModel, Motion

N_TURN_ROWS = 6      # the states a platform turn mixes: tilt, velocity, Earth rate (the rows of T - I)
# the kernels' state indices (compile-time constants): core.kalman_model's names
_AX, _AY, _VX, _VY, _UX, _UE = km.I_ALPHA_X, km.I_ALPHA_Y, 2, 3, km.I_U_XI, km.I_U_ETA
_BX, _BY = km.I_BIAS_X, km.I_BIAS_Y
_N_LEVEL = km.VEL.stop              # the tilt and velocity rows, which a turn steps through the tilt
assert (_VX, _VY) == (km.VEL.start, km.VEL.start + 1) and km.U.stop == N_TURN_ROWS


def rotations(angle: np.ndarray, k_n: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rotation` for a batch of angles ``(B,)``, and its derivative in the angle.

    Returns ``T, dT`` of shape ``(B, n, n)``: the exact state map of a platform turn by
    each angle (cosines and sines, not the first-order ``I + angle D``, so a large
    motion, e.g. the hold loop taking out a 10 deg azimuth error, keeps the tilt's
    length), and ``d T / d angle``.
    """
    angle = np.asarray(angle, float)
    B = angle.shape[0]
    c, s = np.cos(angle), np.sin(angle)
    Rot = np.empty((B, 2, 2))
    Rot[:, 0, 0], Rot[:, 0, 1], Rot[:, 1, 0], Rot[:, 1, 1] = c, -s, s, c
    dRot = np.empty((B, 2, 2))
    dRot[:, 0, 0], dRot[:, 0, 1], dRot[:, 1, 0], dRot[:, 1, 1] = -s, -c, c, -s
    out = []
    for R, I2 in ((Rot, np.eye(2)), (dRot, np.zeros((2, 2)))):
        T = np.zeros((B, n, n)) if I2[0, 0] == 0 else np.broadcast_to(np.eye(n), (B, n, n)).copy()
        T[:, 4:6, 4:6] = R
        D = np.zeros((B, 2, n))
        D[:, :, 0:2] = R - I2
        if n >= N_BIAS_STATE:
            D[:, :, 10:12] = I2 - R
        T[:, 0:2] += D
        T[:, 2] += -k_n * D[:, 1]
        T[:, 3] += k_n * D[:, 0]
        out.append(T)
    return out[0], out[1]


N_TURN_ROWS = 6      # the states a platform turn mixes: tilt, velocity, Earth rate (the rows of T - I)


def _rotation_rows_py(angle, k_n, E, dT):
    """``T - I`` and ``dT`` of :func:`rotations` for one angle, their first :data:`N_TURN_ROWS` rows.

    ``E``, ``dT`` are (6, n) with ``n >= N_BIAS_STATE``; the rows below are zero.  ``T -
    I`` is non-zero in the tilt and velocity rows (0..3) at the columns of the tilt and
    the biases (0, 1, 10, 11), and in the Earth-rate rows (4, 5) at their own columns.
    """
    c, s = np.cos(angle), np.sin(angle)
    E[:, :] = 0.0
    dT[:, :] = 0.0
    E[_UX, _UX], E[_UX, _UE], E[_UE, _UX], E[_UE, _UE] = c - 1.0, -s, s, c - 1.0
    dT[_UX, _UX], dT[_UX, _UE], dT[_UE, _UX], dT[_UE, _UE] = -s, -c, c, -s
    # D: the change of the true tilt (rows 0, 1) in terms of x over the columns alpha_x,
    # alpha_y, b_x, b_y: (Rot - I) on alpha, (I - Rot) on b; dD its derivative (dRot, -dRot).
    # The velocity rows get -k_n D[1] and k_n D[0] (the levelling loop's positional path).
    D0, D1 = (c - 1.0, -s, 1.0 - c, s), (s, c - 1.0, -s, 1.0 - c)
    dD0, dD1 = (-s, -c, s, c), (c, -s, -c, s)
    cols = (_AX, _AY, _BX, _BY)
    for q in range(4):
        j = cols[q]
        E[_AX, j] = D0[q]
        E[_AY, j] = D1[q]
        E[_VX, j] = -k_n * D1[q]
        E[_VY, j] = k_n * D0[q]
        dT[_AX, j] = dD0[q]
        dT[_AY, j] = dD1[q]
        dT[_VX, j] = -k_n * dD1[q]
        dT[_VY, j] = k_n * dD0[q]


def _two_position_predict_py(x, P, F, Q, dt, fraction, k_n, w0, w1, wm, w_bound, dt3_over_12h2, loop2, gap,
                             x_out, P_out):
    """The two-position filter's predict, run by run (``KalmanEstimator._predict_turn_numpy``'s model).

    Per run: the platform's azimuth motion over the interval ``angle = w dt + (delta -
    delta_old) fraction`` with ``w = (w0 + w1) / 2 - e_z - coupling``; half of it before
    and half after the dynamics, ``x' = T F T x`` with ``T = rotation(angle / 2)``; the
    covariance through ``T F T`` plus the linearised dependence of the angle on the
    states, ``DFx g^T`` (``DFx = d x' / d angle``), and process noise ``Q + doubt2 DFx
    DFx^T``.  ``T - I`` and ``DFx`` live in the first :data:`N_TURN_ROWS` rows, and ``F`` is
    diagonal below them, so ``T F T`` is built from 6-row products and the covariance
    by :func:`kalman_batch._cov_predict_rows` (the dense ``F P F^T`` would be 4x the work).

    Parameters
    ----------
    x : (B, n) ; P : (B, n, n), symmetric
    F, Q : (n, n)
        The interval's transition at the nominal turn rate and its process noise; rows of
        ``F`` from ``N_TURN_ROWS`` on diagonal.
    dt, fraction, k_n : float
    w0, w1, wm : (B,)
        Loop rate at the previous and the current reading and the one before [rad/s].
    w_bound : (B,)
        Recent bound of the loop rate [rad/s].
    dt3_over_12h2, loop2, gap : float
        ``dt^3 / (12 h^2)``, the reading noise's share of ``doubt2``, the gap [s].
    x_out, P_out : (B, n), (B, n, n)
        The predicted state and covariance (exactly symmetric).
    """
    B, n = x.shape
    na = N_TURN_ROWS
    E = np.empty((na, n))
    dT = np.empty((na, n))
    FT = np.empty((na, n))
    Fa = np.empty((na, n))
    W = np.empty((na, n))
    u = np.empty(na)
    v = np.empty(na)
    Fv = np.empty(na)
    DFx = np.empty(na)
    g = np.zeros(n)
    d = np.empty(n)
    for i in range(n):
        d[i] = F[i, i]
    tilt_cols = (_AX, _AY, _BX, _BY)      # the columns of T - I in the tilt and velocity rows (0..3)
    for b in range(B):
        xb = x[b]
        coupling = xb[_UE] * (xb[_AX] - xb[_BX]) - xb[_UX] * (xb[_AY] - xb[_BY])
        w = (w0[b] + w1[b]) / 2 - xb[I_EZ] - coupling
        angle = w * dt + (xb[I_DELTA] - xb[I_DELTA_OLD]) * fraction
        _rotation_rows(angle / 2, k_n, E, dT)
        # F T = F + F E, rows < na: E = T - I is (rows 0..3) x (tilt_cols) and (rows 4, 5) x
        # (4, 5), and T's rows from na on are the identity's
        for i in range(na):
            for j in range(n):
                FT[i, j] = F[i, j]
            for j in tilt_cols:
                acc = 0.0
                for k in range(_N_LEVEL):
                    acc += F[i, k] * E[k, j]
                FT[i, j] += acc
            for j in (_UX, _UE):
                FT[i, j] += F[i, _UX] * E[_UX, j] + F[i, _UE] * E[_UE, j]
        # M = T F T = F T + E F T, rows < na (into Fa): F T's rows 10, 11 are d e_10, d e_11
        for i in range(na):
            for j in range(n):
                Fa[i, j] = FT[i, j]
            ks = (_AX, _AY) if i < _N_LEVEL else (_UX, _UE)
            for k in ks:
                e = E[i, k]
                for j in range(n):
                    Fa[i, j] += e * FT[k, j]
            if i < _N_LEVEL:
                Fa[i, _BX] += E[i, _BX] * d[_BX]
                Fa[i, _BY] += E[i, _BY] * d[_BY]
        # DFx = (dT (F T x) + T F (dT x)) / 2; dT is zero from row na on
        for k in range(na):
            acc = 0.0
            for j in range(n):
                acc += FT[k, j] * xb[j]
            u[k] = acc
        for i in range(na):
            if i < _N_LEVEL:
                v[i] = (dT[i, _AX] * xb[_AX] + dT[i, _AY] * xb[_AY]
                        + dT[i, _BX] * xb[_BX] + dT[i, _BY] * xb[_BY])
            else:
                v[i] = dT[i, _UX] * xb[_UX] + dT[i, _UE] * xb[_UE]
        for i in range(na):
            acc = 0.0
            for k in range(na):
                acc += F[i, k] * v[k]
            Fv[i] = acc
        for i in range(na):
            if i < _N_LEVEL:
                a1 = ((dT[i, _AX] * u[_AX] + dT[i, _AY] * u[_AY])
                      + (dT[i, _BX] * d[_BX] * xb[_BX] + dT[i, _BY] * d[_BY] * xb[_BY]))
                a2 = Fv[i] + (E[i, _AX] * Fv[_AX] + E[i, _AY] * Fv[_AY])
            else:
                a1 = dT[i, _UX] * u[_UX] + dT[i, _UE] * u[_UE]
                a2 = Fv[i] + (E[i, _UX] * Fv[_UX] + E[i, _UE] * Fv[_UE])
            DFx[i] = 0.5 * (a1 + a2)
        # x' = T F T x
        for i in range(n):
            acc = 0.0
            if i < na:
                for j in range(n):
                    acc += Fa[i, j] * xb[j]
            else:
                acc = d[i] * xb[i]
            x_out[b, i] = acc
        # the angle's dependence on the states (linearised): e_z, the coupling's tilt,
        # bias and Earth rate, and during a turn the two sensor errors
        g[I_EZ] = -dt
        g[_UE] = -(dt * (xb[_AX] - xb[_BX]))
        g[_UX] = -(dt * -(xb[_AY] - xb[_BY]))
        g[_AX] = -(dt * xb[_UE])
        g[_BX] = -(dt * -xb[_UE])
        g[_AY] = -(dt * -xb[_UX])
        g[_BY] = -(dt * xb[_UX])
        g[I_DELTA] = fraction
        g[I_DELTA_OLD] = -fraction
        for i in range(na):
            for j in range(n):
                Fa[i, j] += DFx[i] * g[j]
        # the motion the readings do not give: the trapezoid's error, the reading noise, a gap
        doubt2 = (abs(w1[b] - 2 * w0[b] + wm[b]) * dt3_over_12h2) ** 2
        doubt2 = doubt2 + loop2
        doubt2 = doubt2 + (w_bound[b] * gap) ** 2
        _cov_predict_rows(P[b], Fa, na, d, Q, doubt2, DFx, W, P_out[b])


def predict_numpy(x, P, F, Q, dt, fraction, k_n, w0, w1, wm, w_bound, dt3_over_12h2, loop2, gap):
    """The two-position predict in numpy over the run axis: new ``x, P``.

    The reference of :func:`_two_position_predict_py` (which documents the model; equal to
    rounding), with its arguments.
    """
    n = x.shape[1]
    ax, ay = x[:, km.I_ALPHA_X], x[:, km.I_ALPHA_Y]
    u_xi, u_eta = x[:, km.I_U_XI], x[:, km.I_U_ETA]
    bx, by = x[:, km.I_BIAS_X], x[:, km.I_BIAS_Y]
    coupling = u_eta * (ax - bx) - u_xi * (ay - by)
    w = (w0 + w1) / 2 - x[:, I_EZ] - coupling
    angle = w * dt + (x[:, I_DELTA] - x[:, I_DELTA_OLD]) * fraction
    # The motion turns the tilt (stepping V through k_n) and the Earth rate alike,
    # exactly (the rotation, not its first order): the platform's azimuth is
    # integrated, so an error of the drift estimate walks the heading, and P says so
    # (nothing assumes the platform's mean azimuth is fixed).
    # Half the motion before the interval's dynamics and half after (Strang
    # splitting): the motion and the levelling do not commute, and turning at one end
    # leaves a bias of (angle x the interval's change of tilt) per interval.
    T, dT = rotations(angle / 2, k_n, n)
    FT = F @ T
    TFT = T @ FT
    DFx = 0.5 * (np.einsum('bij,bj->bi', dT @ FT, x)
                 + np.einsum('bij,bj->bi', T @ F @ dT, x))  # d x' / d angle
    # the angle's dependence on the states (linearised): the azimuth drift, the
    # coupling of tilt and Earth rate (u_eta (ax - bx) - u_xi (ay - by))
    cols = {I_EZ: -dt * DFx}
    for j, dc in ((km.I_U_ETA, ax - bx), (km.I_U_XI, -(ay - by)), (km.I_ALPHA_X, u_eta),
                  (km.I_BIAS_X, -u_eta), (km.I_ALPHA_Y, -u_xi), (km.I_BIAS_Y, u_xi)):
        cols[j] = cols.get(j, 0.0) - dt * dc[:, None] * DFx
    if fraction:
        cols[I_DELTA] = fraction * DFx
        cols[I_DELTA_OLD] = -fraction * DFx
    doubt2 = (np.abs(w1 - 2 * w0 + wm) * dt3_over_12h2) ** 2 + loop2 + (w_bound * gap) ** 2
    Q = Q + doubt2[:, None, None] * DFx[:, :, None] * DFx[:, None, :]
    return kb.predict_each(x, P, TFT, cols, Q)


_rotation_rows = kernel()(_rotation_rows_py)
_two_position_kernel = kernel(reference=predict_numpy)(_two_position_predict_py)


def two_position_predict(x, P, F, Q, na, dt, fraction, k_n, w0, w1, wm, w_bound, dt3_over_12h2, loop2, gap):
    """The two-position predict: new ``x, P``.

    One compiled loop over the runs (:func:`_two_position_predict_py`) where it applies --
    the kernels on, and ``F`` not mixing states below the turn's rows (``na =
    kalman_batch.active_rows(F) <= N_TURN_ROWS``) -- else :func:`predict_numpy`.
    """
    if not compiled.enabled() or na > N_TURN_ROWS:
        return predict_numpy(x, P, F, Q, dt, fraction, k_n, w0, w1, wm, w_bound, dt3_over_12h2, loop2, gap)
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (x, P, F, Q, w0, w1, wm, w_bound)]
    x_out, P_out = np.empty_like(arrays[0]), np.empty_like(arrays[1])
    _two_position_kernel(*arrays[:4], float(dt), float(fraction), float(k_n), *arrays[4:],
                         float(dt3_over_12h2), float(loop2), float(gap), x_out, P_out)
    return x_out, P_out


class TurningModel(KalmanModel):
    """The consistent model through the schedule's 180 deg turns, 15 states (module docstring)."""

    method = 'kalman_two_position'
    name = 'kalman_two_position'
    variant = 'consistent'
    n = N_TWO_POSITION
    follows_turns = True
    shared_covariance = False         # the linearised rotations depend on each run's state
    checks_latitude = True            # a turn separates u from the drifts

    def __init__(self, p: AlignmentParams, batch: int = 1):
        super().__init__(p, batch)
        self.follow_loop = not p.azimuth_free
        self._loop_gain = float(azimuth_loop_gain(p.azimuth_stabilisation_tau_s, p.step_s))
        self.sensor_error_sigma = km.sensor_error_sd(p)
        self.reset()

    @classmethod
    def turn_times(cls, p: AlignmentParams) -> list[float]:
        return list(p.index_times_s)

    def reset(self) -> None:
        self._w_prev: np.ndarray | None = None     # the loop rate at the reading before the last
        self._dt_prev: float | None = None
        self._w_bound = np.zeros(self.B)      # recent bound of the loop rate [rad/s]

    def measurement_variances(self, tilt) -> np.ndarray:
        """The reading noise alone: the azimuth motion is in the model."""
        return np.diag(self.Rm)

    def heading_variance_extra(self) -> float:
        return 0.0

    def sensor_error_gradient(self, done: float) -> tuple[int, float, int, float]:
        """In a turn the sensor's error goes from the old position's to the new one's at the
        turn's rate, as the platform does (the reading follows the nominal ramp)."""
        return I_DELTA, -done, I_DELTA_OLD, -(1.0 - done)

    def sensor_error(self, x, done: float) -> np.ndarray:
        """The angle sensor's error now, per run [rad] (``done``: the share of the turn made)."""
        return done * x[:, I_DELTA] + (1.0 - done) * x[:, I_DELTA_OLD]

    def _loop_rate(self, gimbal_angle, command: float) -> np.ndarray:
        """Platform azimuth rate the digital azimuth loop commands over the step after a reading:
        ``-(gimbal - command) (1 - exp(-h / tau)) / h`` (``core.platform``)."""
        return wrap_pi(gimbal_angle - command) * (-self._loop_gain / self.p.step_s)

    def predict(self, x, P, dt: float, step: TurnStep, motion: Motion):
        """The interval with the model the platform followed: the nominal turn in ``F``, the
        azimuth motion besides it (the loop's, less the azimuth drift and the coupling, and
        during a turn the new position's sensor error, spread at its constant rate)."""
        F, Q, na = self.transition(dt, step.rotation / dt)
        if step.started:
            x, P = self.begin_turn(x, P)
        # the interval as the transition has it (whole microseconds), so that stamps in whole
        # ns and model times in float seconds, a rounding apart, propagate alike
        dt = round(dt * 1e6) * 1e-6
        # Across a gap the unseen readings' commands are interpolated
        # (core.platform.loop_motion), and their doubt is the rate's recent bound over the
        # unseen time, with the reading noise through the loop
        h = self.p.step_s
        loop2, gap = 0.0, 0.0
        if self.follow_loop:
            w0 = self._loop_rate(motion.gimbal_prev, motion.command_prev)
            w1 = w0
            if dt > 1.5 * h:
                w_now = self._loop_rate(motion.gimbal_now, motion.command_now)
                w1 = loop_motion(w0, w_now, dt, h, self._w_prev, self._dt_prev) / dt
                loop2 = (self.p.gimbal_noise_arcmin * ARCMIN * self._loop_gain / h * dt) ** 2 / 2
                gap = dt - h
                self._w_bound = np.maximum(self._w_bound, np.abs(w_now))
            self._w_prev, self._dt_prev = w0, dt
            self._w_bound = np.maximum(np.abs(w0), self._w_bound * np.exp(-dt / 60.0))
            w0 = wm = w1
        else:
            w0 = w1 = wm = np.zeros(self.B)
        # the motion over the interval besides the azimuth drift's [rad]: the loop's, less the
        # tilt's coupling into the azimuth channel (at the estimate)
        coupling = (x[:, km.I_U_ETA] * (x[:, km.I_ALPHA_X] - x[:, km.I_BIAS_X])
                    - x[:, km.I_U_XI] * (x[:, km.I_ALPHA_Y] - x[:, km.I_BIAS_Y]))
        self.motion_step = (w1 - coupling) * dt
        x, P = two_position_predict(x, P, F, Q, na, dt, step.fraction, self.p.k_n_m_s, w0, w1, wm,
                                    self._w_bound, dt ** 3 / (12 * h ** 2), loop2, gap)
        if step.ended:
            x, P = self.end_turn(x, P)
        return x, P

    def begin_turn(self, x, P):
        """A turn begins: the sensor error of the position left moves to its own state.

        The platform rests at the nominal angle + ``delta_old`` and stops the turn at
        the new nominal angle + ``delta_new``: the turn is nominal + ``delta_new -
        delta_old``, spread over it at its constant rate.  ``delta_old`` keeps its
        estimate and correlations; ``delta_new`` gets a fresh prior.
        """
        i, j = I_DELTA, I_DELTA_OLD
        x[:, j] = x[:, i]
        P[:, j, :] = P[:, i, :]
        P[:, :, j] = P[:, :, i]
        x[:, i] = 0.0
        P[:, i, :] = 0.0
        P[:, :, i] = 0.0
        P[:, i, i] = self.sensor_error_sigma ** 2
        return x, P

    def end_turn(self, x, P):
        """The turn is over: the old position's error is of no further use (marginalised)."""
        j = I_DELTA_OLD
        x[:, j] = 0.0
        P[:, j, :] = 0.0
        P[:, :, j] = 0.0
        return x, P
