"""BLAS thread limits for small matrix products.

ROM evaluations are many small products ((16 x 117) @ (117 x 1000) per RK4 stage): a
multi-threaded BLAS gains nothing there and, on a loaded 2-core machine, its spinning threads
made a 1,000-run campaign 8x slower (measured: 13 ms vs 1.4 ms per batched evaluation). Hot loops
run under ``single_blas_thread()``.
"""
from __future__ import annotations

import contextlib
from typing import Iterator

__all__ = ["single_blas_thread"]


@contextlib.contextmanager
def single_blas_thread() -> Iterator[None]:
    """Limit BLAS to one thread inside the block (no-op where threadpoolctl is missing)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield
