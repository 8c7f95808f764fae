"""Compiled single-point evaluation of 1-step models (optional: the ``fast`` extra, numba).

The numpy fast path of :meth:`RomModel.rate` is about eight numpy calls, each ~0.5 us of
dispatch on a 16 x 117 model, so it cannot go below ~4 us; a real-time step at 1 kHz calls it
four times. This module compiles the same arithmetic into one function: z_i = (w_k(i) - c_i) / h_i
(eq. 12's d~ inputs mapped to [-1, 1]), monomial features as products of factor indices, then
x_dot = C feat. It evaluates the model's exact monomial form, the same polynomial as the numpy
path (they agree to rounding). Without numba, or with ``HSV_ROM_SIM_NO_JIT=1``, nothing here is
used and the numpy path serves.
"""
from __future__ import annotations

import os
from typing import Callable

import numpy as np

__all__ = ["jit_available", "build_rate_1step", "factor_table"]

_KERNEL = None


def jit_available() -> bool:
    """True when numba imports and the JIT is not disabled by HSV_ROM_SIM_NO_JIT."""
    if os.environ.get("HSV_ROM_SIM_NO_JIT", "") not in ("", "0"):
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def factor_table(exponents: np.ndarray) -> np.ndarray:
    """Factor indices (T, p) of monomials with exponents (T, d): variable j repeated e_j times,
    padded with d (which indexes a constant 1); degree p = the largest total degree."""
    ex = np.asarray(exponents, dtype=np.int64)
    T, d = ex.shape
    p = max(int(ex.sum(axis=1).max()), 1)
    out = np.full((T, p), d, dtype=np.int64)
    for t in range(T):
        f = np.repeat(np.arange(d), ex[t])
        out[t, :f.size] = f
    return out


def _kernel():
    """(rate kernel, fused RK4 kernel), compiled once per process (cached on disk)."""
    global _KERNEL
    if _KERNEL is None:
        from numba import njit

        @njit(cache=True)
        def eval_into(x, u, ci, cf, work, out):  # pragma: no cover - jitted
            # ci = [q, d, T, p, idx (d), factors (T p)]; cf = [center (d), inv_hw (d), C (q T)];
            # work = [z (d + 1), feat (T)]: few arguments, since each costs dispatch time
            q, d, T, p = ci[0], ci[1], ci[2], ci[3]
            n = x.shape[0]
            for i in range(d):
                k = ci[4 + i]
                v = x[k] if k < n else u[k - n]
                work[i] = (v - cf[i]) * cf[d + i]
            work[d] = 1.0
            fo = 4 + d
            zo = d + 1
            for t in range(T):
                f = work[ci[fo + t * p]]
                for j in range(1, p):
                    f *= work[ci[fo + t * p + j]]
                work[zo + t] = f
            co = 2 * d
            for i in range(q):
                s = 0.0
                for t in range(T):
                    s += cf[co + i * T + t] * work[zo + t]
                out[i] = s

        @njit(cache=True)
        def rate_1step(x, u, ci, cf, work):  # pragma: no cover - jitted
            out = np.empty(ci[0])
            eval_into(x, u, ci, cf, work, out)
            return out

        @njit(cache=True)
        def rk4_1step(x, u, dt, ci, cf, work):  # pragma: no cover - jitted
            # the classical RK4 step of sim.integrators.rk4_step, operation for operation
            n = x.shape[0]
            k1 = np.empty(n)
            k2 = np.empty(n)
            k3 = np.empty(n)
            k4 = np.empty(n)
            xs = np.empty(n)
            h2 = 0.5 * dt
            eval_into(x, u, ci, cf, work, k1)
            for i in range(n):
                xs[i] = x[i] + h2 * k1[i]
            eval_into(xs, u, ci, cf, work, k2)
            for i in range(n):
                xs[i] = x[i] + h2 * k2[i]
            eval_into(xs, u, ci, cf, work, k3)
            for i in range(n):
                xs[i] = x[i] + dt * k3[i]
            eval_into(xs, u, ci, cf, work, k4)
            c = dt / 6.0
            for i in range(n):
                xs[i] = x[i] + c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
            return xs

        _KERNEL = (rate_1step, rk4_1step)
    return _KERNEL


def build_rate_1step(poly_index: np.ndarray, center: np.ndarray, inv_hw: np.ndarray,
                     exponents: np.ndarray, coef: np.ndarray, n_states: int, n_inputs: int
                     ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """rate(x (n,), u (m,)) -> (n,) of a 1-step model in monomials of z.

    exponents (T, d) and coef (n, T) are the model's exact monomial form; poly_index (d,) picks
    each polynomial input from [x; u]. Compiled on first use (cached on disk by numba).
    """
    kern, rk4 = _kernel()
    idx = np.asarray(poly_index, dtype=np.int64)
    factors = factor_table(exponents)
    C = np.asarray(coef, dtype=float)
    T, p = factors.shape
    if C.shape != (n_states, T):
        raise ValueError(f"coef: expected ({n_states}, {T}), got {C.shape}")
    d = idx.size
    ci = np.concatenate([[n_states, d, T, p], idx, factors.ravel()]).astype(np.int64)
    cf = np.concatenate([np.asarray(center, float), np.asarray(inv_hw, float), C.ravel()])
    work = np.empty(d + 1 + T)

    def rate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State rates (n,) at one state x (n,) and input u (m,): compiled single-point path."""
        return kern(x, u, ci, cf, work)

    def rk4_step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """One classical RK4 step with u held, fused: equals sim.integrators.rk4_step(rate, ...)."""
        return rk4(x, u, dt, ci, cf, work)

    rate.rk4_step = rk4_step                               # found by FixedStepSim
    rate(np.zeros(n_states), np.zeros(n_inputs))          # compile (or load from the cache) now
    rk4_step(np.zeros(n_states), np.zeros(n_inputs), 1e-3)
    return rate
