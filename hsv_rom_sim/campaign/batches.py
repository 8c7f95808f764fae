"""One batch of a campaign as a pure, picklable task, and what it returns.

:func:`run_batch` ``(context, index, rows, samples, keep)`` flies the runs ``rows`` (B,) of a
campaign from their dispersion samples (B,) per quantity and returns a :class:`BatchResult`: the
per-run scalars, the batch's :class:`TraceStats` over its valid runs, and the decimated traces of
the runs in ``keep`` only. The dynamics come from ``context.source``: a ``load_dynamics`` spec
(loaded once per process and cached, so a Dask worker loads a model once, not per task) or a
dynamics object (sent to each worker once by the executor). The result depends only on the
configuration, the dynamics, the rows and their samples, so a batch gives the same bits in this
process and on any worker.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from .config import CampaignConfig
from .flight import campaign_rates, envelope_for, flight_plan, fly_batch

__all__ = ["TraceStats", "BatchResult", "BatchContext", "BatchFailed", "run_batch", "fly_rows", "run_seeds",
           "SENSOR_STREAM",
           "campaign_air",
           "pack_exit_flags", "unpack_exit_flags", "dynamics_of"]


@dataclass
class TraceStats:
    """Per-time statistics of a set of traces (T, R, k), combinable batch by batch.

    ``count`` (T,) runs counted; ``sum``, ``sumsq`` (T, k) of the deviations from ``shift`` (k,)
    (the trim, so that the variance keeps its precision where a state's mean is large);
    ``min``, ``max`` (T, k) of the values. Combining is elementwise addition, min and max, so a
    fixed combination order (batch order) gives the same bits whatever order batches finish in.
    """

    shift: np.ndarray
    count: np.ndarray
    sum: np.ndarray
    sumsq: np.ndarray
    min: np.ndarray
    max: np.ndarray

    @classmethod
    def empty(cls, n_times: int, shift: np.ndarray) -> TraceStats:
        k = shift.size
        return cls(np.asarray(shift, dtype=float).copy(), np.zeros(n_times, dtype=np.int64),
                   np.zeros((n_times, k)), np.zeros((n_times, k)),
                   np.full((n_times, k), np.inf), np.full((n_times, k), -np.inf))

    @classmethod
    def of(cls, traces: np.ndarray, shift: np.ndarray) -> TraceStats:
        """Statistics of traces (T, R, k) over their R runs."""
        T, R, _ = traces.shape
        if R == 0:
            return cls.empty(T, shift)
        d = traces - shift
        return cls(np.asarray(shift, dtype=float).copy(), np.full(T, R, dtype=np.int64), d.sum(axis=1),
                   np.einsum("trk,trk->tk", d, d), traces.min(axis=1), traces.max(axis=1))

    def combine(self, other: TraceStats) -> TraceStats:
        """Statistics of the union of both sets of runs (same shift and times)."""
        if not np.array_equal(self.shift, other.shift) or self.count.shape != other.count.shape:
            raise ValueError("TraceStats.combine: different shifts or times")
        return TraceStats(self.shift, self.count + other.count, self.sum + other.sum, self.sumsq + other.sumsq,
                          np.minimum(self.min, other.min), np.maximum(self.max, other.max))

    @property
    def mean(self) -> np.ndarray:
        """(T, k) mean over the counted runs (nan where none)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.shift + self.sum / self.count[:, None]

    @property
    def std(self) -> np.ndarray:
        """(T, k) population standard deviation (ddof 0) over the counted runs (nan where none)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            c = self.count[:, None]
            m = self.sum / c
            return np.sqrt(np.maximum(self.sumsq / c - m * m, 0.0))

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """``{prefix:count: ..., prefix:sum: ...}`` for an NPZ file."""
        return {f"{prefix}:{k}": getattr(self, k) for k in ("shift", "count", "sum", "sumsq", "min", "max")}

    @classmethod
    def from_arrays(cls, z: Mapping[str, np.ndarray], prefix: str) -> TraceStats:
        return cls(*(np.asarray(z[f"{prefix}:{k}"]) for k in ("shift", "count", "sum", "sumsq", "min", "max")))


#: Per-run arrays of a batch (and of the campaign), in run order: name -> dtype.
PER_RUN_FIELDS: dict[str, Any] = {
    "seeds": np.int64,          # (B,) the runs' seeds (run_seeds)
    "final_x": float,           # (B, n) state at the end of the run
    "peak_abs_dev": float,      # (B, n) max |x(t) - x(0)| over the run
    "left_box": bool,           # (B,) left the envelope at some step
    "first_exit_s": float,      # (B,) time of the first exit [s], nan if none
    "exit_mask": np.uint8,      # (B, ceil(d/8)) envelope variables outside at the first exit (bits)
    "diverged": bool,           # (B,) the state turned non-finite (frozen from then on)
}


def pack_exit_flags(flags: np.ndarray) -> np.ndarray:
    """(R, d) bool -> (R, ceil(d/8)) uint8: bit j of byte j // 8 (little bit order) is variable j."""
    return np.packbits(np.asarray(flags, dtype=bool), axis=1, bitorder="little")


def unpack_exit_flags(mask: np.ndarray, d: int) -> np.ndarray:
    """(R, ceil(d/8)) uint8 -> (R, d) bool (the inverse of :func:`pack_exit_flags`)."""
    return np.unpackbits(np.asarray(mask, dtype=np.uint8), axis=1, count=d, bitorder="little").astype(bool)


#: The seed stream of the sensors (run_seeds(..., stream=SENSOR_STREAM)); 0 is the air's.
SENSOR_STREAM = 1


def run_seeds(seed: int, rows: np.ndarray, stream: int = 0) -> np.ndarray:
    """(R,) int64 seeds in [0, 2**63) of runs ``rows``, from (campaign seed, run index) only:
    ``SeedSequence([seed, i]).generate_state(1, uint64) >> 1``, so a run's seed does not depend on
    the batch size, the batch it is in or the executor. ``stream`` k > 0 gives an independent
    seed per run for another stochastic input (``SeedSequence([seed, i, k])``; 1: the sensors)."""
    key = (lambda i: [int(seed), int(i)]) if stream == 0 else (lambda i: [int(seed), int(i), int(stream)])
    return np.fromiter((int(np.random.SeedSequence(key(i)).generate_state(1, np.uint64)[0]) >> 1
                        for i in np.asarray(rows)), dtype=np.int64, count=len(rows))


@dataclass
class BatchResult:
    """What one batch returns: per-run arrays (B rows, see ``PER_RUN_FIELDS``), the statistics of
    its valid runs' traces, and the traces (T, K, n) / (T, K, m) of its kept runs ``trace_rows`` (K,)."""

    index: int
    rows: np.ndarray
    per_run: dict[str, np.ndarray]
    stats: dict[str, TraceStats]          # "x": states, "fins": fin positions
    trace_rows: np.ndarray
    trace_x: np.ndarray
    trace_fins: np.ndarray
    wall_s: float

    def to_arrays(self) -> dict[str, Any]:
        """The NPZ arrays of a part file (campaign/store.py)."""
        out = {"batch": np.int64(self.index), "rows": self.rows, "trace_rows": self.trace_rows,
               "trace_x": self.trace_x, "trace_fins": self.trace_fins, "wall_s": np.float64(self.wall_s)}
        out.update(self.per_run)
        for k, s in self.stats.items():
            out.update(s.to_arrays(k))
        return out

    @classmethod
    def from_arrays(cls, z: Mapping[str, np.ndarray]) -> BatchResult:
        return cls(int(z["batch"]), np.asarray(z["rows"]), {k: np.asarray(z[k]) for k in PER_RUN_FIELDS},
                   {k: TraceStats.from_arrays(z, k) for k in ("x", "fins")}, np.asarray(z["trace_rows"]),
                   np.asarray(z["trace_x"]), np.asarray(z["trace_fins"]), float(z["wall_s"]))


@dataclass(frozen=True)
class BatchContext:
    """What every batch of a campaign shares: the configuration and the dynamics' source."""

    config: CampaignConfig
    source: Any                     # a load_dynamics spec (mapping) or a dynamics object


class BatchFailed(RuntimeError):
    """A batch raised: its index, its first and last run and the cause (picklable, for Dask)."""

    def __init__(self, batch: int, first: int, last: int, cause: str) -> None:
        super().__init__(batch, first, last, cause)
        self.batch, self.first, self.last, self.cause = batch, first, last, cause

    def __str__(self) -> str:
        return f"batch {self.batch} (runs {self.first}-{self.last}) failed: {self.cause}"


_DYNAMICS: dict[str, Any] = {}


def dynamics_of(source: Any) -> Any:
    """Dynamics from a ``load_dynamics`` spec (cached per process by its JSON) or the object itself."""
    if not isinstance(source, Mapping):
        return source
    key = json.dumps(source, sort_keys=True, default=str)
    if key not in _DYNAMICS:
        from ..sim.dynamics import load_dynamics
        _DYNAMICS.clear()                # one campaign's model per process
        _DYNAMICS[key] = load_dynamics(source)
    return _DYNAMICS[key]


def campaign_air(cfg: CampaignConfig, dyn: Any, dt: float, seeds: np.ndarray) -> Any:
    """The :class:`hsv_rom_sim.sim.air.AirSource` of runs with ``seeds`` (None for still air);
    ValueError naming the air's fields when the dynamics cannot take it."""
    from ..sim.air import AirSource, reference_of
    from ..sim.integrators import check_air_spec
    spec = cfg.air_spec()
    check_air_spec(dyn, spec)
    if spec.still:
        return None
    return AirSource(spec, reference_of(dyn), dt, seeds=np.asarray(seeds, dtype=np.int64))


def fly_rows(cfg: CampaignConfig, dyn: Any, index: int, rows: np.ndarray, samples: Mapping[str, np.ndarray],
             seeds: np.ndarray, keep: np.ndarray,
             progress: Callable[[int, int, str], None] | None = None) -> BatchResult:
    """Fly runs ``rows`` (B,) from their ``samples`` (B,) per quantity; keep the traces of ``keep``
    (sorted run indexes, a subset of rows).

    ``seeds`` (B,) int64 (:func:`run_seeds`) seed the per-run stochastic inputs: the turbulence
    of ``cfg.air`` (run i's from seeds[i], so the same in any batch, on any executor and in one
    offline run with that seed).
    """
    rows = np.asarray(rows, dtype=np.int64)
    X0, F0, commands, n_steps, dt = flight_plan(cfg, dyn, samples, rows.size,
                                                run_seeds(cfg.seed, rows, SENSOR_STREAM))
    air = campaign_air(cfg, dyn, dt, seeds)
    fb = fly_batch(campaign_rates(dyn, samples, rows.size), X0, F0, commands, n_steps, dt, cfg.decimation,
                   envelope_for(dyn, cfg.envelope_rtol), progress=progress, air=air)
    valid = ~(fb.left_box | fb.diverged)
    x0, u0 = (np.asarray(a, dtype=float) for a in dyn.trim)
    pos = np.searchsorted(rows, keep)
    per_run = {"seeds": np.asarray(seeds, dtype=np.int64), "final_x": fb.final_x, "peak_abs_dev": fb.peak_abs_dev,
               "left_box": fb.left_box, "first_exit_s": fb.first_exit_s,
               "exit_mask": pack_exit_flags(fb.exit_flags), "diverged": fb.diverged}
    return BatchResult(index, rows, per_run,
                       {"x": TraceStats.of(fb.x[:, valid], x0), "fins": TraceStats.of(fb.fins[:, valid], u0)},
                       np.asarray(keep, dtype=np.int64), fb.x[:, pos], fb.fins[:, pos], fb.wall_s)


def run_batch(ctx: BatchContext, index: int, rows: np.ndarray, samples: Mapping[str, np.ndarray],
              keep: np.ndarray, progress: Callable[[int, int, str], None] | None = None) -> BatchResult:
    """The task of batch ``index``: dynamics from ``ctx.source``, seeds from the rows, then
    :func:`fly_rows`. Any error is raised as :class:`BatchFailed` naming the batch."""
    rows = np.asarray(rows, dtype=np.int64)
    try:
        dyn = dynamics_of(ctx.source)
        return fly_rows(ctx.config, dyn, index, rows, samples, run_seeds(ctx.config.seed, rows), keep, progress)
    except Exception as exc:
        first, last = (int(rows[0]), int(rows[-1])) if rows.size else (-1, -1)
        raise BatchFailed(index, first, last, f"{type(exc).__name__}: {exc}") from exc
