"""Campaigns over dispersed vehicles (issue 19): mass, inertia, CG and load coefficients enter
the exact part of the envelope ROM and of the reference plant, per run, without retraining."""
from __future__ import annotations

import numpy as np
import pytest

from hsv_rom_sim.campaign import load_campaign_config, run_campaign
from hsv_rom_sim.campaign.flight import vehicle_of
from hsv_rom_sim.campaign.report import summarize
from hsv_rom_sim.plants import SpringMassChain
from hsv_rom_sim.sim.dynamics import PlantDynamics, load_dynamics
from hsv_rom_sim.sim.integrators import simulate_rk4
from hsv_rom_sim.sim.maneuvers import schedule_from_config

CHAIN_MANEUVER = {"type": "tophat", "amplitude_deg": 30.0, "start_s": 0.1, "width_s": 0.3, "duration_s": 1.0}
PITCH = {"type": "tophat", "amplitude_deg": 1.0, "start_s": 0.1, "width_s": 0.4, "duration_s": 1.0}
VEHICLE = {"mass_scale": {"dist": "normal", "sigma": 0.04, "clip": 3},
           "iyy_scale": {"dist": "uniform", "min": 0.92, "max": 1.08},
           "cg_x": {"dist": "normal", "sigma": 10.0, "unit": "mm", "clip": 3},
           "coeff_scale:M": {"dist": "normal", "sigma": 0.03, "clip": 3},
           "coeff_bias:Z": {"dist": "normal", "sigma": 5e-5}}


@pytest.fixture(scope="module")
def rom():
    return load_dynamics({"kind": "rom", "model_path": "envelope"})


@pytest.fixture(scope="module")
def ref():
    return load_dynamics({"kind": "reference", "model_path": "envelope"})


def test_a_chain_campaign_with_mass_dispersion_equals_chains_of_that_mass():
    """The analytic answer: run i of a mass-dispersed campaign flies as the chain built with
    mass m x s_i (eq. 14 divides every force by the mass)."""
    dyn = PlantDynamics(SpringMassChain(n_masses=3, order=3))
    cfg = load_campaign_config({"runs": 5, "seed": 1, "step_rate_hz": 200, "decimation": 1,
                                "maneuver": CHAIN_MANEUVER,
                                "dispersions": {"mass_scale": {"dist": "uniform", "min": 0.5, "max": 2.0}}})
    res = run_campaign(cfg, dyn)
    sched = schedule_from_config(CHAIN_MANEUVER, dyn.trim[1])
    s = res.samples["mass_scale"]
    assert s.min() < 0.9 and s.max() > 1.5
    for i in range(5):
        heavy = PlantDynamics(SpringMassChain(n_masses=3, order=3, mass_kg=1.0 * s[i]))
        single = simulate_rk4(heavy, dyn.trim[0], sched, dt=1 / 200, t_final=1.0, fins0=dyn.trim[1])
        np.testing.assert_allclose(res.trace(i), single.x, rtol=0, atol=1e-12)
    assert np.ptp(res.runs.final_x[:, 2]) > 1e-3                     # the masses changed the flight


def test_vehicle_campaign_rom_equals_the_plant_and_the_batches_do_not_matter(rom, ref):
    """Mass, pitch inertia, CG, pitching-moment scale and normal-force bias dispersed over 24
    runs of a 1-deg pitch top-hat in severe turbulence: the ROM (no retraining) against the
    reference plant with the same vehicles and the same air on 4 runs within eq. 16 max 5 %;
    batches of 5 give the bits of one batch."""
    kw = {"model": "envelope", "runs": 24, "seed": 5, "maneuver": PITCH, "dispersions": VEHICLE,
          "keep_traces": 24, "air": {"turbulence": "severe"}}
    one = run_campaign(load_campaign_config({**kw, "reference_check": {"runs": 4}}), rom, ref)
    worst = max(one.reference["max_norm_error"].values())
    assert worst <= 0.05, one.reference["max_norm_error"]
    assert not any(one.reference["left_box"])
    split = run_campaign(load_campaign_config({**kw, "batch_size": 5}), rom)
    np.testing.assert_array_equal(split.runs.final_x, one.runs.final_x)
    np.testing.assert_array_equal(split.trace_x, one.trace_x)
    nominal = run_campaign(load_campaign_config({**kw, "dispersions": {}}), rom)
    assert np.ptp(one.runs.final_x[:, 10]) > 2 * np.ptp(nominal.runs.final_x[:, 10])  # theta
    v = vehicle_of(rom, one.samples, 24)
    assert v is not None and v.n_runs == 24
    np.testing.assert_array_equal(v.cg_offset_m[:, 0], one.samples["cg_x"])
    assert abs(np.std(one.samples["cg_x"]) - 0.010) < 0.003                 # mm -> m at load


def test_sensitivity_names_the_dispersed_vehicle_quantity_that_drives_the_outcome(rom):
    """The pitching-moment scale spread 20x wider than the mass: the final pitch attitude is
    driven by coeff_scale:M (rank correlation near 1), the report's summary says so."""
    cfg = load_campaign_config({"model": "envelope", "runs": 30, "seed": 2, "maneuver": PITCH,
                                "dispersions": {"coeff_scale:M": {"dist": "uniform", "min": 0.8, "max": 1.2},
                                                "mass_scale": {"dist": "uniform", "min": 0.995, "max": 1.005}}})
    s = summarize(run_campaign(cfg, rom))
    d = s["sensitivity"]["drivers"]["final theta"]
    assert d["quantity"] == "coeff_scale:M" and abs(d["rho"]) > 0.9, s["sensitivity"]["drivers"]


@pytest.mark.parametrize("disp, msg", [
    ({"mass_scale": {"dist": "normal", "sigma": 0.5}}, r"dispersions\.mass_scale: a mass or inertia factor"),
    ({"ixx_scale": {"dist": "uniform", "min": 0.0, "max": 1.1}}, r"dispersions\.ixx_scale"),
    ({"cg_x": {"dist": "normal", "sigma": 1.0, "unit": "deg"}}, r"dispersions\.cg_x\.unit"),
])
def test_bad_vehicle_dispersions_are_refused_at_load(disp, msg):
    with pytest.raises(ValueError, match=msg):
        load_campaign_config({"dispersions": disp})


def test_the_paper_form_and_unknown_loads_are_refused_by_name(rom):
    paper = load_dynamics({"kind": "rom", "model_path": "paper"})
    cfg = load_campaign_config({"model": "paper", "runs": 2,
                                "dispersions": {"mass_scale": {"dist": "normal", "sigma": 0.01}}})
    with pytest.raises(ValueError, match=r"dispersions\.mass_scale: the model takes no vehicle"):
        run_campaign(cfg, paper)
    cfg = load_campaign_config({"runs": 2, "dispersions": {"coeff_scale:Cm": {"dist": "normal", "sigma": 0.01}}})
    with pytest.raises(ValueError, match=r"unknown load 'Cm'"):
        run_campaign(cfg, rom)
