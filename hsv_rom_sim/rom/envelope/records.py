"""The envelope form's rate record (rom/records.py), without numba: built and registered here so
that a process stepping with kernels built ahead of time (util/aot.py) never loads numba; its
compiled evaluation is rom/envelope/kernels.py."""
from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

from ...plants.ic3x.rigid import FLOW_NAMES
from ..records import monomial_runs, register_flow_names, register_record

__all__ = ["EnvRate", "HELD_FROM", "env_rate", "held_key", "with_air", "vehicle_rows", "batch_args", "VEHICLE_WIDTH"]

#: The width of a packed vehicle row (:func:`vehicle_rows`).
VEHICLE_WIDTH = 23

#: The polynomial inputs from this index on (the fin mixes P, Y, R, S) are functions of the fins
#: alone, which the fixed step holds over its four RK4 stages (sim/integrators.py).
HELD_FROM = 11

#: Offsets in the record's ``par`` (float64, P_SIZE): prm (12: m, Ixx, Iyy, Izz, g, thrust,
#: omega, zeta, M_gen, h0, S_ref, l_ref), the atmosphere's 3 layers (3, 4) and the fin mix (4, 4)
#: row-major, the polynomial-input map center and inv_hw (15 each).
P_PRM, P_LAY, P_HMIX, P_CENTER, P_IHW, P_SIZE = 0, 12, 24, 40, 55, 70
#: Offsets in ``work`` (float64, a work buffer): the fin mixes the held part was built for (4; NaN
#: until it is built, which no fins equal), z (15), the loads cl (8), the state features (Es), the
#: held (Ef).
W_KEY, W_Z, W_CL, W_FEAT = 0, 4, 19, 27
#: The header of ``idx`` (int64): Es, Ef, k0, k1, where o (k0 + k1: the loads the classes fill)
#: starts, and per class c (0, 1) where its ga, its bk (B, 2) start, B, where its tb (T)
#: starts in idx and its coefficients (T, k) in ``coef``.
(I_ES, I_EF, I_K0, I_K1, I_O, I_GA0, I_BK0, I_NB0, I_TB0, I_C0,
 I_GA1, I_BK1, I_NB1, I_TB1, I_C1, I_HEAD) = range(16)

#: The envelope form's compiled rate. The loads polynomial in parts: every monomial is a *state
#: part* (inputs 0..10) times a *held part* (inputs 11..14). plan (Es + Ef,) uint32: the feature
#: plans of the two parts' suffix closures over both classes (source feature << 8 | input,
#: rom/kernels.monomial_runs expanded; feature 0 the constant 1), the held part's from Es on.
#: G (k0 + k1, Es): the loads' coefficients of the state features at the held inputs of
#: work[W_KEY:W_KEY + 4]. Its columns that do not move with the fins (no term with a held feature
#: other than 1) are set here once; for the others, a class's terms (one per state and held
#: feature pair) come grouped by state feature, the groups ordered by their size: ga the groups'
#: state features, bk (B, 2) (number of groups, their size) of each size, tb (T) the terms' held
#: features (in ``idx``), their coefficients (T, k) row-major (output scale folded in) in
#: ``coef``. air (9,) the air of the step; veh (0,) the nominal vehicle (or a packed row). Few
#: arrays on purpose: numba counts a reference to every array a compiled function takes (an
#: atomic add and subtract each, per call), which took 0.8 of 1.3 us a rate with 24 arrays.
EnvRate = namedtuple("EnvRate", ["par", "coef", "idx", "plan", "work", "G", "air", "veh"])


def _feature_plan(ex: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """monomial_runs(ex) expanded to one uint32 entry per feature (source << 8 | input), the
    feature index of each row of ``ex`` and the feature count."""
    runs, pos, E = monomial_runs(ex)
    plan = np.zeros(E, dtype=np.uint32)
    for dst, src, var, ln in runs:
        plan[dst:dst + ln] = (np.arange(src, src + ln, dtype=np.uint32) << 8) | var
    return plan, pos, E


def env_rate(prm: np.ndarray, lay: np.ndarray, hmix: np.ndarray, center: np.ndarray,
             inv_hw: np.ndarray, classes: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Any:
    """The record from two classes (outputs (k,), monomial exponents (T, 15), coefficients
    (k, T) with the output scale folded in; repeated monomials are summed)."""
    if len(classes) != 2:
        raise ValueError("envelope kernel: two parity classes expected")
    exs = [np.asarray(ex, dtype=np.int64) for _, ex, _ in classes]
    allex = np.vstack(exs)
    if allex.shape[1] != HELD_FROM + 4:
        raise ValueError(f"envelope kernel: {HELD_FROM + 4} polynomial inputs expected (the last 4 the fin mixes), "
                         f"got {allex.shape[1]}")
    state, held = allex.copy(), allex.copy()
    state[:, HELD_FROM:] = 0
    held[:, :HELD_FROM] = 0
    splan, spos, Es = _feature_plan(state)
    fplan, fpos, Ef = _feature_plan(held)
    if max(Es, Ef) >= 1 << 16:
        raise ValueError(f"envelope kernel: at most 2**16 features a part, got {Es} and {Ef}")
    terms, static = [], []
    off = 0
    for (outs, _, coef), ex in zip(classes, exs):
        key = spos[off:off + ex.shape[0]] * Ef + fpos[off:off + ex.shape[0]]
        off += ex.shape[0]
        uk, inv = np.unique(key, return_inverse=True)   # one term per (state, held) pair
        Ct = np.zeros((uk.size, coef.shape[0]))
        np.add.at(Ct, inv, np.asarray(coef, dtype=float).T)
        a, b = uk // Ef, uk % Ef
        dyn = np.zeros(Es, dtype=bool)                  # the state features whose coefficient
        dyn[a[b != 0]] = True                           # moves with the fins; the others' G
        fixed = ~dyn[a]                                 # columns are their b = 0 terms (1 x C,
        static.append((a[fixed], Ct[fixed]))            # exactly), set here once
        a, b, Ct = a[~fixed], b[~fixed], Ct[~fixed]
        size = np.bincount(a, minlength=Es)
        dg = np.flatnonzero(dyn)
        groups = dg[np.argsort(size[dg], kind="stable")]  # the moving features by their term count
        rank = np.zeros(Es, dtype=np.int64)
        rank[groups] = np.arange(groups.size)
        order = np.argsort(rank[a], kind="stable")      # the terms group by group, each in b's order
        L, ng = np.unique(size[groups], return_counts=True)
        terms.append((groups, np.stack([ng, L], axis=1).ravel(), b[order], Ct[order]))
    o = np.concatenate([np.asarray(outs, dtype=np.int64) for outs, _, _ in classes])
    head = np.zeros(I_HEAD, dtype=np.int64)
    head[[I_ES, I_EF, I_K0, I_K1, I_O]] = Es, Ef, terms[0][3].shape[1], terms[1][3].shape[1], I_HEAD
    parts, at, cat = [head, o], I_HEAD + o.size, 0
    for (ga, bk, tb, Ct), (i_ga, i_bk, i_nb, i_tb, i_c) in zip(terms, ((I_GA0, I_BK0, I_NB0, I_TB0, I_C0),
                                                                      (I_GA1, I_BK1, I_NB1, I_TB1, I_C1))):
        head[i_ga], head[i_bk], head[i_nb], head[i_tb], head[i_c] = (at, at + ga.size, bk.size // 2,
                                                                    at + ga.size + bk.size, cat)
        parts += [ga, bk, tb]
        at += ga.size + bk.size + tb.size
        cat += Ct.size
    par = [np.asarray(v, dtype=float).ravel() for v in (prm, lay, hmix, center, inv_hw)]
    if [v.size for v in par] != [P_LAY - P_PRM, P_HMIX - P_LAY, P_CENTER - P_HMIX, P_IHW - P_CENTER, P_SIZE - P_IHW]:
        raise ValueError(f"envelope kernel: prm (12,), lay (3, 4), hmix (4, 4), center and inv_hw (15,) expected, "
                         f"got {[v.size for v in par]} values")
    G = np.zeros((o.size, Es))
    r0 = 0
    for a, Cs in static:
        G[r0:r0 + Cs.shape[1], a] = Cs.T
        r0 += Cs.shape[1]
    work = np.zeros(W_FEAT + Es + Ef)
    work[W_KEY:W_KEY + 4] = np.nan                      # G's moving columns not built yet
    return EnvRate(np.concatenate(par), np.concatenate([t[3].ravel() for t in terms]),
                   np.concatenate(parts).astype(np.int64), np.concatenate([splan, fplan]),
                   work, G, np.zeros(9), np.zeros(0))


def held_key(rec: Any) -> np.ndarray:
    """A copy of the fin mixes (4,) the record's held part G was last built for (tests read it)."""
    return rec.work[W_KEY:W_KEY + 4].copy()


register_record(EnvRate)
register_flow_names(EnvRate, FLOW_NAMES)


def vehicle_rows(vehicle: Any, n_loads: int = 8) -> np.ndarray:
    """A VehicleDispersion (plants/flow.py) packed as (N, 23) rows, or (1, 23) for one vehicle:
    mass scale, inertia scales (3,), CG offset (3,) [m], coefficient scales and biases (8,) each."""
    R = vehicle.n_runs or 1
    out = np.empty((R, VEHICLE_WIDTH))
    out[:, 0] = vehicle.mass_scale
    out[:, 1:4] = vehicle.inertia_scale
    out[:, 4:7] = vehicle.cg_offset_m
    for j, (a, nominal) in enumerate(((vehicle.coeff_scale, 1.0), (vehicle.coeff_bias, 0.0))):
        if a.size and a.shape[-1] != n_loads:
            raise ValueError(f"vehicle.{('coeff_scale', 'coeff_bias')[j]}: expected {n_loads} loads, "
                             f"got {a.shape[-1]}")
        out[:, 7 + 8 * j:15 + 8 * j] = a if a.size else nominal
    return out


def batch_args(X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
               vehicle: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The arrays a compiled batch of rates takes (rom/envelope/kernels.py's ``rates_batch``, the
    ahead-of-time build's ``rates_r<n>``): X (N, 16), U (N, 4), air (N or 1, 9) and packed
    vehicles (N or 1, 23) or (1, 0), C-contiguous float64; checked (the error names the field)."""
    X = np.ascontiguousarray(X, dtype=float)
    U = np.ascontiguousarray(U, dtype=float)
    A = np.zeros((1, 9)) if air is None else np.ascontiguousarray(np.atleast_2d(air), dtype=float)
    if A.shape[0] not in (1, X.shape[0]) or A.shape[1] != 9:
        raise ValueError(f"air: expected (9,) or ({X.shape[0]}, 9), got {A.shape}")
    V = np.zeros((1, 0)) if vehicle is None else np.ascontiguousarray(vehicle, dtype=float)
    if V.ndim != 2 or V.shape[0] not in (1, X.shape[0]) or V.shape[1] not in (0, VEHICLE_WIDTH):
        raise ValueError(f"vehicle: expected packed rows ({X.shape[0]} or 1, {VEHICLE_WIDTH}), got {V.shape}")
    return X, U, A, V


def with_air(rec: Any) -> Any:
    """A copy of ``rec`` with its own ``air`` buffer (the model's data and work buffers shared):
    the record a run in moving air writes its air into."""
    return rec._replace(air=np.zeros(9))
