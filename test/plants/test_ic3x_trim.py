"""IC3X-like plant: trim residual, the paper's pitch-up manoeuvre and the sampling box (the
manoeuvre flown by the package's one fixed-step convention, sim/integrators.py)."""
import numpy as np
import pytest

from hsv_rom_sim.plants.ic3x import BOX_USER_UNITS, IC3XPlant, solve_trim
from hsv_rom_sim.plants.ic3x.paperbox import TABLE3_USER_UNITS, paper_box_user_units
from hsv_rom_sim.sim.dynamics import PlantDynamics
from hsv_rom_sim.sim.integrators import simulate_rk4
from hsv_rom_sim.sim.maneuvers import paper_pitch_tophat


@pytest.fixture(scope="module")
def plant():
    return IC3XPlant()


@pytest.fixture(scope="module")
def trimmed(plant):
    return plant.trim()


@pytest.fixture(scope="module")
def maneuver(plant, trimmed):
    """The paper's top hat (every fin +1 deg for 1 s) from t = 0, 3 s by RK4 at 1 ms: the flight
    the default box was derived from (x (K+1, 16) and the fins flown (K+1, 4))."""
    x0, u0 = trimmed.x0, trimmed.u0
    return simulate_rk4(PlantDynamics(plant, trim=(x0, u0)), x0, paper_pitch_tophat(u0, start_s=0.0),
                        dt=1e-3, t_final=3.0, fins0=u0)


def test_trim_residual_below_1e8_of_trim_forces(plant, trimmed):
    assert trimmed.converged
    assert trimmed.residual < 1e-8
    f = plant.f(trimmed.x0[None], trimmed.u0[None])[0]
    W = plant.mass * plant.g
    forces = np.concatenate([plant.mass * f[0:3], plant.inertia * f[3:6] / plant.geometry.length_m])
    assert np.max(np.abs(forces)) < 1e-8 * W
    assert abs(f[8]) < 1e-8 * trimmed.speed_mps                    # level: no climb
    assert np.all(f[[9, 10, 11, 12, 13]] == 0.0)                    # angles, eta steady
    assert np.max(np.abs(f[14:16])) * plant.modes.generalized_mass / plant.geometry.length_m < 1e-8 * W


def test_trim_state_is_wings_level_and_symmetric(plant, trimmed):
    x0, u0 = trimmed.x0, trimmed.u0
    assert x0[0] == pytest.approx(1757.0)
    assert np.all(x0[[1, 3, 4, 5, 6, 7, 8, 9, 11, 12, 14, 15]] == 0.0)
    assert x0[10] == pytest.approx(np.arctan(x0[2] / x0[0]), abs=1e-15)
    assert np.all(u0 == u0[0])
    assert trimmed.thrust_n == pytest.approx(plant.thrust_n, rel=1e-12)
    assert plant.default_box().contains(np.concatenate([x0, u0])[None])[0]


def test_fixed_thrust_trim_recovers_speed(plant, trimmed):
    res = solve_trim(plant, free_thrust=False)
    assert res.residual < 1e-8
    assert res.speed_mps == pytest.approx(1757.0, rel=1e-9)
    np.testing.assert_allclose(res.x0, trimmed.x0, rtol=1e-8, atol=1e-10)


def test_the_manoeuvre_is_a_one_second_top_hat_from_t_0(trimmed, maneuver):
    on = np.flatnonzero(np.any(maneuver.cmd != trimmed.u0, axis=1))
    np.testing.assert_array_equal(on, np.arange(1000))             # steps 0..999: t in [0, 1) s
    np.testing.assert_allclose(maneuver.cmd[on] - trimmed.u0, np.deg2rad(1.0), rtol=1e-12)
    assert maneuver.x.shape == (3001, 16) and maneuver.status.name == "OK"


def test_maneuver_stays_inside_the_box_with_margin(plant, maneuver):
    """The whole 3-s manoeuvre (RK4 at 1 ms) lies inside the default box; every state that
    enters a rate keeps >= 5 % of its width to both bounds (x, y enter none)."""
    box = plant.default_box()
    Z = np.concatenate([maneuver.x, maneuver.fins], axis=1)
    assert np.all(box.contains(Z))
    lo = (Z.min(axis=0) - box.lo) / (box.hi - box.lo)
    hi = (box.hi - Z.max(axis=0)) / (box.hi - box.lo)
    margin = np.minimum(lo, hi)
    names = box.names
    for i, n in enumerate(names):
        if n not in ("x", "y"):
            assert margin[i] >= 0.05, f"{n}: margin {margin[i]:.3f} of the width"


def test_maneuver_is_a_pitch_up(plant, trimmed, maneuver):
    X = maneuver.x
    k1 = int(round(1.0 / 1e-3))
    assert np.max(X[:k1, 4]) > np.deg2rad(2.0)                     # q > 0 after the step
    assert np.max(X[:, 10]) > trimmed.x0[10] + np.deg2rad(0.5)    # theta rises
    assert np.max(np.abs(X[:, [1, 3, 5, 7, 9, 11, 12, 14]])) < 1e-9   # lateral stays at rest


def test_default_box_is_table3_shifted_by_the_documented_rule(plant, maneuver):
    """BOX_USER_UNITS (and config/ic3x_ranges.yaml, test_ic3x_plant) is the paperbox rule applied
    to the manoeuvre from this plant's trim: a plant change that moves the trim fails here."""
    Z = np.concatenate([maneuver.x, maneuver.fins], axis=1)
    derived = paper_box_user_units(plant.state_names + plant.input_names, Z)
    assert derived == BOX_USER_UNITS
    changed = {n for n in derived if derived[n] != TABLE3_USER_UNITS[n]}
    assert changed == {"w", "x", "fin1", "fin2", "fin3", "fin4"}
