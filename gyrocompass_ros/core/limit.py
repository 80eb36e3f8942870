"""The accuracy limit: the optimal linear filter's heading sigma for a turn schedule.

A covariance analysis of the consistent model of eq. 2 (``core.kalman_model``: the same
``state_matrix``, ``discretise``, ``rotation_derivative`` and ``measurement_noise`` as the
Kalman estimators, no second model): the covariance of a Kalman filter matched to that
model, fed every sample, propagated over a schedule of 180 deg turns (any list of
turn times; each turn lasts ``turn_steps`` at the slew rate, alternately +180 and -180 deg
as the platform turns).  No real filter on this model can have a smaller heading sigma;
the ratio of an estimator's error to it says what is left to gain.

States: the 10 of eq. 2, the accelerometer biases (a turn rotates the tilt but not the
body-fixed bias; ``accel_bias``) and, with ``indexing``, one servo error ``delta_k`` per
turn: after turn ``k`` the platform stands at its nominal angle ``+ delta_k`` while the
angle sensor reads the nominal angle (as in ``core.platform``: the errors do not add up
from turn to turn), with the uniform prior's variance ``bound^2 / 3``.  It enters the
Earth rate in platform axes as the extra rotation ``(delta_k - delta_{k-1}) d rotation /
d angle`` at the end of the turn, linearised about the nominal Earth rate, and the
vehicle heading as ``- delta_k``.

With ``azimuth_drift`` the azimuth gyro's uncompensated drift ``e_z`` is a state too
(constant, the two-position filter's prior ``max(azimuth_drift_deg_h, |drift_z_deg_h|)``):
the platform's motion besides what the gimbal shows is then unknown by ``e_z t``, which
rotates the Earth rate in platform axes (linearised about the nominal Earth rate of
the position, during a turn of the position it left) -- the model the Kalman
estimators carry.  Without it that motion is taken as known.

Assumptions (stated, since a limit is only as good as them): the platform's azimuth
motion under its loop is known from the gimbal reading (up to ``e_z`` with
``azimuth_drift``), with no random walk on the Earth rate; the priors are the Kalman estimators' (tilt
and V within ten reading sigmas, Earth-rate components ``u_N``, drifts ``drift_prior``,
biases ``accel_bias_prior``); the platform is level at the turns (the tilt's rotation
adds no uncertainty) unless ``initial_tilt_rad`` is given.  Level and settled, the heading
sigma does not depend on the heading (the two channels are alike), which the tests check.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from . import kalman_batch as kb
from . import kalman_model as km
from .estimators import estimator_class
from .estimators.base import MODEL_HEADING_SIGMA
from .params import AlignmentParams, PlatformParams
from .platform import turn_steps
from .units import ARCMIN, DEG, EARTH_RATE


def filter_sigma(P0: np.ndarray, step: Callable[[int], tuple], H: np.ndarray, R: np.ndarray,
                 J: Callable[[int], np.ndarray], n_steps: int, stop=None, extra=None) -> np.ndarray:
    """Sigma of ``J(k) x`` after each measurement of a Kalman filter, covariance only.

    Parameters
    ----------
    P0 : (n, n) prior covariance at step 0 (measured at once).
    step : ``k -> (F, Q, T)``: the transition from step ``k - 1`` to ``k`` and an event map
        ``T`` applied after it (``P = T P T^T``; None for none).
    H, R : measurement matrix (first states only, ``H = [I 0]``) and diagonal noise.
    J : ``k -> (n,)`` the linear functional whose sigma is wanted at step ``k``.
    n_steps : number of steps after step 0.
    stop : ``(k, sigma) -> bool``, optional: end early (the result is then shorter).
    extra : ``k -> (h, r)`` or None, optional: one more scalar measurement ``h x`` of
        variance ``r`` at step ``k`` (None: none then).

    Returns
    -------
    ndarray (n_steps + 1,)
    """
    m = H.shape[0]
    if not np.array_equal(H, np.eye(m, P0.shape[0])):
        raise ValueError('filter_sigma takes measurements of the first states (H = [I 0])')
    z = np.zeros((1, m))
    x = np.zeros((1, P0.shape[0]))
    P = P0[None].copy()
    out = np.empty(n_steps + 1)
    for k in range(n_steps + 1):
        if k:
            F, Q, T = step(k)
            P = F @ P @ F.T + Q
            if T is not None:
                P = T @ P @ T.T
        _, P = kb.update_direct(x, P, z, R)
        more = extra(k) if extra is not None else None
        if more is not None:
            hr, r = more
            Ph = P[0] @ hr
            P = (P[0] - np.outer(Ph, Ph) / (hr @ Ph + r))[None]
            P = 0.5 * (P + np.swapaxes(P, 1, 2))
        j = J(k)
        out[k] = np.sqrt(max(float(j @ P[0] @ j), 0.0))
        if stop is not None and stop(k, out[k]):
            return out[:k + 1]
    return out


def _embed(M: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros((n, n))
    out[:M.shape[0], :M.shape[1]] = M
    return out


def heading_sigma(p: AlignmentParams, turn_times_s: Sequence[float], duration_s: float | None = None,
                  indexing: bool = True, accel_bias: bool = True, heading_deg: float = 0.0,
                  cumulative: bool = False, stop_below: float | None = None, azimuth_drift: bool = False,
                  initial_tilt_rad: tuple[float, float] | None = None, start_error: bool = False,
                  parked: bool = False):
    """The optimal filter's heading sigma vs time for turns starting at ``turn_times_s``.

    Parameters
    ----------
    p : AlignmentParams
        Latitude, loop gains, reading noise (``tilt_sigma``, ``velocity_sigma``: assumed or the sensor's),
        random drift, priors, slew rate, ``indexing_error_arcmin`` and the step.
    turn_times_s : sequence of float
        When each 180 deg turn starts [s] (rounded to the step); turns may not overlap.
    duration_s : float, optional
        End of the analysis (default ``p.duration_s``).
    indexing : bool
        Give each turn its servo error (uniform within ``indexing_error_arcmin``).
    accel_bias : bool
        Carry the accelerometer biases as states.
    heading_deg : float
        The nominal vehicle heading the indexing terms are linearised about.
    cumulative : bool
        Servo errors that add up (each turn is ``180 deg + delta_k`` from where the
        platform stood, the sensor reading the nominal angle), instead of the simulated
        platform's absolute ones (each position at its nominal angle ``+ delta_k``).
    azimuth_drift : bool
        Carry the azimuth drift ``e_z`` as an unknown constant (the Kalman estimators'
        model); without it the platform's azimuth motion is known.
    initial_tilt_rad : (2,) float, optional
        Linearise the platform's rotations (a turn's servo error, the azimuth drift)
        about the loop's noise-free response from this initial tilt, with the
        integrators at zero as the simulator starts: a rotation then also turns the
        tilt (and steps ``V`` through ``k_n``), which a turn made while the platform
        still levels reveals.  Default: about a level, settled platform (the rotation
        shows only in the Earth rate), which understates what such a turn reveals.
    start_error : bool
        The position the alignment starts in has an unknown error of its own, like every
        later one (the Kalman filters' model: they cannot know whether the platform was
        indexed before they started); default: the simulator's, which starts exact.
    stop_below : float, optional
        Stop once the last turn is over and sigma is at or below this [rad] (sigma
        cannot grow after it); the arrays then end there.
    parked : bool
        The vehicle is parked (the Kalman filters' parked model): its heading ``psi`` is
        a state (any prior; a random walk of ``vehicle_wander_deg_rt_h``) and every
        sample at rest reads the gimbal, ``chi - delta - psi`` with the reading noise
        (the swing averaged out perfectly, which no filter beats).

    Returns
    -------
    t : ndarray (T,) [s]
    sigma : ndarray (T,) [rad], the vehicle heading's sigma after the sample at ``t``.
    """
    h = p.step_s
    duration_s = p.duration_s if duration_s is None else duration_s
    n_steps = int(round(duration_s / h))
    n_turn = turn_steps(p.slew_rate_deg_s, h)
    starts = sorted(int(round(t / h)) for t in turn_times_s)
    for a, b in zip(starts, starts[1:]):
        if b < a + n_turn:
            raise ValueError(f'turns at {a * h:g} s and {b * h:g} s overlap (a turn lasts {n_turn * h:g} s)')
    if any(s < 0 for s in starts):
        raise ValueError('turn times must be >= 0')
    bound = p.indexing_error_arcmin * ARCMIN
    use_delta = indexing and bound > 0
    nb = km.N_BIAS_STATE if accel_bias else km.N_STATE
    i_ez = nb                                   # the azimuth drift, if carried
    nd = nb + (1 if azimuth_drift else 0)       # the first servo error
    s0 = 1 if start_error and use_delta else 0  # the start position's error, if unknown
    n_pos = nd + (s0 + len(starts) if use_delta else 0)
    i_psi = n_pos                               # the parked vehicle's heading, if carried
    n = n_pos + (1 if parked else 0)

    def delta_of(pos):
        """The state of the servo error of position ``pos`` (0: the start; ``i + 1``: after turn ``i``)."""
        return nd + s0 + pos - 1
    rate = np.pi / (n_turn * h)
    Qc = _embed(km.process_noise_density(p.replace(azimuth_drift_deg_h=0.0, drift_z_deg_h=0.0), nb), n)
    if parked:
        Qc[i_psi, i_psi] = km.process_noise_density(p, km.N_PARKED)[km.I_PSI, km.I_PSI]
    u_n = EARTH_RATE * np.cos(p.latitude_deg * DEG)

    # schedule: which turn (if any) each step belongs to, and the position after it
    turn_of = np.full(n_steps + 1, -1)
    for i, s in enumerate(starts):
        turn_of[s + 1:min(s + n_turn, n_steps) + 1] = i
    position = np.zeros(n_steps + 1, dtype=int)     # number of turns completed by step k
    for s in starts:
        position[s + n_turn:] += 1

    def u_nominal(pos):
        chi = heading_deg * DEG + np.pi * (pos % 2)
        return np.array([-u_n * np.sin(chi), u_n * np.cos(chi)])

    # transitions by turn direction (0 at rest)
    trans = {}
    for sign in (0, 1, -1):
        A = _embed(km.state_matrix(p, 'consistent', sign * rate, accel_bias=accel_bias, n=nb), n)
        trans[sign] = km.discretise(A, Qc, h)

    def turn_sign(k):
        i = turn_of[k]
        return 0 if i < 0 else (1 if i % 2 == 0 else -1)

    # the state a rotation acts on, per step: the nominal Earth rate of the position
    # (level, settled), or the loop's noise-free response from the initial tilt
    D = km.rotation_derivative(p.k_n_m_s, nb)

    def coupling_gradient(x):
        """d/dx of the tilt's coupling into the azimuth channel, u_eta (ax - bx) - u_xi (ay - by)."""
        g = np.zeros(nb)
        ax, ay, u_xi, u_eta = x[km.I_ALPHA_X], x[km.I_ALPHA_Y], x[km.I_U_XI], x[km.I_U_ETA]
        bx, by = (x[km.I_BIAS_X], x[km.I_BIAS_Y]) if accel_bias else (0.0, 0.0)
        g[[km.I_ALPHA_X, km.I_ALPHA_Y, km.I_U_XI, km.I_U_ETA]] = [u_eta, -u_xi, -(ay - by), ax - bx]
        if accel_bias:
            g[[km.I_BIAS_X, km.I_BIAS_Y]] = [-u_eta, u_xi]
        return g

    nominal = np.zeros((n_steps + 1, nb))
    if initial_tilt_rad is None:
        for k in range(n_steps + 1):
            nominal[k, km.U] = u_nominal(position[k])
    else:
        x = np.zeros(nb)
        x[km.ALPHA] = initial_tilt_rad
        x[km.U] = u_nominal(0)
        for k in range(n_steps + 1):
            if k:
                # the loop, and the coupling's rotation of the platform (as the filter models it)
                x = trans[turn_sign(k)][0][:nb, :nb] @ x
                x = x - h * (coupling_gradient(x) @ x / 2) * (D @ x)
            nominal[k] = x
    moved = nominal @ D.T        # d state / d platform rotation, per step

    def step(k):
        F, Q = trans[turn_sign(k)]
        if azimuth_drift or initial_tilt_rad is not None:
            # the platform turns at -(e_z + coupling) besides the known motion: linearised
            F = F.copy()
            if azimuth_drift:
                F[:nb, i_ez] -= h * moved[k - 1]
            if initial_tilt_rad is not None:
                F[:nb, :nb] -= h * np.outer(moved[k - 1], coupling_gradient(nominal[k - 1]))
        i = turn_of[k]
        T = None
        if i >= 0 and use_delta and k == starts[i] + n_turn:      # the end of turn i: its servo error
            T = np.eye(n)
            T[:nb, delta_of(i + 1)] += moved[k]
            if (i > 0 or s0) and not cumulative:
                T[:nb, delta_of(i)] -= moved[k]
        return F, Q, T

    def J(k):
        pos = position[k]
        u = u_nominal(pos)
        j = np.zeros(n)
        j[km.U] = np.array([-u[1], u[0]]) / u_n ** 2
        if use_delta and (pos > 0 or s0):
            if cumulative:
                j[nd:delta_of(pos) + 1] = -1.0
            else:
                j[delta_of(pos)] = -1.0
        return j

    sd = km.prior_sd(p, km.N_BIAS_STATE if accel_bias else km.N_STATE)
    sd[km.GM] = [max(s, 1e-15) for s in sd[km.GM]]          # P0 stays invertible
    if azimuth_drift:
        sd += [km.azimuth_drift_sd(p)]
    if use_delta:
        sd += [bound / np.sqrt(3.0)] * (s0 + len(starts))
    if parked:
        sd += [np.pi]
    P0 = np.diag(np.square(sd))
    after = (starts[-1] + n_turn) if starts else 0
    stop = None if stop_below is None else (lambda k, s: k >= after and s <= stop_below)
    r_gimbal = (p.gimbal_noise_arcmin * ARCMIN) ** 2 + MODEL_HEADING_SIGMA ** 2

    def gimbal(k):
        """The parked vehicle's reading: heading functional J less psi, at rest."""
        if turn_of[k] >= 0:
            return None
        hr = J(k)
        hr[i_psi] = -1.0
        return hr, r_gimbal
    sigma = filter_sigma(P0, step, km.measurement_matrix(n), km.measurement_noise(p), J, n_steps, stop,
                         extra=gimbal if parked else None)
    return np.arange(sigma.size) * h, sigma


def sigma_at(t: np.ndarray, sigma: np.ndarray, t_s: float) -> float:
    """``sigma`` at the sample nearest ``t_s``."""
    return float(sigma[int(np.argmin(np.abs(t - t_s)))])


def scenario_sigma(params: dict, turn_times_s: Sequence[float], duration_s: float = 900.0,
                   n_headings: int = 12, parked: bool = True, **kw):
    """The limit of a simulated scenario: what no estimator of the Kalman filters' model can beat.

    ``params`` holds both schemas' names (a params file, a Monte Carlo grid point): the
    azimuth drift unknown within the filters' prior (``azimuth_drift``), the rotations
    linearised about the levelling from the platform's initial tilt
    (``initial_tilt_x_deg``, ``initial_tilt_y_deg``), the start position's error unknown
    like every later one's (``start_error``), the vehicle parked (``parked``, the filters'
    model; the simulator's swings about a constant heading), and, since a turn made while tilted
    tells more at some headings than at others, the RMS of sigma over ``n_headings``
    headings spread over the circle (the Monte Carlo draws them uniformly).

    Returns ``t`` [s] and ``sigma`` [rad] as :func:`heading_sigma`.
    """
    p = AlignmentParams.from_mapping(params, unknown='ignore')
    pp = PlatformParams.from_mapping(params, unknown='ignore')
    tilt = (pp.initial_tilt_x_deg * DEG, pp.initial_tilt_y_deg * DEG)
    return sigma_over_headings(p, turn_times_s, duration_s, n_headings, azimuth_drift=True,
                               initial_tilt_rad=tilt, start_error=True, parked=parked, **kw)


def sigma_over_headings(p: AlignmentParams, turn_times_s: Sequence[float], duration_s: float | None = None,
                        n_headings: int = 12, **kw):
    """RMS over ``n_headings`` headings spread over the circle of :func:`heading_sigma`'s sigma.

    Level and settled (no ``initial_tilt_rad``) the sigma does not depend on the
    heading and one is computed; ``stop_below`` is not supported.
    """
    if kw.get('initial_tilt_rad') is None:
        n_headings = 1
    var = None
    for heading in np.arange(n_headings) * 360.0 / n_headings:
        t, s = heading_sigma(p, turn_times_s, duration_s, heading_deg=float(heading), **kw)
        var = s ** 2 if var is None else var + s ** 2
    return t, np.sqrt(var / n_headings)


def method_turns(p: AlignmentParams, method: str) -> list[float] | None:
    """The turn schedule of ``method`` (None: it never turns, no limit below the east-drift ambiguity);
    the method's estimator answers (``Estimator.turn_times``)."""
    return estimator_class(method).turn_times(p)


_STUDY_CACHE: dict = {}


def study_limit(params: dict, method: str, t_s: float) -> float | None:
    """The limit for a Monte Carlo study: ``montecarlo --limit gyrocompass_ros.core.limit:study_limit``.

    For ``kalman_two_position`` (its schedule: ``index_count`` turns from
    ``index_time_s``) and ``double`` (its turn at ``position1_time_s``) the scenario's
    limit (:func:`scenario_sigma`) [deg] at ``t_s``, cached per grid point and method;
    None for the one-position methods.
    """
    turns = method_turns(AlignmentParams.from_mapping(params, unknown='ignore'), method)
    if turns is None:
        return None
    key = (tuple(sorted(params.items())), method)
    if key not in _STUDY_CACHE:
        _STUDY_CACHE[key] = scenario_sigma(params, turns, max(900.0, t_s))
    t, sigma = _STUDY_CACHE[key]
    return float(np.degrees(sigma_at(t, sigma, t_s)))
