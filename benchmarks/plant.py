"""IC3X-like plant benchmark (issues #3, #17): evaluation cost, Jacobian throughput, flight
characteristics, mesh convergence.

    python benchmarks/plant.py --json out.json [--repeats 7] [--jac-points 200] [--no-convergence]
                               [--baseline /path/to/other/checkout]

plant_eval_us: one state (N = 1) through ``plant.f``, median of repeats of 200 calls.
plant_batch_points_per_s: a batch of 1,000 box points in one call. jacobian_points_per_s:
complex-step A and B (20 complex evaluations per point) for --jac-points box points in one
batched call. panels: the default mesh. The convergence table evaluates every mesh level at
the finest mesh's trim state (hsv_rom_sim/plants/ic3x/convergence.py). The trim and the
manoeuvre envelope (RK4 at 1 ms) are reported for the ROM engineer; ``characteristics`` are the
figures of the before/after table of docs/plant-model.md (characteristics.py: derivatives, static
margin, L/D, modes, the manoeuvre's modal response against Table 3). Timings are medians of
``--repeats`` on a noisy shared machine. ``--baseline`` loads the IC3X plant of another checkout
(its ``hsv_rom_sim`` imported under another name) and times its one-state evaluation alternately
with this one's, round by round in this process: ``baseline_plant_eval_us`` and
``plant_eval_us_interleaved`` are then comparable (separate runs on a loaded machine are not).
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hsv_rom_sim.plants.ic3x import IC3XPlant  # noqa: E402
from hsv_rom_sim.plants.ic3x.characteristics import characteristics  # noqa: E402
from hsv_rom_sim.plants.ic3x.convergence import mesh_convergence  # noqa: E402
from hsv_rom_sim.sampling.complex_step import complex_step_jacobians  # noqa: E402
from hsv_rom_sim.sim.dynamics import PlantDynamics  # noqa: E402
from hsv_rom_sim.sim.integrators import simulate_rk4  # noqa: E402
from hsv_rom_sim.sim.maneuvers import paper_pitch_tophat  # noqa: E402


def median_s(fn, calls: int, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        ts.append((time.perf_counter() - t) / calls)
    return float(np.median(ts))


def load_baseline(root: str):
    """The ``hsv_rom_sim.plants.ic3x`` module of another checkout, as package ``hsv_baseline``."""
    spec = importlib.util.spec_from_file_location(
        "hsv_baseline", f"{root}/hsv_rom_sim/__init__.py", submodule_search_locations=[f"{root}/hsv_rom_sim"])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["hsv_baseline"] = mod
    spec.loader.exec_module(mod)
    return importlib.import_module("hsv_baseline.plants.ic3x")


def interleaved_us(fns, calls: int, rounds: int) -> list[float]:
    """Median per-call time [us] of each function, timed alternately ``rounds`` times."""
    ts = [[] for _ in fns]
    for _ in range(rounds):
        for k, fn in enumerate(fns):
            t = time.perf_counter()
            for _ in range(calls):
                fn()
            ts[k].append((time.perf_counter() - t) / calls)
    return [float(np.median(t) * 1e6) for t in ts]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--jac-points", type=int, default=200)
    ap.add_argument("--no-convergence", action="store_true")
    ap.add_argument("--baseline", help="another checkout whose IC3X plant is timed alternately with this one")
    args = ap.parse_args()

    plant = IC3XPlant()
    tr = plant.trim()
    box = plant.default_box()
    Z = box.from_unit01(np.random.default_rng(0).random((1000, box.dim)))
    X, U = Z[:, :16], Z[:, 16:]
    x0, u0 = tr.x0[None], tr.u0[None]

    eval_s = median_s(lambda: plant.f(x0, u0), 200, args.repeats)
    batch_s = median_s(lambda: plant.f(X, U), 1, args.repeats)
    nj = args.jac_points
    jac_s = median_s(lambda: complex_step_jacobians(plant, X[:nj], U[:nj]), 1, max(3, args.repeats // 2))

    t = time.perf_counter()
    man = simulate_rk4(PlantDynamics(plant, trim=(tr.x0, tr.u0)), tr.x0, paper_pitch_tophat(tr.u0, start_s=0.0),
                       dt=1e-3, t_final=3.0, fins0=tr.u0)
    man_s = time.perf_counter() - t
    Xm = man.x
    env = {n: {"min": float(Xm[:, i].min()), "max": float(Xm[:, i].max()), "trim": float(tr.x0[i])}
           for i, n in enumerate(plant.state_names)}
    inside = bool(np.all(box.contains(np.concatenate([man.x, man.fins], axis=1))))
    chars = characteristics(plant, tr)
    chars.update({"maneuver_eta2_span_of_width": float(np.ptp(Xm[:, 13]) / 0.002),
                  "maneuver_eta2dot_span_of_width": float(np.ptp(Xm[:, 15]) / 0.2)})

    out = {
        "plant": plant.spec(),
        "panels": plant.n_panels,
        "panel_counts": plant.mesh.counts(),
        "plant_eval_us": eval_s * 1e6,
        "plant_batch_points_per_s": 1000 / batch_s,
        "jacobian_points_per_s": nj / jac_s,
        "jacobian_points": nj,
        "maneuver_rk4_1ms_s": man_s,
        "trim": {**tr.to_dict(), "alpha_deg": tr.alpha_deg, "fin_deg": tr.fin_deg},
        "maneuver_envelope": env,
        "maneuver_inside_box": inside,
        "characteristics": chars,
        **({} if not args.baseline else _compare(args, plant, x0, u0)),
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "processor": platform.processor() or platform.machine()},
    }
    print(f"default mesh: {plant.n_panels} panels {plant.mesh.counts()}")
    print(f"plant_eval_us            {out['plant_eval_us']:10.1f}   (one state)")
    print(f"plant_batch_points_per_s {out['plant_batch_points_per_s']:10.0f}   (batch of 1,000)")
    print(f"jacobian_points_per_s    {out['jacobian_points_per_s']:10.1f}   (complex step, {nj} points)")
    print(f"manoeuvre RK4 1 ms       {man_s:10.2f} s   inside box: {inside}")
    if args.baseline:
        print(f"interleaved one state: this {out['plant_eval_us_interleaved']:.1f} us, baseline "
              f"{out['baseline_plant_eval_us']:.1f} us ({out['baseline_panels']} panels), ratio "
              f"{out['plant_eval_us_interleaved'] / out['baseline_plant_eval_us']:.3f}")
    print(f"trim: alpha {tr.alpha_deg:.4f} deg, fins {tr.fin_deg:.4f} deg, thrust {tr.thrust_n:.2f} N, "
          f"residual {tr.residual:.1e}")
    print(f"C_N_alpha {chars['C_N_alpha']:.3f}/rad  C_m_alpha {chars['C_m_alpha']:.3f}/rad  static margin "
          f"{chars['static_margin_cal']:.3f} cal  L/D {chars['L_over_D']:.3f}  short period "
          f"{chars.get('short_period_wn_rad_s', float('nan')):.3f} rad/s (flex shift "
          f"{100 * chars.get('short_period_flex_shift', float('nan')):+.2f} %)")
    deg = {"p", "q", "r", "phi", "theta", "psi"}
    for n in ("u", "w", "q", "theta", "z", "eta2", "eta2dot"):
        e = env[n]
        k = 180 / np.pi if n in deg else 1.0
        print(f"  {n:8s} trim {e['trim'] * k:11.5g}  min {e['min'] * k:11.5g}  max {e['max'] * k:11.5g}"
              f"{'  (deg, deg/s)' if n in deg else ''}")
    if not args.no_convergence:
        study = mesh_convergence(timing_repeats=max(20, 10 * args.repeats))
        out["convergence"] = study.to_dict()
        print("mesh convergence (trim loads vs the finest mesh):")
        print(study.table())
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")


def _compare(args, plant, x0, u0) -> dict:
    base = load_baseline(args.baseline).IC3XPlant()
    tb = base.trim()
    xb, ub = tb.x0[None], tb.u0[None]
    new_us, base_us = interleaved_us([lambda: plant.f(x0, u0), lambda: base.f(xb, ub)], 200,
                                     max(15, 3 * args.repeats))
    return {"baseline": args.baseline, "baseline_panels": base.n_panels,
            "plant_eval_us_interleaved": new_us, "baseline_plant_eval_us": base_us}


if __name__ == "__main__":
    main()
