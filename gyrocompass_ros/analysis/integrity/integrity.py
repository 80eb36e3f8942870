"""The integrity stress matrix: does any published heading lie about its sigma?

Each case runs the two-position Kalman alignment over the batched platform model with
one change from the paper case -- a parameter anywhere in the schema's range, a fault
of the input (samples missing, outliers, duplicates), a start in the turned position,
a restart -- and counts, as a consumer of ``alignment/heading`` would see it:

* **misleading**: runs with any published heading whose ``|error|`` exceeds 4 of its
  own published sigmas (the node publishes ``unaligned_sigma_deg`` until aligned);
* **within 3 sigma**: the share of published aligned samples inside 3 sigma;
* **NEES** at 2 and 15 min against its chi-square bounds, and the time to aligned.

The runs go through :class:`~gyrocompass_ros.core.session.AlignmentSession`, the alignment
node's own path (its input gate, so what the gate rejects never reaches the estimator;
its restarts, turn commanding and published sigma), with the model turned where the node
calls ``platform/index``.  Run ``python bench/integrity.py`` for the table; the tests run a
subset with fewer runs.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...contract import PLATFORM_FRAME, VEHICLE_FRAME
from ...core.angles import wrap_pi
from ...core.params import AlignmentNodeParams, AlignmentParams, PlatformParams
from ...core.platform import PlatformModel
from ...core.readings import GIMBAL, TILT, VELOCITY
from ...core.session import AlignmentSession
from ...core.units import DEG
from ..montecarlo import stats
from ..montecarlo.runs import scenario

UNALIGNED_DEG = AlignmentNodeParams().unaligned_sigma_deg     # what the node publishes until aligned


@dataclass
class Case:
    """One row of the matrix: a name, parameter changes and an input fault.

    ``fault`` is one of '', 'gap1', 'gap3', 'gap10', 'drop5', 'outlier', 'duplicate',
    'frame', 'start_turned', 'restart_after_turn', 'huge', 'gap_turn_start', 'gap_turn',
    'gap_long', and for a second turn at 220 s (``index_count`` >= 2, ``index_period_s``
    180) 'gap_turn2_start', 'gap_turn2'.  Forged messages, each arriving before the real
    one of its stamp: 'forged' (a gimbal reading 1 deg off, every 50th stamp),
    'forged_tilt' (a tilt 1e-4 rad off), 'forged_future' (a gimbal reading 1 deg off,
    stamped 3 steps ahead), 'gimbal_frame' (a gimbal reading 10 deg off in another frame).
    """
    name: str
    platform: dict = field(default_factory=dict)
    alignment: dict = field(default_factory=dict)
    fault: str = ''

    def params(self) -> tuple[PlatformParams, AlignmentParams]:
        """The case as one params file for both nodes would give it: a platform value
        whose name the alignment shares reaches it too, unless ``alignment`` sets it."""
        shared = {k: v for k, v in self.platform.items() if k in AlignmentParams.field_map()}
        return (PlatformParams().replace(**self.platform),
                AlignmentParams().replace(**{**shared, **self.alignment}))


MULTI = {'index_count': 5, 'index_period_s': 180.0}     # turns at 40, 220, 400, 580, 760 s
CASES = [
    Case('paper case'),
    Case('latitude 80', {'latitude_deg': 80.0}),
    Case('latitude -80', {'latitude_deg': -80.0}),
    Case('latitude 30', {'latitude_deg': 30.0}),
    Case('latitude 0', {'latitude_deg': 0.0}),
    Case('drift 30 deg/h', {'drift_x_deg_h': 30.0, 'drift_y_deg_h': -30.0}, {'drift_prior_deg_h': 30.0}),
    Case('drift 0', {'drift_x_deg_h': 0.0, 'drift_y_deg_h': 0.0}),
    Case('random drift 0.05 deg/h', {'random_drift_sigma_deg_h': 0.05}),
    Case('random drift 0.05 deg/h, mu 1e-3',
         {'random_drift_sigma_deg_h': 0.05, 'random_drift_mu_per_s': 1e-3}),
    Case('tilt noise 10x', {'tilt_noise_rad': 1e-5}),
    Case('tilt noise 10x, alignment says 1e-6', {'tilt_noise_rad': 1e-5}, {'tilt_sigma_rad': 1e-6}),
    Case('velocity noise 10x', {'velocity_noise_m_s': 1.0}),
    Case('accelerometer bias 1e-3 g', {'accel_bias_g': 1e-3}, {'accel_bias_prior_g': 1e-3}),
    Case('indexing error 10 arcmin', {'indexing_error_arcmin': 10.0}),
    Case('indexing error 0', {'indexing_error_arcmin': 0.0}),
    Case('swing 3 deg', {'swing_amplitude_deg': 3.0}),
    Case('swing 1 deg / 2 s', {'swing_period_s': 2.0}),
    Case('no swing', {'swing_amplitude_deg': 0.0}),
    Case('azimuth drift 3 deg/h', {'drift_z_deg_h': 3.0}),
    Case('azimuth loop tau 5 s', {'azimuth_stabilisation_tau_s': 5.0}),
    Case('azimuth loop tau 300 s', {'azimuth_stabilisation_tau_s': 300.0}),
    Case('free azimuth', {'azimuth_free': True}),
    Case('initial tilt 10 deg', {'initial_tilt_x_deg': 10.0, 'initial_tilt_y_deg': -10.0}),
    Case('initial azimuth error 10 deg', {'initial_azimuth_error_deg': 10.0}),
    Case('1 sample missing', fault='gap1'),
    Case('3 samples missing', fault='gap3'),
    Case('10 samples missing', fault='gap10'),
    Case('random 5% missing', fault='drop5'),
    Case('gap at the turn start', fault='gap_turn_start'),
    Case('turn unseen in a gap', alignment={'max_gap_s': 30.0}, fault='gap_turn'),
    Case('gap longer than max_gap_s', fault='gap_long'),
    Case('outliers', fault='outlier'),
    Case('absurd value 1e308', fault='huge'),
    Case('duplicated stamps', fault='duplicate'),
    Case('wrong frame', fault='frame'),
    Case('forged gimbal reading, first of its stamp', fault='forged'),
    Case('forged tilt, first of its stamp', fault='forged_tilt'),
    Case('forged gimbal reading 3 steps ahead', fault='forged_future'),
    Case('gimbal reading in a foreign frame', fault='gimbal_frame'),
    Case('start turned', fault='start_turned'),
    Case('restart after the turn', fault='restart_after_turn'),
    Case('multi-position (5 turns, 180 s apart)', alignment=MULTI),
    Case('multi-position: gap at the second turn start', alignment=MULTI, fault='gap_turn2_start'),
    Case('multi-position: second turn unseen in a gap', alignment={**MULTI, 'max_gap_s': 30.0},
         fault='gap_turn2'),
    # the classes an independent check found outside the list (issue 19)
    Case('swing 0.5 deg / 1.5 s (3 samples), latitude 45', {'latitude_deg': 45.0, 'swing_amplitude_deg': 0.5,
                                                             'swing_period_s': 1.5}),
    Case('swing 0.5 deg / 1.5 s, multi-position', {'latitude_deg': 45.0, 'swing_amplitude_deg': 0.5,
                                                   'swing_period_s': 1.5}, MULTI),
    Case('swing 0.5 deg / 0.75 s (aliased to 1.5 s)', {'latitude_deg': 45.0, 'swing_amplitude_deg': 0.5,
                                                       'swing_period_s': 0.75}),
    Case('swing 3 s at a step of 1 s', {'swing_amplitude_deg': 0.5, 'swing_period_s': 3.0, 'step_s': 1.0}),
    Case('angle sensor noise 1 arcmin, multi-position', {'gimbal_noise_arcmin': 1.0}, MULTI),
    Case('angle sensor noise 2 arcmin', {'gimbal_noise_arcmin': 2.0}),
    Case('latitude 45, alignment told 60', {'latitude_deg': 45.0}, {'latitude_deg': 60.0}),
]


@dataclass
class CaseResult:
    name: str
    runs: int
    misleading: int
    within_3sigma: float        # share of aligned published samples
    nees_2min: float
    nees_15min: float
    nees_bounds: tuple
    time_aligned: float | None   # when every run was aligned
    p95_2min_deg: float
    p95_15min_deg: float
    rejected: dict
    worst: tuple = ()            # (t [s], error [deg], sigma [deg]) of the largest |error| / sigma


def _messages(s, k: int, fault: str, rng, step_s: float):
    """The sensor messages of model sample ``s`` (step ``k``), with the case's fault."""
    stamp = int(round(s.t * 1e9))
    gimbal = np.stack([s.gimbal_angle, s.gimbal_rate], axis=1)
    msgs = [(TILT, stamp, PLATFORM_FRAME, s.tilt), (VELOCITY, stamp, PLATFORM_FRAME, s.velocity),
            (GIMBAL, stamp, PLATFORM_FRAME, gimbal)]
    at = 160                                      # 80 s: after the turn, before aligned is old
    if (fault == 'gap1' and k == at) or (fault == 'gap3' and at <= k < at + 3) or \
            (fault == 'gap10' and at <= k < at + 10) or (fault == 'drop5' and rng.random() < 0.05):
        return msgs[:1]                           # the partners never come: unmatched
    if (fault == 'gap_turn_start' and 81 <= k < 85) or (fault == 'gap_turn' and 78 <= k < 120) or \
            (fault == 'gap_long' and 300 <= k < 330) or (fault == 'gap_turn2_start' and 441 <= k < 445) or \
            (fault == 'gap_turn2' and 438 <= k < 480):
        return []
    if fault == 'outlier' and k % 97 == 50:
        bad = s.tilt + 5e-4                       # 500 sigma of the tilt noise
        msgs[0] = (TILT, stamp, PLATFORM_FRAME, bad)
    if fault == 'huge' and k == at:
        msgs[0] = (TILT, stamp, PLATFORM_FRAME, np.full_like(s.tilt, 1e308))
    if fault == 'duplicate' and k % 50 == 10:
        msgs.insert(1, (TILT, stamp, PLATFORM_FRAME, s.tilt + 1e-4))
    if fault == 'frame' and k % 20 == 5:
        msgs[1] = (VELOCITY, stamp, VEHICLE_FRAME, s.velocity + 10.0)
    forged = gimbal + [DEG, 0.0]                   # the real angle + 1 deg
    if fault == 'forged' and k % 50 == 10:
        msgs.insert(0, (GIMBAL, stamp, PLATFORM_FRAME, forged))
    if fault == 'forged_tilt' and k % 50 == 10:
        msgs.insert(0, (TILT, stamp, PLATFORM_FRAME, s.tilt + 1e-4))
    if fault == 'forged_future' and k % 50 == 10:
        msgs.append((GIMBAL, stamp + int(round(3 * step_s * 1e9)), PLATFORM_FRAME, forged))
    if fault == 'gimbal_frame' and k % 20 == 5:
        msgs.insert(0, (GIMBAL, stamp, VEHICLE_FRAME, gimbal + [10 * DEG, 0.0]))
    return msgs


class _ModelTurns:
    """The session's :class:`~gyrocompass_ros.core.session.Turns` over the model: the turn
    starts at once (before the model's next step), its reply comes after the sample."""

    def __init__(self, model: PlatformModel):
        self.model = model
        self.calls = 0
        self.sent: int | None = None

    def ready(self) -> bool:
        return True

    def send(self) -> int:
        self.model.command_index()
        self.calls += 1
        self.sent = self.calls
        return self.calls

    def abandon(self, call) -> None:
        pass

    def reply(self, session: AlignmentSession) -> None:
        if self.sent is not None:
            session.on_index_reply(self.sent, session.generation, True, 'turning')
            self.sent = None


def run_case(case: Case, n_runs: int = 100, duration_s: float = 900.0, seed: int = 11,
             schedule: dict | None = None, method: str = 'kalman_two_position') -> CaseResult:
    """Run one case over ``n_runs`` random headings; count what a consumer would see.

    ``schedule`` overrides the case's Kalman schedule (e.g. :data:`MULTI` runs the matrix
    multi-position); a case that sets its own keeps it.  ``method`` is any of the
    estimators (the matrix runs the two-position filter).
    """
    base, ap = case.params()
    if schedule:
        ap = ap.replace(**{k: v for k, v in schedule.items() if k not in case.alignment})
    runs = scenario(base, n_runs, seed=seed)
    model = PlatformModel(runs)
    turns = _ModelTurns(model)
    session = AlignmentSession(ap, AlignmentNodeParams(), n_runs, method, turns=turns)
    rng = np.random.default_rng(seed + 1)
    n = int(round(duration_s / model.h)) + 1
    if case.fault == 'start_turned':            # turned before the alignment starts
        model.command_index()
        model.step(int(round(60.0 / model.h)))
    restart_at = 300.0 if case.fault == 'restart_after_turn' else None
    t = np.empty(n)
    err = np.full((n, n_runs), np.nan)
    sig = np.full((n, n_runs), np.nan)
    truth: dict[int, tuple[int, np.ndarray]] = {}     # stamp -> (step, vehicle heading)

    def published(estimate) -> None:
        """What a node publishes for the sample the estimate is of (one per run)."""
        if estimate is not None:
            k, heading = truth[estimate.stamp_ns]
            err[k], sig[k] = wrap_pi(estimate.heading - heading), estimate.sigma

    first_all = None
    for k in range(n):
        s = model.sample()
        t[k] = s.t
        truth[int(round(s.t * 1e9))] = (k, s.vehicle_heading.copy())
        for msg in _messages(s, k, case.fault, rng, model.h):
            published(session.offer(*msg))
            turns.reply(session)
        if restart_at is not None and s.t >= restart_at:
            session.restart('the case restarts it')
            restart_at = None
        if (case.fault == 'gap_turn' and k == 80) or (case.fault == 'gap_turn2' and k == 440):
            model.command_index()                    # a turn it never sees
        if session.aligned_runs.all() and first_all is None:
            first_all = s.t
        if k < n - 1:
            model.step()
    published(session.flush())
    valid = np.isfinite(err)
    bad = valid & (np.abs(err) > 4 * sig)
    on = valid & (sig < UNALIGNED_DEG * DEG)
    within = float(np.mean(np.abs(err[on]) <= 3 * sig[on])) if on.any() else float('nan')

    def at(time_s):
        k = min(int(np.searchsorted(t, time_s - 1e-9)), len(t) - 1)
        e, sg = err[k], est_sigma_hist[k]
        ok = np.isfinite(e) & np.isfinite(sg)          # the runs aligned by then
        nees = float(stats.nees(e[ok], sg[ok])) if ok.any() else float('nan')
        p95 = float(stats.error_percentiles(e)['p95'] / DEG)
        return nees, p95

    est_sigma_hist = np.where(sig >= UNALIGNED_DEG * DEG, np.nan, sig)
    n2, p2 = at(120.0)
    n15, p15 = at(duration_s)
    gate = session.gate
    rejected = {**{k: v for k, v in gate.rejected.items() if v}, 'unmatched': gate.unmatched,
                'innovation': session.rejected['innovation'],
                'estimator_restarts': session.estimator.restarts}
    ratio = np.where(valid, np.abs(err) / sig, 0.0)
    k, b = np.unravel_index(np.argmax(ratio), ratio.shape)
    worst = (float(t[k]), float(err[k, b] / DEG), float(sig[k, b] / DEG))
    return CaseResult(case.name, n_runs, int(bad.any(axis=0).sum()), within, n2, n15,
                      stats.nees_bounds(n_runs), first_all, p2, p15,
                      {k: v for k, v in rejected.items() if v}, worst)


def format_table(results: list[CaseResult]) -> str:
    """A Markdown table of the matrix."""
    lines = ['| case | runs | misleading | within 3σ | NEES 2 min | NEES 15 min | bounds | aligned at | '
             'p95 2 min | p95 15 min | worst: t, error, σ | rejected / restarts |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for r in results:
        lo, hi = r.nees_bounds
        ta = f'{r.time_aligned:.1f} s' if r.time_aligned is not None else 'never'
        rej = ', '.join(f'{k} {v}' for k, v in r.rejected.items())
        lines.append(f'| {r.name} | {r.runs} | {r.misleading} | {100 * r.within_3sigma:.1f}% | '
                     f'{r.nees_2min:.2f} | {r.nees_15min:.2f} | {lo:.2f}–{hi:.2f} | {ta} | '
                     f'{r.p95_2min_deg:.3f}° | {r.p95_15min_deg:.3f}° | '
                     f'{r.worst[0]:.1f} s, {r.worst[1]:+.3f}°, {r.worst[2]:.3f}° | {rej} |')
    return '\n'.join(lines)
