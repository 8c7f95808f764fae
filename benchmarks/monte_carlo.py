"""Issue #10 and #19 figures: dispersed runs of the paper's 3-s manoeuvre at 1 kHz RK4 on the shipped ROM.

    python benchmarks/monte_carlo.py [--json out.json] [--only base,dask,100k] [--runs 1000]
        [--reference-runs 10] [--scaling-runs 2000] [--scaling-batch 250]
        [--big-runs 100000] [--executor dask|local] [--workers 2]

Parts, all measured in one run unless ``--only`` picks some:

- ``base`` (issue 10): ``campaign_s`` (the batched campaign in this process), ``runs_per_s``, and
  the cost of the same campaign on the reference plant estimated from ``--reference-runs`` of its
  runs (the same dispersed runs, same integrator and rate): flown one at a time (``vs_reference``,
  as a full-order simulation is normally run) and as one batch (``vs_reference_batched``), each
  scaled to the campaign's run count and divided by ``campaign_s``; the reference runs are also
  compared with their ROM runs by eq. 16.
- ``dask`` (issue 19): ``dask_worker_scaling`` = wall time of the same campaign (``--scaling-runs``
  runs in batches of ``--scaling-batch``) on a LocalCluster of 1 worker divided by that on 2
  workers, both measured here; cluster start-up is excluded, everything else (workers loading
  the model, flights, streaming the parts to disk) included. Target >= 1.7 on two free cores.
- ``turbulence`` (issue 19): ``turbulent_campaign_s``, the wall time of the ``--runs`` campaign of
  config/campaign_envelope.yaml (the envelope model, severe Dryden turbulence with per-run seeds,
  a 1-cos gust, a steady wind, per-fin biases, dispersed vehicles) in this process, and in turn
  ``still_campaign_s`` the same campaign in still air and ``nominal_vehicle_campaign_s`` in the
  turbulence without the vehicle dispersions (``vehicle_dispersion_cost``: turbulent over that).
  Target <= 60 s.
- ``closed_loop`` (issue 19): ``closed_loop_campaign_s`` for ``--runs`` runs of
  config/campaign_closed_loop.yaml (the autopilot flying attitude steps with a noisy, biased gyro
  in its rate feedback, turbulence, dispersed vehicles), and the drivers its sensitivity names.
- ``100k`` (issue 19): ``runs_per_s_100k`` for a ``--big-runs`` campaign (``--executor``,
  ``--workers``) streamed to a temporary directory, and ``peak_rss_mb``: the largest sum of the
  resident memory of this process and all its child processes (the workers), sampled every
  0.2 s. Target <= 4,000 MB. Takes minutes.

The load average (``os.getloadavg``) is recorded around each part: the machine may be shared.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from hsv_rom_sim.campaign import load_campaign_config, run_campaign
from hsv_rom_sim.campaign.flight import flight_plan, fly_batch
from hsv_rom_sim.sim.dynamics import load_dynamics
from hsv_rom_sim.util.threads import single_blas_thread
from _figures import print_figures, write_json

ROOT = Path(__file__).resolve().parents[1]
ROM_SPEC: dict[str, Any] = {"kind": "rom", "model_path": "paper", "plant_modules": []}   # campaign_paper.yaml's
#: the parts --only can name
PARTS = ("base", "dask", "turbulence", "closed_loop", "100k")


def _config(path: str, rom: Any, **fields: Any):
    units = dict(zip(rom.state_names + rom.input_names, rom.state_units + rom.input_units))
    cfg = load_campaign_config(path, units, overrides=fields)
    cfg.step_rate_hz = 1000.0
    return cfg


def _load() -> dict[str, float]:
    one, five, _ = os.getloadavg()
    return {"load_1min": one, "load_5min": five}


def base_figures(args: argparse.Namespace, rom: Any) -> dict[str, Any]:
    """Issue 10: the campaign in this process and its estimated cost on the reference plant."""
    ref = load_dynamics({"kind": "reference"})
    cfg = _config(args.config, rom, runs=args.runs, executor={"type": "local"})
    cfg.reference_runs = args.reference_runs
    before = _load()
    t = time.perf_counter()
    res = run_campaign(cfg, rom, reference_dyn=ref)        # ROM campaign + batched reference subset
    total_s = time.perf_counter() - t
    campaign_s = res.wall_s
    ref_batched_s = res.reference["wall_s"]
    rows = np.asarray(res.reference["runs"])
    # the same reference runs flown one at a time
    X0, F0, commands, K, dt = flight_plan(cfg, rom, {k: v[rows] for k, v in res.samples.items()}, rows.size)
    single_s = []
    for i in range(rows.size):
        t = time.perf_counter()
        with single_blas_thread():
            fly_batch(ref.rates, X0[i:i + 1], F0[i:i + 1], commands.rows(np.array([i])), K, dt, cfg.decimation)
        single_s.append(time.perf_counter() - t)
    scale_runs = cfg.runs / len(rows)
    ref_seq_est = float(np.sum(single_s) * scale_runs)
    ref_batch_est = float(ref_batched_s * scale_runs)
    return {
        "runs": cfg.runs,
        "batch_size": cfg.batch_size,
        "steps_per_run": K,
        "step_rate_hz": cfg.step_rate_hz,
        "campaign_s": campaign_s,
        "campaign_total_s": total_s,
        "runs_per_s": cfg.runs / campaign_s,
        "valid_runs": int(res.valid.sum()),
        "left_box_runs": int(res.runs.left_box.sum()),
        "reference_runs": int(len(rows)),
        "reference_run_s_median": float(np.median(single_s)),
        "reference_campaign_s_estimated": ref_seq_est,
        "vs_reference": ref_seq_est / campaign_s,
        "reference_batched_campaign_s_estimated": ref_batch_est,
        "vs_reference_batched": ref_batch_est / campaign_s,
        "reference_max_norm_error": res.reference["max_norm_error"],
        "reference_mean_norm_error": res.reference["mean_norm_error"],
        "base_load": {"before": before, "after": _load()},
    }


def turbulence_figures(args: argparse.Namespace) -> dict[str, Any]:
    """Issue 19: the envelope model's campaign through turbulence, and in still air."""
    env = load_dynamics({"kind": "rom", "model_path": "envelope", "plant_modules": []})
    cfg = _config(args.turbulence_config, env, runs=args.runs, executor={"type": "local"})
    still = _config(args.turbulence_config, env, runs=args.runs, executor={"type": "local"}, air={})
    from hsv_rom_sim.campaign.config import is_vehicle_dispersion
    nominal = _config(args.turbulence_config, env, runs=args.runs, executor={"type": "local"})
    nominal.dispersions = [d for d in nominal.dispersions if not is_vehicle_dispersion(d.name)]
    before = _load()
    res = run_campaign(cfg, env)
    res_still = run_campaign(still, env)
    res_nominal = run_campaign(nominal, env)
    return {"turbulent_runs": cfg.runs, "turbulent_campaign_s": res.wall_s, "still_campaign_s": res_still.wall_s,
            "nominal_vehicle_campaign_s": res_nominal.wall_s,
            "vehicle_dispersion_cost": res.wall_s / res_nominal.wall_s,
            "turbulent_runs_per_s": cfg.runs / res.wall_s, "turbulent_valid_runs": int(res.valid.sum()),
            "turbulent_air": cfg.air, "turbulence_load": {"before": before, "after": _load()}}


def closed_loop_figures(args: argparse.Namespace) -> dict[str, Any]:
    """Issue 19: the closed-loop campaign (autopilot, gyro errors, turbulence, dispersed vehicles)."""
    from hsv_rom_sim.campaign.report import summarize
    env = load_dynamics({"kind": "rom", "model_path": "envelope", "plant_modules": []})
    cfg = _config(args.closed_loop_config, env, runs=args.runs, executor={"type": "local"})
    before = _load()
    res = run_campaign(cfg, env)
    drivers = summarize(res)["sensitivity"]["drivers"]
    return {"closed_loop_runs": cfg.runs, "closed_loop_campaign_s": res.wall_s,
            "closed_loop_runs_per_s": cfg.runs / res.wall_s, "closed_loop_valid_runs": int(res.valid.sum()),
            "closed_loop_drivers": {k: drivers[k] for k in ("final phi", "final theta", "final psi", "peak p",
                                                           "peak q", "peak r") if k in drivers},
            "closed_loop_load": {"before": before, "after": _load()}}


def _dask_campaign(cfg: Any, rom: Any, workers: int, progress: Any = None) -> tuple[float, Any]:
    """(wall s, result) of ``cfg`` on a fresh LocalCluster of ``workers`` (start-up not timed)."""
    from distributed import Client, LocalCluster

    from hsv_rom_sim.sampling.dask_executor import DaskExecutor
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as cluster, Client(cluster) as client, \
            tempfile.TemporaryDirectory(prefix="mc_bench_") as out:
        client.wait_for_workers(workers)
        t = time.perf_counter()
        res = run_campaign(cfg, rom, executor=DaskExecutor(client=client), dynamics_spec=ROM_SPEC, out_dir=out,
                           progress=progress)
        return time.perf_counter() - t, res


def dask_figures(args: argparse.Namespace, rom: Any) -> dict[str, Any]:
    """Issue 19: the same campaign on 1 and on 2 Dask workers."""
    cfg = _config(args.config, rom, runs=args.scaling_runs, batch_size=args.scaling_batch)
    before = _load()
    t1, r1 = _dask_campaign(cfg, rom, 1)
    mid = _load()
    t2, r2 = _dask_campaign(cfg, rom, 2)
    same = all(np.array_equal(getattr(r1.runs, k), getattr(r2.runs, k), equal_nan=True)
               for k in ("final_x", "peak_abs_dev", "left_box", "first_exit_s"))
    return {"scaling_runs": cfg.runs, "scaling_batch_size": cfg.batch_size, "dask_1_worker_s": t1,
            "dask_2_workers_s": t2, "dask_worker_scaling": t1 / t2, "dask_1_and_2_workers_identical": same,
            "dask_load": {"before": before, "between": mid, "after": _load()}}


class _RssSampler:
    """Peak over time of the summed RSS [MB] of this process and all its descendants."""

    def __init__(self, period_s: float = 0.2) -> None:
        import psutil
        self._psutil = psutil
        self.period_s = period_s
        self.peak_mb = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _sample(self) -> float:
        me = self._psutil.Process()
        total = 0
        for p in [me, *me.children(recursive=True)]:
            try:
                total += p.memory_info().rss
            except (self._psutil.NoSuchProcess, self._psutil.AccessDenied):
                pass
        return total / 2**20

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak_mb = max(self.peak_mb, self._sample())
            self._stop.wait(self.period_s)

    def __enter__(self) -> _RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.peak_mb = max(self.peak_mb, self._sample())


def big_figures(args: argparse.Namespace, rom: Any) -> dict[str, Any]:
    """Issue 19: a --big-runs campaign's throughput and peak memory (main process + workers)."""
    cfg = _config(args.config, rom, runs=args.big_runs, executor={"type": args.executor, "workers": args.workers})
    before = _load()
    with _RssSampler() as rss:
        if args.executor == "dask":
            wall, res = _dask_campaign(cfg, rom, args.workers)
        else:
            with tempfile.TemporaryDirectory(prefix="mc_bench_") as out:
                t = time.perf_counter()
                res = run_campaign(cfg, rom, out_dir=out)
                wall = time.perf_counter() - t
    return {"big_runs": cfg.runs, "big_batch_size": cfg.batch_size, "big_executor": args.executor,
            "big_workers": args.workers if args.executor == "dask" else 1, "big_campaign_s": wall,
            "runs_per_s_100k": cfg.runs / wall, "peak_rss_mb": rss.peak_mb, "big_valid_runs": int(res.valid.sum()),
            "big_load": {"before": before, "after": _load()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--config", default=str(ROOT / "config" / "campaign_paper.yaml"))
    ap.add_argument("--only", default=",".join(PARTS), help=f"comma-separated parts of {list(PARTS)}")
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--turbulence-config", default=str(ROOT / "config" / "campaign_envelope.yaml"))
    ap.add_argument("--closed-loop-config", default=str(ROOT / "config" / "campaign_closed_loop.yaml"))
    ap.add_argument("--reference-runs", type=int, default=10)
    ap.add_argument("--scaling-runs", type=int, default=2000)
    ap.add_argument("--scaling-batch", type=int, default=250)
    ap.add_argument("--big-runs", type=int, default=100_000)
    ap.add_argument("--executor", choices=("dask", "local"), default="dask", help="for the 100k part")
    ap.add_argument("--workers", type=int, default=2, help="dask workers for the 100k part")
    args = ap.parse_args()
    parts = [p.strip() for p in args.only.split(",") if p.strip()]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        ap.error(f"--only: unknown parts {unknown} (known: {list(PARTS)})")
    rom = load_dynamics(ROM_SPEC)
    out: dict[str, Any] = {"cpu_count": os.cpu_count()}
    if "base" in parts:
        out.update(base_figures(args, rom))
    if "dask" in parts:
        out.update(dask_figures(args, rom))
    if "turbulence" in parts:
        out.update(turbulence_figures(args))
    if "closed_loop" in parts:
        out.update(closed_loop_figures(args))
    if "100k" in parts:
        out.update(big_figures(args, rom))
    print_figures(out, 40)
    targets = [("campaign_s", "<=", 60), ("vs_reference", ">=", 300), ("dask_worker_scaling", ">=", 1.7),
               ("turbulent_campaign_s", "<=", 60),
               ("peak_rss_mb", "<=", 4000)]
    print("targets:", " | ".join(f"{k} {op} {v} -> " + ("met" if (out[k] <= v if op == "<=" else out[k] >= v)
                                                        else "NOT met") for k, op, v in targets if k in out))
    write_json(out, args.json)


if __name__ == "__main__":
    main()
