"""The compiled kernels (``core.compiled``): one shim, one registry, one switch; and the
platform step/sample and the Kalman update equal their numpy references bit for bit,
through turns, in both directions."""
import dataclasses
import importlib
from pathlib import Path

import numpy as np
import pytest

from gyrocompass_ros.analysis.montecarlo.runs import scenario
from gyrocompass_ros.core import compiled, warmup
from gyrocompass_ros.core import kalman_batch as kb
from gyrocompass_ros.core import platform as pm
from gyrocompass_ros.core.params import PlatformParams

pytestmark = pytest.mark.skipif(not compiled.HAVE_NUMBA, reason='numba absent')
CORE = Path(compiled.__file__).parent


def test_numba_is_imported_by_the_shim_alone_and_every_kernel_is_registered():
    """No core module but ``compiled`` imports numba; every compiled function of the core is in
    ``KERNELS``, beside its numpy reference (same module) where it has one."""
    from numba.core.dispatcher import Dispatcher
    importers = [p.relative_to(CORE).as_posix() for p in CORE.rglob('*.py')
                 if p.name != 'compiled.py' and 'numba' in p.read_text()
                 and any(line.lstrip().startswith(('import numba', 'from numba'))
                         for line in p.read_text().splitlines())]
    assert importers == []
    modules = {}
    for path in CORE.rglob('*.py'):
        name = 'gyrocompass_ros.core.' + '.'.join(path.relative_to(CORE).with_suffix('').parts)
        modules[name] = importlib.import_module(name.removesuffix('.__init__'))
    registered = {id(k.compiled) for k in compiled.KERNELS.values()}
    found = 0
    for name, module in modules.items():
        for attr, value in vars(module).items():
            if isinstance(value, Dispatcher):
                found += 1
                assert id(value) in registered, f'{name}.{attr} is compiled outside core.compiled.kernel'
    assert found >= 20 and len(compiled.KERNELS) >= 20
    for k in compiled.KERNELS.values():
        assert isinstance(k.compiled, Dispatcher) and k.compiled.py_func is k.py
        if k.reference is not None:
            assert k.reference.__module__ == k.py.__module__, k.name
    # warm-up counts exactly the registered kernels
    assert len(warmup._dispatchers()) == len(compiled.KERNELS)


def test_one_switch_turns_every_compiled_path_off_and_on():
    assert compiled.enabled()
    with compiled.switched(False):
        assert not compiled.enabled()
        with compiled.switched(True):
            assert compiled.enabled()
        assert not compiled.enabled()
    assert compiled.enabled()


def test_compiled_platform_step_and_sample_equal_numpy():
    runs = scenario(PlatformParams(slew_rate_deg_s=20.0, azimuth_free=True), 5, 3)
    runs += scenario(PlatformParams(latitude_deg=-40.0, swing_amplitude_deg=3.0), 4, 4, start=5)
    fast, ref = pm.PlatformModel(runs), pm.PlatformModel(runs)
    for k in range(400):
        if k in (30, 150):                                    # a turn out and a turn back
            assert np.array_equal(fast.command_index(), ref.command_index())
        a, b = fast.sample(), ref._sample_numpy()
        for f in dataclasses.fields(a):
            assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), (k, f.name)
        fast.step()
        ref._step_numpy()
        assert np.array_equal(fast.y, ref.y) and np.array_equal(fast.eps_tilde, ref.eps_tilde), k
    assert ref.position.tolist() == [0] * 9 and np.ptp(ref.y[:, 2]) > 0


@pytest.mark.parametrize('runs, shared', [(7, False), (7, True), (1, False)])
def test_compiled_update_equals_numpy(runs, shared):
    rng = np.random.default_rng(runs + shared)
    n = 14
    L = rng.standard_normal((1 if shared else runs, n, n))
    P = L @ np.swapaxes(L, 1, 2)
    x = rng.standard_normal((runs, n))
    z = rng.standard_normal((runs, 4))
    R = np.diag([1e-12, 2e-12, 1e-2, 3e-2])
    x0, P0 = x.copy(), P.copy()
    xa, Pa = kb.update_direct(x, P, z, R)
    xb, Pb = kb._update_direct_numpy(x, P, z, R)
    assert np.array_equal(xa, xb) and np.array_equal(Pa, Pb)
    assert np.array_equal(x, x0) and np.array_equal(P, P0)          # inputs untouched
