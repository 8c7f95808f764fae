"""Monte Carlo campaigns in batches, in this process or on a Dask cluster.

The dispersions of all N runs are drawn once (LHS or random over all runs, as one draw, so the
samples do not depend on the batch size). The runs are then flown in batches of ``batch_size``
(:func:`batches.run_batch`, a pure function of the configuration, the dynamics, the rows and
their samples), by the executor the configuration names: ``local`` flies them in order in this
process; ``dask`` sends them as tasks to a cluster (at most 2 x workers in flight, the dynamics
sent or loaded once per worker, a task lost with its worker rerun). Results are taken in
completion order, written to ``out_dir/runs/`` as they arrive (campaign/store.py) and combined
in batch order, so the same seed gives the same bits on either executor. Memory holds the
per-run scalars, the kept traces and the batches in flight, not the traces of every run.

Runs that leave the training box are flagged with the time and variables of the first exit and
kept out of every statistic; runs whose state turns non-finite are frozen and flagged as diverged.
"""
from __future__ import annotations

import pickle
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np

from ..sampling.lhs import unit_latin_hypercube
from .batches import SENSOR_STREAM, BatchContext, BatchFailed, BatchResult, campaign_air, run_batch, run_seeds
from .config import CampaignConfig
from .flight import (FlightBatch, campaign_rates, envelope_for, flight_plan, fly_batch, initial_conditions,
                     plan_steps, sensor_samples)
from .result import CampaignResult, Collector
from .store import PartWriter, meta_of

__all__ = ["CampaignResult", "CampaignError", "CampaignInterrupted", "draw_dispersions", "run_campaign",
           "fly_batch", "FlightBatch", "initial_conditions", "reference_rows", "trace_errors"]

Progress = Callable[[int, int, str], None]


class CampaignError(RuntimeError):
    """The campaign stopped before its last batch; the message names the batch and the parts."""

    def __init__(self, message: str, batch: int | None = None, parts_dir: Path | None = None) -> None:
        super().__init__(message)
        self.batch = batch
        self.parts_dir = parts_dir


class CampaignInterrupted(KeyboardInterrupt):
    """Ctrl-C during a campaign; the message names the unfinished batches and the parts."""


def draw_dispersions(cfg: CampaignConfig, input_names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Dispersion samples (N,) per quantity (``fin_bias`` expands to one column per fin)."""
    cols: list[tuple[str, Any]] = []
    for d in cfg.dispersions:
        if d.name == "fin_bias":
            cols += [(f"fin_bias:{name}", d) for name in input_names]
        else:
            cols.append((d.name, d))
    if not cols:
        return {}
    if cfg.sampling == "lhs":
        u = unit_latin_hypercube(len(cols), cfg.runs, cfg.seed)
    else:
        u = np.random.default_rng(cfg.seed).random((cfg.runs, len(cols)))
    return {name: d.transform(u[:, j]) for j, (name, d) in enumerate(cols)}


def reference_rows(cfg: CampaignConfig) -> np.ndarray:
    """The sorted runs (R,) flown again on the reference plant: a seeded random subset."""
    if cfg.reference_runs <= 0:
        return np.zeros(0, dtype=np.int64)
    rng = np.random.default_rng(cfg.seed + 1)
    return np.sort(rng.choice(cfg.runs, cfg.reference_runs, replace=False)).astype(np.int64)


def _state_floor(dyn: Any, fraction: float = 1e-3) -> np.ndarray:
    """Per-state normaliser floor: ``fraction`` of the training box's half-width (0 if not in the box)."""
    floor = np.zeros(len(dyn.state_names))
    for j, name in enumerate(dyn.state_names):
        if name in dyn.box.names:
            floor[j] = fraction * dyn.box.half_width[dyn.box.index(name)]
    return floor


def trace_errors(x_ref: np.ndarray, x: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Eq. 16 for traces (T, R, n): |x_ref - x| / max(max_t |x_ref|, floor) per run and state.

    The floor (n,) keeps a state whose reference trace is numerically zero (the lateral states of a
    symmetric pitch manoeuvre, ~1e-16) from turning round-off into a huge normalized error.
    """
    peak = np.abs(x_ref).max(axis=0, keepdims=True)
    return np.abs(x_ref - x) / np.maximum(peak, floor)


def _executor(cfg: CampaignConfig, executor: Any) -> Any:
    """None (in this process) or an object with ``run(fn, context, tasks)`` (sampling/executors.py)."""
    if executor is None:
        executor = cfg.executor.type
    if hasattr(executor, "run"):
        return executor
    if executor == "local":
        return None
    if executor != "dask":
        raise ValueError(f"executor.type: must be one of ['local', 'dask'], got {executor!r}")
    try:
        from ..sampling.dask_executor import DaskExecutor   # the optional extra
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ValueError(f"executor.type: 'dask' needs the dask extra (pip install .[dask]): {exc}") from exc
    return DaskExecutor(address=cfg.executor.address, workers=cfg.executor.workers)


def _describe(ex: Any) -> str:
    if ex is None:
        return "local"
    workers = getattr(ex, "workers", None)
    return f"{type(ex).__name__} ({workers} workers)" if workers else type(ex).__name__


def _source(dyn: Any, spec: Mapping[str, Any] | None, remote: bool) -> Any:
    """What the batches load their dynamics from: the object in this process; for a cluster the
    ``load_dynamics`` spec if given, else the object itself (it must pickle)."""
    if not remote:
        return dyn
    if spec is not None:
        return dict(spec)
    try:
        pickle.dumps(dyn)
    except Exception as exc:  # noqa: BLE001 - any pickling failure means the same thing here
        raise ValueError(f"executor dask: the dynamics cannot be sent to the workers ({exc}); pass "
                         f"dynamics_spec (the load_dynamics mapping) so each worker loads them") from exc
    return dyn


BatchArgs = tuple[int, np.ndarray, dict[str, np.ndarray], np.ndarray]


def _batch_tasks(cfg: CampaignConfig, samples: dict[str, np.ndarray],
                 keep: np.ndarray) -> Iterator[tuple[int, BatchArgs]]:
    """(batch, (batch, rows, rows' samples, kept rows)) for every batch, in order."""
    for b in range(cfg.n_batches):
        lo, hi = b * cfg.batch_size, min((b + 1) * cfg.batch_size, cfg.runs)
        yield b, (b, np.arange(lo, hi, dtype=np.int64), {k: v[lo:hi] for k, v in samples.items()},
                  keep[(keep >= lo) & (keep < hi)])


def _in_process(ctx: BatchContext, tasks: Iterator[tuple[int, BatchArgs]], cfg: CampaignConfig,
                progress: Progress | None) -> Iterator[tuple[int, BatchResult]]:
    """The local executor: batches in order in this process (progress within each batch too)."""
    for b, (index, rows, samples, keep) in tasks:
        step = None if progress is None else _step_progress(progress, cfg, b)
        yield b, run_batch(ctx, index, rows, samples, keep, progress=step)


def _step_progress(progress: Progress, cfg: CampaignConfig, b: int) -> Progress:
    lo = b * cfg.batch_size
    n = min(cfg.batch_size, cfg.runs - lo)
    return lambda k, n_steps, _text: progress(lo + n * k // n_steps, cfg.runs, f"batch {b}")


def run_campaign(cfg: CampaignConfig, dyn: Any, reference_dyn: Any = None, progress: Progress | None = None, *,
                 executor: Any = None, dynamics_spec: Mapping[str, Any] | None = None,
                 out_dir: str | Path | None = None) -> CampaignResult:
    """Fly ``cfg.runs`` dispersed runs of the manoeuvre on ``dyn`` in batches of ``cfg.batch_size``.

    executor: None (``cfg.executor``), ``"local"``, ``"dask"`` or an executor object (e.g.
    ``DaskExecutor(client=...)``). dynamics_spec: the ``load_dynamics`` mapping of ``dyn``; Dask
    workers load the dynamics from it once each (needed for a ROM, whose compiled rates do not
    pickle). out_dir: stream each batch to ``out_dir/runs/part_NNNNN.npz`` as it arrives.
    With ``reference_dyn`` and ``cfg.reference_runs`` > 0, a seeded random subset is flown again on
    the reference dynamics (in this process, as one batch) and compared by eq. 16 per state.
    Raises :class:`CampaignError` (a batch failed) or :class:`CampaignInterrupted` (Ctrl-C); the
    parts already written stay readable (``store.load_campaign``).
    """
    cfg.validate_for(dyn)
    if reference_dyn is not None and cfg.reference_runs > 0:
        cfg.validate_for(reference_dyn)
    samples = draw_dispersions(cfg, tuple(dyn.input_names))
    samples.update(sensor_samples(cfg, lambda: run_seeds(cfg.seed, np.arange(cfg.runs), SENSOR_STREAM)))
    x0, u0 = (np.asarray(a, dtype=float) for a in dyn.trim)
    ref_rows = reference_rows(cfg) if reference_dyn is not None else np.zeros(0, dtype=np.int64)
    keep = np.union1d(np.arange(min(cfg.keep_traces, cfg.runs), dtype=np.int64), ref_rows)
    n_steps, dt = plan_steps(cfg, u0)
    campaign_air(cfg, dyn, dt, np.zeros(1, dtype=np.int64))     # refused by name before any batch
    if reference_dyn is not None and ref_rows.size:
        campaign_air(cfg, reference_dyn, dt, np.zeros(1, dtype=np.int64))
    t = np.arange(n_steps // cfg.decimation + 1) * cfg.decimation * dt
    names = {"state": tuple(dyn.state_names), "input": tuple(dyn.input_names),
             "exit": envelope_for(dyn, cfg.envelope_rtol).names}
    col = Collector(cfg.runs, t.size, x0, u0, len(names["exit"]), keep)
    writer = PartWriter(out_dir, meta_of(cfg, names, x0, u0, t, keep, list(samples))) if out_dir else None
    ex = _executor(cfg, executor)
    ctx = BatchContext(cfg, _source(dyn, dynamics_spec, ex is not None))
    tasks = _batch_tasks(cfg, samples, keep)
    t0 = time.perf_counter()
    stream = _in_process(ctx, tasks, cfg, progress) if ex is None else ex.run(run_batch, ctx, tasks)
    try:
        try:
            for _, br in stream:
                if writer is not None:
                    writer.write(br, samples)
                col.add(br)
                if progress is not None:
                    progress(col.runs_done, cfg.runs, f"batch {br.index}")
        finally:
            close = getattr(stream, "close", None)   # a generator: stops the executor's cluster, if any
            if close is not None:
                close()
        if col.runs_done != cfg.runs:
            raise RuntimeError(f"the executor returned {len(col.batches)} of {cfg.n_batches} batches")
    except (Exception, KeyboardInterrupt) as exc:
        raise _stopped(exc, cfg, col, writer) from exc
    wall = time.perf_counter() - t0
    res = CampaignResult(cfg, names["state"], names["input"], names["exit"], samples, x0, u0, t, col.runs,
                         col.stats, col.trace_rows, col.trace_x, col.trace_fins, wall_s=wall,
                         info={"dt": dt, "steps": n_steps, "maneuver": cfg.maneuver, "batches": cfg.n_batches,
                               "batch_size": cfg.batch_size, "flight_s": col.flight_s,
                               "executor": _describe(ex)},
                         parts_dir=writer.dir if writer is not None else None)
    if ref_rows.size:
        res.reference = _reference_check(cfg, dyn, reference_dyn, samples, ref_rows, res)
    return res


def _stopped(exc: BaseException, cfg: CampaignConfig, col: Collector, writer: PartWriter | None) -> BaseException:
    """The error to raise when the batch loop stops: it names the batch and where the parts are."""
    missing = [b for b in range(cfg.n_batches) if b not in col.batches]
    where = (f"; the {len(col.batches)} finished batches are in {writer.dir} "
             f"(hsv_rom_sim.campaign.load_campaign reads them)") if writer is not None else ""
    if isinstance(exc, BatchFailed):
        return CampaignError(f"campaign: {exc}{where}", exc.batch, writer.dir if writer else None)
    if isinstance(exc, KeyboardInterrupt):
        return CampaignInterrupted(f"campaign interrupted with batches {missing[:8]}"
                                   f"{'...' if len(missing) > 8 else ''} unfinished{where}")
    first = missing[0] if missing else None
    return CampaignError(f"campaign: stopped at batch {first} ({type(exc).__name__}: {exc}){where}", first,
                         writer.dir if writer else None)


def _reference_check(cfg: CampaignConfig, dyn: Any, reference_dyn: Any, samples: dict[str, np.ndarray],
                     rows: np.ndarray, res: CampaignResult) -> dict[str, Any]:
    """Fly ``rows`` on the reference dynamics (same initial conditions, commands, air from the
    runs' seeds and dispersed vehicles) and compare with their kept ROM traces by eq. 16."""
    sub = {k: v[rows] for k, v in samples.items()}
    X0, F0, commands, n_steps, dt = flight_plan(cfg, dyn, sub, rows.size, run_seeds(cfg.seed, rows, SENSOR_STREAM))
    air = campaign_air(cfg, reference_dyn, dt, run_seeds(cfg.seed, rows))
    ref = fly_batch(campaign_rates(reference_dyn, sub, rows.size), X0, F0, commands, n_steps, dt, cfg.decimation,
                    envelope_for(reference_dyn, cfg.envelope_rtol), air=air)
    x_rom = res.trace_x[:, np.searchsorted(res.trace_rows, rows)]
    floor = _state_floor(dyn)
    err = trace_errors(ref.x, x_rom, floor)
    return {"runs": rows.tolist(), "wall_s": ref.wall_s,
            "max_norm_error": dict(zip(dyn.state_names, err.max(axis=(0, 1)).tolist())),
            "mean_norm_error": dict(zip(dyn.state_names, err.mean(axis=(0, 1)).tolist())),
            "left_box": ref.left_box.tolist(), "normalizer_floor": dict(zip(dyn.state_names, floor.tolist())),
            "x": ref.x}
