"""Flights through the air and with a dispersed vehicle, envelope ROM against the reference plant
(issue 19): the same fixed step (sim/integrators.py) and the same air rows (sim/air.py) for both."""
from __future__ import annotations

import numpy as np
import pytest

from hsv_rom_sim.plants import load_plant
from hsv_rom_sim.plants.flow import VehicleDispersion
from hsv_rom_sim.rom.model_file import envelope_model_path, load_model, paper_model_path
from hsv_rom_sim.sim.air import AirSource, AirSpec, air_spec_from_config, reference_of
from hsv_rom_sim.sim.dynamics import PlantDynamics, RomDynamics
from hsv_rom_sim.sim.integrators import FixedStepSim, simulate_rk4, simulate_rk4_batch
from hsv_rom_sim.sim.suite_metrics import FlightEnvelope, score

DT = 1e-3


@pytest.fixture(scope="module")
def rom():
    return RomDynamics(load_model(envelope_model_path()))


@pytest.fixture(scope="module")
def ref(rom):
    return PlantDynamics(load_plant(rom.plant_spec), trim=rom.trim)


class Dispersed:
    """Dynamics with a dispersed vehicle: ``rates(X, U, air)`` -> the base's with ``vehicle=``."""

    accepts_air = True

    def __init__(self, base, vehicle: VehicleDispersion, rates) -> None:
        self.base, self.vehicle, self._rates = base, vehicle, rates
        self.trim, self.state_names = base.trim, base.state_names

    def rates(self, X, U, air=None):
        return self._rates(np.atleast_2d(X), np.atleast_2d(U), air, self.vehicle)

    def rate(self, x, u, air=None):
        return self.rates(x[None], u[None], None if air is None else air[None])[0]


def _score(rom, ref_tr, rom_tr) -> dict:
    """The manoeuvre suite's metrics (sim/suite_metrics.py): eq. 16 over the states that move by
    more than 1e-3 of their envelope width, counted while the reference is inside the envelope."""
    env = FlightEnvelope.about_trim(rom)
    return score(ref_tr.x, ref_tr.fins, rom_tr.x, env, DT)


def test_a_1_cos_gust_flown_by_the_rom_and_the_plant_agrees(rom, ref):
    """A 3-m/s vertical and a 2-m/s lateral 1-cos gust (each 150 m, 85 ms at trim speed) at 0.2 s,
    1 s of flight: eq. 16 max over the moving states <= 5 %."""
    spec = air_spec_from_config(gusts=["w,3.0,150,0.2", "v,2.0,150,0.4"])
    x0, u0 = rom.trim
    K = 1000
    air_r = AirSource(spec, reference_of(rom), DT)
    tr_rom = simulate_rk4(rom, x0, None, DT, n_steps=K, air=air_r)
    tr_ref = simulate_rk4(ref, x0, None, DT, n_steps=K, air=AirSource(spec, reference_of(rom), DT))
    still = simulate_rk4(rom, x0, None, DT, n_steps=K)
    assert np.abs(tr_rom.x[:, 3:6] - still.x[:, 3:6]).max() > 1e-3      # the gust moved the rates
    sc = _score(rom, tr_ref, tr_rom)
    assert {"v", "w", "q", "r"} <= set(sc["moving"]), sc["moving"]        # the gusts moved them
    assert sc["left_envelope_s"] == 0.0
    assert sc["eq16_max"] <= 0.05, sc


def test_a_mass_and_inertia_dispersion_flown_by_the_rom_equals_the_plant(rom, ref):
    """+5 % mass, -4 % pitch inertia, CG 2 cm aft, +3 % on the pitching-moment coefficient, a
    1-deg pitch doublet, 1 s: the ROM with the dispersed vehicle (no retraining) agrees with the
    plant with the same vehicle within eq. 16 max 5 %, and both differ from the nominal flight."""
    veh = VehicleDispersion(mass_scale=1.05, inertia_scale=(1.0, 0.96, 1.0), cg_offset_m=(-0.02, 0.0, 0.0),
                            coeff_scale=(1.0, 1.0, 1.0, 1.0, 1.03, 1.0, 1.0, 1.0))
    x0, u0 = rom.trim
    K = 1000
    t = np.arange(K) * DT
    s = ((t >= 0.1) & (t < 0.3)).astype(float) - ((t >= 0.3) & (t < 0.5)).astype(float)
    cmds = u0[None] + np.radians(1.0) * s[:, None]
    tr_rom = simulate_rk4(rom, x0, cmds, DT, n_steps=K, vehicle=veh)
    tr_ref = simulate_rk4(ref, x0, cmds, DT, n_steps=K, vehicle=veh)
    nominal = simulate_rk4(rom, x0, cmds, DT, n_steps=K)
    sc, sc_nominal = _score(rom, tr_ref, tr_rom), _score(rom, tr_ref, nominal)
    assert sc["left_envelope_s"] == 0.0
    assert sc["eq16_max"] <= 0.05, sc
    assert sc_nominal["eq16_max"] > 2 * sc["eq16_max"], (sc_nominal, sc)     # the dispersion matters
    # the compiled single run (the record's own vehicle row) is the numpy model's flight
    d_np = Dispersed(rom, veh, rom.model.rates_numpy)
    np.testing.assert_allclose(tr_rom.x, simulate_rk4(d_np, x0, cmds, DT, n_steps=K, fins0=u0).x,
                               rtol=1e-10, atol=1e-9)
    assert rom.model.compiled.veh.size == 0                                  # the model's stays nominal


def test_a_batch_of_dispersed_vehicles_flies_each_vehicle_s_single_run(rom):
    """simulate_rk4_batch with one vehicle per run: row i is simulate_rk4 with vehicle i (to
    rounding: the batched numpy RK4 and the compiled single step)."""
    from plants_for_tests import random_vehicles
    x0, u0 = rom.trim
    v = random_vehicles(3, seed=8)
    batch = simulate_rk4_batch(rom, np.tile(x0, (3, 1)), None, DT, n_steps=300, vehicle=v)
    for i in range(3):
        single = simulate_rk4(rom, x0, None, DT, n_steps=300, vehicle=v.rows([i]))
        np.testing.assert_allclose(batch.x[:, i], single.x, rtol=1e-11, atol=1e-10)
    assert np.ptp(batch.x[-1, :, 2]) > 1e-4                                # the vehicles differ
    with pytest.raises(ValueError, match="vehicle"):
        simulate_rk4(rom, x0, None, DT, n_steps=3, vehicle=v)
    paper = RomDynamics(load_model(paper_model_path()))
    with pytest.raises(ValueError, match=r"vehicle .*the paper's form"):
        simulate_rk4(paper, paper.trim[0], None, DT, n_steps=3, vehicle=v.rows([0]))


def test_turbulence_same_seed_same_flight_and_still_air_is_today_s(rom):
    """Severe turbulence (MIL-F-8785C: moderate is zero above 65,000 ft; this vehicle flies at
    82,000), seed 4: two offline runs are the same bits; a still AirSource flies
    exactly the run without air (the compiled step, untouched)."""
    x0, _ = rom.trim
    src = lambda: AirSource(AirSpec("severe", seed=4), reference_of(rom), DT)  # noqa: E731
    a = simulate_rk4(rom, x0, None, DT, n_steps=300, air=src())
    b = simulate_rk4(rom, x0, None, DT, n_steps=300, air=src())
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(a.x[:, 5]).max() > 0                                    # r moved (lateral gusts)
    plain = simulate_rk4(rom, x0, None, DT, n_steps=300)
    still = simulate_rk4(rom, x0, None, DT, n_steps=300, air=AirSource(AirSpec(), reference_of(rom), DT))
    np.testing.assert_array_equal(plain.x, still.x)


def test_the_compiled_step_in_moving_air_equals_the_numpy_rates_and_leaves_the_model_still(rom):
    """The envelope kernel reads the step's air from a copy of the record: same flight as the
    numpy model's rates(air=) to rounding, and the model's own record keeps still air."""
    if rom.compiled is None:
        pytest.skip("numba not available")

    class NumpyOnly:
        accepts_air = True
        trim, state_names = rom.trim, rom.state_names

        def rates(self, X, U, air=None):
            return rom.model.rates_numpy(X, U, air=air)

        def rate(self, x, u, air=None):
            return rom.model.rates_numpy(x[None], u[None], None if air is None else air[None])[0]

    spec = air_spec_from_config("severe", 3, ["w,3.0,150,0.05"], [5.0, 20.0, -1.0])
    x0 = rom.trim[0]
    a = simulate_rk4(rom, x0, None, DT, n_steps=300, air=AirSource(spec, reference_of(rom), DT))
    b = simulate_rk4(NumpyOnly(), x0, None, DT, n_steps=300, air=AirSource(spec, reference_of(rom), DT))
    scale = np.maximum(np.abs(b.x).max(0), 1e-30)
    assert np.max(np.abs(a.x - b.x) / scale) < 1e-9
    assert not rom.compiled.air.any()


def test_the_state_rate_a_run_reports_is_in_the_air_of_its_last_step(rom):
    """FixedStepSim.state_rate (what the stepping process records for the IMU's specific force)
    is the rates at (x, fins) in the air of the step just taken: during a 5-m/s vertical gust it
    equals the numpy model's rates with that air row (to rounding) and not the still-air ones."""
    spec = air_spec_from_config(gusts=["w,5.0,150,0.0"])
    x0, u0 = rom.trim
    src = AirSource(spec, reference_of(rom), DT)
    sim = FixedStepSim(rom, DT, x0, u0, air=src)
    rows = AirSource(spec, reference_of(rom), DT)
    np.testing.assert_allclose(sim.state_rate(), rom.model.rates_numpy(x0[None], u0[None])[0], rtol=1e-12, atol=1e-12)
    for _ in range(40):                                        # 40 ms into the gust
        a = rows.at_step()[0]
        sim.step(u0)
    in_air = rom.model.rates_numpy(sim.x[None], sim.fins[None], air=a[None])[0]
    still = rom.model.rates_numpy(sim.x[None], sim.fins[None])[0]
    r = sim.state_rate()
    np.testing.assert_allclose(r, in_air, rtol=1e-10, atol=1e-10)
    assert abs(r[2] - still[2]) > 1e3 * abs(r[2] - in_air[2]) + 1e-3     # w' feels the gust
