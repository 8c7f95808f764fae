"""Least-squares accumulation on a Dask cluster, for samples that live there (optional extra ``dask``).

``gram_from_dask(basis, Z, Y)`` builds the same :class:`~hsv_rom_sim.rom.svd_rom.Gram` (G = d d^T,
H = d Y) as ``Gram.add`` from dask arrays Z (s, d) in [-1, 1] coordinates and Y (s, q) chunked
along rows: each block's features and products are computed where the block lives and the (T, T+q)
partial sums are added in a binary tree, so no worker ever holds the design matrix. The result is
solved with ``Gram.solve`` as usual (eqs. 10-11).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .basis import PolynomialBasis
from .svd_rom import Gram

__all__ = ["gram_from_dask"]


def _block_products(zb: np.ndarray, yb: np.ndarray, basis: PolynomialBasis, chunk: int) -> np.ndarray:
    T, q = basis.n_terms, yb.shape[1]
    out = np.zeros((T, T + q))
    for s in range(0, zb.shape[0], chunk):
        F = basis.features_T(zb[s:s + chunk])
        out[:, :T] += F @ F.T
        out[:, T:] += F @ yb[s:s + chunk]
    return out


def gram_from_dask(basis: PolynomialBasis, Z: Any, Y: Any, *, chunk_size: int = 4096,
                   scheduler: Any = None) -> Gram:
    """Gram of dask arrays Z (s, d), Y (s, q) with matching row chunks; ``scheduler`` a Client or name."""
    import dask
    import dask.array as da
    Z = da.asarray(Z)
    Y = da.asarray(Y)
    if Z.ndim != 2 or Z.shape[1] != basis.n_vars:
        raise ValueError(f"gram_from_dask: Z must have shape (s, {basis.n_vars}), got {Z.shape}")
    if Y.ndim != 2 or Y.shape[0] != Z.shape[0]:
        raise ValueError(f"gram_from_dask: Y must have shape ({Z.shape[0]}, q), got {Y.shape}")
    Z = Z.rechunk({1: -1})
    Y = Y.rechunk({0: Z.chunks[0], 1: -1})
    parts = [dask.delayed(_block_products)(zb, yb, basis, chunk_size)
             for zb, yb in zip(Z.to_delayed().ravel(), Y.to_delayed().ravel())]
    while len(parts) > 1:
        parts = [dask.delayed(np.add)(parts[i], parts[i + 1]) if i + 1 < len(parts) else parts[i]
                 for i in range(0, len(parts), 2)]
    kw = {} if scheduler is None else ({"scheduler": scheduler} if isinstance(scheduler, str) else {})
    if scheduler is not None and not isinstance(scheduler, str):
        GH = scheduler.compute(parts[0]).result()
    else:
        GH = dask.compute(parts[0], **kw)[0]
    q = Y.shape[1]
    g = Gram(basis, q, "cholesky", chunk_size)
    T = basis.n_terms
    g.G = np.ascontiguousarray(GH[:, :T])
    g.H = np.ascontiguousarray(GH[:, T:])
    g.n_samples = int(Z.shape[0])
    return g
