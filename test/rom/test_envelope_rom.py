"""The envelope form (rom/envelope/) and the shipped envelope model hsv_rom_sim/models/ic3x_envelope.npz:
exact at its trim, at rest there, accurate over the envelope, its compiled rate equal to the numpy
model, the air hook, the model file, the public API, the flow guard, and the chain as a second plant."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hsv_rom_sim as hs
from hsv_rom_sim.plants import load_plant
from hsv_rom_sim.rom.envelope.records import held_key
from hsv_rom_sim.rom.model_file import ModelFileError, envelope_model_path, load_model, save_model
from hsv_rom_sim.sim.dynamics import PlantDynamics, RomDynamics, load_dynamics
from hsv_rom_sim.sim.envelope import FlowEnvelope, make_envelope
from hsv_rom_sim.sim.integrators import FixedStepSim, StepStatus, simulate_rk4, simulate_rk4_batch

from plants_for_tests import random_vehicles  # noqa: E402

CONFIG = Path(__file__).resolve().parents[2] / "config"
DEG = np.pi / 180


@pytest.fixture(scope="module")
def model():
    return load_model(envelope_model_path())


@pytest.fixture(scope="module")
def plant(model):
    return load_plant(model.plant_spec)


def _envelope_points(model, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """States and fins at LHS points of the model's envelope (attitude over its listed ranges)."""
    from hsv_rom_sim.rom.envelope.train import draw_flow
    x0, u0 = model.trim
    w0 = model.flow(x0[None], u0[None])[0]
    _, X, U = draw_flow(_PlantShim(model), model.envelope, w0, u0, n, seed)
    rng = np.random.default_rng(seed)
    st = model.envelope.states
    for j, name in enumerate(st.names):
        X[:, model.state_names.index(name)] = rng.uniform(st.lo[j], st.hi[j], n)
    return X, U


class _PlantShim:
    def __init__(self, model) -> None:
        self._ph = model.physics

    def flow_physics(self):
        return self._ph


def test_shipped_model_file(model) -> None:
    p = envelope_model_path()
    assert p.parent.name == "models" and p.stat().st_size <= 5 * 2 ** 20
    assert model.form == "envelope" and model.header["format"] == "hsv_rom_sim.envelope_rom"
    m = model.metrics
    assert m["test"]["nrmse_max"] <= 1e-3                       # held out, whole envelope
    assert m["n_test"] >= 5000 and m["n_train_envelope"] >= 20000
    assert m["trim_rate_max_rel"] <= 1e-9


def test_rates_at_trim_are_the_plants(model, plant) -> None:
    x0, u0 = model.trim
    ranges = np.asarray(model.metrics["rate_ranges"])
    f_plant = plant.f(x0[None], u0[None])[0]
    for f in (model.rate(x0, u0), model.rates(x0[None], u0[None])[0]):
        still = np.abs(f_plant) <= 1e-6 * ranges                # all but x' (the ground speed)
        assert still.sum() == 15
        assert np.max(np.abs(f[still]) / ranges[still]) <= 1e-9
        assert np.max(np.abs(f - f_plant) / ranges) <= 1e-9


def test_rest_at_trim_60_s(model) -> None:
    x0, u0 = model.trim
    tr = simulate_rk4(RomDynamics(model), x0, None, 1e-3, 60.0)
    assert tr.x.shape[0] == 60001
    expect = np.repeat(x0[None], tr.x.shape[0], 0)
    expect[:, 6] += model.rate(x0, u0)[6] * tr.t                # x advances at the trim's x'
    width = model.box.hi[:16] - model.box.lo[:16]
    assert np.max(np.abs(tr.x - expect) / width) <= 1e-6


def test_longitudinal_loads_follow_the_alpha_curvature(model, plant) -> None:
    """On the alpha line through trim (alpha trim +-5 deg, every other flow variable at trim) the
    plant's d2M/dalpha2 changes ~10x within 2 deg below trim; the learned X, Z, M, Q2 follow it
    within 1e-3 of their range there (issue 18: at degree 4 in alpha_t, M was 3.4e-3 off, which
    drifted the pitch doublets; docs/envelope-model.md section 2)."""
    x0, u0 = model.trim
    W = np.repeat(model.flow(x0[None], u0[None]), 41, 0)
    W[:, 1] += np.linspace(-5, 5, 41) * DEG
    Lp, Lr = plant.loads_of_flow(W), model.loads_of_flow(W)
    for i in (0, 2, 4, 7):                                      # X Z M Q2
        assert np.abs(Lr[:, i] - Lp[:, i]).max() <= 1e-3 * np.ptp(Lp[:, i])


def test_compiled_rate_equals_numpy_model(model) -> None:
    assert model.compiled is not None
    X, U = _envelope_points(model, 300, 5)
    a = model.rates_numpy(X, U)
    b = np.array([model.rate(x, u) for x, u in zip(X, U)])
    rel = np.abs(b - a).max(0) / np.abs(a).max(0)              # of each rate's largest value
    assert rel.max() <= 1e-12, dict(zip(model.state_names, rel))
    np.testing.assert_array_equal(model.rates(X, U), b)         # the compiled batch: row = point
    air = np.zeros((300, 9))
    air[:, 2], air[:, 7] = np.linspace(-4, 4, 300), 15.0
    rel_air = np.abs(model.rates(X, U, air=air) - model.rates_numpy(X, U, air=air)).max(0) / np.abs(a).max(0)
    assert rel_air.max() <= 1e-12
    from hsv_rom_sim.sim.kernels import rk4_point
    from hsv_rom_sim.sim.integrators import rk4_step
    for x, u in zip(X[:5], U[:5]):
        np.testing.assert_allclose(rk4_point(model.compiled, x, u, 1e-3), rk4_step(model._rate_numpy, x, u, 1e-3),
                                   rtol=1e-13, atol=1e-12)


def test_held_part_reused_for_the_same_fins_changes_no_bit(model) -> None:
    """The compiled rate evaluates the fin mixes' part of the loads polynomial once per fins
    (rom/envelope/kernels.py, ``_held_part``) and reuses it while the fins are the same, as in
    the four RK4 stages of a step. A result never depends on what was evaluated before: each
    point at fresh fins (every call rebuilds) equals, bit for bit, the same point after another
    state at the same fins (reused), after NaN fins, and the row of a batch; the reused part is
    rebuilt when one fin moves by 1e-12 rad."""
    X, U = _envelope_points(model, 60, 11)
    fresh = np.array([model.rate(x, u) for x, u in zip(X, U)])
    assert np.all(np.isfinite(fresh))
    for i in range(60):
        model.rate(X[(i + 7) % 60], U[i])                          # the part built for U[i]
        np.testing.assert_array_equal(model.rate(X[i], U[i]), fresh[i])
    assert np.all(np.isnan(model.rate(X[0], np.full(4, np.nan))[[0, 1, 2, 3, 4, 5, 14, 15]]))  # the loads' rates
    np.testing.assert_array_equal(model.rate(X[0], U[0]), fresh[0])
    u1 = U[3] + np.array([0.0, 0.0, 1e-12, 0.0])
    model.rate(X[3], U[3])
    key = held_key(model.compiled)                             # the fin mixes it was built for
    a = model.rate(X[3], u1)
    assert not np.array_equal(held_key(model.compiled), key)  # rebuilt for a 1e-12-rad change
    model.rate(X[4], U[4])
    np.testing.assert_array_equal(model.rate(X[3], u1), a)
    np.testing.assert_array_equal(model.rates(X, np.repeat(U[:1], 60, 0)),
                                  np.array([model.rate(x, U[0]) for x in X]))


@pytest.mark.parametrize("k", [3, 4, 5])
def test_held_part_terms_sum_each_state_feature_for_any_class_size(k) -> None:
    """``_terms`` (rom/envelope/kernels.py) writes G[r0 + j, a] = sum_t C[t, j] ffeat[tb[t]] over
    the terms of state feature a, its groups ordered by size: the IC3X classes' four loads (k = 4,
    sums in registers) and the loop any other class size takes (k = 3, 5), against numpy sums."""
    from hsv_rom_sim.rom.envelope.kernels import _terms
    rng = np.random.default_rng(k)
    sizes = np.array([1, 1, 2, 3, 3, 3, 5])                  # terms per group, grouped by size
    ga = rng.permutation(20)[:sizes.size]                    # each group's state feature (column)
    u, n = np.unique(sizes, return_counts=True)
    bk = np.stack([n, u], axis=1).astype(np.int64)           # (groups, size) per bucket
    T = int(sizes.sum())
    tb = rng.integers(0, 9, T)                               # each term's held feature
    C, ffeat = rng.standard_normal((T, k)), rng.standard_normal(9)
    G = np.full((k + 2, 20), 7.0)
    _terms(ga, bk, tb, C, ffeat, G, 1)
    want = np.full((k + 2, 20), 7.0)                         # the other rows and columns untouched
    ends = np.cumsum(sizes)
    for a, e, L in zip(ga, ends, sizes):
        want[1:1 + k, a] = C[e - L:e].T @ ffeat[tb[e - L:e]]
    np.testing.assert_allclose(G, want, rtol=1e-13, atol=1e-13)   # sums of <= 5 terms of O(1)


def test_held_out_accuracy_recomputed(model, plant) -> None:
    from hsv_rom_sim import metrics
    X, U = _envelope_points(model, 400, 77)
    nr = metrics.nrmse(plant.f(X, U), model.rates(X, U))
    assert nr.max() <= 1e-3, dict(zip(model.state_names, nr))


def test_zero_air_is_no_air_and_wind_matches_the_plant(model, plant) -> None:
    X, U = _envelope_points(model, 60, 9)
    assert np.array_equal(model.rates(X, U, air=np.zeros((60, 9))), model.rates(X, U))
    air = np.zeros((60, 9))
    air[:, 6] = 30.0                                           # 30 m/s from the south (blowing north)
    air[:, 2] = np.linspace(-5, 5, 60)                          # vertical gusts
    f_p, f_r = plant.f(X, U, air=air), model.rates(X, U, air=air)
    assert not np.allclose(f_p, plant.f(X, U))
    ranges = np.asarray(model.metrics["rate_ranges"])
    assert np.max(np.sqrt(np.mean((f_p - f_r) ** 2, axis=0)) / ranges) <= 2e-3


def test_vehicle_dispersion_without_retraining(model, plant) -> None:
    from hsv_rom_sim.plants.flow import VehicleDispersion
    X, U = _envelope_points(model, 200, 13)
    v = VehicleDispersion(mass_scale=1.05, inertia_scale=(0.95, 1.1, 1.1), cg_offset_m=(-0.03, 0.0, 0.002),
                          coeff_scale=(1.02,) + (1.0,) * 7, coeff_bias=(0.0,) * 4 + (1e-4,) + (0.0,) * 3)
    f_p, f_r = plant.f(X, U, vehicle=v), model.rates(X, U, vehicle=v)
    assert not np.allclose(f_p, plant.f(X, U))
    ranges = np.asarray(model.metrics["rate_ranges"])
    assert np.max(np.sqrt(np.mean((f_p - f_r) ** 2, axis=0)) / ranges) <= 1e-3


def test_compiled_rates_take_one_vehicle_per_row(model) -> None:
    """The compiled batch with N dispersed vehicles equals the numpy model to rounding, each row
    equals that row alone bit for bit, and the nominal vehicle is today's arithmetic exactly."""
    from hsv_rom_sim.plants.flow import VehicleDispersion
    if model.compiled is None:
        pytest.skip("numba not available")
    X, U = _envelope_points(model, 64, 21)
    v = random_vehicles(64, seed=5)
    f_c, f_n = model.rates(X, U, vehicle=v), model.rates_numpy(X, U, vehicle=v)
    scale = np.maximum(np.abs(f_n).max(axis=0), 1e-9)
    assert np.max(np.abs(f_c - f_n) / scale) <= 1e-12
    for i in (0, 17, 63):
        np.testing.assert_array_equal(model.rates(X[i:i + 1], U[i:i + 1], vehicle=v.rows([i]))[0], f_c[i])
    np.testing.assert_array_equal(model.rates(X, U, vehicle=VehicleDispersion()), model.rates(X, U))
    assert not np.allclose(f_c, model.rates(X, U))
    with pytest.raises(ValueError, match="vehicle"):
        model.rates(X[:3], U[:3], vehicle=v)


def _doublet(u0: np.ndarray, K: int, mix: np.ndarray, amp_deg: float, half: float) -> np.ndarray:
    t = np.arange(K) * 1e-3
    s = np.where((t >= 0.2) & (t < 0.2 + half), 1.0, 0.0) - np.where((t >= 0.2 + half) & (t < 0.2 + 2 * half), 1.0, 0.0)
    return u0[None] + s[:, None] * amp_deg * DEG * mix[None]


def test_per_axis_short_flights_match_the_plant(model, plant) -> None:
    """Pitch, yaw and roll doublets of 1.5 s: ROM (compiled) vs plant, same RK4 at 1 ms."""
    x0, u0 = model.trim
    K = 1500
    mixes = {"pitch": np.ones(4), "yaw": np.array([-1.0, 1, -1, 1]), "roll": np.array([1.0, 1, -1, -1])}
    cmds = np.stack([_doublet(u0, K, mx, 2.0, 0.2) for mx in mixes.values()], axis=1)
    ref = simulate_rk4_batch(PlantDynamics(plant, trim=(x0, u0)), np.repeat(x0[None], 3, 0), cmds, 1e-3,
                             n_steps=K)
    fb = model.envelope.flow
    width = np.array([fb.hi[fb.index(n)] - fb.lo[fb.index(n)] for n in ("p", "q", "r")])
    for j, axis in enumerate(mixes):
        tr = simulate_rk4(RomDynamics(model), x0, cmds[:, j], 1e-3, n_steps=K)
        err = np.abs(tr.x[:, 3:6] - ref.x[:, j, 3:6]).max(0) / width
        moved = np.abs(ref.x[:, j, 3:6]).max(0) / width
        k = int(np.argmax(moved))                                # the axis flown
        assert moved[k] > 0.1, axis
        assert err[k] <= 0.01 * moved[k], (axis, err)             # 1 % of its own peak
        assert err.max() <= 1.5e-3, (axis, err)                   # measured <= 6.4e-4 (NC96 model)
        assert np.abs(tr.x[:, 9:12] - ref.x[:, j, 9:12]).max() <= 4e-4, axis   # attitude [rad]
        if axis == "pitch":                                      # mirror parity: no sideways motion
            assert np.abs(tr.x[:, [1, 3, 5, 7, 9, 11, 12, 14]]).max() == 0.0


def test_model_file_round_trip_and_tamper(model, tmp_path) -> None:
    p = save_model(model, tmp_path / "env.npz")
    m2 = load_model(p)
    X, U = _envelope_points(model, 20, 3)
    assert np.array_equal(m2.rates(X, U), model.rates(X, U))
    raw = bytearray(p.read_bytes())
    i = raw.find(b"coef_0")
    raw[i + 200] ^= 0xFF
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError):
        load_model(bad)


def test_public_api_and_dynamics(model) -> None:
    x0, u0 = model.trim
    dyn = load_dynamics({"kind": "rom", "model_path": str(envelope_model_path())})
    assert isinstance(dyn, RomDynamics) and dyn.compiled is not None and dyn.flow_guard is not None
    tr = hs.simulate(model, x0, hs.paper_pitch_tophat(u0), dt=1e-3, t_final=0.5)
    tr2 = simulate_rk4(dyn, x0, hs.paper_pitch_tophat(u0), 1e-3, 0.5)
    assert np.array_equal(tr.x, tr2.x) and np.all(np.isfinite(tr.x))
    ref = load_dynamics({"kind": "reference", "model_path": str(envelope_model_path())})
    assert isinstance(ref, PlantDynamics) and np.array_equal(ref.trim[0], x0)


def test_flow_guard_flags_sideslip_before_the_states_do(model) -> None:
    x0, u0 = model.trim
    dyn = RomDynamics(model)
    env = make_envelope(dyn, policy="stop")
    assert isinstance(env, FlowEnvelope) and {"V", "alpha", "beta", "h", "theta", "fin1"} <= set(env.names)
    assert set(env.unchecked) == {"x", "y", "phi", "psi"}       # flat Earth, free angles
    V = np.linalg.norm(x0[:3])
    x = x0.copy()
    x[1] = V * np.sin(3.2 * DEG)                               # beta 3.2 deg: out
    st = env.status(x, u0)
    assert st[env.names.index("beta")] == 1 and np.count_nonzero(st) == 1
    assert env.inside_point(x0, u0) and not env.inside_point(x, u0)
    X, U = _envelope_points(model, 300, 17)
    X = X + np.random.default_rng(2).normal(size=X.shape) * 0.05 * np.abs(X).max(0)   # some leave
    fast = np.array([env.inside_point(a, b) for a, b in zip(X, U)])
    assert np.array_equal(fast, env.inside(X, U)) and 0 < fast.sum() < 300
    sim = FixedStepSim(dyn, 1e-3, x, u0, envelope=env)
    assert sim.n_outside == 1
    assert sim.step(u0) == StepStatus.STOPPED
    x[1] = V * np.sin(2.9 * DEG)
    sim = FixedStepSim(dyn, 1e-3, x, u0, envelope=make_envelope(dyn, policy="hold"))
    assert sim.step(u0) == StepStatus.OK


def test_compiled_flow_guard_decides_as_the_python_guard(model) -> None:
    """The compiled step checks the flow guard itself (sim/kernels.py, flow_into): after one step
    from each of 300 points (some outside), its verdict and status are the Python guard's on the
    state and fins it reached."""
    dyn = RomDynamics(model)
    env = make_envelope(dyn, policy="warn")
    X, U = _envelope_points(model, 300, 17)
    X = X + np.random.default_rng(2).normal(size=X.shape) * 0.05 * np.abs(X).max(0)
    sim = FixedStepSim(dyn, 1e-3, X[0], U[0], envelope=env)
    assert sim.flow_guard_compiled == (dyn.compiled is not None)     # numba: the compiled check
    outside = 0
    for x, u in zip(X, U):
        sim.reset(x, u)
        st = sim.step(u)
        if st == StepStatus.DIVERGED:
            continue
        py_inside = env.inside_point(sim.x, sim.fins)
        assert (st == StepStatus.OK) == py_inside and (st == StepStatus.OUTSIDE) == (not py_inside)
        if py_inside:
            assert not np.any(sim.env_status) and sim.n_outside == 0
        else:
            assert np.array_equal(sim.env_status, env.status(sim.x, sim.fins))
            assert sim.n_outside == np.count_nonzero(sim.env_status) > 0
        outside += not py_inside
    assert 0 < outside < 300


def test_chain_envelope_form_trains_and_flies(tmp_path) -> None:
    """The second plant: spring forces learned (cubic: exact), Newton's law exact."""
    m = hs.train(CONFIG / "train_chain_envelope.yaml")
    assert m.form == "envelope" and m.metrics["test"]["nrmse_max"] <= 1e-8 and m.compiled is None
    m2 = load_model(save_model(m, tmp_path / "chain.npz"))
    plant = load_plant("chain", n_masses=8, order=3)
    x0 = np.zeros(16)
    x0[7] = 0.3                                                 # last mass displaced, released
    a = hs.simulate(m2, x0, np.zeros(1), dt=1e-3, t_final=5.0)
    b = hs.simulate(plant, x0, np.zeros(1), dt=1e-3, t_final=5.0, fins0=np.zeros(1))
    assert np.abs(a.x - b.x).max() <= 1e-9 * np.abs(b.x).max()
    assert np.abs(b.x[:, :8]).max() > 0.1


@pytest.mark.slow
def test_shipped_model_rebuilds_from_its_config(model) -> None:
    """train --config config/train_ic3x_envelope.yaml gives the shipped model (within round-off:
    the plant's sums differ in the last bits between BLAS builds; the fit amplifies that)."""
    from hsv_rom_sim.rom.training import load_train_config, train
    cfg = load_train_config(CONFIG / "train_ic3x_envelope.yaml")
    new = train(cfg).model
    assert new.info["config_hash"] == model.info["config_hash"]
    assert abs(new.n_active_terms - model.n_active_terms) <= 0.01 * model.n_active_terms
    X, U = _envelope_points(model, 500, 21)
    a, b = model.rates(X, U), new.rates(X, U)
    assert np.max(np.abs(a - b) / np.asarray(model.metrics["rate_ranges"])) <= 1e-6


def test_training_entry_selects_the_form(tmp_path) -> None:
    """train (rom/cli.py, what train_node runs) with a config whose forms are [envelope]."""
    from hsv_rom_sim.rom.cli import EXIT_OK, main
    out = tmp_path / "chain_env.npz"
    assert main(["--config", str(CONFIG / "train_chain_envelope.yaml"), "--output", str(out), "-q"]) == EXIT_OK
    m = load_model(out)
    assert m.form == "envelope" and m.physics.kind == "spring_chain"
    assert m.header["config_hash"] == m.info["config_hash"]
