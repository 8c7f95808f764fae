"""The shipped default IC3X model: found by default, built from config/train_ic3x.yaml, accurate."""
from pathlib import Path

import numpy as np
import pytest

from hsv_rom_sim import metrics
from hsv_rom_sim.rom.model_file import default_model_path, load_model, read_header
from hsv_rom_sim.rom.training import load_train_config, train, training_hash
from hsv_rom_sim.sampling import latin_hypercube

CONFIG = Path(__file__).resolve().parent.parent / "config" / "train_ic3x.yaml"


@pytest.fixture(scope="module")
def plant():
    from hsv_rom_sim.plants import load_plant
    return load_plant("ic3x")


@pytest.fixture(scope="module")
def model():
    return load_model()


def test_default_model_is_shipped_in_the_package_and_small():
    p = default_model_path()
    assert p.exists() and p.parent.name == "models" and p.parent.parent.name == "hsv_rom_sim"
    assert p.stat().st_size <= 5 * 2 ** 20
    h = read_header(p)
    assert h["plant_id"] == "ic3x" and h["metrics"]["converged"]


def test_default_model_comes_from_the_committed_config(model, plant):
    cfg = load_train_config(CONFIG)
    assert model.info["config_hash"] == training_hash(cfg)
    assert model.metrics["n_train"] <= 27_000
    load_model(expect_plant=plant)                                   # same plant configuration


def test_default_model_contract_for_the_sim_node(model, plant):
    assert model.state_names == plant.state_names and model.input_names == plant.input_names
    assert model.state_units == tuple(v.unit for v in plant.states)
    assert model.input_units == tuple(v.unit for v in plant.inputs)
    assert model.modal_state_names == ("eta1", "eta2", "eta1dot", "eta2dot")
    assert model.box.names == plant.state_names + plant.input_names
    tr = plant.trim()
    np.testing.assert_allclose(model.trim[0], tr.x0)
    np.testing.assert_allclose(model.trim[1], tr.u0)
    assert {"x", "y"} & set(model.poly_inputs) == set()              # flight distance is not bounded
    assert model.metrics["test"]["nrmse_max"] <= 1e-3


def test_default_model_predicts_fresh_points(model, plant):
    P = latin_hypercube(model.box, 300, 2024)
    X, U = P[:, :16], P[:, 16:]
    truth = plant.f(X, U)
    pred = model.rates(X, U)
    assert metrics.nrmse(truth, pred).max() < 1e-3
    peak = np.abs(pred).max(axis=0)
    for i in range(5):
        assert np.all(np.abs(model.rate(X[i], U[i]) - pred[i]) <= 1e-12 * peak)
    x0, u0 = model.trim
    assert np.abs(model.rate(x0, u0)[:6]).max() < 0.05               # near-equilibrium at the trim


def test_retraining_from_the_config_reproduces_the_coefficients(model):
    cfg = load_train_config(CONFIG)
    cfg.executor = "serial"                                           # same numbers as the pool
    fresh = train(cfg).model
    assert np.array_equal(fresh.terms, model.terms)
    assert np.abs(fresh.coef - model.coef).max() <= 1e-10
