"""``observability``: rank and singular values of the Kalman model's observability matrix.

Prints, for the paper's printed A, the consistent A in one position and the consistent
A over two positions (a 180 deg turn half way), the rank and the scaled singular
values (states scaled by their typical size, measurements by their noise), and the
unobservable directions when the rank is short.
"""
from __future__ import annotations

import argparse
import sys

from ...core import kalman_model as km
from ...core.params import AlignmentParams
from ...core.schema import ParameterError, load_yaml

CASES = ('paper', 'consistent', 'two_position')


def report(p: AlignmentParams, span_s: float) -> str:
    lines = [f'observability of eq. 2 (latitude {p.latitude_deg:g} deg, blocks {span_s:g} s apart)']
    for case in CASES:
        rank, sv, null = km.observability(p, case, span_s=span_s, return_null_space=True)
        lines.append(f'  {case:13s} rank {rank:2d} of {km.N_STATE}   singular values / max: '
                     + ' '.join(f'{v:.1e}' for v in sv / sv[0]))
        for v in null:
            terms = [f'{c:+.2f} {km.STATE_NAMES[i]}' for i, c in enumerate(v) if abs(c) > 1e-3]
            lines.append('                unobservable: ' + ' '.join(terms) + '  (scaled states)')
    return '\n'.join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='observability', description=__doc__.splitlines()[0])
    ap.add_argument('--params-file', help='ROS params YAML (e.g. config/paper.yaml)')
    ap.add_argument('--span', type=float, default=60.0, help='seconds between stacked blocks')
    args = ap.parse_args(argv)
    try:
        values = load_yaml(args.params_file, 'alignment') if args.params_file else {}
        p = AlignmentParams.from_mapping(values, unknown='ignore')
    except (OSError, ParameterError) as err:
        print(f'observability: {err}', file=sys.stderr)
        return 2
    print(report(p, args.span))
    return 0


if __name__ == '__main__':
    sys.exit(main())
