"""Flight characteristics of an IC3X-like plant: the figures of docs/plant-model.md's before/after table.

Works on any plant with the IC3X interface (``loads``, ``trim``, ``f``, ``modes``, ``geometry``),
so the same code measures an older plant too. Definitions (all at the trim, elastic states frozen
at their trim values unless stated):

* C_N = -Z / (q S), C_m = M / (q S D) about the CG, S = pi D^2 / 4 the base area, D the diameter;
  alpha derivatives at constant airspeed (velocity turned in the body x-z plane), delta derivatives
  for all four fins together (the pitch mixing), both by complex step; static margin
  -C_m_alpha / C_N_alpha in calibres; L/D of the aerodynamic forces alone (wind axes);
* modes: eigenvalues of the complex-step A at trim, each named by the state that dominates its
  eigenvector after scaling every state by its paper-box width; the rigid short period from A
  with the four modal rows and columns removed (the structure frozen at its trim shape);
* alpha_neutral_deg: the angle of attack (fins at zero, alpha > 0) below which C_m_alpha > 0;
* thrust_modal_stiffness_ratio: T Phi(L) Phi'(L) / (M_gen w^2), what a follower thrust at the base
  would add to the modal stiffness (the plant omits it).

The manoeuvre's modal response (the spans of eta2 and eta2dot over their Table 3 widths) needs a
flight, which the plant room does not fly: benchmarks/plant.py flies it by sim/integrators.py.
"""
from __future__ import annotations

import numpy as np

from ...sampling.complex_step import complex_step_jacobians

__all__ = ["aero_coefficients", "derivatives", "mode_table", "characteristics"]

_H = 1e-30
#: state scales for naming eigenvectors: the paper box's longitudinal widths (SI), used for the
#: lateral states too; x and y (they enter no rate) are left out of the naming
_SCALE = np.array([26.0, 64.0, 64.0, 0.91, 0.91, 0.91, np.inf, np.inf, 15.0, 0.23, 0.23, 0.23,
                   0.002, 0.002, 0.2, 0.2])
_KIND = {"eta2": "bending_long", "eta2dot": "bending_long", "eta1": "bending_lat", "eta1dot": "bending_lat",
         "w": "short_period", "q": "short_period", "theta": "short_period",
         "v": "yaw_oscillation", "r": "yaw_oscillation", "psi": "spiral",
         "p": "roll_subsidence", "phi": "roll_subsidence", "u": "speed_height", "z": "speed_height"}
_NAMES = ("u v w p q r x y z phi theta psi eta1 eta2 eta1dot eta2dot").split()


def aero_coefficients(plant, X, U):
    """(C_N, C_m, C_X) (N,) for states X (N, 16), inputs U (N, 4); complex-safe."""
    from .atmosphere import atmosphere
    g = plant.geometry
    S, D = 0.25 * np.pi * g.diameter_m ** 2, g.diameter_m
    ld = plant.loads(X, U)
    rho = atmosphere(plant.altitude_m - X[:, 8]).rho
    q = 0.5 * rho * np.sum(X[:, 0:3] * X[:, 0:3], axis=1)
    return -ld.F[:, 2] / (q * S), ld.M[:, 1] / (q * S * D), ld.F[:, 0] / (q * S)


def _at_alpha(x0, u0, dalpha, ddelta):
    """States/inputs with alpha and the pitch fin deflection offset (complex allowed)."""
    V = np.hypot(x0[0], x0[2])
    a = np.arctan(x0[2] / x0[0]) + dalpha
    X = np.array(x0, dtype=complex)[None].repeat(len(np.atleast_1d(dalpha)), 0)
    X[:, 0], X[:, 2] = V * np.cos(a), V * np.sin(a)
    U = np.array(u0, dtype=complex)[None] + np.atleast_1d(ddelta)[:, None] * np.ones((1, 4))
    return X, U


def derivatives(plant, x0, u0) -> dict:
    """C_N_alpha, C_m_alpha, C_N_delta, C_m_delta [1/rad], static margin [calibres], L/D."""
    h = 1j * _H
    X, U = _at_alpha(x0, u0, np.array([h, 0.0]), np.array([0.0, h]))
    CN, Cm, _ = aero_coefficients(plant, X, U)
    d = {"C_N_alpha": float(CN[0].imag / _H), "C_m_alpha": float(Cm[0].imag / _H),
         "C_N_delta": float(CN[1].imag / _H), "C_m_delta": float(Cm[1].imag / _H)}
    d["static_margin_cal"] = -d["C_m_alpha"] / d["C_N_alpha"]
    ld = plant.loads(x0[None], u0[None])
    a = np.arctan(x0[2] / x0[0])
    Fx, Fz = ld.F[0, 0], ld.F[0, 2]
    lift, drag = Fx * np.sin(a) - Fz * np.cos(a), -(Fx * np.cos(a) + Fz * np.sin(a))
    d.update(lift_n=float(lift), drag_n=float(drag), L_over_D=float(lift / drag))
    return d


def mode_table(A: np.ndarray) -> list[dict]:
    """Eigenvalues of A (16, 16), one entry per oscillatory pair or real root, with the state
    that dominates the (box-scaled) eigenvector."""
    w, V = np.linalg.eig(A)
    out = []
    for k in np.argsort(-np.abs(w.imag)):
        lam = w[k]
        if lam.imag < -1e-12 or abs(lam) < 1e-9:
            continue
        v = np.abs(V[:, k]) / _SCALE
        wn = abs(lam)
        dom = _NAMES[int(np.argmax(v))]
        kind = _KIND[dom]
        if lam.imag <= 1e-9 and kind == "yaw_oscillation":
            kind = "spiral"
        if lam.imag > 1e-9 and kind in ("speed_height", "spiral", "roll_subsidence"):
            kind = "phugoid_height" if kind == "speed_height" else "lateral_slow"
        out.append({"real": float(lam.real), "imag": float(lam.imag), "wn_rad_s": float(wn),
                    "zeta": float(-lam.real / wn), "dominant": dom, "mode": kind})
    return out


def _pick(modes, kind):
    c = [m for m in modes if m["mode"] == kind]
    return c[0] if c else None


def characteristics(plant, trim=None) -> dict:
    """The before/after figures (module docstring) as a flat dict of plain numbers."""
    tr = trim or plant.trim()
    x0, u0 = tr.x0, tr.u0
    out = {"alpha_deg": tr.alpha_deg, "delta_deg": tr.fin_deg, "thrust_n": float(tr.thrust_n),
           "eta2_trim": float(x0[13]), "trim_residual": float(tr.residual), "trim_iterations": int(tr.iterations)}
    out.update(derivatives(plant, x0, u0))
    A, _ = complex_step_jacobians(plant, x0[None], u0[None])
    A = A[0]
    modes = mode_table(A)
    out["modes"] = modes
    sp = _pick(modes, "short_period")
    for key in ("short_period", "yaw_oscillation", "bending_long", "bending_lat"):
        m = _pick(modes, key)
        if m:
            out[f"{key}_wn_rad_s"], out[f"{key}_zeta"] = m["wn_rad_s"], m["zeta"]
    rigid = np.delete(np.delete(A, np.s_[12:16], 0), np.s_[12:16], 1)
    wr = np.linalg.eigvals(rigid)
    if sp:
        cand = wr[np.abs(wr.imag) > 1e-9]
        r_sp = cand[np.argmin(np.abs(np.abs(cand) - sp["wn_rad_s"]))]
        out["short_period_rigid_wn_rad_s"] = float(abs(r_sp))
        out["short_period_flex_shift"] = float(sp["wn_rad_s"] / abs(r_sp) - 1.0)
    md, g = plant.modes, plant.geometry
    out["in_vacuo_bending_hz"] = float(md.frequency_hz)
    out["in_vacuo_bending_zeta"] = float(md.zeta)
    out["generalized_mass_kg_m2"] = float(md.generalized_mass)
    # omitted thrust-line modal work: a follower thrust at the base adds T Phi(L) Phi'(L) to the
    # modal stiffness M_gen w^2
    PhiL, dPhiL = md.shape(np.array([g.length_m]))
    out["thrust_modal_stiffness_ratio"] = float(tr.thrust_n * PhiL[0] * dPhiL[0]
                                                / (md.generalized_mass * md.omega ** 2))
    # static stability at zero fin deflection
    al = np.deg2rad(np.linspace(0.0, 10.0, 201))
    X = np.zeros((al.size, 16), dtype=complex)
    V = np.hypot(x0[0], x0[2])
    X[:, 0], X[:, 2] = V * np.cos(al + 1j * _H), V * np.sin(al + 1j * _H)
    _, Cm, _ = aero_coefficients(plant, X, np.zeros((al.size, 4), dtype=complex))
    cma = Cm.imag / _H
    out["C_m_alpha_at_alpha0_fins0"] = float(np.interp(0.0, al, cma))
    sign = np.flatnonzero(np.diff(np.sign(cma)) != 0)
    out["alpha_neutral_deg"] = float(np.rad2deg(np.interp(
        0.0, cma[sign[0]:sign[0] + 2][::-1], al[sign[0]:sign[0] + 2][::-1]))) if sign.size else float("nan")
    return out
