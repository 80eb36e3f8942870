"""The core's compiled kernels: one numba shim, one registry, one switch.

A kernel is a plain-Python loop over the runs, written so that numba compiles it
(``cache=True``, ``nogil=True``, no fast-math: no reassociation, no fused multiply-add,
so a run's numbers do not depend on the CPU or the batch).  :func:`kernel` compiles it
and records it in :data:`KERNELS`, with the function it must agree with:

* ``reference`` -- the numpy path over the run axis that the kernel replaces (equal to
  rounding, or bit for bit where the kernel's docstring says so); the caller takes it
  when the kernels are switched off (:func:`enabled`) or do not apply;
* none -- the loop *is* the implementation (``core.linalg``'s fixed-order products,
  whose BLAS equivalent would depend on the kernel OpenBLAS picks).

Without numba (it is pinned; this is for a reader's checkout) every kernel is its plain
Python loop and :func:`enabled` is false, so the numpy references run where there are
any.  Kernels that call kernels (``_cov_predict_rows`` in the predictions) name the
compiled function, which numba inlines as a compile-time global.

:func:`switched` turns the compiled paths off and on for a block (tests, benchmarks),
and ``core.warmup`` compiles every registered kernel before a node subscribes.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable

try:
    from numba import njit as _njit
    HAVE_NUMBA = True
except ImportError:                    # pragma: no cover - numba is pinned in requirements.txt
    HAVE_NUMBA = False

__all__ = ['KERNELS', 'Kernel', 'enabled', 'kernel', 'switched']


@dataclass(frozen=True)
class Kernel:
    """A registered kernel: its compiled function, its plain loop and its numpy reference."""
    name: str                          # module.function of the plain loop
    compiled: Callable                 # the numba dispatcher (the plain loop without numba)
    py: Callable                       # the plain Python loop (the kernel's source)
    reference: Callable | None         # the numpy path it replaces (None: the loop is the implementation)


KERNELS: dict[str, Kernel] = {}
_state = {'on': HAVE_NUMBA}


def kernel(reference: Callable | None = None):
    """Decorator: compile a plain-loop kernel and register it with its numpy ``reference``.

    Returns the compiled function (the plain loop without numba).  The name the module
    gives the loop ends in ``_py`` by convention when the compiled one is bound to
    another name (``_publish_kernel = kernel(ref)(_publish_kernel_py)``).
    """
    def compile_(py: Callable) -> Callable:
        compiled = _njit(cache=True, nogil=True)(py) if HAVE_NUMBA else py
        name = f'{py.__module__}.{py.__name__}'
        KERNELS[name] = Kernel(name, compiled, py, reference)
        return compiled
    return compile_


def enabled() -> bool:
    """Whether callers take the compiled paths (numba there, and not switched off)."""
    return _state['on']


@contextmanager
def switched(on: bool):
    """Within the block every caller takes the compiled paths (``on``) or the numpy references."""
    before = _state['on']
    _state['on'] = bool(on) and HAVE_NUMBA
    try:
        yield
    finally:
        _state['on'] = before
