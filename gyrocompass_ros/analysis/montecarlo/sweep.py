"""Parameter sweeps: ``NAME=V1,V2,...`` or ``NAME=START:STOP:STEP`` over schema fields.

Any field of :class:`~gyrocompass_ros.core.params.PlatformParams` or
:class:`~gyrocompass_ros.core.params.AlignmentParams` can be swept; a name both know
(``latitude_deg``, ``k_u``, ``indexing_error_arcmin``, ...) is set in both, as one params
file sets both nodes.  Several sweeps make a grid (their Cartesian product, the first
sweep varying slowest).  Fields the Monte Carlo draws per run (the vehicle heading, the
swing phase, the seed) and the method (``--methods``) cannot be swept.

Every grid point is validated before anything runs: an unknown name, a malformed value
or one the schema refuses is a :class:`SweepError` whose message is one line.
"""
from __future__ import annotations

import itertools
from typing import Any, Mapping, Sequence

from ...core.params import AlignmentParams, PlatformParams
from ...core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from ...core.schema import ParameterError

DRAWN_PER_RUN = ('vehicle_heading_deg', 'swing_phase_deg', 'seed')
NOT_SWEPT = DRAWN_PER_RUN + ('method',)


class SweepError(ValueError):
    """A sweep specification is refused (one line)."""


def sweepable() -> dict[str, Any]:
    """Every field a sweep may name, with its dataclass field."""
    out = {}
    for cls in (PlatformParams, AlignmentParams, StrapdownParams, StrapdownAlignmentParams):
        for name, f in cls.field_map().items():
            if name not in NOT_SWEPT:
                out.setdefault(name, f)
    return out


def _number(text: str, name: str):
    try:
        return float(text)
    except ValueError:
        raise SweepError(f"--sweep {name}: '{text}' is not a number") from None


def _value(text: str, name: str, kind: str):
    text = text.strip()
    if not text:
        raise SweepError(f'--sweep {name}: empty value')
    if kind == 'str':
        return text
    if kind == 'int':
        v = _number(text, name)
        if v != int(v):
            raise SweepError(f"--sweep {name}: '{text}' is not an integer")
        return int(v)
    return _number(text, name)


def _range(text: str, name: str, kind: str) -> list:
    parts = text.split(':')
    if len(parts) != 3:
        raise SweepError(f"--sweep {name}: a range is START:STOP:STEP, got '{text}'")
    start, stop, step = (_number(p.strip(), name) for p in parts)
    if step <= 0 or stop < start:
        raise SweepError(f"--sweep {name}: range '{text}' needs STEP > 0 and STOP >= START")
    n = int((stop - start) / step + 1e-9) + 1
    if n > 10_000:
        raise SweepError(f"--sweep {name}: range '{text}' has {n} values (at most 10000)")
    values = [float(f'{start + k * step:.12g}') for k in range(n)]
    return [int(v) for v in values] if kind == 'int' else values


def parse_sweep(spec: str) -> tuple[str, list]:
    """``'latitude_deg=0:80:10'`` -> ``('latitude_deg', [0.0, 10.0, ..., 80.0])``."""
    name, eq, values = spec.partition('=')
    name = name.strip()
    if not eq or not name:
        raise SweepError(f"--sweep '{spec}': expected NAME=V1,V2,... or NAME=START:STOP:STEP")
    if name in NOT_SWEPT:
        why = 'drawn per run by the Monte Carlo' if name in DRAWN_PER_RUN else 'chosen with --methods'
        raise SweepError(f'--sweep {name}: cannot be swept ({why})')
    fields = sweepable()
    if name not in fields:
        raise SweepError(f'--sweep {name}: unknown parameter (any PlatformParams/AlignmentParams field, '
                         f'e.g. latitude_deg, drift_x_deg_h, random_drift_sigma_deg_h, '
                         f'indexing_error_arcmin, swing_amplitude_deg, index_time_s)')
    kind = fields[name].type if isinstance(fields[name].type, str) else fields[name].type.__name__
    if ':' in values:
        out = _range(values, name, kind)
    else:
        out = [_value(v, name, kind) for v in values.split(',')]
    if len(set(out)) != len(out):
        raise SweepError(f'--sweep {name}: repeated value')
    return name, out


def expand_grid(specs: Sequence[str], base: Mapping[str, Any] | None = None) -> tuple[list[str], list[dict]]:
    """Names swept and the parameter dict of every grid point (``base`` updated).

    Raises :class:`SweepError` (one line) for a bad spec or a grid point the schema refuses.
    """
    base = dict(base or {})
    parsed = [parse_sweep(s) for s in specs]
    names = [n for n, _ in parsed]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SweepError(f'--sweep {dup[0]}: swept twice')
    points = []
    for combo in itertools.product(*[v for _, v in parsed]):
        values = dict(base)
        values.update(zip(names, combo))
        try:
            for cls in (PlatformParams, AlignmentParams, StrapdownParams, StrapdownAlignmentParams):
                cls.from_mapping(values, unknown='ignore')
        except ParameterError as err:
            where = ' '.join(f'{n}={v}' for n, v in zip(names, combo))
            raise SweepError(f'--sweep {where}: {err}') from None
        points.append(values)
    return names, points
