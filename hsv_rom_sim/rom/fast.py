"""Compiled single-point evaluation of 1-step models (optional: the ``fast`` extra, numba).

The numpy fast path of :meth:`RomModel.rate` is about eight numpy calls, each ~0.5 us of
dispatch on a 16 x 117 model, so it cannot go below ~4 us; a real-time step at 1 kHz calls it
four times. This module compiles the same arithmetic into one function: z_i = (w_k(i) - c_i) / h_i
(eq. 12's d~ inputs mapped to [-1, 1]), the monomial features, then x_dot = C feat. It evaluates
the model's exact monomial form, the same polynomial as the numpy path (they agree to rounding).
Without numba, or with ``HSV_ROM_SIM_NO_JIT=1``, nothing here is used and the numpy path serves.

Features are built as *runs* (:func:`monomial_runs`): every monomial is its first (lowest-index)
variable times the monomial of its remaining factors, and in graded lexicographic order the
monomials of degree k that start with variable i are z_i times a contiguous block of degree
k - 1 monomials, so ``feat[dst:dst+len] = z[var] * feat[src:src+len]`` fills them in one vector
loop (a complete cubic in 18 variables is 54 runs for 1,330 terms). The
matrix-vector product x_dot = C feat is blocked eight rows at a time and compiled with
reassociation allowed (``fastmath={'reassoc', 'contract'}``, never 'nnan'/'ninf', so NaN and Inf
still propagate): the sums are vectorised and agree with the numpy path to rounding (1e-13
relative), and are the same on every call of the same build.
"""
from __future__ import annotations

import math
import os
from typing import Callable

import numpy as np

__all__ = ["jit_available", "build_rate_1step", "monomial_runs", "actuator_params", "step_params"]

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
    closure = {()}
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


def _kernel():
    """(rate, whole-run and whole-step kernels), compiled once per process (cached on disk)."""
    global _KERNEL
    if _KERNEL is None:
        from numba import njit

        @njit(cache=True, fastmath={"reassoc", "contract"})
        def matvec(C, feat, out):  # pragma: no cover - jitted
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

        @njit(cache=True)
        def eval_into(x, u, ci, cf, C, z, feat, out):  # pragma: no cover - jitted
            # ci = [d, R, idx (d), runs (R x 4)]; cf = [center (d), inv_hw (d)]; C (q, E);
            # z (d), feat (E): work arrays
            d, R = ci[0], ci[1]
            n = x.shape[0]
            for i in range(d):
                k = ci[2 + i]
                v = x[k] if k < n else u[k - n]
                z[i] = (v - cf[i]) * cf[d + i]
            feat[0] = 1.0
            ro = 2 + d
            for r in range(R):
                dst = ci[ro + 4 * r]
                src = ci[ro + 4 * r + 1]
                zv = z[ci[ro + 4 * r + 2]]
                ln = ci[ro + 4 * r + 3]
                a = feat[src:src + ln]                 # views: the loop vectorises (a runtime
                b = feat[dst:dst + ln]                 # overlap check instead of none at all)
                for j in range(ln):
                    b[j] = zv * a[j]
            matvec(C, feat, out)

        @njit(cache=True)
        def rate_1step(x, u, ci, cf, C, z, feat):  # pragma: no cover - jitted
            out = np.empty(C.shape[0])
            eval_into(x, u, ci, cf, C, z, feat, out)
            return out

        @njit(cache=True)
        def rk4_1step(x, u, dt, ci, cf, C, z, feat):  # pragma: no cover - jitted
            # the classical RK4 step of sim.integrators.rk4_step, operation for operation
            n = x.shape[0]
            k1 = np.empty(n)
            k2 = np.empty(n)
            k3 = np.empty(n)
            k4 = np.empty(n)
            xs = np.empty(n)
            h2 = 0.5 * dt
            eval_into(x, u, ci, cf, C, z, feat, k1)
            for i in range(n):
                xs[i] = x[i] + h2 * k1[i]
            eval_into(xs, u, ci, cf, C, z, feat, k2)
            for i in range(n):
                xs[i] = x[i] + h2 * k2[i]
            eval_into(xs, u, ci, cf, C, z, feat, k3)
            for i in range(n):
                xs[i] = x[i] + dt * k3[i]
            eval_into(xs, u, ci, cf, C, z, feat, k4)
            c = dt / 6.0
            for i in range(n):
                xs[i] = x[i] + c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
            return xs

        @njit(cache=True)
        def actuate(fins, cmd, L, lag, r, new):  # pragma: no cover - jitted
            # sim.actuator.FinActuator.step, operation for operation: clip to L, lag factor
            # (lag < 0: none), rate clip r = R dt; inf switches a limit off; NaN passes through
            for i in range(fins.shape[0]):
                t = cmd[i]
                if t < -L:
                    t = -L
                elif t > L:
                    t = L
                delta = t - fins[i]
                if lag >= 0.0:
                    delta *= lag
                if delta < -r:
                    delta = -r
                elif delta > r:
                    delta = r
                new[i] = fins[i] + delta

        @njit(cache=True)
        def finite_sum(x):  # pragma: no cover - jitted
            s = 0.0
            for i in range(x.shape[0]):
                s += x[i]
            return np.isfinite(s)

        @njit(cache=True)
        def rk4_run(x0, fins0, cmds, dt, L, lag, r, ci, cf, C, z, feat, X, F, FR):  # pragma: no cover
            # a whole fixed-step run: per step the actuator, then rk4_1step with the fins held;
            # stops before a step whose state is not finite. Returns the number of steps taken;
            # X, F, FR rows 1..steps are written.
            K, m = cmds.shape
            n = x0.shape[0]
            x = x0.copy()
            fins = fins0.copy()
            new = np.empty(m)
            for k in range(K):
                actuate(fins, cmds[k], L, lag, r, new)
                xn = rk4_1step(x, new, dt, ci, cf, C, z, feat)
                if not finite_sum(xn):
                    return k
                for i in range(n):
                    X[k + 1, i] = xn[i]
                for i in range(m):
                    F[k + 1, i] = new[i]
                    FR[k + 1, i] = (new[i] - fins[i]) / dt
                    fins[i] = new[i]
                x = xn
            return K

        @njit(cache=True)
        def sim_step(x, fins, cmd, prm, eidx, ci, cf, C, z, feat):  # pragma: no cover - jitted
            # one FixedStepSim step: actuator, RK4, finiteness, envelope. prm = [dt, L, lag, r,
            # lo_all (n+m), hi_all (n+m), lo (d), hi (d)] (see step_params); eidx (d,) indexes
            # the envelope variables in [x; fins]. Returns (x', fins', fin_rate, code, status
            # int8 (d,), outside count): code 0 inside, 1 outside, 2 x' not finite.
            n = x.shape[0]
            m = fins.shape[0]
            d = eidx.shape[0]
            dt = prm[0]
            new = np.empty(m)
            actuate(fins, cmd, prm[1], prm[2], prm[3], new)
            xn = rk4_1step(x, new, dt, ci, cf, C, z, feat)
            fr = np.empty(m)
            for i in range(m):
                fr[i] = (new[i] - fins[i]) / dt
            st = np.zeros(d, dtype=np.int8)
            if not finite_sum(xn):
                return xn, new, fr, 2, st, 0
            w = n + m
            lo, hi = 4, 4 + w
            code = 0
            for i in range(n):
                if not (xn[i] >= prm[lo + i] and xn[i] <= prm[hi + i]):
                    code = 1
            for i in range(m):
                if not (new[i] >= prm[lo + n + i] and new[i] <= prm[hi + n + i]):
                    code = 1
            nout = 0
            if code == 1:                # Envelope.status: -1 below lo, +1 above hi or NaN
                elo, ehi = 4 + 2 * w, 4 + 2 * w + d
                for k in range(d):
                    j = eidx[k]
                    v = xn[j] if j < n else new[j - n]
                    s = 0
                    if not (v <= prm[ehi + k]):
                        s += 1
                    if v < prm[elo + k]:
                        s -= 1
                    st[k] = s
                    if s != 0:
                        nout += 1
            return xn, new, fr, code, st, nout

        _KERNEL = (rate_1step, rk4_run, sim_step)
    return _KERNEL


def actuator_params(actuator, dt: float) -> tuple[float, float, float]:
    """(L, lag, r) of a :class:`~hsv_rom_sim.sim.actuator.FinActuator` for a step of ``dt``:
    position limit [rad], lag factor 1 - exp(-dt / tau) (-1: no lag), rate limit R dt [rad]."""
    tau = actuator.time_constant_s
    lag = -math.expm1(-dt / tau) if tau > 0.0 else -1.0
    return float(actuator.position_limit_rad), lag, float(actuator.rate_limit_rad_s) * dt


def step_params(actuator, envelope, dt: float, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(prm, eidx) of the compiled step for an actuator, an envelope (or None) and ``dt``:
    prm = [dt, L, lag, r, lo_all (n+m), hi_all (n+m), lo (d), hi (d)] with the bounds of
    :class:`~hsv_rom_sim.sim.envelope.Envelope` (+-inf: unchecked), eidx its variables' indexes
    in [x; fins]."""
    L, lag, r = actuator_params(actuator, dt)
    if envelope is None:
        lo_all, hi_all = np.full(n + m, -np.inf), np.full(n + m, np.inf)
        elo = ehi = np.zeros(0)
        eidx = np.zeros(0, dtype=np.int64)
    else:
        lo_all, hi_all, elo, ehi = envelope._lo_all, envelope._hi_all, envelope.lo, envelope.hi
        eidx = np.asarray(envelope.point_index, dtype=np.int64)
    prm = np.concatenate([[float(dt), L, lag, r], lo_all, hi_all, elo, ehi]).astype(float)
    return prm, eidx


def build_rate_1step(poly_index: np.ndarray, center: np.ndarray, inv_hw: np.ndarray,
                     exponents: np.ndarray, coef: np.ndarray, n_states: int, n_inputs: int
                     ) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """rate(x (n,), u (m,)) -> (n,) of a 1-step model in monomials of z.

    exponents (T, d) and coef (n, T) are the model's exact monomial form; poly_index (d,) picks
    each polynomial input from [x; u]. Compiled on first use (cached on disk by numba).
    """
    kern, run, step = _kernel()
    idx = np.asarray(poly_index, dtype=np.int64)
    ex = np.asarray(exponents, dtype=np.int64)
    C = np.asarray(coef, dtype=float)
    T = ex.shape[0]
    if C.shape != (n_states, T):
        raise ValueError(f"coef: expected ({n_states}, {T}), got {C.shape}")
    d = idx.size
    if ex.shape[1] != d:
        raise ValueError(f"exponents: expected {d} columns (one per polynomial input), got {ex.shape[1]}")
    runs, pos, E = monomial_runs(ex)
    Ce = np.zeros((n_states, E))                           # columns in feature order; prefixes 0
    np.add.at(Ce, (slice(None), pos), C)                   # (a repeated monomial sums its columns)
    ci = np.concatenate([[d, runs.shape[0]], idx, runs.ravel()]).astype(np.int64)
    cf = np.concatenate([np.asarray(center, float), np.asarray(inv_hw, float)])
    z = np.empty(d)
    feat = np.empty(E)

    def rate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """State rates (n,) at one state x (n,) and input u (m,): compiled single-point path."""
        return kern(x, u, ci, cf, Ce, z, feat)

    def rk4_run(x0: np.ndarray, fins0: np.ndarray, cmds: np.ndarray, dt: float, actuator,
                X: np.ndarray, F: np.ndarray, FR: np.ndarray) -> int:
        """A whole fixed-step run in one call (see sim.integrators.simulate_rk4): rows 1..k of
        X (K+1, n), F, FR (K+1, m) written; returns k, the steps taken (< K: not finite)."""
        L, lag, r = actuator_params(actuator, dt)
        return run(np.asarray(x0, dtype=float), np.asarray(fins0, dtype=float),
                   np.ascontiguousarray(cmds, dtype=float), float(dt), L, lag, r,
                   ci, cf, Ce, z, feat, X, F, FR)

    def sim_step(x: np.ndarray, fins: np.ndarray, cmd: np.ndarray, prm: np.ndarray,
                 eidx: np.ndarray):
        """One FixedStepSim step in one call: (x', fins', fin_rate, code, envelope status int8
        (d,), outside count), code 0 inside, 1 outside, 2 x' not finite; ``prm``, ``eidx`` from
        :func:`step_params`."""
        return step(x, fins, cmd, prm, eidx, ci, cf, Ce, z, feat)

    rate.rk4_run = rk4_run                                 # found by simulate_rk4
    rate.sim_step = sim_step                               # found by FixedStepSim
    rate(np.zeros(n_states), np.zeros(n_inputs))          # compile (or load from the cache) now
    from ..sim.actuator import IDEAL_ACTUATOR
    rk4_run(np.zeros(n_states), np.zeros(n_inputs), np.zeros((1, n_inputs)), 1e-3, IDEAL_ACTUATOR,
            np.empty((2, n_states)), np.empty((2, n_inputs)), np.empty((2, n_inputs)))
    sim_step(np.zeros(n_states), np.zeros(n_inputs), np.zeros(n_inputs),
             *step_params(IDEAL_ACTUATOR, None, 1e-3, n_states, n_inputs))
    return rate
