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


class PanelAero:
    """Precomputed panel data and the batched load evaluation.

    ``psi`` (2, P, 3) modal displacement per unit eta at each panel and ``omega_modal``
    (2, P, 3) the section rotation per unit eta (mode 0 = lateral eta1, mode 1 = longitudinal eta2).
    Everything linear in the state is folded into constant matrices, so a batch costs a few
    matrix products plus the pressure laws on (N, P) arrays.
    """

    def __init__(self, mesh: PanelMesh, psi: np.ndarray, omega_modal: np.ndarray) -> None:
        self.mesh = mesh
        body = mesh.kind != KIND_FIN
        ib = np.flatnonzero(body)
        kb = mesh.kind[ib]
        n_nose = int(np.sum(kb == KIND_NOSE))
        if not (np.all(kb[:n_nose] == KIND_NOSE) and np.all(kb[n_nose:-1] == KIND_BODY)
                and kb[-1] == KIND_BASE):
            raise ValueError("mesh: body panels must be ordered nose, body, base (one base panel)")
        self.ib, self.if_ = ib, np.flatnonzero(~body)
        self.n_nose = n_nose
        Pb = ib.size
        r, n0 = mesh.r[ib], mesh.n[ib]                                   # (Pb, 3)
        dn = np.stack([np.cross(omega_modal[i, ib], n0) for i in range(2)])   # (2, Pb, 3)
        psb = psi[:, ib, :]
        self.Ab = mesh.area[ib]
        # normals n = n0 + eta_1 dn_1 + eta_2 dn_2, as (3, Pb) blocks
        self.n0b = n0.T.copy()
        self.dnb = dn.transpose(0, 2, 1).reshape(2, 3 * Pb).copy()
        # motion-induced velocity [omega, eta'] (N, 5) @ Kb -> (N, 3 Pb): omega x r + psi eta'
        K = np.zeros((5, 3, Pb))
        for j, e in enumerate(np.eye(3)):
            K[j] = np.cross(e, r).T
        K[3], K[4] = psb[0].T, psb[1].T
        self.Kb = K.reshape(5, 3 * Pb)
        # reductions: with f_k = -q Cp_k A_k, F = sum f n, M = sum f r x n, Q_i = sum f n . psi_i,
        # and n linear in eta: columns for the constant part and for eta_1, eta_2 parts
        cols = []
        for nn in (n0, dn[0], dn[1]):
            cols += [nn, np.cross(r, nn), np.stack([np.sum(nn * psb[0], 1), np.sum(nn * psb[1], 1)], 1)]
        self.Gb = np.concatenate(cols, axis=1)                              # (Pb, 24)
        # fin panels: Rodrigues pieces about each fin's hinge axis k, as (3, Pf) blocks
        f = self.if_
        k = mesh.fin_axis[mesh.fin[f]]
        self.fin_of = mesh.fin[f]
        self.fin_sign = mesh.fin_sign
        nf0 = mesh.n[f]
        d0 = mesh.r[f] - mesh.hinge
        self.fn = (nf0, np.cross(k, nf0), k * np.sum(k * nf0, axis=1, keepdims=True))
        self.fd = (d0, np.cross(k, d0), k * np.sum(k * d0, axis=1, keepdims=True))
        self.fnT = tuple(a.T.copy() for a in self.fn)
        self.fdT = tuple(a.T.copy() for a in self.fd)
        self.hinge = mesh.hinge
        self.Af = mesh.area[f]
        self.psif = psi[:, f, :]
        self.psifT = psi[:, f, :].transpose(0, 2, 1).copy()                 # (2, 3, Pf)
        om_f = omega_modal[:, f, :]
        if not np.allclose(om_f, om_f[:, :1, :], rtol=0, atol=1e-15):
            raise ValueError("mesh: fin panels must all move with one (hinge) section")
        self.omf = om_f[:, 0, :]                                            # (2, 3)

    @property
    def n_panels(self) -> int:
        return self.mesh.n_panels

    def loads(self, Vb, om, eta, etad, delta, rho, a) -> Loads:
        """Loads for body velocity Vb (N, 3) [m/s], rates om (N, 3) [rad/s], modal amplitudes
        eta, eta' (N, 2), fin deflections delta (N, 4) [rad], ambient rho, a (N,); real or complex."""
        N = Vb.shape[0]
        V2 = np.sum(Vb * Vb, axis=1)
        Vm = np.sqrt(V2)
        Mach = Vm / a
        M_ = Mach[:, None]
        M2 = M_ * M_
        qd = (0.5 * rho * V2)[:, None]

        # ---------------- body, nose and base -------------------------------------------
        # component views (N, Pb) of contiguous (N, 3 Pb) products keep every ufunc unit-stride
        Pb = self.Ab.size
        n = (self.n0b.reshape(1, -1) + eta @ self.dnb).reshape(N, 3, Pb)
        v = (np.concatenate([om, etad], axis=1) @ self.Kb).reshape(N, 3, Pb)
        vx, vy, vz = v[:, 0] + Vb[:, 0:1], v[:, 1] + Vb[:, 1:2], v[:, 2] + Vb[:, 2:3]
        s = (vx * n[:, 0] + vy * n[:, 1] + vz * n[:, 2]) / np.sqrt(vx * vx + vy * vy + vz * vz)
        k = self.n_nose
        sn, sb = s[:, :k], s[:, k:-1]
        cp = np.concatenate([cp_max_newtonian(M_) * sn * sn, cp_tangent_cone(sb, M_),
                             -1.0 / M2], axis=1)
        keep = s.real > 0
        keep[:, -1] = True                                                   # base: always loaded
        fb = np.where(keep, -qd * cp * self.Ab, 0.0 * s)                   # (N, Pb)
        R = fb @ self.Gb                                                     # (N, 24)
        e1, e2 = eta[:, 0:1], eta[:, 1:2]
        R = R[:, 0:8] + e1 * R[:, 8:16] + e2 * R[:, 16:24]
        F, Mo, Q = R[:, 0:3], R[:, 3:6], R[:, 6:8]

        # ---------------- fins -----------------------------------------------------------
        th = (delta * self.fin_sign)[:, self.fin_of]                        # (N, Pf)
        c, sn_ = np.cos(th), np.sin(th)
        omc = 1.0 - c
        n0, kxn, kkn = self.fnT
        d0, kxd, kkd = self.fdT
        nf = [c * n0[j] + sn_ * kxn[j] + omc * kkn[j] for j in range(3)]
        rf = [self.hinge[j] + c * d0[j] + sn_ * kxd[j] + omc * kkd[j] for j in range(3)]
        Om = eta @ self.omf                                                  # (N, 3) bending rotation
        ox, oy, oz = Om[:, 0:1], Om[:, 1:2], Om[:, 2:3]
        nf = [nf[0] + (oy * nf[2] - oz * nf[1]), nf[1] + (oz * nf[0] - ox * nf[2]),
              nf[2] + (ox * nf[1] - oy * nf[0])]
        # steady inclination from the translational velocity
        s0 = (Vb[:, 0:1] * nf[0] + Vb[:, 1:2] * nf[1] + Vb[:, 2:3] * nf[2]) / Vm[:, None]
        comp = s0.real > 0
        turn = np.where(comp, 0.0 * s0, -np.arcsin(s0))       # PM only sees expansion turns
        cp_s = np.where(comp, cp_tangent_wedge(s0, M_), cp_prandtl_meyer(turn, M_))
        # motion-induced normal velocity: rotation and elastic velocity
        p_, q_, r_ = om[:, 0:1], om[:, 1:2], om[:, 2:3]
        el = [etad[:, 0:1] * self.psifT[0, j] + etad[:, 1:2] * self.psifT[1, j] for j in range(3)]
        wu = ((q_ * rf[2] - r_ * rf[1] + el[0]) * nf[0] + (r_ * rf[0] - p_ * rf[2] + el[1]) * nf[1]
              + (p_ * rf[1] - q_ * rf[0] + el[2]) * nf[2])
        pl_ratio = 1.0 + 0.5 * _G * M2 * cp_s                               # p_l / p_inf
        al = a[:, None] * pl_ratio ** ((_G - 1) / (2 * _G))
        mu = wu / al
        dcp = pl_ratio * (2.0 / M2) * (mu + (_G + 1) / 4 * mu * mu + (_G + 1) / 12 * mu ** 3)
        ff = -qd * (cp_s + dcp) * self.Af                                   # (N, Pf)
        fx, fy, fz = ff * nf[0], ff * nf[1], ff * nf[2]
        F = F + np.stack([fx.sum(1), fy.sum(1), fz.sum(1)], axis=1)
        Mo = Mo + np.stack([(rf[1] * fz - rf[2] * fy).sum(1), (rf[2] * fx - rf[0] * fz).sum(1),
                            (rf[0] * fy - rf[1] * fx).sum(1)], axis=1)
        Q = Q + np.stack([(fx * self.psifT[i, 0] + fy * self.psifT[i, 1] + fz * self.psifT[i, 2]).sum(1)
                          for i in range(2)], axis=1)
        return Loads(F=F, M=Mo, Q=Q)
