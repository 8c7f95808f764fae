"""Issue #9 figures: paper-scale training of the IC3X 1-step order-4 ROM on one machine.

    python benchmarks/scale.py [--json out.json] [--samples 270000] [--executor local|dask]

Measured in one run: sampling the IC3X rates at the paper's 270,000 LHS points with 1 and with 2
worker processes (``worker_scaling`` = 1-worker time / 2-worker time; both stream into an on-disk
sample store), then the streaming least-squares fit (chunked Gram d d^T of 4,845 terms, SVD,
Cholesky) and the process's peak resident memory. BLAS threads are pinned to 1 per process so
the worker comparison is fair; both pools are started before their timed run, so the ratio
compares sampling speed, not process start-up. The fit runs in the main process with its BLAS.
"""
from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time

import numpy as np

from hsv_rom_sim.metrics import nrmse
from hsv_rom_sim.plants import load_plant
from hsv_rom_sim.rom.basis import PolynomialBasis
from hsv_rom_sim.rom.svd_rom import Gram, solve_svd_rom
from hsv_rom_sim.sampling import LocalExecutor, sample
from hsv_rom_sim.util.progress import ProgressBar
from _figures import print_figures, write_json

DROPPED = ("x", "y")          # enter no rate of the flat-Earth plant (docs/plant-model.md)


def _rss_mb() -> tuple[float, float]:
    self_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return self_mb, child_mb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json")
    ap.add_argument("--samples", type=int, default=270_000)
    ap.add_argument("--test-samples", type=int, default=20_000)
    ap.add_argument("--order", type=int, default=4)
    ap.add_argument("--chunk", type=int, default=10_000, help="points per sampling chunk")
    ap.add_argument("--executor", default="local", choices=["local", "dask"])
    ap.add_argument("--repeats", type=int, default=3, help="alternating 1- and 2-worker sampling runs")
    args = ap.parse_args()
    plant = load_plant("ic3x")
    box = plant.default_box()
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"                 # read by the worker processes at their start
    if args.executor == "dask":
        from distributed import Client, LocalCluster
        from hsv_rom_sim.sampling.dask_executor import DaskExecutor
        clients = [Client(LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)) for w in (1, 2)]
        ex1, ex2 = (DaskExecutor(client=c) for c in clients)
    else:
        ex1, ex2 = LocalExecutor(1), LocalExecutor(2)
        ex1.warm(plant)
        ex2.warm(plant)
    out: dict = {"samples": args.samples, "order": args.order, "executor": args.executor}
    t1s, t2s = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):          # alternate 1 and 2 workers; medians and ratios
            t = time.perf_counter()
            with ProgressBar(f"sampling, 1 worker ({rep + 1}/{args.repeats})", args.samples) as bar:
                s1 = sample(plant, box, args.samples, 1, store_dir=os.path.join(tmp, f"w1_{rep}"),
                            chunk_size=args.chunk, executor=ex1, progress=bar)
            t1s.append(time.perf_counter() - t)
            t = time.perf_counter()
            with ProgressBar(f"sampling, 2 workers ({rep + 1}/{args.repeats})", args.samples) as bar:
                s2 = sample(plant, box, args.samples, 1, store_dir=os.path.join(tmp, f"w2_{rep}"),
                            chunk_size=args.chunk, executor=ex2, progress=bar)
            t2s.append(time.perf_counter() - t)
    t1, t2 = float(np.median(t1s)), float(np.median(t2s))
    assert np.array_equal(s1.Xdot, s2.Xdot), "1- and 2-worker samples must be identical"
    out.update(sample_s=t2, sample_s_1_worker=t1,
               worker_scaling=float(np.median(np.array(t1s) / np.array(t2s))),
               worker_scaling_runs=[a / b for a, b in zip(t1s, t2s)], failed_points=len(s2.failed))
    keep = [i for i, n in enumerate(box.names) if n not in DROPPED]
    sub = box.subset([box.names[i] for i in keep])
    basis = PolynomialBasis(len(keep), args.order, "legendre")
    scale = np.maximum(np.abs(s2.Xdot).max(axis=0), 1e-300)
    t = time.perf_counter()
    gram = Gram(basis, plant.n_states, "cholesky", chunk_size=4096)
    Z = sub.to_unit(s2.Z[:, keep])
    with ProgressBar("fit (Gram)", Z.shape[0]) as bar:
        step = 50_000
        for a in range(0, Z.shape[0], step):
            gram.add(Z[a:a + step], s2.Xdot[a:a + step] / scale)
            bar.update(min(a + step, Z.shape[0]))
    sol = solve_svd_rom((s2.Xdot / scale).T, gram, [args.order], output_scale=np.ones(plant.n_states))
    C = scale[:, None] * sol.coefficients(basis.n_terms)
    fit_s = time.perf_counter() - t
    test = sample(plant, box, args.test_samples, 99, executor=ex2, chunk_size=args.chunk)
    for ex in (ex1, ex2):
        if hasattr(ex, "close"):
            ex.close()
    pred = (C @ basis.features_T(sub.to_unit(test.Z[:, keep]))).T
    err = nrmse(test.Xdot, pred)
    self_mb, child_mb = _rss_mb()
    out.update(fit_s=fit_s, terms=basis.n_terms, gram_mb=gram.G.nbytes / 2 ** 20,
               peak_rss_mb=max(self_mb, child_mb), peak_rss_mb_main=self_mb, peak_rss_mb_workers=child_mb,
               test_nrmse_max=float(err.max()), test_nrmse_by_state=dict(zip(plant.state_names, err.tolist())))
    print_figures(out, 26)
    print("targets: peak_rss_mb <= 8000 ->", "met" if out["peak_rss_mb"] <= 8000 else "NOT met",
          "| worker_scaling >= 1.7 ->", "met" if out["worker_scaling"] >= 1.7 else "NOT met")
    write_json(out, args.json)


if __name__ == "__main__":
    main()
