"""Steady, wings-level, level-flight trim of the IC3X-like plant.

Trim at the reference altitude h0 (z = 0): v = p = q = r = 0, phi = psi = 0, eta1 = 0, all
eta rates 0, theta = arctan(w/u) (flight-path angle 0), all four fins at one deflection delta.
Unknowns (w, delta, eta2, T) at a given speed u (``free_thrust``), or (u, w, delta, eta2) for
the plant's own thrust. Equations: u' = w' = q' = eta2'' = 0 (the lateral ones vanish by
symmetry). Newton's method with complex-step Jacobians, to round-off.

``residual`` is the largest generalized-force imbalance of all six rigid and two modal
equations, m |u'|, m |v'|, m |w'|, |I p'|/L, ..., M_gen |eta''|/L, divided by the weight m g.

The paper's manoeuvre from this trim is flown by the fixed-step convention of sim/integrators.py
(``simulate_rk4`` with sim/maneuvers.py's ``paper_pitch_tophat``), not here: one RK4 in the package.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TrimResult", "solve_trim", "trim"]


@dataclass(frozen=True)
class TrimResult:
    """x0 (16,) and u0 (4,) in SI; thrust [N]; alpha = theta [rad]; residual (relative to m g)."""

    x0: np.ndarray
    u0: np.ndarray
    thrust_n: float
    alpha_rad: float
    altitude_m: float
    speed_mps: float
    residual: float
    residual_forces_n: np.ndarray = field(repr=False)
    iterations: int = 0
    converged: bool = False

    @property
    def alpha_deg(self) -> float:
        return float(np.rad2deg(self.alpha_rad))

    @property
    def fin_deg(self) -> float:
        return float(np.rad2deg(self.u0[0]))

    def to_dict(self) -> dict:
        return {"x0": self.x0.tolist(), "u0": self.u0.tolist(), "thrust_n": self.thrust_n,
                "alpha_rad": self.alpha_rad, "altitude_m": self.altitude_m,
                "speed_mps": self.speed_mps, "residual": self.residual,
                "iterations": self.iterations, "converged": self.converged}


def _assemble(plant, Z, speed, free_thrust):
    """States, inputs and thrust for unknown rows Z (k, 4)."""
    k = Z.shape[0]
    X = np.zeros((k, 16), dtype=Z.dtype)
    if free_thrust:
        u, w, d, e2, T = speed + 0 * Z[:, 0], Z[:, 0], Z[:, 1], Z[:, 2], Z[:, 3]
    else:
        u, w, d, e2 = Z[:, 0], Z[:, 1], Z[:, 2], Z[:, 3]
        T = plant.thrust_n + 0 * Z[:, 0]
    X[:, 0] = u
    X[:, 2] = w
    X[:, 10] = np.arctan(w / u)
    X[:, 13] = e2
    U = d[:, None] * np.ones((1, 4))
    return X, U, T


def _gen_forces(plant, X, U, T):
    """Generalized-force form of the rates (k, 8) [N]."""
    f = plant._rates(X, U, T)
    m, L = plant.mass, plant.geometry.length_m
    inertia = plant.inertia
    mg = plant.modes.generalized_mass
    return np.concatenate([m * f[:, 0:3], inertia * f[:, 3:6] / L, mg * f[:, 14:16] / L], axis=1)


def solve_trim(plant, speed_mps: float = 1757.0, free_thrust: bool = True, tol: float = 1e-13,
               max_iter: int = 40) -> TrimResult:
    """Newton trim (see module docstring). Raises RuntimeError naming the residual if it fails."""
    eq = [0, 2, 4, 7]                     # u', w', q', eta2'' rows of the generalized forces
    W = plant.mass * plant.g
    if free_thrust:
        Z = np.array([0.04 * speed_mps, 0.0, 0.0, 0.05 * W])
    else:
        # start from the free-thrust trim at the design speed: constant thrust has a second,
        # faster equilibrium (friction drag rises with speed, lift-dependent drag falls)
        start = solve_trim(plant, speed_mps=plant.trim_speed_mps, free_thrust=True, tol=tol, max_iter=max_iter)
        Z = np.array([start.x0[0], start.x0[2], start.u0[0], start.x0[13]])
    h = 1e-30
    it = 0
    converged = False
    for it in range(1, max_iter + 1):
        Zc = Z[None, :] + 1j * h * np.vstack([np.zeros(4), np.eye(4)])
        X, U, T = _assemble(plant, Zc, speed_mps, free_thrust)
        G = _gen_forces(plant, X, U, T)[:, eq]
        r0 = G[0].real
        J = (G[1:].imag / h).T
        step = np.linalg.solve(J, -r0)
        # keep Newton steps modest far from the solution (angle of attack below ~15 deg)
        lim = np.array([0.1 * speed_mps, 0.05, 1e-3, W]) if free_thrust else \
            np.array([50.0, 0.1 * plant.trim_speed_mps, 0.05, 1e-3])
        scale = np.min(np.minimum(1.0, lim / np.maximum(np.abs(step), 1e-300)))
        Z = Z + scale * step
        if np.max(np.abs(r0)) < tol * W and scale == 1.0:
            converged = True
            break
    X, U, T = _assemble(plant, Z[None, :], speed_mps, free_thrust)
    Gfull = _gen_forces(plant, X, U, T)[0]
    res = float(np.max(np.abs(Gfull)) / W)
    if not converged and res > 1e-8:
        raise RuntimeError(f"trim: Newton did not converge at speed {speed_mps} m/s, altitude "
                           f"{plant.altitude_m} m (relative residual {res:.3g})")
    return TrimResult(x0=X[0].real.copy(), u0=U[0].real.copy(), thrust_n=float(T[0].real),
                      alpha_rad=float(X[0, 10].real), altitude_m=plant.altitude_m,
                      speed_mps=float(X[0, 0].real), residual=res, residual_forces_n=Gfull,
                      iterations=it, converged=converged or res <= 1e-8)


def trim(plant, speed_mps: float | None = None) -> TrimResult:
    """``plant.trim(speed_mps)``: the plant's trim (its own thrust) or a free-thrust trim at a speed."""
    return plant.trim(speed_mps)
