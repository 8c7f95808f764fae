"""The envelope form's rate record (rom/records.py), without numba: built and registered here so
that a process stepping with kernels built ahead of time (util/aot.py) never loads numba; its
compiled evaluation is rom/envelope/kernels.py."""
from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

from ...plants.ic3x.rigid import FLOW_NAMES
from ..records import monomial_runs, register_flow_names, register_record

__all__ = ["EnvRate", "HELD_FROM", "env_rate", "with_air", "vehicle_rows", "batch_args", "VEHICLE_WIDTH"]

#: The width of a packed vehicle row (:func:`vehicle_rows`).
VEHICLE_WIDTH = 23

#: The polynomial inputs from this index on (the fin mixes P, Y, R, S) are functions of the fins
#: alone, which the fixed step holds over its four RK4 stages (sim/integrators.py).
HELD_FROM = 11

#: prm (12,): m, Ixx, Iyy, Izz, g, thrust, omega, zeta, M_gen, h0, S_ref, l_ref; lay (3, 4) the
#: atmosphere layers; hmix (4, 4) the fin mix; center, inv_hw (15,) the polynomial-input map.
#: The loads polynomial in parts: every monomial is a *state part* (inputs 0..10) times a *held
#: part* (inputs 11..14). splan (Es,) and fplan (Ef,) uint32 feature plans of the two parts'
#: suffix closures over both classes (source feature << 8 | input, rom/kernels.monomial_runs
#: expanded; feature 0 the constant 1); a class's terms (one per state and held feature pair)
#: grouped by state feature, the groups ordered by their size: ga0/ga1 (Es,) the groups' state
#: features, bk0/bk1 (B, 2) (number of groups, their size) of each size, tb0/tb1 (T,) the terms'
#: held features (int64), C0/C1 (T, k) their coefficients (output scale folded in); o (k0 + k1,)
#: the loads the classes fill. G (k0 + k1, Es): the loads' coefficients of the state features at the held
#: inputs gkey[:4] (gkey[4] = 1: built); feat, ffeat, z, cl work buffers; air (9,) the air of the
#: step; veh (0,) the nominal vehicle (or a packed row).
EnvRate = namedtuple("EnvRate", ["prm", "lay", "hmix", "center", "inv_hw", "splan", "fplan",
                                 "ga0", "bk0", "tb0", "C0", "ga1", "bk1", "tb1", "C1", "o", "G", "gkey",
                                 "feat", "ffeat", "z", "cl", "air", "veh"])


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
    terms = []
    off = 0
    for (outs, _, coef), ex in zip(classes, exs):
        key = spos[off:off + ex.shape[0]] * Ef + fpos[off:off + ex.shape[0]]
        off += ex.shape[0]
        uk, inv = np.unique(key, return_inverse=True)   # one term per (state, held) pair
        Ct = np.zeros((uk.size, coef.shape[0]))
        np.add.at(Ct, inv, np.asarray(coef, dtype=float).T)
        a, b = uk // Ef, uk % Ef
        size = np.bincount(a, minlength=Es)
        groups = np.lexsort((np.arange(Es), size))      # the state features by their term count
        rank = np.empty(Es, dtype=np.int64)
        rank[groups] = np.arange(Es)
        order = np.argsort(rank[a], kind="stable")      # the terms group by group, each in b's order
        L, ng = np.unique(size[groups], return_counts=True)
        terms.append((groups.astype(np.int64), np.stack([ng, L], axis=1).astype(np.int64),
                      b[order].astype(np.int64), np.ascontiguousarray(Ct[order])))
    o = np.concatenate([np.asarray(outs, dtype=np.int64) for outs, _, _ in classes])
    c = np.ascontiguousarray
    return EnvRate(c(prm, dtype=float), c(lay, dtype=float), c(hmix, dtype=float),
                   c(center, dtype=float), c(inv_hw, dtype=float), splan, fplan, *terms[0], *terms[1], o,
                   np.zeros((o.size, Es)), np.zeros(5), np.empty(Es), np.empty(Ef), np.empty(center.size),
                   np.empty(8), np.zeros(9), np.zeros(0))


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
