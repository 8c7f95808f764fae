"""Rate records, the data half of the compiled-rate protocol (rom/kernels.py), without numba.

A rate record is a namedtuple of numpy arrays holding a model's data and work buffers; compiled
code (rom/kernels.py, sim/kernels.py, or the ahead-of-time build of util/aot.py) evaluates it.
This module builds and registers records and imports no numba, so a process that steps with
kernels built ahead of time builds its model's record without loading numba (issue #15). The
protocol itself (``rate_into``, ``flow_into``, ``as_record``) is in rom/kernels.py.
"""
from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

__all__ = ["PolyRate", "register_record", "record_args", "registered_record", "register_flow_names",
           "record_flow_names", "monomial_runs", "poly_rate"]

#: The 1-step polynomial: ``idx`` (d,) int64 picks each polynomial input from [x; u]; ``center``,
#: ``inv_hw`` (d,) map it to [-1, 1]; ``runs`` (R, 4) int64 the feature plan (dst, src, var, len);
#: ``C`` (n, E) the coefficients in feature order; ``z`` (d,), ``feat`` (E,) work buffers.
PolyRate = namedtuple("PolyRate", ["idx", "center", "inv_hw", "runs", "C", "z", "feat"])


_RECORDS: dict[int, type] = {}


def register_record(record_type: type) -> None:
    """Declare the rate-record namedtuple type ``record_type``: compiled entries rebuild it from
    its plain tuple (:func:`as_record`), told apart from the other record types by field count."""
    n = len(getattr(record_type, "_fields"))
    other = _RECORDS.get(n)
    if other is not None and other is not record_type:
        raise ValueError(f"register_record: {record_type.__name__} has {n} fields, as {other.__name__} "
                         "already registered: record types are told apart by their field count")
    _RECORDS[n] = record_type


def record_args(rec: Any) -> tuple:
    """``rec`` as the plain tuple the compiled entries take (a plain tuple is returned as is)."""
    return rec if type(rec) is tuple else tuple(rec)


_FLOW_NAMES: dict[type, tuple[str, ...]] = {}


def register_flow_names(record_type: type, names: tuple[str, ...]) -> None:
    """Declare that ``flow_into`` of ``record_type`` computes the flow variables ``names`` (in order)."""
    _FLOW_NAMES[record_type] = tuple(names)


def record_flow_names(rec: Any) -> tuple[str, ...] | None:
    """The flow variables ``flow_into(rec, ...)`` computes, or None (the record's form has none)."""
    return _FLOW_NAMES.get(type(rec))


def registered_record(n_fields: int) -> type | None:
    """The record type registered with ``n_fields`` fields, or None."""
    return _RECORDS.get(n_fields)


register_record(PolyRate)


def monomial_runs(exponents: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Evaluation plan of the monomials with exponents (T, d).

    Returns ``runs`` (R, 4) int64 rows (dst, src, var, length): ``feat[dst + l] = z[var] *
    feat[src + l]`` for l < length, in order; ``pos`` (T,) the feature index of each monomial;
    and E, the number of features (index 0 is the constant 1, then every monomial of the suffix
    closure of the set in graded lexicographic order - the sub-monomials a sparse set needs are
    evaluated too).
    """
    ex = np.asarray(exponents, dtype=np.int64)
    if ex.ndim != 2 or np.any(ex < 0):
        raise ValueError(f"exponents: expected a non-negative (T, d) integer array, got {ex.shape}")
    d = ex.shape[1]
    factors = [tuple(np.repeat(np.arange(d), e).tolist()) for e in ex]
    closure: set[tuple[int, ...]] = {()}
    for f in factors:
        for k in range(len(f)):
            closure.add(f[k:])
    order = sorted(closure, key=lambda f: (len(f), f))           # sub-monomials first
    index = {f: i for i, f in enumerate(order)}
    runs: list[list[int]] = []
    for f in order[1:]:
        i, src, var = index[f], index[f[1:]], f[0]
        r = runs[-1] if runs else None
        if r is not None and r[2] == var and r[0] + r[3] == i and r[1] + r[3] == src:
            r[3] += 1
        else:
            runs.append([i, src, var, 1])
    pos = np.array([index[f] for f in factors], dtype=np.int64)
    return np.array(runs, dtype=np.int64).reshape(-1, 4), pos, len(order)


def poly_rate(poly_index: np.ndarray, center: np.ndarray, inv_hw: np.ndarray,
              exponents: np.ndarray, coef: np.ndarray) -> PolyRate:
    """The record of x_dot = coef @ monomials(z): exponents (T, d), coef (n, T) in monomials of z,
    poly_index (d,) picking each polynomial input from [x; u]."""
    idx = np.ascontiguousarray(poly_index, dtype=np.int64)
    ex = np.asarray(exponents, dtype=np.int64)
    C = np.asarray(coef, dtype=float)
    d = idx.size
    if ex.ndim != 2 or ex.shape[1] != d:
        raise ValueError(f"exponents: expected {d} columns (one per polynomial input), got {ex.shape}")
    if C.ndim != 2 or C.shape[1] != ex.shape[0]:
        raise ValueError(f"coef: expected (n, {ex.shape[0]}), got {C.shape}")
    runs, pos, E = monomial_runs(ex)
    Ce = np.zeros((C.shape[0], E))                         # columns in feature order; prefixes 0
    np.add.at(Ce.T, pos, C.T)                              # (a repeated monomial sums its columns)
    return PolyRate(idx, np.ascontiguousarray(center, dtype=float),
                    np.ascontiguousarray(inv_hw, dtype=float), np.ascontiguousarray(runs), Ce,
                    np.empty(d), np.empty(E))
