"""The manoeuvre suite (sim/suite.py), its metrics (sim/suite_metrics.py) and benchmarks/envelope.py."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from hsv_rom_sim.control.autopilot import design_gains, linearize
from hsv_rom_sim.control.closed_loop import fly_closed_loop, parse_steps
from hsv_rom_sim.metrics import normalized_error
from hsv_rom_sim.sim.dynamics import load_dynamics
from hsv_rom_sim.sim.integrators import simulate_rk4
from hsv_rom_sim.sim.maneuvers import Doublet, SineSweep
from hsv_rom_sim.sim.suite import (MIX_PITCH, MIX_ROLL, MIX_YAW, Manoeuvre, fly_batch, quick_suite,
                                  single_run_wall_s, suite)
from hsv_rom_sim.sim.suite_metrics import (MOVING_HEADLINE, FlightEnvelope, envelope_samples,
                                           flow_variables, score)
from hsv_rom_sim.util.units import DEG

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def rom():
    return load_dynamics({"kind": "rom", "compiled": False})


@pytest.fixture(scope="module")
def gains(rom):
    x0, u0 = rom.trim
    return design_gains(*linearize(rom.rates, x0, u0), x0, u0, rom.state_names)


def test_the_suite_covers_every_axis_sweeps_long_runs_and_closed_loop():
    mans = suite()
    assert len(mans) >= 12 and len({m.name for m in mans}) == len(mans)
    axes = {"pitch": MIX_PITCH, "yaw": MIX_YAW, "roll": MIX_ROLL}
    seen = {ax: [] for ax in axes}
    for m in mans:
        for p in m.parts:
            for ax, mix in axes.items():
                if np.allclose(p.amplitude / np.abs(p.amplitude).max(), mix):
                    seen[ax].append(np.abs(p.amplitude).max() / DEG)
    assert all(seen.values()), seen
    doublets = [np.abs(p.amplitude).max() / DEG for m in mans for p in m.parts if isinstance(p, Doublet)]
    assert min(doublets) <= 1.0 + 1e-12 and max(doublets) >= 5.0 - 1e-12
    sweeps = [p for m in mans for p in m.parts if isinstance(p, SineSweep)]
    assert min(s.f0_hz for s in sweeps) <= 0.1 and max(s.f1_hz for s in sweeps) >= 10.0
    assert any(len(m.parts) >= 2 for m in mans)                      # combined axes
    assert sum(m.t_end_s >= 30.0 for m in mans) >= 4
    closed = [m for m in mans if m.closed]
    assert {s.axis for m in closed for s in parse_steps(list(m.steps))} == {"phi", "theta", "psi"}


def test_open_loop_commands_are_trim_plus_the_summed_parts():
    u0 = np.full(4, 0.2)
    m = suite()[11]                                                   # combined_doublet
    assert m.name == "combined_doublet"
    C = m.commands(u0)
    t = np.arange(C.shape[0]) * 1e-3
    expect = u0 + sum(p(t) for p in m.parts)
    np.testing.assert_allclose(C, expect, rtol=0, atol=1e-15)
    k = int(0.55 / 1e-3)                                             # pitch +1, yaw off, roll off
    np.testing.assert_allclose(C[k] - u0, 1.0 * DEG * MIX_PITCH, rtol=0, atol=1e-15)


def test_batch_rows_equal_single_runs_open_and_closed_loop(rom, gains):
    """Every row of one batch is the run flown alone: simulate_rk4 (open loop) and
    fly_closed_loop (closed loop), to rounding (the batched rate function sums in another order)."""
    mans = quick_suite(0.15)
    runs = fly_batch(rom, mans, gains)
    x0, u0 = rom.trim
    for m, r in zip(mans, runs):
        assert r.x.shape == (151, 16) and r.diverged_step is None
        if m.closed:
            fl = fly_closed_loop(rom, gains, parse_steps(list(m.steps)), m.t_end_s, 1e-3)
            xs, cs = fl.x, fl.commands
        else:
            tr = simulate_rk4(rom, x0, m.commands(u0), 1e-3, n_steps=150)
            xs, cs = tr.x, tr.cmd
        assert np.all(np.abs(r.x - xs) <= 1e-10 * np.abs(xs).max(axis=0) + 1e-13), m.name
        np.testing.assert_allclose(r.commands, cs, rtol=0, atol=1e-12)
        assert np.abs(r.x - x0).max() > 0                           # it did fly
    assert all(r.wall_share_s > 0 for r in runs)
    cl = next(m for m in mans if m.closed)
    w, xs, wt = single_run_wall_s(rom, cl, gains)                  # the timed loop is fly_closed_loop's
    np.testing.assert_array_equal(xs, fly_closed_loop(rom, gains, parse_steps(list(cl.steps)),
                                                      cl.t_end_s, 1e-3).x)
    assert 0 < w < wt


def test_rows_of_different_lengths_and_a_diverging_row():
    """A row stops at its own length; a row that goes non-finite stops there (NaN after) and
    the others fly on unchanged."""
    class Dyn:
        state_names = tuple("u v w p q r x y z phi theta psi eta1 eta2 eta1dot eta2dot".split())
        trim = (np.ones(16), np.zeros(4))

        def rates(self, X, U):
            out = -0.1 * X + U.sum(axis=1, keepdims=True)
            out[U[:, 0] > 0.5] = np.inf                             # the "blow-up" row
            return out
    short = Manoeuvre("short", 0.02, "", parts=(Doublet(base=np.zeros(4), amplitude=0.1, duration_s=0.02),))
    bad = Manoeuvre("bad", 0.05, "", parts=(Doublet(base=np.zeros(4), amplitude=1.0, duration_s=0.05,
                                                      start_s=0.01, width_s=0.01),))
    runs = fly_batch(Dyn(), [short, bad])
    assert runs[0].x.shape == (21, 16) and np.all(np.isfinite(runs[0].x)) and runs[0].diverged_step is None
    assert runs[1].diverged_step == 10 and np.all(np.isfinite(runs[1].x[:11]))
    assert np.all(np.isnan(runs[1].x[11:]))
    alone = fly_batch(Dyn(), [short])[0]
    np.testing.assert_array_equal(alone.x, runs[0].x)


def _env():
    x0 = np.zeros(16)
    x0[0], x0[2], x0[10] = 1757.0, 216.7, 0.1227
    return FlightEnvelope(x0, np.full(4, 0.26), tuple("u v w p q r x y z phi theta psi eta1 eta2 "
                                                       "eta1dot eta2dot".split()))


def test_envelope_bounds_and_widths_follow_the_issue():
    env = _env()
    lo, hi = env.flow_bounds()
    V0 = math.hypot(1757.0, 216.7)
    np.testing.assert_allclose([lo[0], hi[0]], [V0 - 100, V0 + 100])
    np.testing.assert_allclose(hi[1] - lo[1], 10 * DEG)
    np.testing.assert_allclose([lo[2], hi[2], hi[3], hi[4], hi[5], hi[6]],
                               [-3 * DEG, 3 * DEG, 90 * DEG, 40 * DEG, 40 * DEG, 2000.0])
    w = env.widths()
    assert w[3] == pytest.approx(180 * DEG) and w[10] == pytest.approx(120 * DEG) and w[8] == 4000.0
    assert 150 < w[0] < 300 and w[1] == pytest.approx(2 * (V0 + 100) * math.sin(3 * DEG))
    X = np.tile(env.x_trim, (4, 1))
    F = np.tile(env.u_trim, (4, 1))
    X[1, 1] = math.sin(3.2 * DEG) * V0                               # beta 3.2 deg
    X[2, 10] = 61 * DEG
    F[3, 2] += 5.01 * DEG
    assert env.inside(X, F).tolist() == [True, False, False, False]
    F[3, 2] = env.u_trim[2] + 5 * DEG + 1e-12                        # trims differ by ~1e-12
    assert env.inside(X, F)[3]


def test_score_moving_states_exit_and_divergence():
    env = _env()
    K = 1001
    t = np.arange(K) * 1e-3
    Xr = np.tile(env.x_trim, (K, 1))
    Xr[:, 4] = 0.1 * np.sin(2 * np.pi * t)                           # q moves (0.1 rad/s)
    Xr[:, 13] = 1e-6 * t                                             # eta2: 1e-6 of width 1.13e-3: still
    Fr = np.tile(env.u_trim, (K, 1))
    Xm = Xr.copy()
    Xm[:, 4] += 0.001                                                # 1 % of q's peak
    Xm[:, 13] += 1e-6                                                # 100 % of eta2's peak
    s = score(Xr, Fr, Xm, env, 1e-3)
    assert s["moving"] == ["q"] and s["eq16_max_state"] == "q"
    assert s["eq16_max"] == pytest.approx(0.01, rel=1e-3)
    assert s["eq16_mean"] == pytest.approx(0.001 / 0.1, rel=1e-3)
    assert "eta2" in s["moving_strict"] and s["eq16_max_strict"] >= 1.0  # the strict definition sees it
    assert s["range_norm_per_state"]["q"] == pytest.approx(0.001 / (80 * DEG))
    assert s["range_norm_max"] == pytest.approx(1e-6 / 1.13e-3) and s["range_norm_state"] == "eta2"
    assert s["first_exit_s"] is None and s["left_envelope_s"] == 0.0
    # the reference leaves (beta) at step 600 and comes back at 800: counted up to 600 only
    Xr2 = Xr.copy()
    V = np.linalg.norm(env.x_trim[:3])
    Xr2[600:800, 1] = math.sin(4 * DEG) * V
    Xm2 = Xm.copy()
    Xm2[700:, 4] += 10.0                                             # after the exit: not counted
    s2 = score(Xr2, Fr, Xm2, env, 1e-3)
    assert s2["first_exit_s"] == pytest.approx(0.6) and s2["exit_variables"] == ["beta"]
    assert s2["left_envelope_s"] == pytest.approx(0.2) and s2["counted_s"] == pytest.approx(0.599)
    assert s2["eq16_max"] < 0.02
    Xm3 = Xm.copy()
    Xm3[500:] = np.nan
    s3 = score(Xr, Fr, Xm3, env, 1e-3)
    assert s3["rom_diverged"] and s3["eq16_max"] == math.inf and s3["rom_diverged_s"] == pytest.approx(0.5)


def test_envelope_samples_fill_the_envelope():
    env = _env()
    X, U = envelope_samples(env, 400, 3)
    W = flow_variables(X, list(env.state_names), 0.0)
    lo, hi = env.flow_bounds()
    assert np.all((W >= lo - 1e-9) & (W <= hi + 1e-9))
    for j in range(7):                                               # LHS: spans each range
        assert W[:, j].min() < lo[j] + 0.01 * (hi[j] - lo[j]) and W[:, j].max() > hi[j] - 0.01 * (hi[j] - lo[j])
    assert np.all(env.inside(X, U))
    assert np.abs(X[:, 9]).max() > 3.0 and np.abs(X[:, 10]).max() > 59 * DEG


def test_offline_closed_loop_rom_vs_reference_plant_holds_attitude_steps():
    """The shipped ROM and the reference plant fly the autopilot through attitude steps in all
    three axes for 1 s (fly_closed_loop, the law autopilot_node flies): eq. 16 max over the
    moving states <= 5 %, and the attitude did follow the references."""
    rom = load_dynamics({"kind": "rom"})
    plant = load_dynamics({"kind": "reference"})
    x0, u0 = (np.asarray(a) for a in rom.trim)
    g = design_gains(*linearize(rom.rates, x0, u0), x0, u0, rom.state_names)
    steps = parse_steps(["theta,0.05,none,0.5", "phi,0.1,none,3.0", "psi,0.15,none,0.5"])
    fr = fly_closed_loop(plant, g, steps, 1.0, 1e-3)
    fm = fly_closed_loop(rom, g, steps, 1.0, 1e-3)
    env = FlightEnvelope(x0, u0, tuple(rom.state_names))
    moving = np.abs(fr.x - fr.x[0]).max(axis=0) > MOVING_HEADLINE * env.widths()
    e16 = normalized_error(fr.x, fm.x)[:, moving]
    assert e16.max() <= 0.05, e16.max(axis=0)
    assert fr.x[-1, 9] > 1.0 * DEG and fr.x[-1, 11] > 0.1 * DEG      # roll and yaw followed
    assert np.all(env.inside(fr.x, fr.fins))


def _bench():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import envelope as bench
    finally:
        sys.path.pop(0)
    return bench


def test_benchmark_quick_writes_every_figure(tmp_path, capsys):
    bench = _bench()
    out = tmp_path / "q.json"
    model = ROOT / "hsv_rom_sim" / "models" / "ic3x_paper.npz"
    assert bench.main(["--quick", "--model", str(model), "--n-test", "200", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    for k in ("suite", "suite_eq16_max_worst", "suite_eq16_mean_worst", "suite_range_norm_max_worst",
              "trim_rate_max_rel", "test_nrmse_max", "suite_speedup", "train_s", "train_samples",
              "model_bytes"):
        assert k in d, k
    assert len(d["suite"]) == len(quick_suite())
    for r in d["suite"]:
        for k in ("name", "eq16_mean", "eq16_max", "range_norm_max", "left_envelope_s", "rom_s", "plant_s"):
            assert r[k] is not None, (r["name"], k)
        assert 0 <= r["eq16_mean"] <= r["eq16_max"] and r["rom_s"] > 0 and r["plant_s"] > 0
        assert r["rom_single_vs_batch_max_abs"] < 1e-6
        assert len(r["rom_s_rounds"]) == d["info"]["rom_rounds"] == 3      # the default rounds
        assert r["rom_s"] == pytest.approx(float(np.median(r["rom_s_rounds"])))
    assert d["suite_eq16_max_worst"] == max(r["eq16_max"] for r in d["suite"])
    assert d["model_bytes"] == model.stat().st_size and d["train_samples"] == 4000
    assert d["suite_speedup"] == pytest.approx(sum(r["plant_s"] for r in d["suite"]) /
                                               sum(r["rom_s"] for r in d["suite"]))
    # the paper model's box is narrow: over the whole envelope its held-out error is large
    assert d["test_nrmse_max"] > 1e-2 and d["trim_rate_max_rel"] > 1e-9
    text = capsys.readouterr().out
    assert "q_yaw_doublet_1deg" in text and "NOT MET" in text


def test_benchmark_refuses_a_bad_number_of_rom_rounds(capsys):
    bench = _bench()
    for bad in ("0", "101"):
        with pytest.raises(SystemExit):
            bench.main(["--quick", "--rom-rounds", bad])
        assert "--rom-rounds: must be an integer in [1, 100]" in capsys.readouterr().err


def test_benchmark_without_a_model_names_the_missing_file(tmp_path, capsys, monkeypatch):
    bench = _bench()
    monkeypatch.setattr(bench, "ENVELOPE_MODEL", tmp_path / "ic3x_envelope.npz")
    assert bench.main(["--quick"]) == 2
    assert "ic3x_envelope.npz" in capsys.readouterr().err


def test_the_envelope_stored_in_the_envelope_model_matches_the_issue():
    """The benchmark scores in the envelope the envelope model stores (bending bounds included)."""
    from hsv_rom_sim.rom.model_file import envelope_model_path, read_header
    path = envelope_model_path()
    if not path.exists():
        pytest.skip("no envelope model in this tree")
    rom = load_dynamics({"kind": "rom", "model_path": str(path), "compiled": False})
    env = FlightEnvelope.from_stored(read_header(path)["envelope"], rom, 25000.0, "test")
    x0, u0 = rom.trim
    lo, hi = env.flow_bounds()
    V0 = float(np.linalg.norm(x0[:3]))
    np.testing.assert_allclose([lo[0], hi[0], lo[2], hi[2], hi[3], hi[4], lo[6], hi[6]],
                               [V0 - 100, V0 + 100, -3 * DEG, 3 * DEG, 90 * DEG, 40 * DEG, -2000, 2000],
                               rtol=1e-9, atol=1e-9)
    assert env.fin_rad == pytest.approx(5 * DEG) and env.theta_max_rad == pytest.approx(60 * DEG)
    assert set(env.eta_bounds) == {"eta1", "eta2", "eta1dot", "eta2dot"}
    assert env.check_names()[-4:] == ("eta1", "eta2", "eta1dot", "eta2dot")
    assert env.inside(x0[None], u0[None])[0]
    X = np.tile(x0, (2, 1))
    X[1, 13] = env.eta_bounds["eta2"][1] * 1.01
    assert env.inside(X, np.tile(u0, (2, 1))).tolist() == [True, False]
    Xs, Us = envelope_samples(env, 300, 1)
    assert np.all(env.inside(Xs, Us))


def test_model_envelope_is_the_stored_one_and_moving_is_the_suite_rule():
    """sim/suite_metrics.model_envelope: the envelope model's stored envelope about its trim (the
    altitude band placed at its plant's 25 km), the paper model's the issue's about its trim;
    ``moving``: the reference moves by more than k x the width (equal is still)."""
    from hsv_rom_sim.rom.model_file import envelope_model_path, read_header
    from hsv_rom_sim.sim.suite_metrics import model_envelope, moving
    path = envelope_model_path()
    if not path.exists():
        pytest.skip("no envelope model in this tree")
    env = model_envelope(path)
    rom = load_dynamics({"kind": "rom", "model_path": str(path), "compiled": False})
    direct = FlightEnvelope.from_stored(read_header(path)["envelope"], rom, 25000.0, "test")
    np.testing.assert_array_equal(env.widths(), direct.widths())
    np.testing.assert_array_equal(np.concatenate(env.flow_bounds()), np.concatenate(direct.flow_bounds()))
    w = dict(zip(env.state_names, env.widths()))
    assert (w["p"], w["q"], w["r"]) == pytest.approx((180 * DEG, 80 * DEG, 80 * DEG), rel=1e-12)
    assert (w["phi"], w["theta"], w["x"]) == pytest.approx((2 * math.pi, 120 * DEG, 4000.0), rel=1e-12)
    paper = path.with_name("ic3x_paper.npz")
    if paper.exists():
        assert model_envelope(paper).source.startswith("issue 18 widths")
    X = np.zeros((4, 3))
    X[:, 0] = [1.0, 1.5, 0.5, 1.0]          # moves by 0.5
    X[:, 1] = [2.0, 2.0, 2.0, 2.0 + 1e-3]   # moves by 1e-3
    assert moving(X, np.array([100.0, 1.0, 1.0]), 1e-3).tolist() == [True, False, False]
    assert moving(X, np.array([600.0, 0.999, 1.0]), 1e-3).tolist() == [False, True, False]
