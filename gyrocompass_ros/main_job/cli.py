"""``gyrocompass_demo``: the paper's 15-min headline case over real DDS, in one process.

The command line of the main job (``scripts/main_job``): options, then one fresh run per
method (:func:`~gyrocompass_ros.main_job.runner.run_method`), the first run's table and
messages, and the summary (:mod:`~gyrocompass_ros.main_job.report`).
"""
from __future__ import annotations

import argparse
import datetime
import os
from pathlib import Path

import rclpy
from rclpy.utilities import get_rmw_implementation_identifier

from gyrocompass_ros.core.schema import ParameterError

from .report import print_messages, print_summary, print_table, run_table
from .runner import DemoOptions, make_context, run_method

def parse_args(argv=None) -> DemoOptions:
    d = DemoOptions()
    p = argparse.ArgumentParser(prog='gyrocompass_demo', description=__doc__.split('\n')[0])
    p.add_argument('--real-time-factor', type=float, default=d.real_time_factor)
    p.add_argument('--duration', type=float, default=d.duration_s,
                   help='alignment duration_s [s]; the simulator runs --margin longer')
    p.add_argument('--margin', type=float, default=d.margin_s,
                   help='extra simulated seconds for the turn command latency [s]')
    p.add_argument('--every', type=float, default=d.every_s, help='table row interval [s]')
    p.add_argument('--methods', default=','.join(d.methods),
                   help='comma-separated alignment methods (or multi_position: kalman_two_position with '
                   'five turns 180 s apart), one fresh run each')
    p.add_argument('--params-file', help='ROS params file (default: the paper case)')
    p.add_argument('--domain-id', type=int, help='ROS domain id (default: ROS_DOMAIN_ID or 0)')
    p.add_argument('--record-dir', default=d.record_dir,
                   help='record each run to <dir>/main_job_<time>/<method> (default: out)')
    p.add_argument('--no-record', action='store_true', help='do not record bags')
    a = p.parse_args(argv)
    if a.params_file and not os.path.isfile(a.params_file):
        p.error(f'no such params file: {a.params_file}')
    methods = tuple(m.strip() for m in a.methods.split(',') if m.strip())
    return DemoOptions(a.real_time_factor, a.duration, a.margin, a.every, methods, a.params_file,
                       a.domain_id, None if a.no_record else a.record_dir)


def main(argv=None) -> int:
    options = parse_args(argv)
    context = make_context(options.domain_id)
    root = None
    if options.record_dir:
        root = Path(options.record_dir) / datetime.datetime.now().strftime('main_job_%Y%m%d_%H%M%S')
    results = []
    try:
        for i, method in enumerate(options.methods):
            try:
                result, nodes = run_method(context, options, method,
                                           root / method if root else None)
            except ParameterError as exc:
                print(f'gyrocompass_demo: {exc}')
                return 1
            results.append(result)
            if i == 0:
                simulator, alignment, monitor, _ = nodes
                print_table(method, run_table(monitor, options.every_s))
                print(f'wall time {result.wall_s:.2f} s ({result.start_s:.2f} s before t = 0), achieved '
                      f'real-time factor {result.real_time_factor:.1f} from t = 0 (requested '
                      f'{options.real_time_factor:g}; simulator held back {result.holds} times for the '
                      f'alignment), over DDS ({get_rmw_implementation_identifier()})')
                print_messages(simulator, alignment, monitor)
            nodes.destroy()
        print_summary(results, options)
        if root:
            print(f'bags: {root}/<method> (replay one with: ros2 run gyrocompass_ros player '
                  f'--ros-args -p bag:={root}/{options.methods[0]})')
        ok = all(r.finished and sum(r.lost.values()) == 0 for r in results)
        return 0 if ok else 1
    finally:
        rclpy.try_shutdown(context=context)
