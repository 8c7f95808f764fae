"""Panel aerodynamics: local-inclination methods summed over the mesh, batched (N, P).

Per panel k (centroid r_k about the CG, outward normal n_k, area A_k, body axes FRD):

* local velocity of the surface through still air  V_k = V_b + omega x r_k + d_dot_k
  (d_dot_k = sum_i psi_ik eta_i' the elastic velocity); inclination s_k = V_k . n_k / |V_k|,
  |V| = sqrt(V . V) (complex-safe), positive on windward panels;
* nose sphere: modified Newtonian Cp = Cp_max s^2 (s > 0), Cp_max from the Rayleigh pitot formula;
* forebody and cylinder: empirical tangent cone (HABP Mark IV, Gentry 1973)
  Cp = 48 T s^2 / (23 T - 5), T = (1.090909 M s + exp(-0.5454545 M s))^2 (s > 0); leeward 0;
  both are O(s^2) at s = 0, so the shadow switch ``where(s.real > 0, Cp, 0)`` is C1;
* fin facets: steady state from the translational velocity V_b (s_0 = V_b . n_k / |V_b|):
  empirical tangent wedge Cp = ((1.2 M s + exp(-0.6 M s))^2 - 1) / (0.6 M^2) in compression,
  Prandtl-Meyer expansion (Newton inversion of nu) for s_0 < 0; then the third-order
  piston-theory increment on the local (post-wedge) state from the motion-induced normal
  velocity w_k = (omega x r_k + d_dot_k) . n_k (McNamara et al., J. Aircraft 47(6), 2010):
  dp = p_l gamma (mu + (gamma+1)/4 mu^2 + (gamma+1)/12 mu^3), mu = w_k / a_l,
  a_l = a (p_l / p)^((gamma-1)/(2 gamma)) (isentropic local sound speed);
* base: Cp = -1/M^2 over the base polygon.

Loads: F_k = -q Cp_k A_k n_k, F = sum F_k, M = sum r_k x F_k (about the CG), generalized forces
Q_i = sum F_k . psi_ik (virtual work of the mode shapes). Normals follow the fin deflection
(exact rotation about each hinge axis) and the bending slope (small rotation n + Omega x n).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .atmosphere import GAMMA
from .geometry import KIND_BASE, KIND_BODY, KIND_FIN, KIND_NOSE, PanelMesh

__all__ = ["cp_max_newtonian", "cp_tangent_cone", "cp_tangent_wedge", "prandtl_meyer_nu",
           "cp_prandtl_meyer", "PanelAero", "Loads"]

_G = GAMMA


def cp_max_newtonian(M):
    """Stagnation Cp behind a normal shock (Rayleigh pitot), gamma = 1.4."""
    M2 = M * M
    p02 = ((_G + 1) * M2 / 2) ** (_G / (_G - 1)) * ((_G + 1) / (2 * _G * M2 - (_G - 1))) ** (1 / (_G - 1))
    return 2.0 * (p02 - 1.0) / (_G * M2)


def cp_tangent_cone(s, M):
    """Empirical tangent-cone Cp at inclination sine s (compression branch, any s)."""
    mn = M * s
    T = (1.090909 * mn + np.exp(-0.5454545 * mn)) ** 2
    return 48.0 * T * s * s / (23.0 * T - 5.0)


def cp_tangent_wedge(s, M):
    """Empirical tangent-wedge Cp at inclination sine s (compression branch)."""
    mn = M * s
    return ((1.2 * mn + np.exp(-0.6 * mn)) ** 2 - 1.0) / (0.6 * M * M)


def prandtl_meyer_nu(M):
    """Prandtl-Meyer angle nu(M) [rad]."""
    b = np.sqrt(M * M - 1.0)
    k = np.sqrt((_G + 1) / (_G - 1))
    return k * np.arctan(b / k) - np.arctan(b)


def _dnu_dM(M):
    return np.sqrt(M * M - 1.0) / (M * (1.0 + 0.5 * (_G - 1) * M * M))


def cp_prandtl_meyer(theta_e, M, iterations: int = 5):
    """Cp after an isentropic turn by theta_e [rad] (> 0 expansion) from Mach M; Newton on nu
    (analytic, so complex steps carry through; converged to round-off in 5 steps for
    |theta_e| < 20 deg at M 4-8)."""
    target = prandtl_meyer_nu(M) + theta_e
    Ml = M + theta_e / _dnu_dM(M)
    for _ in range(iterations):
        Ml = Ml - (prandtl_meyer_nu(Ml) - target) / _dnu_dM(Ml)
    ratio = ((1.0 + 0.5 * (_G - 1) * M * M) / (1.0 + 0.5 * (_G - 1) * Ml * Ml)) ** (_G / (_G - 1))
    return 2.0 * (ratio - 1.0) / (_G * M * M)


@dataclass
class Loads:
    """Aerodynamic loads on a batch: force F (N, 3) [N] and moment M (N, 3) [N m] about the CG
    in body axes, generalized modal forces Q (N, 2) [N m per unit eta]."""

    F: np.ndarray
    M: np.ndarray
    Q: np.ndarray


def _cross(a, b):
    """Cross product of component tuples (each broadcastable)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


class PanelAero:
    """Precomputed panel data and the batched load evaluation.

    ``psi`` (2, P, 3) modal displacement per unit eta at each panel and ``omega_modal``
    (2, P, 3) the section rotation per unit eta (mode 0 = lateral eta1, mode 1 = longitudinal eta2).
    """

    def __init__(self, mesh: PanelMesh, psi: np.ndarray, omega_modal: np.ndarray) -> None:
        self.mesh = mesh
        body = mesh.kind != KIND_FIN
        self.ib = np.flatnonzero(body)
        self.if_ = np.flatnonzero(~body)
        kb = mesh.kind[self.ib]
        self.nose_mask = kb == KIND_NOSE
        self.body_mask = kb == KIND_BODY
        self.base_mask = kb == KIND_BASE
        # body panels: fixed r, n; precomputed bending corrections Omega_i x n
        self.rb = tuple(mesh.r[self.ib, c] for c in range(3))
        self.nb = tuple(mesh.n[self.ib, c] for c in range(3))
        self.Ab = mesh.area[self.ib]
        self.psib = psi[:, self.ib, :]
        self.dnb = np.stack([np.cross(omega_modal[i, self.ib], mesh.n[self.ib]) for i in range(2)])
        # r x n and r x (Omega_i x n) for the moment of body panels
        self.rxnb = np.cross(mesh.r[self.ib], mesh.n[self.ib])
        self.rxdnb = np.stack([np.cross(mesh.r[self.ib], self.dnb[i]) for i in range(2)])
        # fin panels: Rodrigues pieces about each fin's hinge axis k
        f = self.if_
        k = mesh.fin_axis[mesh.fin[f]]                     # (Pf, 3)
        self.fin_of = mesh.fin[f]
        self.fin_sign = mesh.fin_sign
        n0 = mesh.n[f]
        d0 = mesh.r[f] - mesh.hinge
        self.fn = (n0, np.cross(k, n0), k * np.sum(k * n0, axis=1, keepdims=True))
        self.fd = (d0, np.cross(k, d0), k * np.sum(k * d0, axis=1, keepdims=True))
        self.hinge = mesh.hinge
        self.Af = mesh.area[f]
        self.psif = psi[:, f, :]
        self.omf = omega_modal[:, f, :]

    @property
    def n_panels(self) -> int:
        return self.mesh.n_panels

    def loads(self, Vb, om, eta, etad, delta, rho, a) -> Loads:
        """Loads for body velocity Vb (N, 3) [m/s], rates om (N, 3) [rad/s], modal amplitudes
        eta, eta' (N, 2), fin deflections delta (N, 4) [rad], ambient rho, a (N,); real or complex."""
        N = Vb.shape[0]
        V2 = Vb[:, 0] ** 2 + Vb[:, 1] ** 2 + Vb[:, 2] ** 2
        Vm = np.sqrt(V2)
        Mach = Vm / a
        qd = 0.5 * rho * V2
        col = lambda v: v[:, None]                          # noqa: E731
        u, v, w = (col(Vb[:, c]) for c in range(3))
        p, q, r = (col(om[:, c]) for c in range(3))
        e1, e2 = col(eta[:, 0]), col(eta[:, 1])
        e1d, e2d = col(etad[:, 0]), col(etad[:, 1])
        M_ = col(Mach)

        # ---------------- body, nose and base -------------------------------------------
        nx = self.nb[0] + e1 * self.dnb[0, :, 0] + e2 * self.dnb[1, :, 0]
        ny = self.nb[1] + e1 * self.dnb[0, :, 1] + e2 * self.dnb[1, :, 1]
        nz = self.nb[2] + e1 * self.dnb[0, :, 2] + e2 * self.dnb[1, :, 2]
        rx, ry, rz = self.rb
        vx = u + (q * rz - r * ry) + e1d * self.psib[0, :, 0] + e2d * self.psib[1, :, 0]
        vy = v + (r * rx - p * rz) + e1d * self.psib[0, :, 1] + e2d * self.psib[1, :, 1]
        vz = w + (p * ry - q * rx) + e1d * self.psib[0, :, 2] + e2d * self.psib[1, :, 2]
        s = (vx * nx + vy * ny + vz * nz) / np.sqrt(vx * vx + vy * vy + vz * vz)
        zero = 0.0 * s
        windward = s.real > 0
        cp_nose = col(cp_max_newtonian(Mach)) * s * s
        cp_body = cp_tangent_cone(s, M_)
        cp = np.where(self.nose_mask, cp_nose, np.where(self.base_mask, -1.0 / (M_ * M_) + zero, cp_body))
        cp = np.where(windward | self.base_mask, cp, zero)
        fb = -col(qd) * cp * self.Ab                              # (N, Pb): F_k = fb n_k
        Fx = np.sum(fb * nx, axis=1)
        Fy = np.sum(fb * ny, axis=1)
        Fz = np.sum(fb * nz, axis=1)
        Mx = fb @ self.rxnb[:, 0] + (fb * e1) @ self.rxdnb[0, :, 0] + (fb * e2) @ self.rxdnb[1, :, 0]
        My = fb @ self.rxnb[:, 1] + (fb * e1) @ self.rxdnb[0, :, 1] + (fb * e2) @ self.rxdnb[1, :, 1]
        Mz = fb @ self.rxnb[:, 2] + (fb * e1) @ self.rxdnb[0, :, 2] + (fb * e2) @ self.rxdnb[1, :, 2]
        Q = [np.sum(fb * (nx * self.psib[i, :, 0] + ny * self.psib[i, :, 1] + nz * self.psib[i, :, 2]),
                    axis=1) for i in range(2)]

        # ---------------- fins -----------------------------------------------------------
        th = delta * self.fin_sign                                  # physical rotation about e_r
        th = th[:, self.fin_of]                                     # (N, Pf)
        c, sn = np.cos(th), np.sin(th)
        omc = 1.0 - c
        n0, kxn, kkn = self.fn
        d0, kxd, kkd = self.fd
        fnx = [c * n0[:, j] + sn * kxn[:, j] + omc * kkn[:, j] for j in range(3)]
        frx = [self.hinge[j] + c * d0[:, j] + sn * kxd[:, j] + omc * kkd[:, j] for j in range(3)]
        Om = [e1 * self.omf[0, :, j] + e2 * self.omf[1, :, j] for j in range(3)]
        dn = _cross(Om, fnx)
        fnx = [fnx[j] + dn[j] for j in range(3)]
        # steady inclination from the translational velocity
        s0 = (u * fnx[0] + v * fnx[1] + w * fnx[2]) / col(Vm)
        cp_c = cp_tangent_wedge(s0, M_)
        cp_e = cp_prandtl_meyer(-np.arcsin(s0), M_)
        cp_s = np.where(s0.real > 0, cp_c, cp_e)
        # motion-induced normal velocity: rotation and elastic velocity
        rot = _cross((p, q, r), frx)
        wu = sum((rot[j] + e1d * self.psif[0, :, j] + e2d * self.psif[1, :, j]) * fnx[j] for j in range(3))
        pl_ratio = 1.0 + 0.5 * _G * M_ * M_ * cp_s                  # p_l / p_inf
        al = col(a) * pl_ratio ** ((_G - 1) / (2 * _G))
        mu = wu / al
        dcp = pl_ratio * (2.0 / (M_ * M_)) * (mu + (_G + 1) / 4 * mu * mu + (_G + 1) / 12 * mu ** 3)
        ff = -col(qd) * (cp_s + dcp) * self.Af
        Ffx = [ff * fnx[j] for j in range(3)]
        Fx = Fx + np.sum(Ffx[0], axis=1)
        Fy = Fy + np.sum(Ffx[1], axis=1)
        Fz = Fz + np.sum(Ffx[2], axis=1)
        mom = _cross(frx, Ffx)
        Mx = Mx + np.sum(mom[0], axis=1)
        My = My + np.sum(mom[1], axis=1)
        Mz = Mz + np.sum(mom[2], axis=1)
        for i in range(2):
            Q[i] = Q[i] + np.sum(sum(Ffx[j] * self.psif[i, :, j] for j in range(3)), axis=1)
        F = np.stack([Fx, Fy, Fz], axis=1)
        Mo = np.stack([Mx, My, Mz], axis=1)
        return Loads(F=F, M=Mo, Q=np.stack(Q, axis=1))
