"""The fixed step, compiled (numba, the ``fast`` extra): the same arithmetic as sim/integrators.py.

One step k of the package's fixed-step convention (sim/integrators.py's module docstring):
fins_k+1 = actuator(fins_k, cmd_k), x_k+1 = RK4(x_k, fins_k+1, dt), then the finiteness check and
the envelope status. Every operation matches the generic Python step operation for operation, so
the two are bit-identical (a test); the model's rate comes from a *rate record*
(``rom/kernels.py``: the compiled-rate protocol, ``rate_into(rec, x, u, out)``), so this module
knows no model form. Kernels are module-level functions with cache=True: one build on disk serves
every model (util/jit.py).

:data:`StepParams` carries what a step needs besides the state: dt, the actuator (L position limit
[rad], lag factor 1 - exp(-dt / tau) (-1: no lag), r = rate limit x dt [rad]) and the envelope
(lo_all/hi_all (n+m,) bounds over [x; fins], +-inf where unchecked; lo/hi (d,) and eidx (d,) the
checked variables and their indexes in [x; fins]) and the flow guard of an envelope-form ROM
(fcol (f,) the checked flow variables among the nflow that the record's ``flow_into`` computes,
flo/fhi (f,) their bounds; f = 0: none; a step outside it has code 1 and leaves the status to
the caller, which knows the guard's variables).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ..rom.kernels import as_record, flow_into, rate_into, rate_point, record_args
from ..util.jit import kernel_cache
from .records import StepParams

__all__ = ["StepParams", "step", "run", "rate_point", "rk4_point", "dryden_block"]

_EIDX = StepParams._fields.index("eidx")

with kernel_cache():
    @njit(cache=True)
    def _actuate(fins, cmd, L, lag, r, new):  # pragma: no cover - compiled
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
    def _finite_sum(x):  # pragma: no cover - compiled
        s = 0.0
        for i in range(x.shape[0]):
            s += x[i]
        return np.isfinite(s)

    @njit(cache=True)
    def _rk4_work(rec, x, u, dt, xs, k1, k2, k3, k4):  # pragma: no cover - compiled
        # the classical RK4 step of sim.integrators.rk4_step, operation for operation, into xs
        # (the stage rates in the work buffers k1..k4 (n,))
        n = x.shape[0]
        h2 = 0.5 * dt
        rate_into(rec, x, u, k1)
        for i in range(n):
            xs[i] = x[i] + h2 * k1[i]
        rate_into(rec, xs, u, k2)
        for i in range(n):
            xs[i] = x[i] + h2 * k2[i]
        rate_into(rec, xs, u, k3)
        for i in range(n):
            xs[i] = x[i] + dt * k3[i]
        rate_into(rec, xs, u, k4)
        c = dt / 6.0
        for i in range(n):
            xs[i] = x[i] + c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])

    @njit(cache=True)
    def _rk4_into(rec, x, u, dt, xs):  # pragma: no cover - compiled
        n = x.shape[0]
        _rk4_work(rec, x, u, dt, xs, np.empty(n), np.empty(n), np.empty(n), np.empty(n))

    @njit(cache=True)
    def _rk4(rec, x, u, dt):  # pragma: no cover - compiled
        xs = np.empty(x.shape[0])
        _rk4_into(rec, x, u, dt, xs)
        return xs

    @njit(cache=True)
    def _step(rt, pt, x, fins, cmd, xn, new, fr, st):  # pragma: no cover - compiled
        # one step into xn (n,), new, fr (m,) and the envelope status st (d,) int8; returns
        # (code, outside count): code 0 inside, 1 outside, 2 x' not finite. rt, pt: the rate
        # record and the StepParams as plain tuples (numba types a plain tuple in C, a
        # namedtuple through Python: rom/kernels.py, record_args)
        rec = as_record(rt)
        p = StepParams(*pt)
        n = x.shape[0]
        m = fins.shape[0]
        d = p.eidx.shape[0]
        dt = p.dt
        _actuate(fins, cmd, p.L, p.lag, p.r, new)
        _rk4_into(rec, x, new, dt, xn)
        for i in range(m):
            fr[i] = (new[i] - fins[i]) / dt
        for k in range(d):
            st[k] = 0
        if not _finite_sum(xn):
            return 2, 0
        code = 0
        for i in range(n):
            if not (xn[i] >= p.lo_all[i] and xn[i] <= p.hi_all[i]):
                code = 1
        for i in range(m):
            if not (new[i] >= p.lo_all[n + i] and new[i] <= p.hi_all[n + i]):
                code = 1
        nf = p.fcol.shape[0]
        if nf > 0:                   # the flow guard: the model's flow variables (NaN is outside)
            w = np.empty(p.nflow)
            flow_into(rec, xn, new, w)
            for k in range(nf):
                v = w[p.fcol[k]]
                if not (p.flo[k] <= v and v <= p.fhi[k]):
                    code = 1
        nout = 0
        if code == 1:                # Envelope.status: -1 below lo, +1 above hi or NaN
            for k in range(d):
                j = p.eidx[k]
                v = xn[j] if j < n else new[j - n]
                s = 0
                if not (v <= p.hi[k]):
                    s += 1
                if v < p.lo[k]:
                    s -= 1
                st[k] = s
                if s != 0:
                    nout += 1
        return code, nout

    @njit(cache=True)
    def _run(rt, dt, L, lag, r, x0, fins0, fr0, cmds, X, F, FR):  # pragma: no cover - compiled
        # a whole fixed-step run (no envelope policy): per step the actuator, then RK4 with the
        # fins held; stops before a step whose state is not finite. Returns the steps taken;
        # X, F, FR row 0 (x0, fins0, fr0) and rows 1..steps are written. rt: as _step; dt and
        # the actuator's L, lag, r, the StepParams fields a run uses (its arrays are the
        # envelope's: a run takes none, and numba unboxes each array argument on every call)
        rec = as_record(rt)
        K, m = cmds.shape
        n = x0.shape[0]
        for i in range(n):
            X[0, i] = x0[i]
        for i in range(m):
            F[0, i] = fins0[i]
            FR[0, i] = fr0[i]
        x = x0.copy()
        xn = np.empty(n)
        k1 = np.empty(n)             # work buffers, once per run
        k2 = np.empty(n)
        k3 = np.empty(n)
        k4 = np.empty(n)
        fins = fins0.copy()
        new = np.empty(m)
        for k in range(K):
            _actuate(fins, cmds[k], L, lag, r, new)
            _rk4_work(rec, x, new, dt, xn, k1, k2, k3, k4)
            if not _finite_sum(xn):
                return k
            for i in range(n):
                X[k + 1, i] = xn[i]
                x[i] = xn[i]
            for i in range(m):
                F[k + 1, i] = new[i]
                FR[k + 1, i] = (new[i] - fins[i]) / dt
                fins[i] = new[i]
        return K

    @njit(cache=True)
    def _dryden(Phi, G, C, x0, w, y, xn):  # pragma: no cover - compiled
        # sim.turbulence._dryden_numpy, operation for operation, run by run
        N, K, q = w.shape
        p = C.shape[0]
        x = np.empty(q)
        s = np.empty(q)
        for r in range(N):
            for i in range(q):
                x[i] = x0[r, i]
            for k in range(K):
                for i in range(p):
                    a = 0.0
                    for j in range(q):
                        if C[i, j] != 0.0:
                            a += C[i, j] * x[j]
                    y[r, k, i] = a
                for i in range(q):
                    a = 0.0
                    for j in range(q):
                        if Phi[i, j] != 0.0:
                            a += Phi[i, j] * x[j]
                    for j in range(q):
                        if G[i, j] != 0.0:
                            a += G[i, j] * w[r, k, j]
                    s[i] = a
                for i in range(q):
                    x[i] = s[i]
            for i in range(q):
                xn[r, i] = x[i]


def step(rec: Any, p: StepParams | tuple, x: np.ndarray, fins: np.ndarray, cmd: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray, int]:
    """One fixed step: (x', fins', fin_rate, code, envelope status int8 (d,), outside count);
    code 0 inside, 1 outside, 2 x' not finite. ``p``: the StepParams or ``tuple(p)``. The
    outputs are new arrays, written by the compiled step (numba boxes no arrays on return).
    ``rec``: the rate record or its plain tuple (rom/kernels.py, ``record_args``)."""
    pt = p if type(p) is tuple else tuple(p)
    xn, new, fr = np.empty(x.shape[0]), np.empty(fins.shape[0]), np.empty(fins.shape[0])
    st = np.empty(pt[_EIDX].shape[0], dtype=np.int8)
    code, nout = _step(record_args(rec), pt, x, fins, cmd, xn, new, fr, st)
    return xn, new, fr, code, st, nout


def run(rec: Any, p: StepParams | tuple, x0: np.ndarray, fins0: np.ndarray, fr0: np.ndarray,
        cmds: np.ndarray, X: np.ndarray, F: np.ndarray, FR: np.ndarray) -> int:
    """A whole fixed-step run of commands (K, m) from (x0 (n,), fins0, fin rates fr0 (m,)): row 0
    and rows 1..k of X (K+1, n), F, FR (K+1, m) written; returns k, the steps taken (< K: the
    next state was not finite). ``rec``, ``p``: the record and the StepParams or their plain
    tuples (what the compiled code takes; a caller may keep them)."""
    dt, L, lag, r = p[:4]
    return int(_run(record_args(rec), dt, L, lag, r, x0, fins0, fr0, cmds, X, F, FR))


def rk4_point(rec: Any, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """One RK4 step with u held (tests: compare with sim.integrators.rk4_step)."""
    return _rk4(rec, x, u, dt)


def dryden_block(Phi: np.ndarray, G: np.ndarray, C: np.ndarray, x0: np.ndarray, w: np.ndarray,
                 y: np.ndarray, xn: np.ndarray) -> None:
    """The Dryden filter recursion (sim.turbulence): y (N, K, p) = C x_k, x_k+1 = Phi x_k + G w_k
    for w (N, K, q); the final states into xn (N, q)."""
    _dryden(Phi, G, C, x0, w, y, xn)
