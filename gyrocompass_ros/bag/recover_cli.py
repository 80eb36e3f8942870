"""``recover``: rewrite the readable part of an unfinished bag as a new, complete bag.

    ros2 run gyrocompass_ros recover bags/rec_20250101_120000
    recover bags/rec_20250101_120000 --output /tmp/fixed --compression zstd

A recorder killed with SIGKILL (or stopped by a full disk) leaves no ``metadata.yaml``
and a last ``.mcap`` without summary; everything written up to then is copied into
``<bag>_recovered`` (the source is left as it is).  A missing, non-regular or
non-MCAP input is one line on stderr and exit status 1.
"""
from __future__ import annotations

import argparse
import sys

from .errors import BagError
from .reader import recover_bag
from .writer import COMPRESSIONS


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='recover', description=__doc__.split('\n\n')[0].split(': ', 1)[1],
        epilog='The new bag is complete: analyze, player and ros2 bag read it.')
    parser.add_argument('bag', help='the unfinished bag directory or one .mcap file')
    parser.add_argument('--output', '-o', default=None,
                        help='the new bag directory (default: <bag>_recovered; must not exist)')
    parser.add_argument('--compression', choices=tuple(COMPRESSIONS), default='none',
                        help='chunk compression of the new bag (default: none)')
    args = parser.parse_args(argv)
    try:
        report = recover_bag(args.bag, args.output, compression=args.compression)
    except BagError as exc:
        print(f'recover: {exc}', file=sys.stderr)
        return 1
    print(f'{report.output}: {report.message_count} messages recovered')
    for topic, count in report.topic_counts.items():
        print(f'  {topic}: {count}')
    if report.damaged_files:
        print(f"  ended early (cut or damaged): {', '.join(report.damaged_files)}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
