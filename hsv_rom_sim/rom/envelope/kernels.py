"""Compiled rate of the envelope form for the ``rigid_body_modal`` physics (numba).

A rate record for rom/kernels.py's protocol (``rate_into(rec, x, u, out)``, registered here with
``numba.extending.overload``), so sim/kernels.py's one fixed step (actuator, RK4, envelope) runs
the envelope ROM exactly as it runs the paper form. Per call, still air:

1. flow: V = |(u, v, w)|, alpha_t = acos(u / V), phi_a = atan(v / w), h = h0 - z, the fin mixes;
2. US 1976 density at h (plants/ic3x/atmosphere.py's layers), q_bar = rho V^2 / 2;
3. z = (xi - c) / hw and the loads polynomial (aeroballistic-frame coefficients) in two parts:
   each monomial is a state part (inputs 0..10: V, alpha_t, phi_a, p, q, r, h, the bending
   states) times a *held* part (inputs 11..14, the fin mixes: functions of the fins alone,
   which the fixed step holds over its four RK4 stages). ``_held_part`` evaluates the held
   parts once for the fins at hand: G (8, Es), each load's coefficient of each state feature
   (of the two classes' 720 columns of 4, the 257 that move with the fins, from 1,142 terms;
   the rest are set once); a call with the same fins (bit for bit) reuses it. Each call then takes the state
   features (rom/kernels.py's ``monomial_runs`` plan over the union of both classes' state
   parts, one feature per entry: 360) and G's products with them (2,880). Either way a call
   does the same arithmetic, so its result does not depend on what was called before;
4. rotation back to body axes by -phi_a, times q_bar S (forces) or q_bar S l (moments);
5. the rigid-body and modal equations (plants/ic3x/rigid.py), operation for operation.

**Air** (sim/air.py): the record's ``air`` (9,) holds the air of the step being taken (gusts
u_g, v_g, w_g, p_g, q_g, r_g and the NED wind); steps 1-4 then use the air-relative velocity
(u, v, w) - (u_g, v_g, w_g) - C_bn wind and rates (p, q, r) - (p_g, q_g, r_g), as
plants/ic3x/rigid.py's ``air_relative``; step 5 the inertial ones. All zero (the model's own
record, never written): the still-air arithmetic exactly. The fixed step gives a run in moving
air its own copy of the record (``with_air``), so the model's record never holds a stale gust.

**Vehicle** (plants/flow.py's VehicleDispersion, packed by :func:`vehicle_rows` as (23,) rows:
mass scale, Ixx/Iyy/Izz scales, CG offset (3,) [m], coefficient scales (8,), biases (8,)): the
coefficients become k C + b before step 4, the moments are moved to the CG (M - d x F) and the
mass and inertias scaled in step 5, as rigid.py's ``rates_thrust`` and ``disperse_loads``. An
empty row (the record's ``veh``, and a batch without a dispersion) is the nominal arithmetic.

**Flow guard** (``flow_into``, the fixed step's compiled envelope check): the flow variables of
plants/ic3x/rigid.py's ``flow_point`` (V, alpha, beta, p, q, r, h, the bending states, the fin
mixes P Y R S; from the inertial velocities, as the guard takes them), in its scalar arithmetic.

The numpy model (model.py) computes the same quantities through ``alpha, beta`` and agrees with
this to rounding (a test, 1e-12 relative).
"""
from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba import njit, prange
from numba.extending import overload

from ...util.jit import kernel_cache
from ..kernels import as_record, flow_into, rate_into
from .records import (HELD_FROM, I_BK0, I_BK1, I_C0, I_C1, I_EF, I_ES, I_GA0, I_GA1, I_K0, I_K1, I_NB0, I_NB1,
                      I_O, I_TB0, I_TB1, P_CENTER, P_HMIX, P_IHW, P_LAY, P_PRM, VEHICLE_WIDTH, W_CL, W_FEAT, W_KEY,
                      W_Z, EnvRate, batch_args, env_rate, vehicle_rows, with_air)

__all__ = ["EnvRate", "env_rate", "rate_point", "rates_batch", "with_air", "vehicle_rows", "VEHICLE_WIDTH"]

with kernel_cache():
    @njit(cache=True)
    def _features(plan, p0, n, work, zoff, foff):  # pragma: no cover - compiled
        # plan[p0:p0 + n] uint32 source << 8 | input: work[foff + i] = z[input] * work[foff + source]
        # (z at work[zoff:]; entry 0: the constant 1); every monomial's suffix comes before it,
        # so one pass in order fills them all. The loads' indexes are unsigned (no negative-index
        # fix-up: 1.35 -> 0.84 us for 1,672 features)
        zo = np.uint64(zoff)
        fo = np.uint64(foff)
        work[foff] = 1.0
        for i in range(1, n):
            c = plan[p0 + i]
            work[foff + i] = work[zo + (c & np.uint32(255))] * work[fo + (c >> np.uint32(8))]

    @njit(cache=True, fastmath={"reassoc", "contract"})
    def _dot(G, work, foff, coff, idx, ooff):  # pragma: no cover - compiled
        # cl[o] = G feat for G (k, E) row-major, feat at work[foff:], cl at work[coff:], o at
        # idx[ooff:]: four rows per pass over feat (the sums vectorise along the features), then
        # any rest one at a time
        k, E = G.shape
        i = 0
        while i + 4 <= k:
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            s3 = 0.0
            for e in range(E):
                f = work[foff + e]
                s0 += G[i, e] * f
                s1 += G[i + 1, e] * f
                s2 += G[i + 2, e] * f
                s3 += G[i + 3, e] * f
            work[coff + idx[ooff + i]] = s0
            work[coff + idx[ooff + i + 1]] = s1
            work[coff + idx[ooff + i + 2]] = s2
            work[coff + idx[ooff + i + 3]] = s3
            i += 4
        while i < k:
            s0 = 0.0
            for e in range(E):
                s0 += G[i, e] * work[foff + e]
            work[coff + idx[ooff + i]] = s0
            i += 1

    @njit(cache=True)
    def _terms(ga, bk, tb, C, ffeat, G, r0):  # pragma: no cover - compiled
        # G[r0 + j, a] = sum of C[t, j] * ffeat[tb[t]] over the terms t of state feature a, in
        # order; every entry written once, from a register. The groups come by size, so the
        # innermost loop's trip count changes once per size, not per group (a data-dependent
        # trip count per group mispredicts its exit: 5.7 against 1.2 us for a class). C (T, k),
        # bk (B, 2): (number of groups, size)
        k = C.shape[1]
        g = 0
        t = 0
        for i in range(bk.shape[0]):
            L = bk[i, 1]
            for _ in range(bk[i, 0]):
                a = ga[g]
                if k == 4:               # the IC3X classes: four sums in registers
                    s0 = 0.0
                    s1 = 0.0
                    s2 = 0.0
                    s3 = 0.0
                    for m in range(t, t + L):
                        f = ffeat[tb[m]]
                        s0 += C[m, 0] * f
                        s1 += C[m, 1] * f
                        s2 += C[m, 2] * f
                        s3 += C[m, 3] * f
                    G[r0, a] = s0
                    G[r0 + 1, a] = s1
                    G[r0 + 2, a] = s2
                    G[r0 + 3, a] = s3
                else:
                    for j in range(k):
                        s = 0.0
                        for m in range(t, t + L):
                            s += C[m, j] * ffeat[tb[m]]
                        G[r0 + j, a] = s
                g += 1
                t += L

    @njit(cache=True)
    def _class_terms(idx, coef, ffeat, G, i_ga, i_bk, i_nb, i_tb, i_c, k, r0):  # pragma: no cover - compiled
        # one class's _terms, its arrays as views of idx and coef (rom/envelope/records.py)
        nb = idx[i_nb]
        bk = idx[idx[i_bk]:idx[i_bk] + 2 * nb].reshape((nb, 2))
        ng = 0
        T = 0
        for i in range(nb):
            ng += bk[i, 0]
            T += bk[i, 0] * bk[i, 1]
        tb = idx[idx[i_tb]:idx[i_tb] + T]
        C = coef[idx[i_c]:idx[i_c] + T * k].reshape((T, k))
        _terms(idx[idx[i_ga]:idx[i_ga] + ng], bk, tb, C, ffeat, G, r0)

    @njit(cache=True)
    def _rebuild(plan, idx, coef, work, G):  # pragma: no cover - compiled
        # the held features at the fin mixes z[HELD_FROM:], then G from both classes' terms
        Es = idx[I_ES]
        ff = W_FEAT + Es
        _features(plan, Es, idx[I_EF], work, W_Z, ff)
        ffeat = work[ff:ff + idx[I_EF]]
        _class_terms(idx, coef, ffeat, G, I_GA0, I_BK0, I_NB0, I_TB0, I_C0, idx[I_K0], 0)
        _class_terms(idx, coef, ffeat, G, I_GA1, I_BK1, I_NB1, I_TB1, I_C1, idx[I_K1], idx[I_K0])

    @njit(cache=True, inline="always")
    def _held_part(rec, work, G):  # pragma: no cover - compiled
        # G: the loads' coefficients of the state features at the held inputs z[HELD_FROM:]
        # (the fin mixes), rebuilt only when those differ from the ones it was built for (bit
        # for bit: a signed zero or a NaN rebuilds; the key is NaN until the first build), so the
        # four RK4 stages of a step build it once; the result never depends on whether it was
        # rebuilt (the same arithmetic)
        same = True
        for i in range(4):
            v = work[W_Z + HELD_FROM + i]
            k = work[W_KEY + i]
            if not (v == k and math.copysign(1.0, v) == math.copysign(1.0, k)):
                same = False
        if not same:
            _rebuild(rec.plan, rec.idx, rec.coef, work, G)
            for i in range(4):
                work[W_KEY + i] = work[W_Z + HELD_FROM + i]

    @njit(cache=True, inline="always")
    def _env_flow_into(rec, x, u, w):  # pragma: no cover - compiled
        # plants/ic3x/rigid.py RigidBodyModal.flow_point, operation for operation
        u_ = x[0]
        v_ = x[1]
        w_ = x[2]
        V = math.sqrt(u_ * u_ + v_ * v_ + w_ * w_)
        w[0] = V
        w[1] = math.atan(w_ / u_) if u_ != 0.0 else math.copysign(math.pi / 2, w_)
        w[2] = math.asin(v_ / V) if V > 0.0 and abs(v_) <= V else math.nan
        w[3] = x[3]
        w[4] = x[4]
        w[5] = x[5]
        w[6] = rec.par[P_PRM + 9] - x[8]
        for i in range(4):
            w[7 + i] = x[12 + i]
        f1 = u[0]
        f2 = u[1]
        f3 = u[2]
        f4 = u[3]
        w[11] = 0.5 * (f1 + f2 + f3 + f4)
        w[12] = 0.5 * (-f1 + f2 - f3 + f4)
        w[13] = 0.5 * (f1 + f2 - f3 - f4)
        w[14] = 0.5 * (f1 - f2 - f3 + f4)

    @njit(cache=True, inline="always")
    def _env_rate_into(rec, x, u, out):  # pragma: no cover - compiled
        _env_rate_buf(rec, x, u, rec.air, rec.veh, out, rec.work, rec.G)

    @njit(cache=True, parallel=True)
    def _env_rates_batch(rec, X, U, A, V, out, nch):  # pragma: no cover - compiled
        # row by row, the single-point arithmetic (a batch equals its rows flown alone, bit for
        # bit), in nch contiguous chunks of rows across numba's threads, each with its own buffers
        N = X.shape[0]
        for c in prange(nch):
            _env_rows(rec, X, U, A, V, out, c * N // nch, (c + 1) * N // nch)

    @njit(cache=True)
    def _env_rates_rows(rt, X, U, A, V, out):  # pragma: no cover - compiled
        # _env_rates_batch on one thread, the record as the plain tuple (rom/kernels.record_args):
        # the ahead-of-time build's batch entry (sim/aot_build.py), the same bits row by row
        _env_rows(as_record(rt), X, U, A, V, out, 0, X.shape[0])

    @njit(cache=True, inline="always")
    def _env_rows(rec, X, U, A, V, out, lo, hi):  # pragma: no cover - compiled
        # rows lo..hi-1 with work buffers of their own; air and vehicle rows (1, .) broadcast
        work = np.zeros(rec.work.size)
        work[W_KEY:W_KEY + 4] = np.nan   # as the record's: G's moving columns not built yet
        G = rec.G.copy()                 # the fixed columns (the moving ones built at row lo)
        for i in range(lo, hi):
            _env_rate_buf(rec, X[i], U[i], A[i if A.shape[0] > 1 else 0], V[i if V.shape[0] > 1 else 0],
                          out[i], work, G)

    @njit(cache=True, inline="always")
    def _env_rate_buf(rec, x, u, air, veh, out, work, G):  # pragma: no cover - compiled
        par = rec.par
        m = par[P_PRM]
        Ixx = par[P_PRM + 1]
        Iyy = par[P_PRM + 2]
        Izz = par[P_PRM + 3]
        g = par[P_PRM + 4]
        thrust = par[P_PRM + 5]
        om = par[P_PRM + 6]
        ze = par[P_PRM + 7]
        mgen = par[P_PRM + 8]
        h0 = par[P_PRM + 9]
        sref = par[P_PRM + 10]
        lref = par[P_PRM + 11]
        uu = x[0]
        vv = x[1]
        ww = x[2]
        p = x[3]
        q = x[4]
        r = x[5]
        sf = np.sin(x[9])
        st = np.sin(x[10])
        sp = np.sin(x[11])
        cf = np.cos(x[9])
        ct = np.cos(x[10])
        cp = np.cos(x[11])
        moving = False
        for i in range(9):
            if air[i] != 0.0:
                moving = True
        if moving:                       # air-relative (plants/ic3x/rigid.py air_relative)
            wn = air[6]
            we = air[7]
            wd = air[8]
            sfst = sf * st
            cfst = cf * st
            ua = uu - air[0] - (ct * cp * wn + ct * sp * we - st * wd)
            va = vv - air[1] - ((sfst * cp - cf * sp) * wn + (sfst * sp + cf * cp) * we + sf * ct * wd)
            wa = ww - air[2] - ((cfst * cp + sf * sp) * wn + (cfst * sp - sf * cp) * we + cf * ct * wd)
            pa = p - air[3]
            qa = q - air[4]
            ra = r - air[5]
        else:
            ua = uu
            va = vv
            wa = ww
            pa = p
            qa = q
            ra = r
        V = np.sqrt(ua * ua + va * va + wa * wa)
        h = h0 - x[8]
        H = 6356766.0 * h / (6356766.0 + h)
        j = 0                            # the layer: the last whose base H reaches (as the
        for i in range(1, 3):            # plant's loop, which overwrites), computed once
            if H >= par[P_LAY + 4 * i]:
                j = i
        ly = P_LAY + 4 * j
        if j == 0:
            Tk = par[ly + 1]
            pr = par[ly + 2] * np.exp(-9.80665 * (H - par[ly]) / (287.05287 * par[ly + 1]))
        else:
            Tk = par[ly + 1] + par[ly + 3] * (H - par[ly])
            pr = par[ly + 2] * (par[ly + 1] / Tk) ** (9.80665 / (287.05287 * par[ly + 3]))
        rho = pr / (287.05287 * Tk)
        qb = 0.5 * rho * V * V
        z = W_Z
        work[z] = (V - par[P_CENTER]) * par[P_IHW]
        work[z + 1] = (np.arccos(ua / V) - par[P_CENTER + 1]) * par[P_IHW + 1]
        work[z + 2] = (np.arctan(va / wa) - par[P_CENTER + 2]) * par[P_IHW + 2]
        work[z + 3] = (pa - par[P_CENTER + 3]) * par[P_IHW + 3]
        work[z + 4] = (qa - par[P_CENTER + 4]) * par[P_IHW + 4]
        work[z + 5] = (ra - par[P_CENTER + 5]) * par[P_IHW + 5]
        work[z + 6] = (h - par[P_CENTER + 6]) * par[P_IHW + 6]
        for i in range(4):
            work[z + 7 + i] = (x[12 + i] - par[P_CENTER + 7 + i]) * par[P_IHW + 7 + i]
        for i in range(4):
            hm = P_HMIX + 4 * i
            mix = par[hm] * u[0] + par[hm + 1] * u[1] + par[hm + 2] * u[2] + par[hm + 3] * u[3]
            work[z + 11 + i] = (mix - par[P_CENTER + 11 + i]) * par[P_IHW + 11 + i]
        _held_part(rec, work, G)
        idx = rec.idx
        _features(rec.plan, 0, idx[I_ES], work, W_Z, W_FEAT)
        _dot(G, work, W_FEAT, W_CL, idx, idx[I_O])
        cl = W_CL
        dispersed = veh.size > 0
        if dispersed:                    # coefficient scales and biases (learning frame)
            for i in range(8):
                work[cl + i] = work[cl + i] * veh[7 + i] + veh[15 + i]
            m = m * veh[0]
            Ixx = Ixx * veh[1]
            Iyy = Iyy * veh[2]
            Izz = Izz * veh[3]
        vw = np.sqrt(va * va + wa * wa)
        ca = wa / vw
        sa = va / vw
        for k in range(3):
            i = 1 if k == 0 else (4 if k == 1 else 6)
            a = work[cl + i]
            b = work[cl + i + 1]
            work[cl + i] = a * ca + b * sa
            work[cl + i + 1] = -a * sa + b * ca
        sF = qb * sref
        sM = sF * lref
        X_ = work[cl + 0] * sF
        Y_ = work[cl + 1] * sF
        Z_ = work[cl + 2] * sF
        L_ = work[cl + 3] * sM
        M_ = work[cl + 4] * sM
        N_ = work[cl + 5] * sM
        Q1 = work[cl + 6] * sM
        Q2 = work[cl + 7] * sM
        if dispersed:                    # moments about the shifted CG: M - d x F
            dx = veh[4]
            dy = veh[5]
            dz = veh[6]
            L_ = L_ - (dy * Z_ - dz * Y_)
            M_ = M_ - (dz * X_ - dx * Z_)
            N_ = N_ - (dx * Y_ - dy * X_)
        out[0] = r * vv - q * ww - g * st + (X_ + thrust) / m
        gct = g * ct
        out[1] = p * ww - r * uu + gct * sf + Y_ / m
        out[2] = q * uu - p * vv + gct * cf + Z_ / m
        out[3] = (L_ + (Iyy - Izz) * q * r) / Ixx
        out[4] = (M_ + (Izz - Ixx) * r * p) / Iyy
        out[5] = (N_ + (Ixx - Iyy) * p * q) / Izz
        sfst = sf * st
        cfst = cf * st
        out[6] = uu * ct * cp + vv * (sfst * cp - cf * sp) + ww * (cfst * cp + sf * sp)
        out[7] = uu * ct * sp + vv * (sfst * sp + cf * cp) + ww * (cfst * sp - sf * cp)
        out[8] = -uu * st + (vv * sf + ww * cf) * ct
        qs = q * sf + r * cf
        out[9] = p + qs * st / ct
        out[10] = q * cf - r * sf
        out[11] = qs / ct
        out[12] = x[14]
        out[13] = x[15]
        out[14] = Q1 / mgen - (2 * ze * om) * x[14] - (om * om) * x[12]
        out[15] = Q2 / mgen - (2 * ze * om) * x[15] - (om * om) * x[13]

    # numba's stubs list no "cache" in overload's jit_options (_JITOptions), which jit() takes
    @overload(rate_into, jit_options={"cache": True})  # type: ignore[typeddict-unknown-key]
    def _rate_into_env(rec, x, u, out):  # pragma: no cover - compile-time dispatch
        if getattr(rec, "instance_class", None) is EnvRate:
            def impl(rec, x, u, out):
                _env_rate_into(rec, x, u, out)
            return impl
        return None

    @overload(flow_into, jit_options={"cache": True})  # type: ignore[typeddict-unknown-key]
    def _flow_into_env(rec, x, u, w):  # pragma: no cover - compile-time dispatch
        if getattr(rec, "instance_class", None) is EnvRate:
            def impl(rec, x, u, w):
                _env_flow_into(rec, x, u, w)
            return impl
        return None

    @njit(cache=True)
    def _rate_point(rec, x, u):  # pragma: no cover - compiled
        out = np.empty(x.shape[0])
        rate_into(rec, x, u, out)
        return out


def rates_batch(rec: Any, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
                vehicle: np.ndarray | None = None) -> np.ndarray:
    """x_dot (N, 16) at states X (N, 16), fins U (N, 4), air (N, 9) or (9,) (None: still) and
    packed vehicles (N, 23) or (1, 23) (:func:`vehicle_rows`; None: nominal), row by row in one
    compiled call: each row the same bits as :func:`rate_point` at that row."""
    X, U, A, V = batch_args(X, U, air, vehicle)
    out = np.empty(X.shape)
    _env_rates_batch(rec, X, U, A, V, out, max(1, min(X.shape[0], 4 * numba.get_num_threads())))
    return out


def rate_point(rec: Any, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x_dot (16,) at one point from Python: one compiled call."""
    return _rate_point(rec, np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float))
