"""The loads contract (plants/flow.py): the exact part equals the plant's f at its own loads."""
from __future__ import annotations

import numpy as np
import pytest

from hsv_rom_sim.plants.chain import SpringMassChain
from hsv_rom_sim.plants.flow import (AIR_NAMES, LoadsPlant, VehicleDispersion, check_rates_contract,
                                     physics_from_spec, wind_body)
from hsv_rom_sim.plants.ic3x import IC3XPlant

from plants_for_tests import random_vehicles  # noqa: E402


@pytest.fixture(scope="module")
def ic3x() -> IC3XPlant:
    return IC3XPlant()


def _points(p: IC3XPlant, n: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    tr = p.trim()
    rng = np.random.default_rng(seed)
    sd = np.r_[30, 20, 30, .5, .3, .3, 10, 10, 500, 1, .5, 1, 1e-4, 1e-4, 1e-2, 1e-2]
    X = tr.x0 + rng.normal(size=(n, 16)) * sd
    U = tr.u0 + rng.uniform(-1, 1, size=(n, 4)) * 5 * np.pi / 180
    return X, U


def _air(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, len(AIR_NAMES))) * np.r_[5, 5, 5, .02, .02, .02, 20, 20, 5]


def test_ic3x_contract_exact(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x)
    assert isinstance(ic3x, LoadsPlant)
    f = ic3x.f(X, U)
    assert np.array_equal(ic3x.rates_from_loads(X, U, ic3x.aero_loads(X, U)), f)
    air = _air(X.shape[0])
    assert check_rates_contract(ic3x, X, U, air) == 0.0


def test_ic3x_zero_air_is_no_air_bit_for_bit(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x, seed=3)
    assert np.array_equal(ic3x.f(X, U, air=np.zeros((X.shape[0], 9))), ic3x.f(X, U))
    ph = ic3x.flow_physics()
    assert np.array_equal(ph.flow_variables(X, U, np.zeros(9)), ph.flow_variables(X, U))


def test_ic3x_wind_enters_through_the_relative_velocity(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x, seed=4)
    air = _air(X.shape[0], seed=5)
    # C_bn from the 3-2-1 rotation matrices, independently of wind_body
    phi, th, psi = X[:, 9], X[:, 10], X[:, 11]
    for k in range(X.shape[0]):
        c, s = np.cos, np.sin
        R3 = np.array([[c(psi[k]), s(psi[k]), 0], [-s(psi[k]), c(psi[k]), 0], [0, 0, 1]])
        R2 = np.array([[c(th[k]), 0, -s(th[k])], [0, 1, 0], [s(th[k]), 0, c(th[k])]])
        R1 = np.array([[1, 0, 0], [0, c(phi[k]), s(phi[k])], [0, -s(phi[k]), c(phi[k])]])
        np.testing.assert_allclose(wind_body(X[k:k + 1, 9:12], air[k:k + 1, 6:9])[0],
                                   R1 @ R2 @ R3 @ air[k, 6:9], rtol=1e-12, atol=1e-12)
    Xr = X.copy()
    Xr[:, 0:3] -= air[:, 0:3] + wind_body(X[:, 9:12], air[:, 6:9])
    Xr[:, 3:6] -= air[:, 3:6]
    L_air = ic3x.aero_loads(X, U, air)
    np.testing.assert_allclose(L_air, ic3x.aero_loads(Xr, U), rtol=1e-12, atol=1e-9)
    # the kinematics keep the inertial velocity: only the loads differ
    f = ic3x.f(X, U, air=air)
    np.testing.assert_array_equal(f[:, 6:14], ic3x.f(X, U)[:, 6:14])
    assert not np.allclose(f[:, 0:6], ic3x.f(X, U)[:, 0:6])


def test_ic3x_flow_point_equals_flow_variables(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x, seed=11)
    ph = ic3x.flow_physics()
    W = ph.flow_variables(X, U)
    np.testing.assert_allclose([ph.flow_point(x, u) for x, u in zip(X, U)], W, rtol=1e-15, atol=1e-15)


def test_ic3x_flow_variables_complex_step(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x, n=5, seed=6)
    ph = ic3x.flow_physics()
    h = 1e-30
    for j in (0, 1, 2):
        Xc = X.astype(complex)
        Xc[:, j] += 1j * h
        d_cs = ph.flow_variables(Xc, U).imag / h
        Xp, Xm = X.copy(), X.copy()
        Xp[:, j] += 1e-4
        Xm[:, j] -= 1e-4
        d_fd = (ph.flow_variables(Xp, U) - ph.flow_variables(Xm, U)) / 2e-4
        np.testing.assert_allclose(d_cs, d_fd, rtol=1e-6, atol=1e-9)


def test_ic3x_flow_to_state_inverts_and_frame_is_orthogonal(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x, seed=7)
    ph = ic3x.flow_physics()
    W = ph.flow_variables(X, U)
    X2, U2 = ph.flow_to_state(W)
    np.testing.assert_allclose(ph.flow_variables(X2, U2), W, rtol=1e-12, atol=1e-12)
    L = ic3x.aero_loads(X, U)
    np.testing.assert_allclose(ph.from_frame(ph.to_frame(L, W), W), L, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(ic3x.loads_of_flow(W), L, rtol=1e-9, atol=1e-6)


def test_ic3x_mirror_parity_of_the_frame_loads(ic3x: IC3XPlant) -> None:
    """y -> -y: the odd loads change sign, the even ones do not (the term selection relies on it)."""
    X, U = _points(ic3x, n=10, seed=8)
    ph = ic3x.flow_physics()
    Xm = X.copy()
    Xm[:, [1, 3, 5, 12, 14]] *= -1                   # v, p, r, eta1, eta1dot
    Um = U[:, [3, 2, 1, 0]]                          # the mirror swaps fins 1-4 and 2-3
    W, Wm = ph.flow_variables(X, U), ph.flow_variables(Xm, Um)
    C = ph.to_frame(ic3x.aero_loads(X, U), W)
    Cm = ph.to_frame(ic3x.aero_loads(Xm, Um), Wm)
    scale = np.abs(C).max(0)
    np.testing.assert_allclose(Cm / scale, C * ph.load_parity / scale, atol=1e-9)
    xi, xim = ph.poly_variables(W), ph.poly_variables(Wm)
    np.testing.assert_allclose(xim, xi * ph.poly_parity, rtol=1e-12, atol=1e-12)


def test_ic3x_vehicle_dispersion(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x, n=8, seed=9)
    ph = ic3x.flow_physics()
    L = ic3x.aero_loads(X, U)
    assert np.array_equal(ph.rates_from_loads(X, U, L, VehicleDispersion()), ph.rates_from_loads(X, U, L))
    v = VehicleDispersion(mass_scale=1.1, inertia_scale=(1.0, 1.2, 1.0), cg_offset_m=(0.05, 0.0, 0.0))
    g = ph.rates_from_loads(X, U, L, v)
    g0 = ph.rates_from_loads(X, U, np.zeros_like(L), v)
    np.testing.assert_allclose(g[:, 0] - g0[:, 0], L[:, 0] / (ic3x.mass * 1.1), rtol=1e-9)
    M_cg = L[:, 4] - (0.05 * L[:, 2] * -1)            # M' = M - (d x F)_y, d = (dx, 0, 0)
    np.testing.assert_allclose(g[:, 4] - g0[:, 4], M_cg / (ic3x.inertia[1] * 1.2), rtol=1e-9)
    np.testing.assert_array_equal(ic3x.f(X, U, vehicle=v), g)
    vc = VehicleDispersion(coeff_scale=(1.0, 1.0, 1.1, 1, 1, 1, 1, 1))
    W = ph.flow_variables(X, U)
    dL = ph.to_frame(ic3x.aero_loads(X, U, vehicle=vc), W) - ph.to_frame(L, W)
    np.testing.assert_allclose(dL[:, 2], 0.1 * ph.to_frame(L, W)[:, 2], rtol=1e-9)
    with pytest.raises(ValueError, match="mass_scale"):
        VehicleDispersion(mass_scale=0.0)


def test_ic3x_vehicle_per_row_equals_each_row_s_own_vehicle(ic3x: IC3XPlant) -> None:
    """A batch of N runs with N vehicles (a leading run axis) gives row i the rates of row i
    flown alone with vehicle i (to rounding: the plant's panel sums are vectorised over rows)."""
    X, U = _points(ic3x, n=6, seed=4)
    v = random_vehicles(6, seed=2)
    assert v.n_runs == 6 and v.rows(slice(2, 4)).n_runs == 2
    f = ic3x.f(X, U, vehicle=v)
    for i in range(6):
        vi = VehicleDispersion(float(v.mass_scale[i]), v.inertia_scale[i], v.cg_offset_m[i], v.coeff_scale[i],
                               v.coeff_bias[i])
        np.testing.assert_allclose(ic3x.f(X[i:i + 1], U[i:i + 1], vehicle=vi)[0], f[i], rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("kw, field", [
    ({"mass_scale": -1.0}, "mass_scale"), ({"mass_scale": [1.0, 0.0]}, "mass_scale"),
    ({"inertia_scale": (1.0, 1.0)}, "inertia_scale"), ({"cg_offset_m": [[0.0, 0.0, np.nan]]}, "cg_offset_m"),
    ({"mass_scale": [1.0, 1.1], "cg_offset_m": np.zeros((3, 3))}, "different numbers of runs"),
    ({"coeff_scale": (1.0,) * 8, "coeff_bias": (0.0,) * 7}, "coeff_scale/coeff_bias"),
    ({"mass_scale": "heavy"}, "mass_scale"),
])
def test_bad_vehicle_dispersion_names_the_field(kw: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        VehicleDispersion(**kw)


def test_physics_spec_rebuilds_bit_for_bit(ic3x: IC3XPlant) -> None:
    X, U = _points(ic3x, n=8, seed=10)
    ph = ic3x.flow_physics()
    ph2 = physics_from_spec(ph.spec())
    L = ic3x.aero_loads(X, U)
    assert np.array_equal(ph2.rates_from_loads(X, U, L), ph.rates_from_loads(X, U, L))
    with pytest.raises(ValueError, match="kind"):
        physics_from_spec({"kind": "os:system", "params": {}})
    with pytest.raises(ValueError, match="params"):
        physics_from_spec({"kind": "rigid_body_modal", "params": {"mass_kg": 1.0, "evil": 2}})


@pytest.mark.parametrize("kw", [{}, {"mass_kg": 2.0, "order": 5, "n_masses": 4}])
def test_chain_contract_exact(kw: dict) -> None:
    p = SpringMassChain(**kw)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 2 * p.n_masses)) * 0.5
    U = rng.normal(size=(30, 1))
    assert check_rates_contract(p, X, U) == 0.0
    ph = p.flow_physics()
    W = ph.flow_variables(X, U)
    np.testing.assert_array_equal(p.loads_of_flow(W), p.spring_force(W.copy()))
    X2, _ = ph.flow_to_state(W)
    np.testing.assert_allclose(ph.flow_variables(X2, U), W, atol=1e-12)
    g = ph.rates_from_loads(X, U, p.aero_loads(X, U), VehicleDispersion(mass_scale=2.0))
    np.testing.assert_allclose(g[:, p.n_masses:], p.f(X, U)[:, p.n_masses:] / 2.0, rtol=1e-12)
    with pytest.raises(ValueError, match="air"):
        p.f(X, U, air=np.zeros((30, 9)))
