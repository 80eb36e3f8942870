"""Print the integrity stress matrix (gyrocompass_ros.analysis.integrity.integrity); asserts nothing.

    python bench/integrity.py            # every case, 100 runs each (~3 min)
    python bench/integrity.py -n 300 -k latitude
    python bench/integrity.py --multi    # every case with the multi-position schedule
"""
import argparse
import sys
import time

from gyrocompass_ros.analysis.integrity.integrity import CASES, MULTI, format_table, run_case


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('-n', '--runs', type=int, default=100, help='random headings per case (100)')
    ap.add_argument('-k', '--keyword', default='', help='only the cases whose name contains this')
    ap.add_argument('--multi', action='store_true',
                    help=f'every case with the multi-position schedule {MULTI} (where it sets none)')
    args = ap.parse_args(argv)
    results = []
    for case in CASES:
        if args.keyword and args.keyword not in case.name:
            continue
        t0 = time.perf_counter()
        results.append(run_case(case, args.runs, schedule=MULTI if args.multi else None))
        print(f'{case.name}: {time.perf_counter() - t0:.1f} s', file=sys.stderr, flush=True)
    print(format_table(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())
