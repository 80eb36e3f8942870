"""The sample strapdown bag ``bags/strapdown_navigation`` (recorded live over DDS by
``scripts/make_strapdown_bag.py``: imu_simulator, the alignment on its IMU input, the recorder):
what ``analyze`` gives on it (the numbers of ``bags/README.md``, to rounding), and the bag round
trip -- the alignment's session fed the recorded IMU messages offline gives every heading the
node published live, to 1e-9 rad.  If the strapdown estimators change on purpose, re-record the
bag and update both."""
import json
import math
from pathlib import Path

import pytest

from gyrocompass_ros.analysis.cli import analyze
from gyrocompass_ros.bag import BagReader
from gyrocompass_ros.core.rep103 import quaternion_to_heading
from gyrocompass_ros.core.schema import load_yaml
from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams
from gyrocompass_ros.core.strapdown.session import ImuInputParams, StrapdownSession
from gyrocompass_ros.core.strapdown.wire import decode_imu

REPO = Path(__file__).resolve().parents[2]
BAG = REPO / 'bags' / 'strapdown_navigation'
PARAMS = REPO / 'config' / 'strapdown_navigation.yaml'
TOL = 2e-6           # deg: the stored numbers have 6 decimals
# method -> (heading deg, sigma deg, error deg against sim/truth/heading, aligned, aligned at [s])
STORED = {
    'strapdown_coarse': (210.125201, 0.104395, 0.140730, False, None),
    'strapdown_kalman': (210.034635, 0.077389, 0.050164, True, 66.99),
}


def test_analyze_gives_the_stored_numbers(capsys):
    assert analyze.main([str(BAG), '--latitude-deg', '45.0', '--params-file', str(PARAMS), '--json',
                         '--no-plots']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc['readings'] == 12001 and doc['rejected'] == {} and doc['imu_topic'] == '/imu/data_raw'
    for method, (heading, sigma, error, aligned, at) in STORED.items():
        r = doc['methods'][method]
        assert r['heading_deg'] == pytest.approx(heading, abs=TOL)
        assert r['sigma_deg'] == pytest.approx(sigma, abs=TOL)
        assert r['error_deg'] == pytest.approx(error, abs=TOL)
        assert r['aligned'] is aligned and abs(r['error_deg']) < 4 * r['sigma_deg']
        assert (r['time_aligned_s'] is None) == (at is None)
        if at is not None:
            assert r['time_aligned_s'] == pytest.approx(at, abs=1e-6)


def test_the_bag_replayed_through_the_session_gives_the_live_headings():
    values = load_yaml(PARAMS, 'alignment')
    session = StrapdownSession(StrapdownAlignmentParams.from_mapping(values, unknown='ignore'),
                               ImuInputParams.from_mapping(values, unknown='ignore'))
    with BagReader(BAG) as reader:
        raw = [m.rawdata for m in reader.messages(['/imu/data_raw'])]
        live = {}
        for *_, msg in reader.decoded_messages(['/alignment/heading']):
            q = msg.orientation
            live[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = (
                float(quaternion_to_heading((q.x, q.y, q.z, q.w))), math.sqrt(msg.orientation_covariance[8]))
    replayed = []
    for a in range(0, len(raw), 500):
        replayed += session.offer(decode_imu(raw[a:a + 500]))
    matched = [(e, live[e.stamp_ns]) for e in replayed if e.stamp_ns in live]
    assert len(live) >= 100 and len(matched) == len(live)     # every live heading, and at its stamp
    for e, (h, s) in matched:
        assert abs(math.remainder(e.heading - h, 2 * math.pi)) < 1e-9 and abs(e.sigma - s) < 1e-9
    assert session.result == 'aligned' and session.plan.state == ['seen']
