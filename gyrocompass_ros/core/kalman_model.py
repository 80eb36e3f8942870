"""The linear model of paper eq. 2 for the Kalman estimators, and its observability.

State ``x = [ax, ay, Vx, Vy, u_xi, u_eta, ebar_x, ebar_y, etil_x, etil_y]``
(rad, rad, m/s, m/s, rad/s x 6); measurements ``z = [ax, ay, Vx, Vy]``.

Two versions of the state matrix ``A``:

* ``paper`` -- exactly as printed in the paper.  Its rows 3-4 (``Vx'``, ``Vy'``) drop
  the ``k_n`` times drift terms that eq. 2 itself implies (``Vx' = ... - k_n ay'`` and
  ``ay'`` contains ``+ebar_y + etil_y``).  With them dropped, the drift is seen through
  ``V`` apart from ``u``, which is what makes the paper's observability rank 10.
* ``consistent`` -- derived from eq. 2 with those terms.  In one stationary position
  ``u_xi`` and ``ebar_x`` (``u_eta`` and ``ebar_y``) then only enter as differences:
  the observability rank is 8, the classical result that a stationary gyrocompass
  cannot tell east drift from heading.  Turning the platform by 180 deg flips ``u`` in
  platform axes while the drifts stay, which restores rank 10 over two positions.

While the platform turns at rate ``chi_rate`` about its vertical, the Earth-rate
components and the tilt vector rotate in platform axes (``u_xi' = -chi_rate u_eta``,
``u_eta' = chi_rate u_xi``, ``ax' += -chi_rate ay``, ``ay' += chi_rate ax``); the
consistent model carries these terms, so one filter runs through the turn.
"""
from __future__ import annotations

import numpy as np

from . import linalg as la
from .params import AlignmentParams
from .units import ARCMIN, DEG, DEG_PER_H, EARTH_RADIUS, EARTH_RATE, GRAVITY

N_STATE = 10          # the states of eq. 2
N_BIAS_STATE = 12     # ... and the accelerometer biases b_x, b_y
N_TWO_POSITION = 15   # ... the angle sensor's error delta in the position now, the azimuth drift
I_DELTA, I_EZ, I_DELTA_OLD = 12, 13, 14   # e_z, and during a turn the error of the position left
N_PARKED = 16         # ... the parked vehicle's heading (its mean: the swing is about it)
I_PSI = 15
# the states by name (STATE_NAMES): blocks of the two axes, and the single states used alone
ALPHA = slice(0, 2)       # alpha_x, alpha_y: the measured accelerometer angles
VEL = slice(2, 4)         # V_x, V_y: the integrator outputs
U = slice(4, 6)           # u_xi, u_eta: the horizontal Earth rate in platform axes
DRIFT = slice(6, 8)       # the systematic drifts ebar_x, ebar_y
GM = slice(8, 10)         # the Gauss-Markov random drifts etilde_x, etilde_y
BIAS = slice(10, 12)      # the accelerometer biases b_x, b_y
I_ALPHA_X, I_ALPHA_Y, I_U_XI, I_U_ETA, I_DRIFT_X, I_BIAS_X, I_BIAS_Y = 0, 1, 4, 5, 6, 10, 11
N_MEAS = 4
STATE_NAMES = ('alpha_x', 'alpha_y', 'V_x', 'V_y', 'u_xi', 'u_eta',
               'drift_bar_x', 'drift_bar_y', 'drift_tilde_x', 'drift_tilde_y', 'accel_bias_x', 'accel_bias_y',
               'sensor_error', 'azimuth_drift', 'sensor_error_left', 'vehicle_heading')


def measurement_matrix(n: int = N_STATE) -> np.ndarray:
    """``H``: the accelerometer angles and integrator outputs are the first four states."""
    H = np.zeros((N_MEAS, n))
    H[0, 0] = H[1, 1] = H[2, 2] = H[3, 3] = 1.0
    return H


H = measurement_matrix()


def state_matrix(p: AlignmentParams, variant: str = 'consistent', chi_rate: float = 0.0,
                 accel_bias: bool = False, n: int | None = None) -> np.ndarray:
    """Continuous state matrix ``A`` (10 x 10, or 12 x 12 with ``accel_bias``) of eq. 2.

    With ``accel_bias`` the tilt states are the accelerometer angles as *measured*,
    ``alpha + b`` (the loop levels the measured angle, so ``V`` keeps eq. 2's form),
    and ``b`` is constant.  A turn rotates the true tilt but not the body-fixed bias,
    which is why the two-position filter needs ``b``: rotating the measured angle as a
    whole would leave a ``2 b`` step unexplained at a 180 deg turn.

    Parameters
    ----------
    p : AlignmentParams
        Latitude, loop gains and the random-drift correlation rate.
    variant : {'consistent', 'paper'}
        ``paper`` is the matrix as printed (``chi_rate`` then enters only the ``u``
        rows, as in the paper).
    chi_rate : float
        Platform azimuth rate [rad/s] (non-zero only during a turn).
    """
    R, g = EARTH_RADIUS, GRAVITY
    uz = EARTH_RATE * np.sin(p.latitude_deg * DEG)
    ku, kn, mu = p.k_u, p.k_n_m_s, p.random_drift_mu_per_s
    w = chi_rate
    n = n or (N_BIAS_STATE if accel_bias else N_STATE)
    A = np.zeros((n, n))
    # alpha_x' = -Vy/R + uz ay - u_xi + ebar_x + etil_x   (- w ay while turning)
    A[0, [1, 3, 4, 6, 8]] = [uz, -1.0 / R, -1.0, 1.0, 1.0]
    # alpha_y' =  Vx/R - uz ax - u_eta + ebar_y + etil_y   (+ w ax while turning)
    A[1, [0, 2, 5, 7, 9]] = [-uz, 1.0 / R, -1.0, 1.0, 1.0]
    if variant == 'consistent':
        A[0, 1] -= w
        A[1, 0] += w
        if accel_bias:             # the true tilt is the measured angle less b
            A[0, 11] = -A[0, 1]
            A[1, 10] = -A[1, 0]
        # Vx' = -ku g ay - kn ay'      Vy' = ku g ax + kn ax'
        A[2] = -kn * A[1]
        A[2, 1] += -ku * g
        A[3] = kn * A[0]
        A[3, 0] += ku * g
    elif variant == 'paper':
        A[2, [0, 1, 2, 5]] = [kn * uz, -ku * g, -kn / R, kn]
        A[3, [0, 1, 3, 4]] = [ku * g, kn * uz, -kn / R, -kn]
    else:
        raise ValueError(f"unknown Kalman variant '{variant}' (consistent or paper)")
    A[4, 5] = -w
    A[5, 4] = w
    A[8, 8] = -mu
    A[9, 9] = -mu
    return A


def process_noise_density(p: AlignmentParams, n: int = N_STATE) -> np.ndarray:
    """Continuous white-noise intensity ``G Qc G^T`` (10 x 10) of the consistent model.

    The Gauss-Markov drift gets ``2 mu sigma^2``.  Without an azimuth-drift state
    (``n < 14``) the Earth-rate components get a small random walk standing for the
    uncompensated azimuth drift (the platform azimuth, hence ``u`` in platform axes,
    wanders at up to ``azimuth_drift_deg_h``; the intensity makes the walk reach that
    rate's effect after ``duration_s``).
    """
    sigma = p.random_drift_sigma_deg_h * DEG_PER_H
    u_n = EARTH_RATE * np.cos(p.latitude_deg * DEG)
    wz = max(p.azimuth_drift_deg_h, abs(p.drift_z_deg_h)) * DEG_PER_H
    Qc = np.zeros((n, n))
    Qc[8, 8] = Qc[9, 9] = 2.0 * p.random_drift_mu_per_s * sigma ** 2
    if n < N_TWO_POSITION:          # the two-position filter has the azimuth drift as a state
        Qc[4, 4] = Qc[5, 5] = (u_n * wz) ** 2 * p.duration_s
    if n > I_PSI:                   # the parked vehicle's heading wanders (0: it is parked)
        Qc[I_PSI, I_PSI] = (p.vehicle_wander_deg_rt_h * DEG) ** 2 / 3600.0     # deg/sqrt(h) -> rad^2/s
    return Qc


def discretise(A: np.ndarray, Qc: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation (Van Loan): ``F = expm(A h)``, ``Q = int F Qc F^T``."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    E = la.expm(M * h)
    F = np.ascontiguousarray(E[n:, n:].T)
    Q = la.matmul(F, E[:n, n:])
    return F, 0.5 * (Q + Q.T)


def transition(p: AlignmentParams, variant: str, chi_rate: float = 0.0,
               n: int = N_STATE, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Discrete ``(F, Q)`` over an interval ``dt`` (default one step ``h``).

    ``consistent``: ``F = expm(A dt)``, ``Q`` from the process-noise intensity.
    ``paper``: ``F = I + A dt`` and ``Q = I`` per step (``dt / h`` of it), as printed.
    ``n = 12`` or ``14`` adds the accelerometer biases (and the turn error and azimuth
    drift, constant states).
    """
    dt = p.step_s if dt is None else dt
    A = state_matrix(p, variant, chi_rate, accel_bias=n >= N_BIAS_STATE, n=n)
    if variant == 'paper':
        return np.eye(N_STATE) + A * dt, np.eye(N_STATE) * (dt / p.step_s)
    return discretise(A, process_noise_density(p, A.shape[0]), dt)


def azimuth_drift_sd(p: AlignmentParams) -> float:
    """The azimuth drift's prior sigma [rad/s]: the uncompensated drift the platform may have
    (``azimuth_drift_deg_h``), or the simulated one if that is larger."""
    return max(p.azimuth_drift_deg_h, abs(p.drift_z_deg_h), 1e-6) * DEG_PER_H


def sensor_error_sd(p: AlignmentParams) -> float:
    """The angle sensor's error in a position [rad]: uniform within the indexing error."""
    return p.indexing_error_arcmin * ARCMIN / np.sqrt(3.0)


def prior_sd(p: AlignmentParams, n: int = N_STATE) -> list[float]:
    """The prior sigma of the first ``n`` states of :data:`STATE_NAMES` (10, 12, 15 or 16).

    Tilt and velocity ten times their reading noise (the first reading sets them), the
    horizontal Earth rate its magnitude (any heading), the systematic drifts their prior,
    the Gauss-Markov drifts their steady sigma, the accelerometer biases their prior,
    then the angle sensor's error in the position now, the azimuth drift and the error of
    the position left (which holds nothing until a turn begins) and the parked vehicle's
    heading (any: pi).
    """
    u_n = EARTH_RATE * np.cos(p.latitude_deg * DEG)
    drift = p.drift_prior_deg_h * DEG_PER_H
    gm = p.random_drift_sigma_deg_h * DEG_PER_H
    sd = [10 * p.tilt_sigma] * 2 + [10 * p.velocity_sigma] * 2 + [u_n] * 2 + [drift] * 2 + [gm] * 2
    sd += [p.accel_bias_prior_g] * 2 + [sensor_error_sd(p), azimuth_drift_sd(p), 0.0, np.pi]
    return sd[:n]


def measurement_noise(p: AlignmentParams) -> np.ndarray:
    """``R``: the tilt and velocity reading noise the filter assumes (diagonal)."""
    return np.diag([p.tilt_sigma ** 2] * 2 + [p.velocity_sigma ** 2] * 2)


def rotation(angle: float, k_n: float = 0.0, n: int = N_STATE) -> np.ndarray:
    """State map of an instantaneous platform turn by ``angle`` (clockwise azimuth).

    Rotates the tilt and ``(u_xi, u_eta)`` in platform axes; the drifts (and biases)
    stay.  The positional path of the levelling loop (``Vx' = ... - k_n ay'``,
    ``Vy' = ... + k_n ax'``) turns the tilt's rotation into a step of ``V``, included
    with ``k_n``.  With ``n = 12`` the tilt states are measured angles ``alpha + b``:
    only ``alpha`` rotates.
    """
    c, s = np.cos(angle), np.sin(angle)
    Rot = np.array([[c, -s], [s, c]])
    T = np.eye(n)
    T[4:6, 4:6] = Rot
    D = np.zeros((2, n))                     # change of the true tilt, in terms of x
    D[:, 0:2] = Rot - np.eye(2)
    if n >= N_BIAS_STATE:
        D[:, 10:12] = np.eye(2) - Rot
    T[0:2] += D
    T[2] += -k_n * D[1]
    T[3] += k_n * D[0]
    return T


def rotation_derivative(k_n: float, n: int) -> np.ndarray:
    """``d rotation(angle) / d angle`` at 0: the state change per radian of platform turn."""
    T = np.zeros((n, n))
    T[0, [1]] = -1.0
    T[1, [0]] = 1.0
    if n >= N_BIAS_STATE:
        T[0, 11] = 1.0
        T[1, 10] = -1.0
    T[4, 5] = -1.0
    T[5, 4] = 1.0
    T[2] = -k_n * T[1]
    T[3] = k_n * T[0]
    return T


def state_scale(p: AlignmentParams) -> np.ndarray:
    """Typical magnitudes of the states, to make observability singular values comparable."""
    u_n = EARTH_RATE * np.cos(p.latitude_deg * DEG)
    drift = p.drift_prior_deg_h * DEG_PER_H
    gm = max(p.random_drift_sigma_deg_h * DEG_PER_H, 1e-12)
    return np.array([1e-3, 1e-3, 100.0, 100.0, u_n, u_n, drift, drift, gm, gm])


def observability(p: AlignmentParams, case: str, span_s: float = 60.0, n_blocks: int = N_STATE,
                  return_null_space: bool = False):
    """Rank and singular values of the (scaled) observability matrix.

    Parameters
    ----------
    case : {'paper', 'consistent', 'two_position'}
        ``paper``: the printed ``A`` in one position; ``consistent``: the derived ``A``
        in one position; ``two_position``: the derived ``A`` with a 180 deg turn after
        ``n_blocks // 2`` blocks.
    span_s : float
        Time between the stacked measurement blocks (``H F^k`` with ``F = expm(A span)``).

    Returns
    -------
    rank : int
    singular_values : ndarray
        Descending, of ``O S`` with measurements scaled by their noise and states by
        their typical magnitude (``state_scale``).
    null_space : ndarray, optional
        Unobservable directions (rows, in scaled states), with ``return_null_space``.
    """
    variant = 'paper' if case == 'paper' else 'consistent'
    if case not in ('paper', 'consistent', 'two_position'):
        raise ValueError(f"unknown case '{case}' (paper, consistent, two_position)")
    A = state_matrix(p, variant)
    F = la.expm(A * span_s)
    S = np.diag(state_scale(p))
    W = np.diag(1.0 / np.sqrt(np.diag(measurement_noise(p))))
    turn_at = n_blocks // 2 if case == 'two_position' else n_blocks
    T = np.eye(N_STATE)
    blocks = []
    for k in range(n_blocks):
        if k == turn_at:
            T = rotation(np.pi, p.k_n_m_s) @ T
        blocks.append(W @ H @ T @ S)
        T = F @ T
    obs = np.vstack(blocks)
    _, sv, Vt = np.linalg.svd(obs)
    rank = int(np.sum(sv > sv[0] * 1e-10))
    if return_null_space:
        return rank, sv, Vt[rank:]
    return rank, sv


class LinearWorld:
    """A world that obeys eq. 2's linear model exactly (``F = expm(A h)``), batched.

    For checking a filter against the model it was built on: the paper's variant
    against a world with the paper's own ``A`` (where drift and heading are separable,
    which the physical platform does not allow).  States ``(B, 10)``; the Gauss-Markov
    drift is driven with its exact discretisation; readings carry white noise.
    """

    def __init__(self, p: AlignmentParams, variant: str, heading_rad, drift_rad_s, tilt_rad=(0.0, 0.0),
                 seed: int = 0):
        heading = np.atleast_1d(np.asarray(heading_rad, float))
        self.B = heading.size
        self.p = p
        self.F = la.expm(state_matrix(p, variant) * p.step_s)
        u_n = EARTH_RATE * np.cos(p.latitude_deg * DEG)
        self.x = np.zeros((self.B, N_STATE))
        self.x[:, 0:2] = tilt_rad
        self.x[:, 4] = -u_n * np.sin(heading)
        self.x[:, 5] = u_n * np.cos(heading)
        self.x[:, 6:8] = drift_rad_s
        self.rng = np.random.default_rng(seed)
        self.phi = np.exp(-p.random_drift_mu_per_s * p.step_s)
        self.gm = p.random_drift_sigma_deg_h * DEG_PER_H * np.sqrt(1.0 - self.phi ** 2)
        self.noise = np.sqrt(np.diag(measurement_noise(p)))
        self.t = 0.0

    def reading(self):
        """``(tilt, velocity)`` with white noise, each ``(B, 2)``."""
        z = self.x[:, :N_MEAS] + self.noise * self.rng.standard_normal((self.B, N_MEAS))
        return z[:, 0:2], z[:, 2:4]

    def heading(self):
        return np.arctan2(-self.x[:, 4], self.x[:, 5])

    def step(self):
        self.x = la.rows(self.x, self.F)
        self.x[:, 8:10] = self.phi * self.x[:, 8:10] + self.gm * self.rng.standard_normal((self.B, 2))
        self.t += self.p.step_s
