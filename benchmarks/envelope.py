"""Envelope benchmark (issue 18, items 4 and 6): the manoeuvre suite, ROM against the reference plant.

    python benchmarks/envelope.py --json out_envelope.json                  # the envelope model
    python benchmarks/envelope.py --model hsv_rom_sim/models/ic3x_paper.npz --json out_paper.json
    python benchmarks/envelope.py --quick --json q.json                      # CI smoke (5 x 0.3 s)

Every manoeuvre of hsv_rom_sim/sim/suite.py flies from the model's trim by the ROM and by the
reference plant (``load_dynamics({"kind": "reference", "model_path": ...})``: the model's plant,
its trim), the same fixed step (ideal actuator, RK4, 1 ms); the closed-loop rows fly the
autopilot with gains placed on the *reference plant's* linearisation at trim, so both flights
and both models see the same controller. Both fly all manoeuvres as rows of one batch
(sim.suite.fly_batch). Metrics: sim/suite_metrics.py (eq. 16 over the moving states, k = 1e-3
of the envelope width the headline and 1e-6 strict; range-normalised error; time out of the
envelope; counted until the reference's first exit).

Times are of the integration (actuator + RK4 of the dynamics); the autopilot's own time (the
odometry conversions and the law, the same for both) is reported apart. ``plant_s`` is the
manoeuvre's share of the batched plant run (each step's wall time divided among the rows still
flying: the cheapest way this machine flies the plant); ``rom_s`` the manoeuvre flown alone, as
a user flies it (open loop: simulate_rk4, one compiled call; closed loop: fly_closed_loop's loop,
its fixed steps timed; ``rom_total_s`` with the autopilot), after a warm-up, the median of
``--rom-rounds`` rounds over the suite (3: the first before the plant's batch, the others after it;
every round's trajectories bit-identical; a slow spell of the shared host lands in one round, the
plant's one long batch averages over them). ``suite_speedup`` =
sum plant_s / sum rom_s. ``plant_step_single_ms`` (one RK4 step of the plant at one point, mean
of 100) is measured too, for scale.

Held-out test (``test_nrmse_max``): ``--n-test`` Latin-hypercube points over the whole envelope
(suite_metrics.envelope_samples, seed ``--seed``), NRMSE of every state rate (metrics.nrmse).
``trim_rate_max_rel``: max_i |f_rom(trim) - f_plant(trim)|_i / range_i of the plant's rate i over
the held-out points. ``train_s``, ``train_samples`` from the model file's training report;
``model_bytes`` the file's size.

``--ref-cache F.npz`` keeps the plant's runs (keyed by trim, gains, suite and dt; rerun when any
differs). ``--save-traj T.npz`` writes this ROM's trajectories; ``--figures DIR`` writes one png
per manoeuvre (plant, this ROM and, with ``--beside T.npz --beside-label NAME``, another ROM).
"""
from __future__ import annotations

import argparse
import ast
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hsv_rom_sim import metrics  # noqa: E402
from hsv_rom_sim.control.autopilot import design_gains, linearize  # noqa: E402
from hsv_rom_sim.rom.model_file import read_header  # noqa: E402
from hsv_rom_sim.sim.dynamics import load_dynamics  # noqa: E402
from hsv_rom_sim.sim.suite import DT_S, Manoeuvre, fly_batch, quick_suite, single_run_wall_s, suite  # noqa: E402
from hsv_rom_sim.sim.suite_metrics import FlightEnvelope, envelope_samples, model_envelope, score  # noqa: E402

ENVELOPE_MODEL = ROOT / "hsv_rom_sim" / "models" / "ic3x_envelope.npz"
TARGETS = {"eq16_max": 0.05, "eq16_mean": 0.005, "range_norm_max": 0.01, "trim_rate_max_rel": 1e-9,
           "test_nrmse_max": 1e-3, "suite_speedup": 100.0, "model_bytes": 5e6, "train_s": 1800.0}


def _rel(p: Path) -> str:
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _parse(v: Any) -> Any:
    if isinstance(v, str):
        try:
            return ast.literal_eval(v)
        except (ValueError, SyntaxError):
            return v
    return v


def training_report(path: Path) -> dict[str, Any]:
    """train_s, train_samples from the model file's stored report (None where it has none)."""
    h = read_header(path)
    met, info = _parse(h.get("metrics")) or {}, _parse(h.get("info")) or {}
    met = met if isinstance(met, dict) else {}
    info = info if isinstance(info, dict) else {}
    timings = _parse(met.get("timings", info.get("timings")))
    train_s = _parse(met.get("train_s", info.get("train_s")))
    how = "stored train_s"
    if train_s is None and isinstance(timings, dict) and "train_s" in timings:
        train_s, how = _parse(timings["train_s"]), "stored timings.train_s"
        timings = None
    if train_s is None and isinstance(timings, dict):
        train_s, how = sum(float(_parse(v)) for v in timings.values()), "sum of stored timings " + \
            "+".join(timings)
    n_train = _parse(met.get("n_train", info.get("n_train")))
    return {"train_s": None if train_s is None else float(train_s),
            "train_samples": None if n_train is None else int(n_train), "train_s_source": how}


def _key(x0: np.ndarray, u0: np.ndarray, gains: Any, mans: list, dt: float) -> str:
    h = hashlib.sha256()
    for a in (x0, u0, gains.allocation, np.array([gains.k_p, gains.k_phi, gains.k_q, gains.k_theta,
                                                  gains.k_itheta, gains.k_r, gains.k_psi, gains.k_ipsi])):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    h.update(repr([(m.name, m.t_end_s, m.steps, [repr(p) for p in m.parts]) for m in mans]).encode())
    h.update(repr((dt, "timing v2: integration only")).encode())
    return h.hexdigest()[:16]


def envelope_for(plant: Any, model_file: Path | None) -> FlightEnvelope:
    """The envelope an envelope-form model file stores (about ``plant``'s trim), else the
    issue's widths about the trim (sim/suite_metrics.py)."""
    if model_file is None:
        return FlightEnvelope.about_trim(plant)
    return model_envelope(model_file, plant, f"stored in {_rel(model_file)}")


def reference_runs(plant: Any, mans: list, gains: Any, cache: str | None) -> tuple[list, str]:
    key = _key(*plant.trim, gains, mans, DT_S)
    if cache and Path(cache).exists():
        d = np.load(cache, allow_pickle=False)
        if str(d["key"]) == key:
            _log(f"envelope: reference runs from {cache} (key {key})")
            return [{"x": d[f"{m.name}__x"], "fins": d[f"{m.name}__fins"],
                     "wall_share_s": float(d[f"{m.name}__share"]),
                     "autopilot_s": float(d[f"{m.name}__ap"])} for m in mans], "cache " + cache
        _log(f"envelope: {cache} is for another trim/gains/suite; flying the plant again")
    _log(f"envelope: flying the reference plant, {len(mans)} rows, {max(m.t_end_s for m in mans):g} s")
    t0 = time.perf_counter()
    runs = fly_batch(plant, mans, gains, progress=lambda k, K: k % 5000 == 0 and _log(f"  plant step {k}/{K}"))
    _log(f"envelope: plant batch {time.perf_counter() - t0:.1f} s")
    out = [{"x": r.x, "fins": r.fins, "wall_share_s": r.wall_share_s,
            "autopilot_s": r.info["autopilot_s"]} for r in runs]
    if cache:
        arrs: dict[str, Any] = {"key": np.array(key)}
        for m, r in zip(mans, out):
            arrs[f"{m.name}__x"], arrs[f"{m.name}__fins"] = r["x"], r["fins"]
            arrs[f"{m.name}__share"] = np.array(r["wall_share_s"])
            arrs[f"{m.name}__ap"] = np.array(r["autopilot_s"])
        np.savez_compressed(cache, **arrs)
    return out, "flown in this run"


def plant_step_ms(plant: Any, n: int = 100) -> float:
    """Median-free plain mean of n single-point RK4 steps of the plant at trim [ms]."""
    from hsv_rom_sim.sim.integrators import rk4_step
    x, u = (np.asarray(a, float) for a in plant.trim)
    rk4_step(plant.rate, x, u, DT_S)
    t0 = time.perf_counter()
    for _ in range(n):
        x = rk4_step(plant.rate, x, u, DT_S)
    return (time.perf_counter() - t0) / n * 1e3


def held_out(rom: Any, plant: Any, env: FlightEnvelope, n: int, seed: int) -> dict[str, Any]:
    X, U = envelope_samples(env, n, seed)
    Yp = plant.rates(X, U)
    Ym = rom.rates(X, U)
    ok = np.all(np.isfinite(Ym), axis=1)
    nr = metrics.nrmse(Yp[ok], Ym[ok]) if ok.any() else np.full(Yp.shape[1], math.inf)
    scale = metrics.normalizers(Yp)
    x0, u0 = (np.asarray(a, float) for a in rom.trim)
    trim_err = np.abs(rom.rate(x0, u0) - plant.rate(x0, u0)) / scale
    names = list(rom.state_names)
    return {"test_nrmse_max": float(np.max(nr)), "test_worst_rate": names[int(np.argmax(nr))],
            "test_nrmse": {s: float(v) for s, v in zip(names, nr)}, "test_n": int(n),
            "test_nonfinite": int((~ok).sum()), "test_seed": int(seed),
            "trim_rate_max_rel": float(np.max(trim_err)), "trim_worst_rate": names[int(np.argmax(trim_err))],
            "trim_rate_rel": {s: float(v) for s, v in zip(names, trim_err)}}


def _ratio(records: list[dict[str, Any]], closed: bool) -> float | None:
    rs = [r for r in records if r["closed_loop"] == closed]
    return sum(r["plant_s"] for r in rs) / sum(r["rom_s"] for r in rs) if rs else None


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite(x) for x in v]
    return v


def table(records: list[dict[str, Any]]) -> str:
    def pc(v: Any, d: int = 3) -> str:
        return "diverged" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{100 * v:.{d}f}%"
    rows = ["| manoeuvre | eq16 mean | eq16 max (state) | strict max (1e-6) | range-norm max (state) | "
            "out of envelope | rom_s | plant_s |", "|---|---|---|---|---|---|---|---|"]
    for r in records:
        ex = (f"{r['left_envelope_s']:.2f} s from {r['first_exit_s']:.2f} s ({','.join(r['exit_variables'])})"
              if r["first_exit_s"] is not None else "-")
        rows.append(f"| {r['name']} | {pc(r['eq16_mean'])} | {pc(r['eq16_max'], 2)} ({r['eq16_max_state']}) | "
                    f"{pc(r['eq16_max_strict'], 2)} | {pc(r['range_norm_max'])} ({r['range_norm_state']}) | "
                    f"{ex} | {r['rom_s']:.3f} | {r['plant_s']:.1f} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--model", help=f"model file (default: {_rel(ENVELOPE_MODEL)})")
    ap.add_argument("--quick", action="store_true", help="5 short manoeuvres, 300 test points (smoke)")
    ap.add_argument("--n-test", type=int, default=None, help="held-out points (default 3000, quick 300)")
    ap.add_argument("--seed", type=int, default=18180, help="held-out LHS seed")
    ap.add_argument("--ref-cache", help="npz that keeps the plant's runs between invocations")
    ap.add_argument("--envelope-from", help="model file whose stored envelope scores the suite (default: "
                    "the envelope model when it exists, else the issue's widths about the trim)")
    ap.add_argument("--save-traj", help="write this ROM's trajectories (npz)")
    ap.add_argument("--rom-batch", action="store_true", help="also fly the ROM rows as one batch (numpy "
                    "path) and record how far it is from the single runs (on with --quick)")
    ap.add_argument("--rom-rounds", type=int, default=3, help="rounds of the ROM's single runs over the "
                    "suite; rom_s is each manoeuvre's median (default 3; the plant is flown once, batched)")
    ap.add_argument("--figures", help="folder for one png per manoeuvre")
    ap.add_argument("--figure-prefix", default="", help="file-name prefix of the pngs")
    ap.add_argument("--beside", help="another ROM's --save-traj file, drawn in the figures")
    ap.add_argument("--beside-label", default="other ROM")
    a = ap.parse_args(argv)
    if not 1 <= a.rom_rounds <= 100:
        ap.error(f"--rom-rounds: must be an integer in [1, 100], got {a.rom_rounds}")
    path = Path(a.model) if a.model else ENVELOPE_MODEL
    if not path.exists():
        print(f"envelope: the model {path} does not exist (the envelope model is "
              f"{_rel(ENVELOPE_MODEL)}; give --model PATH)", file=sys.stderr)
        return 2
    mans = quick_suite() if a.quick else suite()
    a.rom_batch = a.rom_batch or a.quick
    n_test = a.n_test or (300 if a.quick else 3000)
    rom = load_dynamics({"kind": "rom", "model_path": str(path)})
    plant = load_dynamics({"kind": "reference", "model_path": str(path)})
    x0, u0 = (np.asarray(v, float) for v in plant.trim)
    gains = design_gains(*linearize(plant.rates, x0, u0), x0, u0, plant.state_names)
    env = envelope_for(plant, Path(a.envelope_from) if a.envelope_from else
                       (ENVELOPE_MODEL if ENVELOPE_MODEL.exists() else None))
    _log(f"envelope: model {path}, {len(mans)} manoeuvres")
    for m in mans:                                # warm-up: compile and cache every path once
        single_run_wall_s(rom, Manoeuvre("warm", 0.01, "", parts=m.parts, steps=m.steps), gains)
    walls: list[list[float]] = [[] for _ in mans]
    totals: list[list[float]] = [[] for _ in mans]
    rom_x: list[np.ndarray] = []

    def rom_round() -> bool:                      # the ROM as a user flies it: one run each
        same = True
        for i, m in enumerate(mans):
            w, xs, wt = single_run_wall_s(rom, m, gains)
            full = np.full((m.n_steps(DT_S) + 1, xs.shape[1]), np.nan)
            full[: xs.shape[0]] = xs              # a run that diverged ends early: NaN after
            walls[i].append(w)
            totals[i].append(wt)
            if len(rom_x) <= i:
                rom_x.append(full)
            else:                                 # every round the same bits (one process)
                same = same and bool(np.array_equal(full, rom_x[i], equal_nan=True))
        return same
    # the first round before the plant's batch, the others after it: a slow spell of the shared
    # host in either phase moves one round, not the median
    same = rom_round()
    dev_batch: list[float | None] = [None] * len(mans)
    rom_batch_s = None
    if a.rom_batch:                               # cross-check: the same rows as one batch
        t0 = time.perf_counter()
        for i, r in enumerate(fly_batch(rom, mans, gains)):
            with np.errstate(invalid="ignore"):
                dev_batch[i] = float(np.nanmax(np.abs(rom_x[i] - r.x)))
        rom_batch_s = time.perf_counter() - t0
    refs, ref_source = reference_runs(plant, mans, gains, a.ref_cache)
    for _ in range(a.rom_rounds - 1):
        same = rom_round() and same
    rom_s = [float(np.median(v)) for v in walls]
    rom_total = [float(np.median(v)) for v in totals]
    if not same:
        print("envelope: the ROM's rounds differ (they must be bit-identical)", file=sys.stderr)
        return 1
    records = []
    for m, xm, ref, w, wt, dv, rw in zip(mans, rom_x, refs, rom_s, rom_total, dev_batch, walls):
        s = score(ref["x"], ref["fins"], xm, env, DT_S)
        records.append({"name": m.name, "text": m.text, "t_end_s": m.t_end_s, "closed_loop": m.closed,
                        **s, "rom_s": w, "plant_s": ref["wall_share_s"], "rom_total_s": wt,
                        "rom_s_rounds": rw, "plant_autopilot_s": ref["autopilot_s"],
                        "rom_single_vs_batch_max_abs": dv})
    inside = [r for r in records if r["first_exit_s"] is None]
    ho = held_out(rom, plant, env, n_test, a.seed)
    rep = training_report(path)
    step_ms = plant_step_ms(plant)

    def worst(k: str, rs: list[dict[str, Any]]) -> float:
        return max((r[k] for r in rs), default=0.0)
    out: dict[str, Any] = {
        "suite": records,
        "suite_eq16_max_worst": worst("eq16_max", inside),
        "suite_eq16_mean_worst": worst("eq16_mean", inside),
        "suite_range_norm_max_worst": worst("range_norm_max", inside),
        "trim_rate_max_rel": ho["trim_rate_max_rel"],
        "test_nrmse_max": ho["test_nrmse_max"],
        "suite_speedup": sum(r["plant_s"] for r in records) / sum(r["rom_s"] for r in records),
        "train_s": rep["train_s"], "train_samples": rep["train_samples"],
        "model_bytes": os.path.getsize(path),
    }
    fails = {k: [r["name"] for r in inside if not r[k] <= TARGETS[k]] for k in ("eq16_max", "eq16_mean",
                                                                                 "range_norm_max")}
    out["info"] = {
        "model": str(path), "quick": a.quick, "envelope": env.source,
        "state_widths": dict(zip(rom.state_names, env.widths().tolist())),
        "reference_plant": getattr(getattr(plant, "plant", None), "config", lambda: {})(),
        "n_manoeuvres": len(records), "n_inside": len(inside),
        "worst_over": "manoeuvres whose reference stays inside the envelope (the others: counted "
                      "until the first exit, in 'suite')",
        "suite_eq16_max_worst_all": worst("eq16_max", records),
        "suite_eq16_max_worst_strict": worst("eq16_max_strict", inside),
        "suite_eq16_mean_worst_strict": worst("eq16_mean_strict", inside),
        "failing_inside": fails, "targets": TARGETS,
        "plant_s_method": "share of the batched plant run (each step's wall time / rows in the step); " + ref_source,
        "rom_s_method": f"each manoeuvre flown alone after a warm-up (simulate_rk4 / fly_closed_loop's loop, "
                        f"its steps timed), in {a.rom_rounds} rounds over the suite (the first before the "
                        "plant's batch, the others after it): the median per manoeuvre (rom_s_rounds: every "
                        "round; the rounds' trajectories bit-identical, the first scored)",
                        "rom_rounds": a.rom_rounds,
        "rom_batch_s": rom_batch_s, "plant_step_single_ms": step_ms,
        "speedup_open_loop": _ratio(records, False), "speedup_closed_loop": _ratio(records, True),
        "speedup_with_autopilot": sum(r["plant_s"] + r["plant_autopilot_s"] for r in records)
        / sum(r["rom_total_s"] for r in records),
        "plant_single_point_estimate_s": step_ms * 1e-3 * sum(round(r["t_end_s"] / DT_S) for r in records),
        "autopilot_gains": {k: v for k, v in vars(gains).items() if isinstance(v, float)},
        "gains_from": "reference plant linearised at trim", "train_s_source": rep["train_s_source"],
        **{k: v for k, v in ho.items() if k not in ("test_nrmse_max", "trim_rate_max_rel")}}
    print(table(records))
    met = {"suite_eq16_max_worst": out["suite_eq16_max_worst"] <= TARGETS["eq16_max"],
           "suite_eq16_mean_worst": out["suite_eq16_mean_worst"] <= TARGETS["eq16_mean"],
           "suite_range_norm_max_worst": out["suite_range_norm_max_worst"] <= TARGETS["range_norm_max"],
           "trim_rate_max_rel": out["trim_rate_max_rel"] <= TARGETS["trim_rate_max_rel"],
           "test_nrmse_max": out["test_nrmse_max"] <= TARGETS["test_nrmse_max"],
           "suite_speedup": out["suite_speedup"] >= TARGETS["suite_speedup"],
           "model_bytes": out["model_bytes"] <= TARGETS["model_bytes"],
           "train_s": out["train_s"] is not None and out["train_s"] <= TARGETS["train_s"]}
    out["info"]["met"] = met
    print()
    for k, ok in met.items():
        print(f"{k:28s} {out[k]!s:>24s}  {'met' if ok else 'NOT MET'}")
    print(f"(worst over the {len(inside)} of {len(records)} manoeuvres that stay inside; plant "
          f"{sum(r['plant_s'] for r in records):.1f} s batched, ROM {sum(rom_s):.2f} s single runs)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(_finite(out), fh, indent=1)
    if a.save_traj:
        np.savez_compressed(a.save_traj, **{m.name: xm for m, xm in zip(mans, rom_x)},
                            _model=np.array(str(path)))
    if a.figures:
        from _envelope_figs import suite_figures
        beside = dict(np.load(a.beside)) if a.beside else None
        suite_figures(Path(a.figures), a.figure_prefix, mans, rom_x, refs, records, rom.state_names,
                      path.name, beside, a.beside_label)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
