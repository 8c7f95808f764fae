"""State matrices A = df/dx and B = df/du by the complex-step method (paper eqs. 3-4).

For a batch of N points, every column of every point is one complex evaluation of the plant:
the (N, n+m) points are copied n+m times with i*h added on one coordinate each, reshaped to
(N (n+m), n+m) and evaluated in one call, processed in memory-bounded chunks of points.
Step h = 1e-30 by default (much smaller steps make intermediate imaginary parts subnormal; see
Martins, Sturdza and Alonso, ACM TOMS 29(3), 2003). A central finite-difference variant serves
plants that cannot take complex input.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from ..plants.base import Plant

__all__ = ["jacobians", "complex_step_jacobians", "central_difference_jacobians", "column_groups",
           "DEFAULT_STEP", "DEFAULT_MAX_ROWS"]

DEFAULT_STEP = 1e-30
#: Perturbed rows evaluated per plant call (bounds memory; small chunks stay in cache).
DEFAULT_MAX_ROWS = 1 << 11


def column_groups(sparsity: np.ndarray | None, width: int) -> np.ndarray:
    """Greedy colouring: group index (width,) per column; columns of a group touch disjoint rows.

    With no sparsity pattern every column is its own group (dense Jacobian).
    """
    if sparsity is None:
        return np.arange(width)
    S = np.asarray(sparsity, dtype=bool)
    if S.ndim != 2 or S.shape[1] != width:
        raise ValueError(f"jacobian_sparsity: expected shape (n, {width}), got {S.shape}")
    group = np.empty(width, dtype=int)
    rows_of: list[np.ndarray] = []
    for j in range(width):
        for g, used in enumerate(rows_of):
            if not np.any(used & S[:, j]):
                used |= S[:, j]
                group[j] = g
                break
        else:
            rows_of.append(S[:, j].copy())
            group[j] = len(rows_of) - 1
    return group


def _colouring(plant: Plant, w: int, h: float):
    """(sparsity mask or None, column group (w,), complex steps (G, w)), cached on the plant."""
    cached = getattr(plant, "_complex_step_colouring", None)
    if cached is None or cached[0] != (w, h):
        sparsity = plant.jacobian_sparsity()
        group = column_groups(sparsity, w)
        step = np.zeros((int(group.max()) + 1, w))
        step[group, np.arange(w)] = h                             # one direction per colour
        mask = None if sparsity is None else np.asarray(sparsity, dtype=bool)
        cached = ((w, h), mask, group, 1j * step)
        try:
            plant._complex_step_colouring = cached
        except AttributeError:
            pass
    return cached[1:]


def _points_per_chunk(width: int, max_rows: int) -> int:
    if max_rows < 1:
        raise ValueError(f"max_rows: must be >= 1, got {max_rows}")
    return max(1, max_rows // max(width, 1))


def complex_step_jacobians(plant: Plant, X: np.ndarray, U: np.ndarray, h: float = DEFAULT_STEP,
                           max_rows: int = DEFAULT_MAX_ROWS) -> tuple[np.ndarray, np.ndarray]:
    """Complex-step A (N, n, n) and B (N, n, m) at points X (N, n), U (N, m) (eqs. 3-4)."""
    if not (np.isfinite(h) and 1e-300 < h <= 1e-6):
        raise ValueError(f"h: complex step must be in (1e-300, 1e-6], got {h!r}")
    X, U = plant.check_batch(np.asarray(X, dtype=float), np.asarray(U, dtype=float))
    N, n = X.shape
    m = U.shape[1]
    w = n + m
    Z = np.concatenate([X, U], axis=1)
    J = np.empty((N, n, w))
    mask, group, step = _colouring(plant, w, h)
    G = step.shape[0]
    per = _points_per_chunk(G, max_rows)
    for s in range(0, N, per):
        zc = (Z[s:s + per, None, :] + step).reshape(-1, w)       # (k G, w)
        fc = plant.evaluate(zc[:, :n], zc[:, n:])               # (k G, n)
        D = fc.imag.reshape(-1, G, n).transpose(0, 2, 1)         # D[k, i, g] = h sum_{j in g} J_ij
        out = J[s:s + per]
        np.take(D, group, axis=2, out=out)                       # (k, n, w)
        out *= (1.0 / h) if mask is None else mask * (1.0 / h)
    return J[:, :, :n], J[:, :, n:]


def central_difference_jacobians(plant: Plant, X: np.ndarray, U: np.ndarray,
                                 rel_step: float | None = None,
                                 max_rows: int = DEFAULT_MAX_ROWS) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference A, B with step h_k = rel_step * max(1, |z_k|) per coordinate.

    Default rel_step = eps^(1/3) (about 6e-6), the truncation/round-off optimum.
    """
    rel = float(np.finfo(float).eps ** (1 / 3)) if rel_step is None else float(rel_step)
    if not (np.isfinite(rel) and 0 < rel < 1):
        raise ValueError(f"rel_step: must be in (0, 1), got {rel_step!r}")
    X, U = plant.check_batch(np.asarray(X, dtype=float), np.asarray(U, dtype=float))
    N, n = X.shape
    w = n + U.shape[1]
    Z = np.concatenate([X, U], axis=1)
    J = np.empty((N, n, w))
    eye = np.eye(w)
    per = _points_per_chunk(2 * w, max_rows)
    for s in range(0, N, per):
        z = Z[s:s + per]
        hk = rel * np.maximum(1.0, np.abs(z))                    # (k, w)
        d = hk[:, :, None] * eye                                 # (k, w, w)
        zp = (z[:, None, :] + d).reshape(-1, w)
        zm = (z[:, None, :] - d).reshape(-1, w)
        zz = np.concatenate([zp, zm])
        fz = plant.evaluate(zz[:, :n], zz[:, n:])
        k = z.shape[0]
        fp, fm = fz[:k * w].reshape(k, w, n), fz[k * w:].reshape(k, w, n)
        J[s:s + per] = ((fp - fm) / (2 * hk[:, :, None])).transpose(0, 2, 1)
    return J[:, :, :n], J[:, :, n:]


def jacobians(plant: Plant, X: np.ndarray, U: np.ndarray,
              method: Literal["auto", "complex", "central"] = "auto",
              **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """A, B by the complex step where the plant supports it, else central differences."""
    if method == "auto":
        method = "complex" if plant.supports_complex else "central"
    if method == "complex":
        return complex_step_jacobians(plant, X, U, **kwargs)
    if method == "central":
        return central_difference_jacobians(plant, X, U, **kwargs)
    raise ValueError(f"method: must be 'auto', 'complex' or 'central', got {method!r}")
