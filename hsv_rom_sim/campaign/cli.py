"""``monte_carlo``: fly a dispersed campaign in batches and write NPZ, JSON, plots and a report.

    monte_carlo config/campaign_paper.yaml [--runs N] [--seed S] [--out DIR] [--model PATH]
                [--reference-runs K] [--no-plots] [--plant-module MODULE]
                [--batch-size B] [--keep-traces K] [--executor local|dask] [--workers N] [--address tcp://...]

Batches stream into DIR/runs/ as they finish; DIR/runs.npz, summary.json and report.md are
written at the end. Exit status 0 when the campaign ran; 2 on a bad configuration (the message
names the field); 1 when a batch failed and 130 on Ctrl-C (the finished batches stay in DIR/runs/).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..util.progress import ProgressBar
from .config import EXECUTOR_TYPES, load_campaign_config
from .report import write_outputs
from .run import CampaignError, CampaignInterrupted, run_campaign


def _spec(model: str, kind: str, plant_modules: list[str]) -> dict[str, Any]:
    path = None if model in ("default", "", None) else model
    return {"kind": kind, "model_path": path, "plant_modules": plant_modules}


def main(argv: list[str] | None = None) -> int:
    from ..sim.dynamics import load_dynamics
    ap = argparse.ArgumentParser(prog="monte_carlo", description=__doc__.splitlines()[0])
    ap.add_argument("config", help="campaign YAML (see config/campaign_paper.yaml)")
    ap.add_argument("--runs", type=int)
    ap.add_argument("--seed", type=int)
    ap.add_argument("--out", help="output directory (overrides the config's 'output')")
    ap.add_argument("--model", help="model file (default: the config's, else the shipped model)")
    ap.add_argument("--reference-runs", type=int, help="runs to check against the reference plant")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--plant-module", action="append", default=[], metavar="MODULE",
                    help="trust this module (or package) for a reference plant the model names")
    ap.add_argument("--batch-size", type=int, help="runs per batch (overrides the config's batch_size)")
    ap.add_argument("--keep-traces", type=int, help="keep the decimated traces of the first K runs")
    ap.add_argument("--executor", choices=EXECUTOR_TYPES, help="local (this process) or dask (a cluster)")
    ap.add_argument("--workers", type=int, help="dask LocalCluster worker processes (0 = one per core)")
    ap.add_argument("--address", help="scheduler of a running Dask cluster (tcp://host:port)")
    args = ap.parse_args(argv)
    overrides = {"runs": args.runs, "seed": args.seed, "batch_size": args.batch_size, "keep_traces": args.keep_traces,
                 "executor": {"type": args.executor, "workers": args.workers, "address": args.address}}
    try:
        raw = load_campaign_config(args.config, overrides=overrides)  # validate before loading a model
        if args.reference_runs is not None and not 0 <= args.reference_runs <= raw.runs:
            raise ValueError(f"reference_check.runs: must be in [0, runs={raw.runs}], got {args.reference_runs}")
        model = args.model or raw.model
        spec = _spec(model, raw.dynamics, args.plant_module)
        dyn = load_dynamics(spec)
        units = dict(zip(dyn.state_names + dyn.input_names, dyn.state_units + dyn.input_units))
        cfg = load_campaign_config(args.config, units, overrides)
        if args.reference_runs is not None:
            cfg.reference_runs = args.reference_runs
        cfg.validate_for(dyn)
        ref = load_dynamics(_spec(model, "reference", args.plant_module)) if cfg.reference_runs > 0 else None
    except (ValueError, OSError) as exc:
        print(f"monte_carlo: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out or cfg.output or "campaigns/latest")
    try:
        with ProgressBar(f"campaign ({cfg.runs} runs, {cfg.n_batches} batches)", cfg.runs) as bar:
            res = run_campaign(cfg, dyn, ref, progress=bar, dynamics_spec=spec, out_dir=out)
    except CampaignInterrupted as exc:
        print(f"\nmonte_carlo: {exc}", file=sys.stderr)
        return 130
    except (CampaignError, ValueError) as exc:
        print(f"monte_carlo: {exc}", file=sys.stderr)
        return 1
    summary = write_outputs(res, out, tuple(dyn.state_units), plots=not args.no_plots)
    print(json.dumps({k: summary[k] for k in ("runs", "valid_runs", "left_box_runs", "diverged_runs",
                                              "wall_s", "runs_per_s")}))
    print(f"monte_carlo: wrote {out}/runs.npz, summary.json, report.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
