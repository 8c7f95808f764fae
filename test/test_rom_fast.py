"""The compiled single-point path (rom/fast.py) equals the numpy path of the same model."""
import subprocess
import sys

import numpy as np
import pytest

from hsv_rom_sim.rom.fast import factor_table, jit_available
from hsv_rom_sim.rom.model_file import default_model_path, load_model


def test_factor_table():
    ex = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [1, 1, 1]])
    np.testing.assert_array_equal(factor_table(ex), [[3, 3, 3], [0, 3, 3], [1, 1, 3], [0, 1, 2]])


@pytest.mark.skipif(not jit_available(), reason="numba not installed (the 'fast' extra)")
def test_jit_rate_equals_numpy_rate_over_the_box():
    m = load_model(default_model_path())
    assert m.rate is not m.rate_numpy
    rng = np.random.default_rng(3)
    W = m.box.from_unit01(rng.random((500, m.box.dim)))
    n = m.n_states
    for w in W:
        a, b = m.rate(w[:n], w[n:]), m.rate_numpy(w[:n], w[n:])
        assert np.max(np.abs(a - b)) <= 1e-13 * np.max(np.abs(b))
    batch = m.rates(W[:, :n], W[:, n:])
    single = np.array([m.rate(w[:n], w[n:]) for w in W])
    assert np.max(np.abs(batch - single)) <= 1e-12 * np.max(np.abs(batch))
    r1 = m.rate(W[0, :n], W[0, n:])
    r2 = m.rate(W[1, :n], W[1, n:])
    assert not np.shares_memory(r1, r2), "each call returns its own array (RK4 keeps k1..k4)"


def test_no_jit_switch_gives_the_numpy_path():
    code = ("from hsv_rom_sim.rom.model_file import load_model, default_model_path;"
            "m = load_model(default_model_path()); print(m.rate is m.rate_numpy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**__import__("os").environ, "HSV_ROM_SIM_NO_JIT": "1"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


@pytest.mark.skipif(not jit_available(), reason="numba not installed (the 'fast' extra)")
def test_fused_rk4_step_is_bit_identical_to_the_generic_step():
    from hsv_rom_sim.sim.integrators import rk4_step
    m = load_model(default_model_path())
    rng = np.random.default_rng(4)
    n = m.n_states
    for w in m.box.from_unit01(rng.random((200, m.box.dim))):
        for dt in (1e-3, 2e-3, 1e-2):
            assert np.array_equal(m.rate.rk4_step(w[:n], w[n:], dt), rk4_step(m.rate, w[:n], w[n:], dt))
