"""Compiled ROM rates (numba, the ``fast`` extra): the *compiled-rate protocol*.

(The records themselves are built and registered by rom/records.py, which imports no numba; this
module re-exports them.)

A compiled rate is a **rate record**, a namedtuple of numpy arrays holding a model's data (and its
work buffers), for whose type :func:`rate_into` has an implementation:

    rate_into(rec, x (n,), u (m,), out (n,))      out = x_dot at (x, u); allocates nothing
    flow_into(rec, x (n,), u (m,), w (d,))        w = the form's flow variables at (x, u)

Implementations are registered with ``numba.extending.overload`` next to the record type (this
module: :data:`PolyRate`, the 1-step polynomial of the paper's form). ``flow_into`` serves the
fixed step's compiled envelope guard for a form that learns in flow variables (the envelope
form: airspeed, alpha, beta...; :func:`record_flow_names` says which, in order); a form without
them (PolyRate: its envelope is a box of [x; u]) has an implementation that writes nothing and is
never called. Compiled code anywhere in
the package (the fixed step in ``sim/kernels.py``) calls ``rate_into`` on whatever record it is
given; numba specialises it per record type, and because the record carries data only, one build
serves every model of that form and is kept on disk (``util/jit.py``). A ROM exposes its record as
``compiled`` (None without numba); :func:`rate_point` evaluates one point from Python.
**At the boundary** a record crosses from Python into compiled code as a plain tuple
(:func:`record_args`) and the compiled entry rebuilds it (:func:`as_record`): numba types a plain
tuple of arrays in C but a namedtuple through Python, on every call (16 arrays: 8.7 against 4.4 us
a call, 2026-12-24). Each record type is declared with :func:`register_record`; the types are told
apart by their number of fields (registering a second type of the same count is an error).
A record whose form takes the air (sim/air.py; the envelope form) has a field ``air`` (9,) its
``rate_into`` reads; the fixed step writes it only in a copy of its own (``rec._replace``).

PolyRate evaluates x_dot = C feat(z), z_i = (w_k(i) - c_i) / h_i (eq. 12's inputs mapped to
[-1, 1]) in the model's exact monomial form. Features are built as *runs*
(:func:`monomial_runs`): every monomial is its first (lowest-index) variable times the monomial
of its remaining factors, and in graded lexicographic order the monomials of degree k that start
with variable i are z_i times a contiguous block of degree k - 1 monomials, so
``feat[dst:dst+len] = z[var] * feat[src:src+len]`` fills them in one vector loop (a complete cubic
in 18 variables is 54 runs for 1,330 terms). The product C feat is blocked eight rows at a time
and compiled with reassociation allowed (``fastmath={'reassoc', 'contract'}``, never 'nnan' or
'ninf', so NaN and Inf still propagate): the sums vectorise and agree with the numpy path to
rounding (1e-13 relative), and are the same on every call of the same build.
"""
from __future__ import annotations

import functools
from typing import Any, Callable

import numpy as np
from numba import njit, types
from numba.extending import overload

from ..util.jit import kernel_cache
from .records import (PolyRate, monomial_runs, poly_rate, record_args, record_flow_names, register_flow_names,
                      register_record, registered_record)

__all__ = ["poly_rate_point", "poly_rate_bound", "PolyRate", "rate_into", "flow_into", "record_flow_names",
           "register_flow_names", "register_record", "record_args", "as_record", "rate_point", "monomial_runs",
           "poly_rate"]

def rate_into(rec: Any, x: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:
    """out[:] = x_dot(x, u) of the compiled rate ``rec`` (numba code only; see the module docs)."""
    raise TypeError("rate_into is compiled code: call it from numba (or use rate_point)")


def flow_into(rec: Any, x: np.ndarray, u: np.ndarray, w: np.ndarray) -> None:
    """w[:] = the flow variables (:func:`record_flow_names`) at (x, u) in still air (numba only)."""
    raise TypeError("flow_into is compiled code: call it from numba")


def as_record(t: Any) -> Any:
    """The record of the plain tuple ``t`` (:func:`record_args`) in compiled code (numba only)."""
    raise TypeError("as_record is compiled code: call it from numba")


with kernel_cache():
    @overload(as_record, jit_options={"cache": True})  # type: ignore[typeddict-unknown-key]
    def _as_record(t):  # pragma: no cover - compile-time dispatch
        cls = registered_record(len(t)) if isinstance(t, types.BaseTuple) else None
        if cls is None:
            return None

        def impl(t):
            return cls(*t)
        return impl

    @njit(cache=True, fastmath={"reassoc", "contract"})
    def _matvec(C, feat, out):  # pragma: no cover - compiled
        # out = C feat, C (q, E) row-major; eight rows per pass over feat, then single rows
        q, E = C.shape
        i = 0
        while i + 8 <= q:
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            s4 = 0.0
            s5 = 0.0
            s6 = 0.0
            s7 = 0.0
            for e in range(E):
                f = feat[e]
                s0 += C[i, e] * f
                s1 += C[i + 1, e] * f
                s2 += C[i + 2, e] * f
                s3 += C[i + 3, e] * f
                s4 += C[i + 4, e] * f
                s5 += C[i + 5, e] * f
                s6 += C[i + 6, e] * f
                s7 += C[i + 7, e] * f
            out[i] = s0
            out[i + 1] = s1
            out[i + 2] = s2
            out[i + 3] = s3
            out[i + 4] = s4
            out[i + 5] = s5
            out[i + 6] = s6
            out[i + 7] = s7
            i += 8
        while i < q:
            s0 = 0.0
            for e in range(E):
                s0 += C[i, e] * feat[e]
            out[i] = s0
            i += 1

    @njit(cache=True, inline="always")
    def _poly_rate_into(idx, center, inv_hw, runs, C, z, feat, x, u, out):  # pragma: no cover
        n = x.shape[0]
        for i in range(idx.shape[0]):
            k = idx[i]
            v = x[k] if k < n else u[k - n]
            z[i] = (v - center[i]) * inv_hw[i]
        feat[0] = 1.0
        for r in range(runs.shape[0]):
            dst = runs[r, 0]
            src = runs[r, 1]
            zv = z[runs[r, 2]]
            ln = runs[r, 3]
            a = feat[src:src + ln]                 # views: the loop vectorises (a runtime
            b = feat[dst:dst + ln]                 # overlap check instead of none at all)
            for j in range(ln):
                b[j] = zv * a[j]
        _matvec(C, feat, out)

    # numba's stubs list no "cache" in overload's jit_options (_JITOptions), which jit() takes
    @overload(rate_into, jit_options={"cache": True})  # type: ignore[typeddict-unknown-key]
    def _rate_into_poly(rec, x, u, out):  # pragma: no cover - compile-time dispatch
        if getattr(rec, "instance_class", None) is PolyRate:
            def impl(rec, x, u, out):
                _poly_rate_into(rec.idx, rec.center, rec.inv_hw, rec.runs, rec.C, rec.z, rec.feat,
                                x, u, out)
            return impl
        return None

    @overload(flow_into, jit_options={"cache": True})  # type: ignore[typeddict-unknown-key]
    def _flow_into_poly(rec, x, u, w):  # pragma: no cover - compile-time dispatch
        if getattr(rec, "instance_class", None) is PolyRate:
            def impl(rec, x, u, w):      # no flow variables: the fixed step never asks for them
                pass
            return impl
        return None

    @njit(cache=True)
    def _rate_point(rt, x, u):  # pragma: no cover - compiled
        out = np.empty(x.shape[0])
        rate_into(as_record(rt), x, u, out)
        return out

    @njit(cache=True)
    def _poly_point(idx, center, inv_hw, runs, C, z, feat, x, u):  # pragma: no cover - compiled
        out = np.empty(x.shape[0])
        _poly_rate_into(idx, center, inv_hw, runs, C, z, feat, x, u, out)
        return out

    @njit(cache=True)
    def _poly_point_packed(idx, runs, C, cw, x, u):  # pragma: no cover - compiled
        # cw = [center (d), inv_hw (d), z (d), feat (E)]: the same kernel on views, fewer
        # arguments for numba to unbox per call from Python
        d = idx.shape[0]
        out = np.empty(x.shape[0])
        _poly_rate_into(idx, cw[:d], cw[d:2 * d], runs, C, cw[2 * d:3 * d], cw[3 * d:], x, u, out)
        return out


def rate_point(rec: Any, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x_dot (n,) at one point from Python: one compiled call (a new array each call)."""
    return _rate_point(record_args(rec), x, u)


def poly_rate_point(rec: Any, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """:func:`rate_point` of a :data:`PolyRate`, the record's arrays passed one by one: the same
    kernel and bits, with less call overhead from Python (numba types a namedtuple argument on
    every call; single arrays go through its fast path)."""
    return _poly_point(rec.idx, rec.center, rec.inv_hw, rec.runs, rec.C, rec.z, rec.feat, x, u)


def poly_rate_bound(rec: Any) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``rate(x, u)``: :func:`poly_rate_point`'s kernel with the record's arrays bound once
    (``functools.partial``: no Python frame, no attribute lookups and six arguments per call: the
    float data and work buffers in one array of its own; the same arithmetic and bits)."""
    cw = np.concatenate([rec.center, rec.inv_hw, np.empty(rec.z.size), np.empty(rec.feat.size)])
    return functools.partial(_poly_point_packed, rec.idx, rec.runs, rec.C, cw)
