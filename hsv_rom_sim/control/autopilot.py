"""A three-axis rate damper with attitude hold, its gains from the linearised model (no ROS).

The law (per run, vectorised over N runs; angles [rad], rates [rad/s], body FRD, Euler 3-2-1)::

    e_phi = phi - phi_ref,  e_theta = theta - (theta_trim + dtheta_ref),  e_psi = psi - psi_ref
    a_p = -k_p p - k_phi e_phi                                  (roll: PD)
    a_q = -k_q q - k_theta e_theta - k_itheta int e_theta       (pitch: PI + rate)
    a_r = -k_r r - k_psi e_psi - k_ipsi int e_psi               (yaw: PI + rate)
    fins = clip(u_trim + W [a_p, a_q, a_r], u_trim - limit, u_trim + limit)

``a`` are commanded angular accelerations [rad/s^2]; the allocation W (m, 3) is the
pseudo-inverse of the fins' angular-acceleration effectiveness ``B_rot = d(p', q', r')/d(fins)``
of the linearised model, so any fin layout is served and each axis sees unit effectiveness.
The gains place each axis's poles from the stability derivatives of the same linearisation at
trim (``A = df/dx``):

- pitch, with M_alpha = dq'/dw u0, M_q = dq'/dq, Z_w = dw'/dw, closed loop
  s^3 + a2 s^2 + a1 s + a0 = (s + c)(s^2 + 2 zeta w s + w^2):
  k_q = a2 + M_q + Z_w,  k_theta = a1 + M_alpha,  k_itheta = a0;
- yaw likewise with N_beta = dr'/dv V0 (sign: beta ~ -psi over a short time), N_r, Y_v:
  k_r = a2 + N_r + Y_v,  k_psi = a1 - N_beta,  k_ipsi = a0;
- roll, s^2 + 2 zeta_r w_r s + w_r^2 on p' = L_p p + a_p: k_p = 2 zeta_r w_r + L_p, k_phi = w_r^2.

Defaults: pitch and yaw w = 8 rad/s, zeta = 0.7, c = 2 rad/s; roll w_r = 5 rad/s, zeta_r = 0.7;
the fins are clipped to trim +- 5 deg (the envelope model's fin range). Integrators stop while
the fins are clipped (anti-windup by conditional integration).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ..frames import RIGID_STATE_NAMES

__all__ = ["AutopilotDesign", "AutopilotGains", "design_gains", "gains_for", "linearize", "Autopilot"]


@dataclass(frozen=True)
class AutopilotDesign:
    """Closed-loop pole targets [rad/s] and the fin clip about trim [rad]."""

    pitch_yaw_omega_rad_s: float = 8.0
    pitch_yaw_zeta: float = 0.7
    integral_pole_rad_s: float = 2.0
    roll_omega_rad_s: float = 5.0
    roll_zeta: float = 0.7
    fin_limit_rad: float = math.radians(5.0)

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"autopilot.{k}: must be a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class AutopilotGains:
    """Gains (rate gains [1/s], attitude [1/s^2], integral [1/s^3]: angular accelerations per
    error), the allocation W (m, 3), the trim they are about and the derivatives they came from."""

    k_p: float
    k_phi: float
    k_q: float
    k_theta: float
    k_itheta: float
    k_r: float
    k_psi: float
    k_ipsi: float
    allocation: np.ndarray
    x_trim: np.ndarray
    u_trim: np.ndarray
    fin_limit_rad: float
    theta_trim_rad: float
    derivatives: dict[str, float] = field(default_factory=dict)

    def table(self) -> dict[str, float]:
        """The scalar gains and derivatives (for logs and docs)."""
        g = {k: float(getattr(self, k)) for k in ("k_p", "k_phi", "k_q", "k_theta", "k_itheta",
                                                     "k_r", "k_psi", "k_ipsi")}
        return {**g, **self.derivatives}


def linearize(rates: Callable[[np.ndarray, np.ndarray], np.ndarray], x0: np.ndarray, u0: np.ndarray,
              dx: np.ndarray | None = None, du: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(A (n, n), B (n, m)) by central differences of a batched ``rates(X (N, n), U (N, m))`` at
    (x0, u0), all perturbations in one batch; steps default to 1e-6 (1 + |x0|)."""
    x0, u0 = np.asarray(x0, float), np.asarray(u0, float)
    n, m = x0.size, u0.size
    hx = 1e-6 * (1 + np.abs(x0)) if dx is None else np.asarray(dx, float)
    hu = 1e-6 * (1 + np.abs(u0)) if du is None else np.asarray(du, float)
    E = np.eye(n + m)
    h = np.concatenate([hx, hu])
    Z = np.concatenate([np.tile(np.concatenate([x0, u0]), (n + m, 1)) + E * h,
                        np.tile(np.concatenate([x0, u0]), (n + m, 1)) - E * h])
    F = rates(Z[:, :n], Z[:, n:])
    J = (F[: n + m] - F[n + m:]).T / (2 * h)
    return J[:, :n], J[:, n:]


def design_gains(A: np.ndarray, B: np.ndarray, x_trim: np.ndarray, u_trim: np.ndarray,
                 state_names: Sequence[str], design: AutopilotDesign | None = None) -> AutopilotGains:
    """Gains by pole placement on the linearised model's stability derivatives (module docstring)."""
    d = design or AutopilotDesign()
    names = list(state_names)
    missing = [s for s in RIGID_STATE_NAMES if s not in names]
    if missing:
        raise ValueError(f"autopilot: the model lacks the rigid-body states {missing}")
    i = {s: names.index(s) for s in RIGID_STATE_NAMES}
    x_trim = np.asarray(x_trim, float)
    u0 = float(x_trim[i["u"]])
    V0 = float(np.linalg.norm(x_trim[[i["u"], i["v"], i["w"]]]))
    B_rot = np.asarray(B)[[i["p"], i["q"], i["r"]]]
    if np.linalg.matrix_rank(B_rot) < 3:
        raise ValueError("autopilot: the fins cannot command all three angular accelerations "
                         f"(rank of d(p', q', r')/d(fins) is {np.linalg.matrix_rank(B_rot)})")
    W = np.linalg.pinv(B_rot)
    der = {"M_alpha": float(A[i["q"], i["w"]] * u0), "M_q": float(A[i["q"], i["q"]]),
           "Z_w": float(A[i["w"], i["w"]]), "N_beta": float(A[i["r"], i["v"]] * V0),
           "N_r": float(A[i["r"], i["r"]]), "Y_v": float(A[i["v"], i["v"]]), "L_p": float(A[i["p"], i["p"]])}
    w, z, c = d.pitch_yaw_omega_rad_s, d.pitch_yaw_zeta, d.integral_pole_rad_s
    a2, a1, a0 = c + 2 * z * w, w * w + 2 * c * z * w, c * w * w
    return AutopilotGains(
        k_p=2 * d.roll_zeta * d.roll_omega_rad_s + der["L_p"], k_phi=d.roll_omega_rad_s ** 2,
        k_q=a2 + der["M_q"] + der["Z_w"], k_theta=a1 + der["M_alpha"], k_itheta=a0,
        k_r=a2 + der["N_r"] + der["Y_v"], k_psi=a1 - der["N_beta"], k_ipsi=a0,
        allocation=W, x_trim=x_trim.copy(), u_trim=np.asarray(u_trim, float).copy(),
        fin_limit_rad=d.fin_limit_rad, theta_trim_rad=float(x_trim[i["theta"]]), derivatives=der)


def gains_for(dyn: Any, design: AutopilotDesign | None = None) -> AutopilotGains:
    """The gains of dynamics ``dyn`` (a ROM or a plant: ``rates``, ``trim``, ``state_names``)
    linearised at its trim, as autopilot_node designs them at start-up."""
    x0, u0 = (np.asarray(a, dtype=float) for a in dyn.trim)
    return design_gains(*linearize(dyn.rates, x0, u0), x0, u0, dyn.state_names, design)


class Autopilot:
    """The law for N runs: ``command(rigid (N, 12), ref (N, 3), dt_s)`` -> fins (N, m) [rad].

    ``rigid`` holds u v w p q r x y z phi theta psi (:data:`RIGID_STATE_NAMES`); ``ref`` the
    attitude references (phi, theta increment over trim, psi) [rad]; ``dt_s`` the control period
    the integrators advance by (forward Euler). State: the two integrators (N,)."""

    def __init__(self, gains: AutopilotGains, n_runs: int = 1) -> None:
        self.g = gains
        self.i_theta = np.zeros(n_runs)
        self.i_psi = np.zeros(n_runs)

    def reset(self) -> None:
        self.i_theta[:] = 0.0
        self.i_psi[:] = 0.0

    def command(self, rigid: np.ndarray, ref: np.ndarray, dt_s: float) -> np.ndarray:
        g = self.g
        X = np.atleast_2d(rigid)
        R = np.atleast_2d(ref)
        p, q, r, phi, th, psi = X[:, 3], X[:, 4], X[:, 5], X[:, 9], X[:, 10], X[:, 11]
        e_phi = phi - R[:, 0]
        e_th = th - (g.theta_trim_rad + R[:, 1])
        e_psi = np.angle(np.exp(1j * (psi - R[:, 2])))          # wrapped to (-pi, pi]
        a_p = -g.k_p * p - g.k_phi * e_phi
        a_q = -g.k_q * q - g.k_theta * e_th - g.k_itheta * self.i_theta
        a_r = -g.k_r * r - g.k_psi * e_psi - g.k_ipsi * self.i_psi
        W = g.allocation                                        # elementwise: a run's bits do not
        raw = g.u_trim + a_p[:, None] * W[:, 0] + a_q[:, None] * W[:, 1] + a_r[:, None] * W[:, 2]  # depend on N
        lo, hi = g.u_trim - g.fin_limit_rad, g.u_trim + g.fin_limit_rad
        fins = np.clip(raw, lo, hi)
        free = np.all(fins == raw, axis=1)                      # conditional integration
        self.i_theta += np.where(free, e_th * dt_s, 0.0)
        self.i_psi += np.where(free, e_psi * dt_s, 0.0)
        return fins
