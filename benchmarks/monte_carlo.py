"""Issue #10 figures: 1,000 dispersed runs of the paper's 3-s manoeuvre at 1 kHz RK4 on the shipped ROM.

    python benchmarks/monte_carlo.py [--json out.json] [--runs 1000] [--reference-runs 10]

Measured in one run: ``campaign_s`` (the whole batched campaign), ``runs_per_s``, and the cost
of the same campaign on the reference plant estimated from ``--reference-runs`` of its runs
(the same dispersed runs, same integrator and rate): flown one at a time (``vs_reference``, as a
full-order simulation is normally run) and as one batch (``vs_reference_batched``, the plant is
vectorised too), each scaled to the campaign's run count and divided by ``campaign_s``. The
reference runs are also compared with their ROM runs by eq. 16.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hsv_rom_sim.campaign import load_campaign_config, run_campaign
from hsv_rom_sim.campaign.run import _initial_conditions, draw_dispersions, fly_batch
from hsv_rom_sim.sim.dynamics import load_dynamics
from hsv_rom_sim.sim.maneuvers import schedule_from_config
from hsv_rom_sim.util.threads import single_blas_thread
from _figures import print_figures, write_json

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--config", default=str(ROOT / "config" / "campaign_paper.yaml"))
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--reference-runs", type=int, default=10)
    args = ap.parse_args()
    rom = load_dynamics({"kind": "rom"})
    ref = load_dynamics({"kind": "reference"})
    units = dict(zip(rom.state_names + rom.input_names, rom.state_units + rom.input_units))
    cfg = load_campaign_config(args.config, units)
    cfg.runs = args.runs
    cfg.step_rate_hz = 1000.0
    cfg.reference_runs = args.reference_runs
    t = time.perf_counter()
    res = run_campaign(cfg, rom, reference_dyn=ref)        # ROM campaign + batched reference subset
    total_s = time.perf_counter() - t
    campaign_s = res.flights.wall_s
    ref_batched_s = res.reference["wall_s"]
    rows = np.asarray(res.reference["runs"])
    # the same reference runs flown one at a time
    samples = draw_dispersions(cfg, tuple(rom.input_names))
    _, u0, X0, bias, delay, scale = _initial_conditions(cfg, rom, samples)
    sched = schedule_from_config(cfg.maneuver, u0)
    dt = 1.0 / cfg.step_rate_hz
    K = int(round(sched.duration_s / dt))
    single_s = []
    for i in rows:
        def command(k, tk, i=i):
            return (sched.base + bias[i] + (sched.shape(np.array([tk - delay[i]])) * scale[i])[:, None]
                    * sched.amplitude)
        t = time.perf_counter()
        with single_blas_thread():
            fly_batch(ref.rates, X0[i:i + 1], (sched.base + bias[i])[None], command, K, dt, cfg.decimation)
        single_s.append(time.perf_counter() - t)
    scale_runs = cfg.runs / len(rows)
    ref_seq_est = float(np.sum(single_s) * scale_runs)
    ref_batch_est = float(ref_batched_s * scale_runs)
    valid = res.valid
    out = {
        "runs": cfg.runs,
        "steps_per_run": K,
        "step_rate_hz": cfg.step_rate_hz,
        "campaign_s": campaign_s,
        "campaign_total_s": total_s,
        "runs_per_s": cfg.runs / campaign_s,
        "valid_runs": int(valid.sum()),
        "left_box_runs": int(res.flights.left_box.sum()),
        "reference_runs": int(len(rows)),
        "reference_run_s_median": float(np.median(single_s)),
        "reference_campaign_s_estimated": ref_seq_est,
        "vs_reference": ref_seq_est / campaign_s,
        "reference_batched_campaign_s_estimated": ref_batch_est,
        "vs_reference_batched": ref_batch_est / campaign_s,
        "reference_max_norm_error": res.reference["max_norm_error"],
        "reference_mean_norm_error": res.reference["mean_norm_error"],
    }
    print_figures(out, 40)
    print("targets: campaign_s <= 60 ->", "met" if campaign_s <= 60 else "NOT met",
          "| vs_reference >= 300 ->", "met" if out["vs_reference"] >= 300 else "NOT met")
    write_json(out, args.json)


if __name__ == "__main__":
    main()
