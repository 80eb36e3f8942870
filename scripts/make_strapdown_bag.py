#!/usr/bin/env python3
"""Record the sample strapdown bag ``bags/strapdown_navigation`` live over DDS (issue 23).

Three processes, as ``launch/strapdown.launch.py`` starts them: ``imu_simulator`` (the navigation
grade file, its turntable), the strapdown alignment (``input: imu`` from the same file, on sim
time; it commands the rotation at 60 s through ``turntable/rotate``) and ``recorder`` (zstd, on
sim time, the strapdown topics).  The simulator waits for both subscribers, so the bag starts at
t = 0.  ``test/analysis/test_strapdown_sample_bag.py`` holds what ``analyze`` gives on it and
replays it through the alignment's session (every live heading back to 1e-9).

    python scripts/make_strapdown_bag.py --force
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))
from make_sample_bags import ros_args, stop  # noqa: E402

NAME = 'strapdown_navigation'
PARAMS_FILE = ROOT / 'config' / 'strapdown_navigation.yaml'
DURATION_S = 120.0
TOPICS = ['/clock', '/imu/data_raw', '/sim/truth/heading', '/alignment/heading', '/alignment/heading_deg',
          '/alignment/gyro_drift', '/diagnostics']


def record(out: Path, real_time_factor: float, domain_id: int, logs: Path) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')

    def node(module, *args):
        return [sys.executable, '-m', f'gyrocompass_ros.nodes.{module}', '--ros-args', *args]
    commands = {
        'recorder': node('recorder', *ros_args({'output_dir': str(out), 'compression': 'zstd',
                                                'use_sim_time': True, 'queue_depth': 40000,
                                                'take_batch': 2000}),
                         '-p', f'topics:={TOPICS!r}'),
        'alignment': node('alignment', '--params-file', str(PARAMS_FILE),
                          *ros_args({'use_sim_time': True})),
        'imu_simulator': node('imu_simulator', '--params-file', str(PARAMS_FILE), *ros_args(
            {'real_time_factor': real_time_factor, 'duration_s': DURATION_S, 'wait_for_subscribers': 2})),
    }
    processes = {}
    for name, command in commands.items():
        with open(logs / f'{name}.log', 'w') as log:
            processes[name] = subprocess.Popen(command, env=env, stderr=log)
    try:
        deadline = time.monotonic() + 60.0 + 3 * DURATION_S / real_time_factor
        while time.monotonic() < deadline:
            if 'reached duration_s' in (logs / 'imu_simulator.log').read_text():
                break
            if any(p.poll() is not None for p in processes.values()):
                raise RuntimeError('a node ended early')
            time.sleep(0.2)       # polling a log file from a script, not synchronising a test
        else:
            raise RuntimeError('the simulator did not reach duration_s')
        time.sleep(2.0)           # the alignment's last heading and the recorder's drain
    finally:
        for name in ('imu_simulator', 'alignment', 'recorder'):
            stop(processes[name], name)


def check(out: Path) -> None:
    from gyrocompass_ros.bag import BagReader
    with BagReader(out) as reader:
        n = reader.topics['/imu/data_raw'].message_count
        want = int(round(DURATION_S * 100.0)) + 1
        if n != want:
            raise RuntimeError(f'{out}: {n} IMU messages, expected {want}')
        if '/alignment/heading' not in reader.topics:
            raise RuntimeError(f'{out}: no /alignment/heading recorded')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, default=ROOT / 'bags')
    parser.add_argument('--real-time-factor', type=float, default=10.0)
    parser.add_argument('--domain-id', type=int, default=1 + os.getpid() % 36)
    parser.add_argument('--force', action='store_true', help='replace the bag')
    args = parser.parse_args(argv)
    out = args.out / NAME
    if out.exists():
        if not args.force:
            print(f'{out} exists (use --force to replace it)', file=sys.stderr)
            return 1
        shutil.rmtree(out)
    logs = Path(tempfile.mkdtemp(prefix=f'{NAME}_logs_'))
    try:
        record(out, args.real_time_factor, args.domain_id, logs)
        check(out)
    except RuntimeError as exc:
        print(f'{NAME}: {exc} (node logs in {logs})', file=sys.stderr)
        return 1
    shutil.rmtree(logs)
    print(f'{out}: {sum(f.stat().st_size for f in out.iterdir()) / 1e6:.2f} MB', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
