"""``recover``: rewrite the readable part of an unfinished or damaged bag as a new, complete bag.

    ros2 run gyrocompass_ros recover bags/rec_20250101_120000
    recover bags/rec_20250101_120000 --output /tmp/fixed --compression zstd

A recorder killed with SIGKILL (or stopped by a full disk) leaves no ``metadata.yaml``
and a last ``.mcap`` without summary; a damaged bag has chunks or records that cannot
be read.  Everything intact is copied into ``<bag>_recovered`` (the source is left as it
is): damaged chunks and records are skipped and reading resumes at the next valid chunk.
The first line says how many messages came back of how many ("5650 of 5711 messages
recovered; chunk 1 of bag_0.mcap unreadable"), then the count per topic, one ``lost:``
line per unreadable part and one ``warning:`` line per disagreement with
``metadata.yaml`` (whose file list is followed when there is one).  Exit status 0 when
something was recovered; 1, with one line on stderr, when nothing could be (a missing,
non-regular or unreadable input).
"""
from __future__ import annotations

import argparse
import sys

from .errors import BagError
from .recover import recover_bag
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
    print(report.summary())
    for topic, count in report.topic_counts.items():
        print(f'  {topic}: {count}')
    for loss in report.losses:
        print(f'  lost: {loss}')
    for warning in report.warnings:
        print(f'  warning: {warning}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
