"""The compiled rate (rom/kernels.py) and step (sim/kernels.py) equal the numpy paths of the same
model, and the kernels load from the on-disk cache in a new process (util/jit.py)."""
import subprocess
import sys

import numpy as np
import pytest

from hsv_rom_sim.rom.basis import PolynomialBasis
from hsv_rom_sim.util.jit import jit_available
from hsv_rom_sim.rom.model_file import paper_model_path, load_model
from hsv_rom_sim.sim.actuator import FinActuator
from hsv_rom_sim.sim.integrators import StepStatus, simulate_rk4

if jit_available():
    from hsv_rom_sim.rom.kernels import monomial_runs, poly_rate, rate_point
else:                                                    # the plan builder needs no numba
    monomial_runs = None

needs_jit = pytest.mark.skipif(not jit_available(), reason="numba not installed (the 'fast' extra)")


def _run_plan(runs, E, z):
    feat = np.empty(E)
    feat[0] = 1.0
    for dst, src, var, ln in runs:
        feat[dst:dst + ln] = z[var] * feat[src:src + ln]
    return feat


@needs_jit
@pytest.mark.parametrize("sparse", [False, True])
def test_monomial_runs_give_every_monomial(sparse):
    rng = np.random.default_rng(0)
    ex = np.array(PolynomialBasis(6, 4, "monomial").exponents)
    if sparse:                                   # a compressed model's arbitrary subset
        ex = ex[rng.random(len(ex)) < 0.2]
    runs, pos, E = monomial_runs(ex)
    z = rng.uniform(-1, 1, 6)
    want = np.prod(z[None, :] ** ex, axis=1)
    np.testing.assert_allclose(_run_plan(runs, E, z)[pos], want, rtol=1e-14, atol=1e-15)
    if not sparse:                               # complete: one run per (degree, first variable)
        assert E == len(ex) + (0 if (ex.sum(axis=1) == 0).any() else 1)
        assert len(runs) == 6 + 6 * 3


@needs_jit
def test_dense_complete_model_compiled_equals_numpy():
    """A 16 x 1330 complete cubic (a dense twin's shape) through the run plan and the blocked
    reassociating matvec agrees with the plain products to rounding."""
    rng = np.random.default_rng(1)
    d, n, m = 18, 16, 4
    ex = np.array(PolynomialBasis(d, 3, "monomial").exponents)
    C = rng.standard_normal((n, len(ex)))
    center, inv_hw = rng.uniform(-1, 1, d), rng.uniform(0.5, 2, d)
    idx = np.arange(d)
    rec = poly_rate(idx, center, inv_hw, ex, C)
    for _ in range(50):
        x, u = rng.uniform(-1, 1, n), rng.uniform(-1, 1, m)
        rate = lambda x, u: rate_point(rec, x, u)  # noqa: E731
        z = (np.concatenate([x, u])[idx] - center) * inv_hw
        want = C @ np.prod(z[None, :] ** ex, axis=1)
        assert np.max(np.abs(rate(x, u) - want)) <= 1e-13 * np.max(np.abs(want))


@pytest.mark.skipif(not jit_available(), reason="numba not installed (the 'fast' extra)")
def test_jit_rate_equals_numpy_rate_over_the_box():
    m = load_model(paper_model_path())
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
    code = ("from hsv_rom_sim.rom.model_file import load_model, paper_model_path;"
            "m = load_model(paper_model_path()); print(m.rate is m.rate_numpy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**__import__("os").environ, "HSV_ROM_SIM_NO_JIT": "1"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


@pytest.mark.skipif(not jit_available(), reason="numba not installed (the 'fast' extra)")
def test_fused_rk4_step_is_bit_identical_to_the_generic_step():
    """The compiled step's RK4 (ideal actuator, fins = command) equals rk4_step(rate, ...)."""
    from hsv_rom_sim.sim import kernels as K
    from hsv_rom_sim.sim.integrators import rk4_step, step_params
    m = load_model(paper_model_path())
    rng = np.random.default_rng(4)
    n = m.n_states
    for dt in (1e-3, 2e-3, 1e-2):
        prm = step_params(FinActuator(), None, dt, n, m.n_inputs)
        for w in m.box.from_unit01(rng.random((200, m.box.dim))):
            x1, fins, _, code, _, _ = K.step(m.compiled, prm, w[:n], w[n:], w[n:])
            assert code == 0 and np.array_equal(fins, w[n:])
            assert np.array_equal(x1, rk4_step(m.rate, w[:n], w[n:], dt))
            assert np.array_equal(K.rk4_point(m.compiled, w[:n], w[n:], dt), x1)


@needs_jit
@pytest.mark.parametrize("actuator", [FinActuator(),
                                      FinActuator(position_limit_rad=0.15, rate_limit_rad_s=0.6,
                                                  time_constant_s=0.02)])
def test_compiled_whole_run_equals_stepping(actuator):
    """simulate_rk4 on a compiled model (one call, sim/kernels.py run) equals the Python loop
    of FixedStepSim steps with the generic RK4, bit for bit: states, fins, fin rates."""
    m = load_model(paper_model_path())
    x0, u0 = (np.asarray(a, dtype=float) for a in m.trim)
    t = np.arange(600) * 1e-3
    cmds = u0 + np.where((t > 0.1) & (t < 0.4), 0.2, 0.0)[:, None] * np.array([1, 1, -1, 1])
    plain = lambda x, u: m.rate(x, u)  # noqa: E731 - hides rk4_step / rk4_run
    a = simulate_rk4(m, x0, cmds, 1e-3, n_steps=600, fins0=u0, actuator=actuator)
    b = simulate_rk4(plain, x0, cmds, 1e-3, n_steps=600, fins0=u0, actuator=actuator)
    assert a.status == b.status == StepStatus.OK
    for f in ("x", "fins", "fin_rate", "t", "cmd"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


@needs_jit
def test_compiled_whole_run_stops_where_stepping_diverges():
    m = load_model(paper_model_path())
    x0, u0 = (np.asarray(a, dtype=float) for a in m.trim)
    plain = lambda x, u: m.rate(x, u)  # noqa: E731
    a = simulate_rk4(m, x0, None, 2.0, n_steps=400, fins0=u0)
    b = simulate_rk4(plain, x0, None, 2.0, n_steps=400, fins0=u0)
    assert a.status == b.status == StepStatus.DIVERGED
    assert a.info["steps"] == b.info["steps"] < 400
    assert np.array_equal(a.x, b.x)


@needs_jit
@pytest.mark.parametrize("policy", ["warn", "hold", "stop"])
def test_compiled_sim_step_equals_the_generic_step(policy):
    """FixedStepSim through the compiled step (sim/kernels.py) and through the
    generic path agree bit for bit, through an envelope exit, an actuator swap and a NaN."""
    from hsv_rom_sim.sim.envelope import Envelope
    from hsv_rom_sim.sim.integrators import FixedStepSim
    m = load_model(paper_model_path())
    x0, u0 = (np.asarray(a, dtype=float) for a in m.trim)
    plain = lambda x, u: m.rate(x, u)  # noqa: E731
    act = FinActuator(position_limit_rad=0.3, rate_limit_rad_s=2.0, time_constant_s=0.01)
    sims = [FixedStepSim(r, 1e-3, x0, u0, act, Envelope(m.box, m.state_names, m.input_names, policy))
            for r in (m, plain)]
    assert sims[0]._rec is not None and sims[1]._rec is None
    rng = np.random.default_rng(5)
    for k in range(400):
        cmd = u0 + (0.4 if 100 <= k < 250 else 0.0) + 0.01 * rng.standard_normal(u0.size)
        if k == 200:
            for s in sims:
                s.actuator = FinActuator(position_limit_rad=0.5)
        if k == 300:
            cmd = cmd.copy()
            cmd[1] = np.nan
        st = [s.step(cmd) for s in sims]
        assert st[0] == st[1], k
        a, b = sims
        for f in ("x", "fins", "fin_rate", "env_status"):
            assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), (k, f)
        assert (a.k, a.t, a.n_outside, a.status) == (b.k, b.t, b.n_outside, b.status)


@needs_jit
def test_a_new_process_loads_every_kernel_from_the_disk_cache():
    """Start-up: the second process compiles nothing (issue #15: the kernels are cached on disk,
    keyed by the package version and the kernel sources, util/jit.py)."""
    code = ("import numpy as np\n"
            "from hsv_rom_sim.rom.model_file import load_model\n"
            "from hsv_rom_sim.sim.integrators import FixedStepSim, simulate_rk4\n"
            "from hsv_rom_sim.sim import kernels as K\n"
            "from hsv_rom_sim.rom import kernels as R\n"
            "from hsv_rom_sim.rom.model_file import paper_model_path\n"
            "m = load_model(paper_model_path()); x0, u0 = m.trim\n"
            "simulate_rk4(m, x0, None, 1e-3, n_steps=3)\n"
            "s = FixedStepSim(m, 1e-3, x0, u0); s.step(u0)\n"
            "print(sum(len(f.stats.cache_misses) for f in (K._run, K._step, R._poly_point_packed)),"
            " sum(sum(f.stats.cache_hits.values()) for f in (K._run, K._step, R._poly_point_packed)))\n")
    outs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
            for _ in range(2)]
    for o in outs:
        assert o.returncode == 0, o.stderr
    misses, hits = map(int, outs[1].stdout.split())
    assert misses == 0 and hits == 3, outs[1].stdout


@needs_jit
def test_records_cross_as_plain_tuples_and_their_types_are_told_apart_by_field_count():
    """A rate record enters the compiled step as its plain tuple (rom/kernels.record_args) and is
    rebuilt there (as_record): the step equals the record's own rate; a second record type with
    the field count of a registered one is refused, naming both."""
    from collections import namedtuple

    from hsv_rom_sim.rom.kernels import PolyRate, record_args, register_record
    from hsv_rom_sim.sim import kernels as K
    from hsv_rom_sim.sim.integrators import rk4_step, step_params
    m = load_model(paper_model_path())
    n = m.n_states
    rt = record_args(m.compiled)
    assert type(rt) is tuple and len(rt) == len(PolyRate._fields) and record_args(rt) is rt
    w = m.box.from_unit01(np.full((1, m.box.dim), 0.3))[0]
    prm = step_params(FinActuator(), None, 1e-3, n, m.n_inputs)
    x1 = K.step(rt, prm, w[:n], w[n:], w[n:])[0]
    assert np.array_equal(x1, rk4_step(m.rate, w[:n], w[n:], 1e-3))
    assert np.array_equal(rate_point(rt, w[:n], w[n:]), rate_point(m.compiled, w[:n], w[n:]))
    register_record(PolyRate)                                   # the same type again: fine
    Other = namedtuple("Other", PolyRate._fields)
    with pytest.raises(ValueError, match="Other has 7 fields, as PolyRate"):
        register_record(Other)
