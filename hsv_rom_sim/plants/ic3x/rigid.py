"""The IC3X's exact part under the loads contract (plants/flow.py): kind ``rigid_body_modal``.

Flat-Earth 6-DOF rigid body in body axes with two mean-axes bending modes (plant.py's module
docstring has the equations; :meth:`RigidBodyModal.rates_from_loads` is the code
``IC3XPlant.f`` itself runs). Loads (q = 8): X Y Z [N] force, L M N [N m] moment about the CG
(body axes), Q1 Q2 [N m per unit eta] generalized modal forces.

Flow variables (d = 15, :data:`FLOW_NAMES`): airspeed V = |v_air| [m/s], alpha = atan(w/u),
beta = asin(v/V) [rad] of the air-relative body velocity, air-relative p q r [rad/s], altitude
h = h0 - z [m], eta1 eta2 [-], eta1dot eta2dot [1/s], and the orthonormal fin mixes [rad]

    P = (f1 + f2 + f3 + f4)/2,  Y = (-f1 + f2 - f3 + f4)/2,  R = (f1 + f2 - f3 - f4)/2,
    S = (f1 - f2 - f3 + f4)/2          (pitch, yaw, roll, squeeze; fins = H^T mixes)

Polynomial inputs: the same with (alpha, beta) replaced by the total angle of attack
alpha_t = acos(cos alpha cos beta) and the aerodynamic roll angle phi_a = atan(tan beta / sin
alpha) (= atan(v / w); alpha > 0 in the envelope). Learning frame: the aeroballistic frame,
the loads' (y, z) pairs (Y, Z), (M, N), (Q1, Q2) rotated about x by phi_a, where the body's
normal force depends on alpha_t alone. Load scale: q_bar S_ref for forces, q_bar S_ref l_ref for
moments and modal forces (q_bar = rho(h) V^2 / 2, US 1976). Mirror symmetry y -> -y: odd are
phi_a, p, r, eta1, eta1dot, Y, R and the loads Y_a, L, N_a, Q1_a.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ..flow import FlowPhysics, VehicleDispersion, check_air, register_physics, wind_body
from .atmosphere import atmosphere

__all__ = ["RigidBodyModal", "FLOW_NAMES", "POLY_NAMES", "LOAD_NAMES", "FIN_MIX"]

LOAD_NAMES = ("X", "Y", "Z", "L", "M", "N", "Q1", "Q2")
LOAD_UNITS = ("N", "N", "N", "N m", "N m", "N m", "N m", "N m")
FLOW_NAMES = ("V", "alpha", "beta", "p", "q", "r", "h", "eta1", "eta2", "eta1dot", "eta2dot",
              "P", "Y", "R", "S")
FLOW_UNITS = ("m/s", "rad", "rad", "rad/s", "rad/s", "rad/s", "m", "1", "1", "1/s", "1/s",
              "rad", "rad", "rad", "rad")
POLY_NAMES = ("V", "alpha_t", "phi_a") + FLOW_NAMES[3:]
#: fin mixes = FIN_MIX @ fins; FIN_MIX orthonormal (fins = FIN_MIX.T @ mixes)
FIN_MIX = 0.5 * np.array([[1, 1, 1, 1], [-1, 1, -1, 1], [1, 1, -1, -1], [1, -1, -1, 1]], float)
_PAIRS = ((1, 2), (4, 5), (6, 7))


@register_physics
class RigidBodyModal(FlowPhysics):
    """Constants [SI]: mass, inertia (Ixx, Iyy, Izz), gravity g, thrust along body x, modal
    omega [rad/s], zeta [-], generalized mass, reference altitude h0 (altitude = h0 - z), load
    reference area s_ref [m^2] and length l_ref [m]."""

    kind = "rigid_body_modal"
    load_names = LOAD_NAMES
    load_units = LOAD_UNITS
    flow_names = FLOW_NAMES
    flow_units = FLOW_UNITS
    poly_names = POLY_NAMES
    poly_parity = np.array([1, 1, -1, -1, 1, -1, 1, -1, 1, -1, 1, 1, -1, -1, 1])
    load_parity = np.array([1, -1, 1, -1, 1, -1, -1, 1])
    input_flow_names = ("P", "Y", "R", "S")

    def __init__(self, mass_kg: float, inertia_kgm2: Sequence[float], g_mps2: float,
                 thrust_n: float, omega_rad_s: float, zeta: float, generalized_mass: float,
                 h0_m: float, s_ref_m2: float, l_ref_m: float) -> None:
        self.mass = float(mass_kg)
        self.inertia = np.array([float(a) for a in inertia_kgm2])
        self.g = float(g_mps2)
        self.thrust = float(thrust_n)
        self.omega = float(omega_rad_s)
        self.zeta = float(zeta)
        self.mgen = float(generalized_mass)
        self.h0 = float(h0_m)
        self.s_ref = float(s_ref_m2)
        self.l_ref = float(l_ref_m)
        if self.inertia.shape != (3,):
            raise ValueError(f"inertia_kgm2: expected 3 values, got {self.inertia.shape}")

    def params(self) -> dict[str, Any]:
        return {"mass_kg": self.mass, "inertia_kgm2": [float(a) for a in self.inertia],
                "g_mps2": self.g, "thrust_n": self.thrust, "omega_rad_s": self.omega,
                "zeta": self.zeta, "generalized_mass": self.mgen, "h0_m": self.h0,
                "s_ref_m2": self.s_ref, "l_ref_m": self.l_ref}

    # --- flow variables --------------------------------------------------------------------
    def air_relative(self, X: np.ndarray, air: np.ndarray | None) -> np.ndarray:
        """States (N, 16) with (u, v, w, p, q, r) made air-relative; X itself without air."""
        a = check_air(air, X.shape[0])
        if a is None:
            return X
        Xr = X.astype(np.result_type(X, a, float), copy=True)
        Xr[:, 0:3] = X[:, 0:3] - a[:, 0:3] - wind_body(X[:, 9:12], a[:, 6:9])
        Xr[:, 3:6] = X[:, 3:6] - a[:, 3:6]
        return Xr

    def flow_variables(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None) -> np.ndarray:
        Xr = self.air_relative(X, air)
        u, v, w = Xr[:, 0], Xr[:, 1], Xr[:, 2]
        V = np.sqrt(u * u + v * v + w * w)
        mix = U @ FIN_MIX.T
        return np.column_stack([V, np.arctan(w / u), np.arcsin(v / V), Xr[:, 3], Xr[:, 4], Xr[:, 5],
                                self.h0 - X[:, 8], X[:, 12], X[:, 13], X[:, 14], X[:, 15], mix])

    def flow_point(self, x: np.ndarray, u: np.ndarray) -> list[float]:
        """:meth:`flow_variables` of one real point in still air, in scalar arithmetic (the
        simulator's guard calls it every step)."""
        u_, v_, w_ = float(x[0]), float(x[1]), float(x[2])
        V = math.sqrt(u_ * u_ + v_ * v_ + w_ * w_)
        f1, f2, f3, f4 = float(u[0]), float(u[1]), float(u[2]), float(u[3])
        return [V, math.atan(w_ / u_) if u_ != 0.0 else math.copysign(math.pi / 2, w_),
                math.asin(v_ / V) if V > 0.0 and abs(v_) <= V else math.nan,
                float(x[3]), float(x[4]), float(x[5]), self.h0 - float(x[8]), float(x[12]),
                float(x[13]), float(x[14]), float(x[15]), 0.5 * (f1 + f2 + f3 + f4),
                0.5 * (-f1 + f2 - f3 + f4), 0.5 * (f1 + f2 - f3 - f4), 0.5 * (f1 - f2 - f3 + f4)]

    def flow_to_state(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = W.shape[0]
        X = np.zeros((N, 16), dtype=W.dtype)
        V, a, b = W[:, 0], W[:, 1], W[:, 2]
        X[:, 0] = V * np.cos(a) * np.cos(b)
        X[:, 1] = V * np.sin(b)
        X[:, 2] = V * np.sin(a) * np.cos(b)
        X[:, 3:6] = W[:, 3:6]
        X[:, 8] = self.h0 - W[:, 6]
        X[:, 12:16] = W[:, 7:11]
        return X, W[:, 11:15] @ FIN_MIX

    def aero_angles(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(alpha_t, phi_a) (N,) [rad] of W; complex-safe."""
        a, b = W[:, 1], W[:, 2]
        cb = np.cos(b)
        return np.arccos(np.cos(a) * cb), np.arctan(np.sin(b) / (np.sin(a) * cb))

    def poly_variables(self, W: np.ndarray) -> np.ndarray:
        at, pa = self.aero_angles(W)
        return np.column_stack([W[:, 0], at, pa, W[:, 3:]])

    def load_scale(self, W: np.ndarray) -> np.ndarray:
        qb = 0.5 * atmosphere(W[:, 6]).rho * W[:, 0] * W[:, 0]
        ref = np.array([self.s_ref] * 3 + [self.s_ref * self.l_ref] * 5)
        return qb[:, None] * ref[None, :]

    def _rotate(self, L: np.ndarray, W: np.ndarray, sign: float) -> np.ndarray:
        _, pa = self.aero_angles(W)
        c, s = np.cos(pa), sign * np.sin(pa)
        out = L.copy()
        for i, j in _PAIRS:
            out[:, i] = L[:, i] * c - L[:, j] * s
            out[:, j] = L[:, i] * s + L[:, j] * c
        return out

    def to_frame(self, L: np.ndarray, W: np.ndarray) -> np.ndarray:
        return self._rotate(L, W, 1.0)

    def from_frame(self, C: np.ndarray, W: np.ndarray) -> np.ndarray:
        return self._rotate(C, W, -1.0)

    def auto_bounds(self, W: np.ndarray, L: np.ndarray, names: tuple[str, ...],
                    margin: float) -> dict[str, tuple[float, float]]:
        """Bending "as far as the plant goes": the static deflection eta_s = Q / (M_gen omega^2)
        over the rigid points, its range widened by ``margin`` of its span on each side; the
        modal rates +- omega x span."""
        es = L[:, 6:8] / (self.mgen * self.omega ** 2)
        slo, shi = es.min(0), es.max(0)
        span = shi - slo
        out = {}
        for i, (e, ed) in enumerate((("eta1", "eta1dot"), ("eta2", "eta2dot"))):
            out[e] = (float(slo[i] - margin * span[i]), float(shi[i] + margin * span[i]))
            out[ed] = (float(-self.omega * span[i]), float(self.omega * span[i]))
        bad = [n for n in names if n not in out]
        if bad:
            raise ValueError(f"envelope.variables: 'auto' is for the bending states only, not {bad}")
        return {n: out[n] for n in names}

    # --- the exact part --------------------------------------------------------------------
    def rates_from_loads(self, X: np.ndarray, U: np.ndarray, L: np.ndarray,
                         vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """Rates (N, 16): IC3XPlant's equations (plant.py) with the loads L (N, 8)."""
        return self.rates_thrust(X, U, L, self.thrust, vehicle)

    def rates_thrust(self, X: np.ndarray, U: np.ndarray, L: np.ndarray, thrust: Any,
                     vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """:meth:`rates_from_loads` with the thrust [N] given (scalar or (N,): the trim frees it)."""
        F, Mo, Q = L[:, 0:3], L[:, 3:6], L[:, 6:8]
        m, g = self.mass, self.g
        Ixx, Iyy, Izz = self.inertia
        if vehicle is not None:                   # one vehicle, or one per row (plants/flow.py)
            m = m * vehicle.mass_scale
            inertia = np.asarray(self.inertia) * vehicle.inertia_scale
            Ixx, Iyy, Izz = inertia[..., 0], inertia[..., 1], inertia[..., 2]
            if vehicle.has_cg_offset:
                Mo = Mo - np.cross(np.broadcast_to(vehicle.cg_offset_m, F.shape), F)
        u, v, w, p, q, r = (X[:, i] for i in range(6))
        eta, etad = X[:, 12:14], X[:, 14:16]
        sa, ca = np.sin(X[:, 9:12]), np.cos(X[:, 9:12])
        sf, st, sp = sa[:, 0], sa[:, 1], sa[:, 2]
        cf, ct, cp = ca[:, 0], ca[:, 1], ca[:, 2]
        out = np.empty((X.shape[0], 16), dtype=np.result_type(X, U, F, float))
        out[:, 0] = r * v - q * w - g * st + (F[:, 0] + thrust) / m
        gct = g * ct
        out[:, 1] = p * w - r * u + gct * sf + F[:, 1] / m
        out[:, 2] = q * u - p * v + gct * cf + F[:, 2] / m
        out[:, 3] = (Mo[:, 0] + (Iyy - Izz) * q * r) / Ixx
        out[:, 4] = (Mo[:, 1] + (Izz - Ixx) * r * p) / Iyy
        out[:, 5] = (Mo[:, 2] + (Ixx - Iyy) * p * q) / Izz
        sfst, cfst = sf * st, cf * st
        out[:, 6] = u * ct * cp + v * (sfst * cp - cf * sp) + w * (cfst * cp + sf * sp)
        out[:, 7] = u * ct * sp + v * (sfst * sp + cf * cp) + w * (cfst * sp - sf * cp)
        out[:, 8] = -u * st + (v * sf + w * cf) * ct
        qs = q * sf + r * cf
        out[:, 9] = p + qs * st / ct
        out[:, 10] = q * cf - r * sf
        out[:, 11] = qs / ct
        om, ze = self.omega, self.zeta
        out[:, 12:14] = etad
        out[:, 14:16] = Q / self.mgen - (2 * ze * om) * etad - (om * om) * eta
        return out
