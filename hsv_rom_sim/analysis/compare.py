"""``analyze compare``: eq. 16 normalized error per state between a reference and a test trace.

Normalized error (paper eq. 16): e_i(t) = |x_ref,i(t) - x_i(t)| / max_t |x_ref,i(t)| for each state
trace i (``hsv_rom_sim.metrics.normalized_error``; a reference trace that is identically 0 is
normalised by 1). The test trace is linearly interpolated onto the reference's sample times
within the overlap of the two time spans; samples outside the overlap are left out. Times are
aligned at each trace's first sample (``align='start'``, default) or taken as recorded
(``align='absolute'``, e.g. both in sim time).

With the states' envelope widths (``widths``: the flight envelope a model file stores,
sim/suite_metrics.model_envelope), the comparison judges as the manoeuvre suite does
(sim/suite_metrics.py): a state whose reference moves by no more than ``moving_k`` (default 1e-3)
times its width is *static* (eq. 16 there divides rounding-level drift by its own tiny peak: a
pitch flight's v, p, r read ~100 %), and the worst eq. 16 is taken over the moving states; every
state also gets its range-normalised error max_t |x_ref - x| / width.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..metrics import normalized_error
from ..frames import STATE_NAMES, STATE_UNITS
from ..sim.suite_metrics import MOVING_HEADLINE, moving

__all__ = ["Trace", "StateError", "Comparison", "compare_traces", "trace_of_run"]


@dataclass
class Trace:
    """A state trace: t [s] (K,), x (K, n) and the state names (n,)."""

    label: str
    t: np.ndarray
    x: np.ndarray
    names: tuple[str, ...]


@dataclass
class StateError:
    name: str
    unit: str
    max: float            # max_t e(t)
    mean: float           # mean_t e(t)
    t_max_s: float        # time of the max (reference time axis)
    ref_peak: float       # max_t |x_ref| (the eq. 16 denominator; 0 means normalised by 1)
    max_abs: float        # max_t |x_ref - x| in the state's unit
    samples: int
    moving: bool | None = None       # the reference moves by > moving_k x width (None: no width)
    range_norm: float | None = None  # max_abs / the state's envelope width (None: no width)


@dataclass
class Comparison:
    reference: str
    test: str
    align: str
    t: np.ndarray                       # (K,) reference times used [s]
    error: np.ndarray                   # (K, n) eq. 16 traces
    states: list[StateError]
    overlap_s: tuple[float, float]
    notes: list[str] = field(default_factory=list)
    widths_from: str | None = None      # where the envelope widths came from (None: no widths)
    moving_k: float | None = None

    @property
    def judged(self) -> list[StateError]:
        """The states whose eq. 16 is judged: the moving ones with widths, else every state."""
        return [s for s in self.states if s.moving is not False]

    @staticmethod
    def _worst(states: list[StateError]) -> StateError | None:
        return max(states, key=lambda s: s.max if np.isfinite(s.max) else -1, default=None)

    def worst_max(self) -> float:
        """The largest finite eq. 16 max over the judged states (0 if none)."""
        return max((s.max for s in self.judged if s.max == s.max), default=0.0)

    def summary(self) -> dict[str, Any]:
        """JSON-able summary (no traces)."""
        worst, worst_all = self._worst(self.judged), self._worst(self.states)
        rn = [s for s in self.states if s.range_norm is not None and np.isfinite(s.range_norm)]
        rworst = max(rn, key=lambda s: s.range_norm or 0.0, default=None)
        return {
            "reference": self.reference, "test": self.test, "align": self.align,
            "metric": "eq. 16 normalized error |x_ref - x| / max|x_ref| per state",
            "judged": (f"moving states: the reference moves by > {self.moving_k:g} x the state's envelope width "
                       f"(widths {self.widths_from})") if self.widths_from else "every state",
            "overlap_s": list(self.overlap_s), "samples": int(self.t.size),
            "states": {s.name: {k: v for k, v in asdict(s).items() if k != "name"} for s in self.states},
            "worst_state": worst.name if worst else None,
            "worst_max": worst.max if worst else None,
            "worst_state_all": worst_all.name if worst_all else None,
            "worst_max_all": worst_all.max if worst_all else None,
            "static": [s.name for s in self.states if s.moving is False],
            "range_norm_state": rworst.name if rworst else None,
            "range_norm_max": rworst.range_norm if rworst else None,
            "widths_from": self.widths_from, "moving_k": self.moving_k,
            "notes": self.notes,
        }

    def write_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.summary(), indent=2, allow_nan=True), encoding="utf-8")

    def table(self) -> str:
        """A terminal table of the per-state errors."""
        lines = [f"reference: {self.reference}", f"test:      {self.test}",
                 f"overlap:   {self.overlap_s[0]:.4f} .. {self.overlap_s[1]:.4f} s ({self.t.size} samples, "
                 f"align={self.align})", "",
                 f"{'state':<8} {'unit':<6} {'max e':>10} {'mean e':>10} {'t(max) s':>9} {'max|ref|':>11} "
                 f"{'max|dx|':>11}" + (f" {'range':>10}" if self.widths_from else "")]
        for s in self.states:
            line = (f"{s.name:<8} {s.unit:<6} {s.max:10.3e} {s.mean:10.3e} {s.t_max_s:9.4f} "
                    f"{s.ref_peak:11.4e} {s.max_abs:11.4e}")
            if self.widths_from:
                line += f" {s.range_norm:10.3e}" if s.range_norm is not None else f" {'-':>10}"
                line += "  static" if s.moving is False else ""
            lines.append(line)
        if self.widths_from:
            w = self._worst(self.judged)
            lines += ["", f"judged: eq. 16 of the moving states (static: the reference moves by <= {self.moving_k:g} "
                      f"x the state's envelope width, widths {self.widths_from}; range = max|dx| / width)",
                      f"worst:  {w.name} {w.max:.4g}" if w else "worst:  - (no state moves)"]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def trace_of_run(run: Any, label: str | None = None) -> Trace:
    """The native-state Trace of an analysis Run (times are header stamps in s)."""
    return Trace(label or run.path, run.t_ns * 1e-9, run.state, tuple(run.state_names))


def compare_traces(ref: Trace, test: Trace, states: Sequence[str] | None = None,
                   align: str = "start", time_tol_s: float = 1e-6, widths: Mapping[str, float] | None = None,
                   moving_k: float = MOVING_HEADLINE, widths_from: str = "given") -> Comparison:
    """Eq. 16 errors of ``test`` against ``ref`` for ``states`` (default: those both have).

    Where the test trace has a sample within ``time_tol_s`` of every reference time those
    samples are used as they are; otherwise the test trace is interpolated linearly. ``widths``
    (state name -> envelope width in the state's unit): judge the moving states only and give
    each state its range-normalised error (module docstring); ``widths_from`` says where they
    came from.
    """
    if align not in ("start", "absolute"):
        raise ValueError(f"align must be 'start' or 'absolute', got {align!r}")
    if not (0.0 < moving_k < 1.0):
        raise ValueError(f"moving_k: must be in (0, 1), got {moving_k!r}")
    if widths is not None:
        bad = {k: v for k, v in widths.items() if not (np.isfinite(v) and v > 0)}
        if bad:
            raise ValueError(f"widths: each must be finite and > 0, got {bad}")
    names = [n for n in (states or STATE_NAMES) if n in ref.names and n in test.names]
    if states:
        missing = [n for n in states if n not in names]
        if missing:
            raise ValueError(f"states {missing} are not in both traces (ref: {ref.names}, test: {test.names})")
    if not names:
        raise ValueError("the traces share no state names")
    tr = np.asarray(ref.t, dtype=float)
    tt = np.asarray(test.t, dtype=float)
    if tr.size < 1 or tt.size < 1:
        raise ValueError("empty trace")
    notes = []
    if align == "start":
        tr, tt = tr - tr[0], tt - tt[0]
    lo, hi = max(tr[0], tt[0]), min(tr[-1], tt[-1])
    if hi < lo:
        raise ValueError(f"the traces do not overlap in time (ref {tr[0]:.3f}..{tr[-1]:.3f} s, "
                         f"test {tt[0]:.3f}..{tt[-1]:.3f} s); try align='start'")
    keep = (tr >= lo - 1e-12) & (tr <= hi + 1e-12)
    if keep.sum() < tr.size:
        notes.append(f"{tr.size - keep.sum()} reference samples outside the overlap were left out")
    t = tr[keep]
    ir = [ref.names.index(n) for n in names]
    it = [test.names.index(n) for n in names]
    xr = np.asarray(ref.x, dtype=float)[keep][:, ir]
    xt_src = np.asarray(test.x, dtype=float)[:, it]
    order = np.argsort(tt, kind="stable")
    tts, xts = tt[order], xt_src[order]
    # a test sample within time_tol of every reference time: take the samples as they are
    j = np.clip(np.searchsorted(tts, t), 1, max(tts.size - 1, 1))
    near = np.where(np.abs(tts[j - 1] - t) <= np.abs(tts[np.minimum(j, tts.size - 1)] - t), j - 1,
                    np.minimum(j, tts.size - 1))
    if tts.size and np.all(np.abs(tts[near] - t) <= time_tol_s):
        xt = xts[near]
    else:
        xt = np.stack([np.interp(t, tts, xts[:, k]) for k in range(len(names))], axis=1)
        notes.append("test trace linearly interpolated onto the reference times")
    err = np.full_like(xr, np.nan)
    out = []
    for j, name in enumerate(names):
        ok = np.isfinite(xr[:, j]) & np.isfinite(xt[:, j])
        if not ok.any():
            out.append(StateError(name, STATE_UNITS.get(name, ""), np.nan, np.nan, np.nan, np.nan, np.nan, 0))
            notes.append(f"{name}: no finite samples in both traces")
            continue
        e = normalized_error(xr[ok, j], xt[ok, j])[:, 0]
        err[ok, j] = e
        k = int(np.argmax(e))
        dx = float(np.abs(xr[ok, j] - xt[ok, j]).max())
        w = None if widths is None else widths.get(name)
        out.append(StateError(name, STATE_UNITS.get(name, ""), float(e[k]), float(e.mean()),
                              float(t[ok][k]), float(np.abs(xr[ok, j]).max()), dx, int(ok.sum()),
                              None if w is None else bool(moving(xr[ok, j][:, None], np.array([w]), moving_k)[0]),
                              None if w is None else dx / w))
    return Comparison(ref.label, test.label, align, t, err, out, (float(lo), float(hi)), notes,
                      widths_from if widths is not None else None, moving_k if widths is not None else None)
