"""The envelope form's rate record (rom/records.py), without numba: built and registered here so
that a process stepping with kernels built ahead of time (util/aot.py) never loads numba; its
compiled evaluation is rom/envelope/kernels.py."""
from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

from ...plants.ic3x.rigid import FLOW_NAMES
from ..records import monomial_runs, register_flow_names, register_record

__all__ = ["EnvRate", "env_rate", "with_air", "vehicle_rows", "batch_args", "VEHICLE_WIDTH"]

#: The width of a packed vehicle row (:func:`vehicle_rows`).
VEHICLE_WIDTH = 23

#: prm (12,): m, Ixx, Iyy, Izz, g, thrust, omega, zeta, M_gen, h0, S_ref, l_ref; lay (3, 4) the
#: atmosphere layers; hmix (4, 4) the fin mix; center, inv_hw (15,) the polynomial-input map;
#: runs0/runs1 (E,) uint32 feature plans (source feature << 8 | variable, rom/kernels.monomial_runs
#: expanded); C0/C1 (k, E) coefficients (row-major), o0/o1 (k,) the loads each class fills; feat,
#: z, cl work buffers; air (9,) the air of the step; veh (0,) the nominal vehicle (or a packed row).
EnvRate = namedtuple("EnvRate", ["prm", "lay", "hmix", "center", "inv_hw", "runs0", "C0", "o0",
                                 "runs1", "C1", "o1", "feat", "z", "cl", "air", "veh"])


def env_rate(prm: np.ndarray, lay: np.ndarray, hmix: np.ndarray, center: np.ndarray,
             inv_hw: np.ndarray, classes: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> Any:
    """The record from two classes (outputs (k,), monomial exponents (T, 15), coefficients
    (k, T) with the output scale folded in)."""
    if len(classes) != 2:
        raise ValueError("envelope kernel: two parity classes expected")
    parts = []
    nfeat = 1
    for outs, ex, coef in classes:
        runs, pos, E = monomial_runs(ex)
        if E >= 1 << 24 or ex.shape[1] > 256:
            raise ValueError(f"envelope kernel: at most 2**24 features of 256 variables, got {E} of {ex.shape[1]}")
        plan = np.zeros(E, dtype=np.uint32)              # the runs, one feature per entry
        for dst, src, var, ln in runs:
            plan[dst:dst + ln] = (np.arange(src, src + ln, dtype=np.uint32) << 8) | var
        Ce = np.zeros((coef.shape[0], E))
        np.add.at(Ce.T, pos, coef.T)
        parts.append((plan, np.ascontiguousarray(Ce), np.ascontiguousarray(outs, dtype=np.int64)))
        nfeat = max(nfeat, E)
    c = np.ascontiguousarray
    return EnvRate(c(prm, dtype=float), c(lay, dtype=float), c(hmix, dtype=float),
                   c(center, dtype=float), c(inv_hw, dtype=float), parts[0][0], parts[0][1],
                   parts[0][2], parts[1][0], parts[1][1], parts[1][2], np.empty(nfeat),
                   np.empty(center.size), np.empty(8), np.zeros(9), np.zeros(0))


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
