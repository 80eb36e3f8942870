"""The alignment's diagnostic status as a function of a snapshot (no ROS)."""
import dataclasses
import math
from collections import Counter

import numpy as np

from gyrocompass_ros.core.alignment_status import (ERROR, OK, WARN, AlignmentSnapshot,
                                                   alignment_status, variant_name)
from gyrocompass_ros.core.units import DEG, DEG_PER_H

ALIGNED = AlignmentSnapshot(
    method='kalman_two_position', kalman_variant='consistent', phase='aligned', result='aligned',
    deadline_s=900.0, samples=200, stamp_s=100.0, heading=30.0 * DEG, sigma=0.05 * DEG,
    elapsed=99.5, time_aligned=63.0, drift=np.array([3.0, -3.0]) * DEG_PER_H,
    drift_sigma=np.array([0.1, 0.2]) * DEG_PER_H, rejected=Counter(), rejected_samples=0, gaps=0,
    missing=0, inconsistent=False, degraded=False, estimator_restarts=0, last_restart='',
    unmatched=0, stale=[], index_given_up=False, index_status='commanded: turning', restarts=0)


def test_variant_is_the_kalman_model_of_the_method():
    assert variant_name('kalman', 'paper') == 'paper'
    assert variant_name('kalman_two_position', 'paper') == 'consistent'
    assert variant_name('double', 'paper') == ''


def test_aligned_is_ok_with_every_value():
    level, message, values = alignment_status(ALIGNED)
    assert level == OK and message == 'aligned: heading 30.000 deg, sigma 0.050 deg'
    assert values['variant'] == 'consistent' and values['heading_deg'] == '30.0000'
    assert values['time_aligned_s'] == '63.0' and values['stamp_s'] == '100.0'
    assert values['drift_x_deg_h'] == '3.0000' and values['drift_sigma_deg_h'] == '0.2000'
    assert values['rejected_innovation'] == '0' and values['index'] == 'commanded: turning'


def test_levels_in_their_order():
    cases = [
        (dict(sigma=math.nan), ERROR, 'estimate lost (not finite)'),
        (dict(stale=['platform/tilt'], result='aligning'), ERROR, 'stale: platform/tilt'),
        (dict(stale=['platform/tilt']), WARN, 'inputs stopped (platform/tilt)'),
        (dict(result='failed', time_aligned=None), ERROR, 'not aligned within 900 s'),
        (dict(inconsistent=True), WARN, 'inconsistent: innovations fail'),
        (dict(degraded=True, gaps=1), WARN, 'aligned, inputs degraded (1 gaps, 0 rejected)'),
        (dict(result='aligning', phase='position1', time_aligned=None), WARN, 'aligning (position1)'),
    ]
    for change, level, start in cases:
        got_level, message, _ = alignment_status(dataclasses.replace(ALIGNED, **change))
        assert (got_level, message[:len(start)]) == (level, start), change


def test_a_given_up_turn_is_an_error_before_the_result_and_a_warning_after():
    given_up = dict(index_given_up=True, index_status='given up after 3 attempts, last refused: busy')
    level, message, _ = alignment_status(dataclasses.replace(ALIGNED, **given_up))
    assert level == WARN
    assert message.endswith('; platform/index given up after 3 attempts, last refused: busy')
    level, _, _ = alignment_status(dataclasses.replace(ALIGNED, result='aligning', time_aligned=None,
                                                       **given_up))
    assert level == ERROR
