"""Mesh convergence of the trim loads (forces and moment vs panel count).

All meshes are evaluated at one state: the trim (x0, u0) of the finest mesh. Errors against the
finest mesh: axial force |dX|/|X|, normal force |dZ|/|Z| and pitching moment |dM|/|M_fins|,
where M_fins is the fins' share of the pitching moment at trim (the moment the trim balances;
the net trim moment is zero, so it cannot scale itself). The default mesh is the coarsest level
whose largest error is within ``tolerance`` (0.1 %).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

from .plant import IC3XPlant

__all__ = ["ConvergenceRow", "ConvergenceStudy", "mesh_convergence"]


@dataclass(frozen=True)
class ConvergenceRow:
    level: int
    panels: int
    axial_force_n: float
    normal_force_n: float
    pitch_moment_nm: float
    err_axial: float
    err_normal: float
    err_moment: float
    eval_us: float

    @property
    def err_max(self) -> float:
        return max(self.err_axial, self.err_normal, self.err_moment)


@dataclass(frozen=True)
class ConvergenceStudy:
    rows: tuple[ConvergenceRow, ...]
    finest_level: int
    tolerance: float
    selected_level: int | None

    def to_dict(self) -> dict:
        return {"finest_level": self.finest_level, "tolerance": self.tolerance,
                "selected_level": self.selected_level,
                "rows": [{**asdict(r), "err_max": r.err_max} for r in self.rows]}

    def table(self) -> str:
        lines = [f"{'level':>5} {'panels':>7} {'X [N]':>12} {'Z [N]':>12} {'M [N m]':>12} "
                 f"{'err X':>9} {'err Z':>9} {'err M':>9} {'eval us':>8}"]
        for r in self.rows:
            mark = "  <- default" if r.level == self.selected_level else ""
            lines.append(f"{r.level:5d} {r.panels:7d} {r.axial_force_n:12.4f} {r.normal_force_n:12.4f} "
                         f"{r.pitch_moment_nm:12.5f} {r.err_axial:9.2e} {r.err_normal:9.2e} "
                         f"{r.err_moment:9.2e} {r.eval_us:8.0f}{mark}")
        return "\n".join(lines)


def _median_eval_us(plant, x, u, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plant.f(x, u)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e6)


def mesh_convergence(levels: Sequence[int] = (1, 2, 3, 4, 5, 6, 8, 10), finest_level: int = 12,
                     tolerance: float = 1e-3, timing_repeats: int = 0, **plant_kwargs) -> ConvergenceStudy:
    """Trim loads vs mesh level (see module docstring); ``timing_repeats`` > 0 also times one
    single-state evaluation per level (median)."""
    if not all(1 <= int(k) < finest_level for k in levels):
        raise ValueError(f"levels: each must be in [1, finest_level={finest_level}), got {list(levels)}")
    fine = IC3XPlant(mesh_level=finest_level, **plant_kwargs)
    tr = fine.trim()
    x0, u0 = tr.x0[None], tr.u0[None]

    def loads(p):
        ld = p.loads(x0, u0)
        area = p.aero.Af
        try:
            p.aero.Af = 0.0 * area
            body = p.loads(x0, u0)
        finally:
            p.aero.Af = area
        return ld.F[0], ld.M[0], ld.M[0, 1] - body.M[0, 1]

    Ff, Mf, Mfin = loads(fine)
    rows = []
    for k in list(levels) + [finest_level]:
        p = fine if k == finest_level else IC3XPlant(mesh_level=int(k), thrust_n=tr.thrust_n, **plant_kwargs)
        F, M, _ = loads(p)
        us = _median_eval_us(p, x0, u0, timing_repeats) if timing_repeats else float("nan")
        rows.append(ConvergenceRow(level=int(k), panels=p.n_panels, axial_force_n=float(F[0]),
                                   normal_force_n=float(F[2]), pitch_moment_nm=float(M[1]),
                                   err_axial=float(abs(F[0] - Ff[0]) / abs(Ff[0])),
                                   err_normal=float(abs(F[2] - Ff[2]) / abs(Ff[2])),
                                   err_moment=float(abs(M[1] - Mf[1]) / abs(Mfin)), eval_us=us))
    ok = [r.level for r in rows if r.level != finest_level and r.err_max <= tolerance]
    return ConvergenceStudy(rows=tuple(rows), finest_level=finest_level, tolerance=tolerance,
                            selected_level=min(ok) if ok else None)
