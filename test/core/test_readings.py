"""The one input path (core.readings.InputGate) and the estimators' reaction to what it
passes: checks by reason, matching by stamp, gaps; time from stamps; NaN restarts."""
import numpy as np
import pytest

from gyrocompass_ros.core.angles import wrap_pi
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.readings import GIMBAL, TILT, VELOCITY, InputGate, Plausibility
from gyrocompass_ros.core.units import DEG

P = AlignmentParams()
NS = 1_000_000_000


def offer_all(gate, t_ns, tilt=(0.0, 0.0), velocity=(0.0, 0.0), gimbal=(0.0, 0.0), frame='platform'):
    """Offer one sample's three messages; the samples they release."""
    out = [gate.offer(TILT, t_ns, frame, tilt), gate.offer(VELOCITY, t_ns, frame, velocity),
           gate.offer(GIMBAL, t_ns, '', gimbal)]
    return [r for o in out for r in o.samples]


def test_complete_samples_in_stamp_order_and_every_rejection_by_reason():
    gate = InputGate(P)
    assert offer_all(gate, 1 * NS, tilt=(1e-3, -1e-3)) == []      # held until every topic moves on
    reasons = [gate.offer(TILT, 2 * NS, 'platform', (np.nan, 0.0)),
               gate.offer(TILT, 2 * NS, 'platform', (1.0, 0.0)),            # 1 rad is no tilt
               gate.offer(TILT, 2 * NS, 'base_link', (0.0, 0.0)),           # wrong frame
               gate.offer(VELOCITY, 1 * NS, 'platform', (0.0, 0.0)),        # duplicate
               gate.offer(GIMBAL, 2 * NS, 'platform', None)]                # no azimuth joint
    assert [o.reason for o in reasons] == ['nonfinite', 'implausible', 'frame', 'duplicate', 'malformed']
    assert all(o.readings is None and o.detail for o in reasons)
    assert reasons[2].detail == "tilt in frame 'base_link', expected 'platform'"
    assert reasons[4].detail == "no angle and rate of joint 'azimuth'"
    (r,) = offer_all(gate, 2 * NS)
    assert r.t == 1.0 and r.stamp_ns == NS and r.tilt.shape == (1, 2) and r.tilt[0, 0] == 1e-3
    late = gate.offer(VELOCITY, NS // 2, 'platform', (0.0, 0.0))         # before the sample used
    assert late.reason == 'out_of_order'
    assert dict(gate.rejected) == {'nonfinite': 1, 'implausible': 1, 'frame': 1, 'duplicate': 1,
                                   'out_of_order': 1, 'malformed': 1}
    assert [r.t for r in gate.flush()] == [2.0]                        # a stream's end


def test_two_readings_for_one_stamp_drop_the_sample_whichever_came_first():
    """No first-come-wins (issue 19 class 5): a forged gimbal reading that arrives before
    the real one, or a tilt sent twice with other values, drops that sample; an exact
    repeat is only a duplicate."""
    for forged_first in (True, False):
        gate = InputGate(P)
        released = offer_all(gate, 0)
        if forged_first:
            assert gate.offer(GIMBAL, NS, '', (DEG, 0.0)).reason == ''
        released += offer_all(gate, NS, gimbal=(0.0, 0.0))
        if not forged_first:
            assert gate.offer(GIMBAL, NS, '', (DEG, 0.0)).reason == 'conflict'
        assert gate.rejected['conflict'] == 1 and gate.unmatched == 1
        released += offer_all(gate, 2 * NS) + offer_all(gate, 3 * NS)
        assert [r.t for r in released] == [0.0, 2.0]                  # 1 s is a gap, not a forgery
        assert gate.gaps == 1 and gate.missing == 3         # steps of 0.5 s
    gate = InputGate(P)
    offer_all(gate, 0)
    assert gate.offer(TILT, 0, 'platform', (0.0, 0.0)).reason == 'duplicate'
    assert gate.rejected['conflict'] == 0


def test_a_message_stamped_ahead_does_not_shut_out_the_real_ones():
    """A gimbal message stamped three steps ahead (forged, or from before a clock jump) is
    held; the real messages in between are used, and the real one of its stamp drops it."""
    gate = InputGate(P)
    offer_all(gate, 0)
    gate.offer(GIMBAL, 3 * NS, '', (DEG, 0.0))
    released = [r.t for k in (1, 2, 3, 4) for r in offer_all(gate, k * NS)]
    assert released == [0.0, 1.0, 2.0] and gate.rejected['conflict'] == 1
    assert [r.t for r in gate.flush()] == [4.0]


def test_a_gimbal_reading_in_another_frame_is_rejected():
    gate = InputGate(P)
    assert gate.offer(GIMBAL, 0, 'base_link', (0.0, 0.0)).reason == 'frame'
    assert gate.offer(GIMBAL, 0, 'platform', (0.0, 0.0)).reason == ''


def test_future_stamps_are_refused_on_a_clock():
    gate = InputGate(P, max_future_s=2.0)
    assert gate.offer(TILT, 10 * NS, 'platform', (0.0, 0.0), now_ns=5 * NS).reason == 'future'
    assert gate.rejected['future'] == 1


def test_gaps_are_counted_and_incomplete_samples_dropped():
    gate = InputGate(P)
    offer_all(gate, 0)
    gate.offer(TILT, NS // 2, 'platform', (0.0, 0.0))                 # its partners never come
    assert [r.t for r in offer_all(gate, 2 * NS)] == [0.0]
    (r,) = gate.flush()
    assert gate.unmatched == 1 and gate.gaps == 1 and gate.missing == 3
    assert r.t == 2.0


def test_plausibility_follows_the_parameters():
    lim = Plausibility.from_params(P)
    assert lim.tilt_rad == pytest.approx(20 * DEG)
    assert lim.velocity_m_s > 2 * P.k_n_m_s * 10 * DEG        # the start transient fits
    assert Plausibility.from_params(P.replace(k_n_m_s=1e3)).velocity_m_s < lim.velocity_m_s


def run(est, model, seconds, drop=()):
    """Feed the model's samples (except those at the steps in ``drop``); return the last."""
    for k in range(int(seconds / model.h)):
        s = model.sample()
        if k not in drop:
            est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
        if est.wants_index():
            model.command_index()
        model.step()
    return s


@pytest.mark.parametrize('missing', [1, 3, 10])
def test_missing_samples_are_propagated_over_their_real_interval(missing):
    """The issue's case: samples missing at 80 s used to cost degrees at sigma 0.03 deg."""
    full = make_estimator(P, 1)
    s_full = run(full, PlatformModel(PlatformParams()), 200.0)
    gapped = make_estimator(P, 1)
    s = run(gapped, PlatformModel(PlatformParams()), 200.0, drop=range(160, 160 + missing))
    err = float(wrap_pi(gapped.heading(s.gimbal_angle) - s.vehicle_heading)[0])
    assert abs(err) <= 3 * gapped.azimuth_sigma[0]
    assert gapped.azimuth_sigma[0] < 0.1 * DEG and gapped.restarts == 0
    assert abs(gapped.heading(s.gimbal_angle)[0] - full.heading(s_full.gimbal_angle)[0]) < 0.02 * DEG


def test_a_gap_longer_than_max_gap_restarts_with_its_reason():
    est = make_estimator(P.replace(max_gap_s=5.0), 1)
    run(est, PlatformModel(PlatformParams()), 150.0, drop=range(160, 180))
    assert est.restarts == 1 and 'gap of 10.5 s' in est.events[0]


def test_a_non_finite_estimate_restarts_and_never_reports_aligned():
    est = make_estimator(P, 1)
    model = PlatformModel(PlatformParams())
    run(est, model, 100.0)
    assert est.time_aligned is not None
    est.P[0, 0, 0] = np.nan                           # whatever made it: the estimate is lost
    s = model.sample()
    est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
    assert est.restarts == 1 and 'not finite' in est.events[-1]
    assert est.time_aligned is None and np.all(np.isfinite(est.P))


@pytest.mark.parametrize('gimbal_deg', [0.0, 180.0, -180.0, 540.0])
def test_any_starting_position(gimbal_deg):
    """The initial position is the multiple of 180 deg nearest the first reading."""
    est = make_estimator(P, 1)
    est.update(0.0, np.zeros((1, 2)), np.zeros((1, 2)), np.array([gimbal_deg * DEG + 1e-3]), np.zeros(1))
    assert est.position == pytest.approx(gimbal_deg * DEG)


@pytest.mark.parametrize('path', ['config/paper.yaml', 'config/default.yaml'])
def test_params_files_list_every_parameter_each_node_reads(path):
    """One source of truth: each file sets every parameter of the simulator and the
    alignment node under `/**` (shared sensor names once; no node sections, which would
    outrank `-p` on the command line), except duration_s, which means the simulator's
    stop time in one node and the alignment's deadline in the other; each set is valid."""
    import dataclasses
    from pathlib import Path

    from gyrocompass_ros.core.schema import load_yaml
    from gyrocompass_ros.nodes.alignment import AlignmentNodeParams
    from gyrocompass_ros.nodes.platform_simulator import SimulatorNodeParams
    full = Path(__file__).resolve().parents[2] / path
    for node, schemas in (('platform_simulator', (PlatformParams, SimulatorNodeParams)),
                          ('alignment', (AlignmentParams, AlignmentNodeParams))):
        values = load_yaml(full, node)
        for schema in schemas:
            names = {f.name for f in dataclasses.fields(schema)} - {'duration_s'}
            assert names <= set(values), (node, sorted(names - set(values)))
            schema(**{k: values[k] for k in names})
    import yaml
    doc = yaml.safe_load(full.read_text())
    assert list(doc) == ['/**'], 'node sections would outrank -p overrides'
    assert 'duration_s' not in doc['/**']['ros__parameters']
    shared = load_yaml(full, None)
    for name in ('tilt_noise_rad', 'velocity_noise_m_s', 'random_drift_sigma_deg_h',
                 'indexing_error_arcmin', 'drift_z_deg_h', 'azimuth_free'):
        assert name in shared, name
