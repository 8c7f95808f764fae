"""The public facade (hsv_rom_sim/api.py): five lines fly the paper's manoeuvre; fit from arrays."""
import numpy as np
import pytest

import hsv_rom_sim as hs


def test_simulate_flies_the_paper_manoeuvre_in_five_lines():
    import hsv_rom_sim as hs
    model = hs.load_model()
    x0, u0 = model.trim
    tr = hs.simulate(model, x0, hs.paper_pitch_tophat(u0), dt=1e-3, t_final=3.0)
    assert tr.x.shape == (3001, 16) and tr.t[-1] == pytest.approx(3.0)
    q = tr.x[:, model.state_names.index("q")]
    assert np.abs(q).max() > np.radians(1.0)                      # the fins pitched it
    # the same numbers as the lower-level call, and the batched and adaptive forms agree
    from hsv_rom_sim.sim.integrators import simulate_rk4
    ref = simulate_rk4(model, x0, hs.paper_pitch_tophat(u0), 1e-3, 3.0)
    np.testing.assert_array_equal(tr.x, ref.x)
    two = hs.simulate(model, np.stack([x0, x0]), hs.paper_pitch_tophat(u0), dt=1e-3, t_final=3.0)
    np.testing.assert_allclose(two.x[:, 1], tr.x, rtol=1e-12, atol=1e-9)
    ad = hs.simulate(model, x0, hs.paper_pitch_tophat(u0), dt=0.01, t_final=3.0, method="rk45",
                     rtol=1e-9, atol=1e-9)
    assert ad.x.shape[0] == 301
    assert np.abs(ad.x[-1] - tr.x[-1]).max() / np.abs(tr.x).max() < 1e-3


def test_simulate_flies_the_envelope_model_through_the_air_with_a_dispersed_vehicle():
    """``simulate(..., air=, vehicle=)`` is the lower-level fixed step with them, bit for bit;
    an adaptive method refuses them by name."""
    from hsv_rom_sim.plants.flow import VehicleDispersion
    from hsv_rom_sim.sim.air import AirSource, AirSpec, reference_of
    from hsv_rom_sim.sim.integrators import simulate_rk4
    from hsv_rom_sim.sim.dynamics import load_dynamics
    env = load_dynamics({"kind": "rom", "model_path": "envelope"})
    x0, _ = env.trim
    veh = VehicleDispersion(mass_scale=1.03, cg_offset_m=(-0.01, 0.0, 0.0))
    air = lambda: AirSource(AirSpec("severe", seed=2), reference_of(env), 1e-3)  # noqa: E731
    tr = hs.simulate(env, x0, None, t_final=0.2, air=air(), vehicle=veh)
    np.testing.assert_array_equal(tr.x, simulate_rk4(env, x0, None, 1e-3, 0.2, air=air(), vehicle=veh).x)
    assert np.abs(tr.x[-1] - hs.simulate(env, x0, None, t_final=0.2).x[-1]).max() > 1e-6
    with pytest.raises(ValueError, match="air, vehicle"):
        hs.simulate(env, x0, None, t_final=0.2, method="rk45", vehicle=veh)


def test_simulate_refuses_an_unknown_method():
    model = hs.load_model()
    with pytest.raises(ValueError, match="method"):
        hs.simulate(model, model.trim[0], None, method="euler")


def test_fit_from_arrays_recovers_a_polynomial_system_and_flies():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (400, 2))
    U = rng.uniform(-1, 1, (400, 1))
    f = lambda X, U: np.stack([X[:, 1], -2.0 * X[:, 0] - 0.3 * X[:, 1] + X[:, 0] ** 3 + U[:, 0]], axis=1)  # noqa: E731
    m = hs.fit(X, U, f(X, U), order=3, state_names=["pos", "vel"], input_names=["force"])
    Xt, Ut = rng.uniform(-0.9, 0.9, (100, 2)), rng.uniform(-0.9, 0.9, (100, 1))
    np.testing.assert_allclose(m.rates(Xt, Ut), f(Xt, Ut), atol=1e-10)
    assert m.state_names == ("pos", "vel") and m.metrics["train"]["nrmse_max"] < 1e-12
    tr = hs.simulate(m, np.array([0.2, 0.0]), np.array([0.0]), dt=0.01, t_final=2.0)
    assert np.all(np.isfinite(tr.x))
    with pytest.raises(ValueError, match="samples for"):
        hs.fit(X[:5], U[:5], f(X[:5], U[:5]), order=3)


def test_a_fitted_model_saves_and_loads_and_names_no_plant(tmp_path):
    from hsv_rom_sim.rom.model_file import save_model
    from hsv_rom_sim.sim.dynamics import load_dynamics
    rng = np.random.default_rng(1)
    X, U = rng.uniform(-1, 1, (200, 2)), rng.uniform(-1, 1, (200, 1))
    m = hs.fit(X, U, np.stack([X[:, 1], -X[:, 0] + U[:, 0]], axis=1), order=2)
    p = save_model(m, tmp_path / "m.npz")
    back = hs.load_model(p)
    np.testing.assert_array_equal(back.rates(X, U), m.rates(X, U))
    with pytest.raises(ValueError, match="not a concrete subclass"):
        load_dynamics({"kind": "reference", "model_path": str(p)})


def test_train_from_a_mapping():
    m = hs.train({"plant": "chain", "plant_args": {"n_masses": 2}, "orders": [1], "n_train": 40,
                  "n_test": 20, "sample_budget": 40, "tolerance": 1.0, "seed": 1})
    assert m.plant_id == "chain" and m.metrics["n_train"] == 40
