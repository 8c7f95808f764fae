"""Nonlinear spring-mass-damper chain (paper section III.A.1, Figure 2, eq. 14).

``n`` masses in a line, mass 1 tied to a fixed wall. Spring i joins mass i-1 (the wall for
i = 1) to mass i; its force is a polynomial of its elongation e_i = x_i - x_{i-1}:

    F_i(e) = sum_{j=1..p} a_j e^j            [N], order p in 1..6

and damper i gives c (v_i - v_{i-1}). One force input u [N] acts on the last mass. States are
ordered as eq. 14: positions x_1..x_n [m], then velocities v_1..v_n [m/s]:

    m_i dv_i/dt = -F_i(e_i) - c (v_i - v_{i-1}) + F_{i+1}(e_{i+1}) + c (v_{i+1} - v_i) + [i = n] u

Defaults (the paper's Table 1 values are not available): m_i = 1 kg, c = 0.1 N s/m and
a_j = 2^(1-j) N/m^j (1, 1/2, 1/4, ...): the linear term dominates, so springs of every order stay
restoring for |e| < 1.5 m, which covers the paper's test (last mass displaced by 1 and released).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .base import Plant, SampleBox, Variable
from .flow import FlowPhysics, LoadsPlant, VehicleDispersion, register_physics

__all__ = ["SpringMassChain", "default_coefficients", "ChainPhysics"]


@register_physics
class ChainPhysics(FlowPhysics):
    """The chain's exact part under the loads contract (plants/flow.py): kind ``spring_chain``.

    Flow variables: the elongations e_i = x_i - x_{i-1} [m] (x_0 = 0, the wall); loads: the
    spring forces T_i = F_i(e_i) [N] (what the ROM learns); exact: x_i' = v_i and Newton's law
    with the dampers c (v_i - v_{i-1}) and the input force on the last mass (eq. 14). No mirror
    symmetry is declared (the spring polynomials have even terms); no air. A dispersion scales
    the masses (``mass_scale``; the chain has no inertia or CG).
    """

    kind = "spring_chain"
    takes_air = False

    def __init__(self, n_masses: int, mass_kg: float, damping_ns_per_m: float) -> None:
        self.n = int(n_masses)
        self.mass_kg = float(mass_kg)
        self.damping = float(damping_ns_per_m)
        self.load_names = tuple(f"T{i + 1}" for i in range(self.n))
        self.load_units = ("N",) * self.n
        self.flow_names = tuple(f"e{i + 1}" for i in range(self.n))
        self.flow_units = ("m",) * self.n
        self.poly_names = self.flow_names

    def params(self) -> dict[str, Any]:
        return {"n_masses": self.n, "mass_kg": self.mass_kg, "damping_ns_per_m": self.damping}

    def elongations(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(e, de) (N, n): spring elongations [m] and their rates [m/s]."""
        n = self.n
        x, v = X[:, :n], X[:, n:]
        e = np.empty_like(x)
        de = np.empty_like(v)
        e[:, 0] = x[:, 0]
        de[:, 0] = v[:, 0]
        np.subtract(x[:, 1:], x[:, :-1], out=e[:, 1:])
        np.subtract(v[:, 1:], v[:, :-1], out=de[:, 1:])
        return e, de

    def flow_variables(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None) -> np.ndarray:
        if air is not None:
            raise ValueError("air: the spring-mass chain has no air (give air=None)")
        return self.elongations(X)[0]

    def flow_to_state(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        N = W.shape[0]
        X = np.zeros((N, 2 * self.n), dtype=W.dtype)
        X[:, :self.n] = np.cumsum(W, axis=1)
        return X, np.zeros((N, 1), dtype=W.dtype)

    def rates_from_loads(self, X: np.ndarray, U: np.ndarray, L: np.ndarray,
                         vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """Rates (N, 2n) of eq. 14 with the spring forces L (N, n)."""
        n = self.n
        m: Any = self.mass_kg
        if vehicle is not None:
            if np.any(vehicle.inertia_scale != 1.0) or vehicle.has_cg_offset:
                raise ValueError("vehicle: the chain takes mass_scale only (no inertia, no CG)")
            m = m * vehicle.mass_scale        # a number, or (N,) one per row
        _, de = self.elongations(X)
        t = np.array(L, dtype=np.result_type(L, X, float))   # tension of each link (N, n)
        de *= self.damping
        t += de
        out = np.empty_like(X, dtype=np.result_type(X, U, t, float))   # keeps X's memory layout
        out[:, :n] = X[:, n:]
        acc = out[:, n:]
        np.negative(t, out=acc)
        acc[:, :-1] += t[:, 1:]
        acc[:, -1] += U[:, 0]
        if np.ndim(m):                               # one mass scale per row
            acc *= (1.0 / np.asarray(m))[:, None]
        elif m != 1.0:                               # (x 1.0 is exact: skip the pass)
            acc *= 1.0 / m
        return out


def default_coefficients(order: int) -> tuple[float, ...]:
    """Default spring polynomial a_1..a_p = 2^(1-j) [N/m^j]."""
    return tuple(2.0 ** (1 - j) for j in range(1, order + 1))


class SpringMassChain(Plant, LoadsPlant):
    """Chain of ``n_masses`` masses with polynomial springs of ``order`` 1..6 (eq. 14)."""

    plant_id = "chain"

    def __init__(self, n_masses: int = 8, order: int = 3,
                 coefficients: Sequence[float] | None = None,
                 mass_kg: float = 1.0, damping_ns_per_m: float = 0.1,
                 position_range_m: float = 1.5, velocity_range_m_per_s: float = 2.0,
                 force_range_n: float = 1.0) -> None:
        if not isinstance(n_masses, (int, np.integer)) or n_masses < 1:
            raise ValueError(f"n_masses: must be an integer >= 1, got {n_masses!r}")
        if not isinstance(order, (int, np.integer)) or not 1 <= order <= 6:
            raise ValueError(f"order: must be an integer in 1..6, got {order!r}")
        coeffs = tuple(float(c) for c in (coefficients if coefficients is not None
                                          else default_coefficients(order)))
        if len(coeffs) != order:
            raise ValueError(f"coefficients: need {order} values a_1..a_{order}, got {len(coeffs)}")
        if not np.all(np.isfinite(coeffs)):
            raise ValueError(f"coefficients: must be finite, got {coeffs}")
        if not (np.isfinite(mass_kg) and mass_kg > 0):
            raise ValueError(f"mass_kg: must be > 0, got {mass_kg!r}")
        if not (np.isfinite(damping_ns_per_m) and damping_ns_per_m >= 0):
            raise ValueError(f"damping_ns_per_m: must be >= 0, got {damping_ns_per_m!r}")
        for name, val in (("position_range_m", position_range_m),
                          ("velocity_range_m_per_s", velocity_range_m_per_s),
                          ("force_range_n", force_range_n)):
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"{name}: must be > 0, got {val!r}")
        self.n_masses = int(n_masses)
        self.order = int(order)
        self.coefficients = coeffs
        self.mass_kg = float(mass_kg)
        self.damping = float(damping_ns_per_m)
        self._ranges = (float(position_range_m), float(velocity_range_m_per_s), float(force_range_n))
        n = self.n_masses
        self.states = tuple(Variable(f"x{i + 1}", "m", f"position of mass {i + 1}") for i in range(n)) + \
            tuple(Variable(f"v{i + 1}", "m/s", f"velocity of mass {i + 1}") for i in range(n))
        self.inputs = (Variable("F", "N", "force on the last mass"),)
        # polynomial and its derivative, highest power first for Horner's rule
        self._a = np.array(coeffs)
        self._physics = ChainPhysics(self.n_masses, self.mass_kg, self.damping)

    def config(self) -> dict[str, Any]:
        pr, vr, fr = self._ranges
        return {"n_masses": self.n_masses, "order": self.order,
                "coefficients": list(self.coefficients), "mass_kg": self.mass_kg,
                "damping_ns_per_m": self.damping, "position_range_m": pr,
                "velocity_range_m_per_s": vr, "force_range_n": fr}

    def default_box(self) -> SampleBox:
        n = self.n_masses
        pr, vr, fr = self._ranges
        lo = np.concatenate([-pr * np.ones(n), -vr * np.ones(n), [-fr]])
        hi = -lo
        units = tuple(v.unit for v in self.variables)
        return SampleBox(self.state_names + self.input_names, lo, hi, units)

    # --- model -----------------------------------------------------------------------------
    def spring_force(self, e: np.ndarray) -> np.ndarray:
        """F(e) = sum_j a_j e^j by Horner's rule, in place; complex-safe."""
        acc = self._a[-1] * e
        for a in self._a[-2::-1]:
            acc += a
            acc *= e
        return acc

    def spring_stiffness(self, e: np.ndarray) -> np.ndarray:
        """dF/de = sum_j j a_j e^(j-1)."""
        d = np.arange(1, self.order + 1) * self._a
        acc = d[-1] * np.ones_like(e)
        for a in d[-2::-1]:
            acc = acc * e + a
        return acc

    def _elongations(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._physics.elongations(X)

    # --- the loads contract (plants/flow.py) ---------------------------------------------------
    def flow_physics(self) -> ChainPhysics:
        return self._physics

    def loads_of_flow(self, W: np.ndarray) -> np.ndarray:
        """Spring forces (N, n) [N] at elongations W (N, n) [m]."""
        return self.spring_force(np.array(W, dtype=np.result_type(W, float)))

    def f(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
          vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """Rates (N, 2n) of eq. 14 for X (N, 2n), U (N, 1) (``vehicle``: a mass dispersion)."""
        ph = self._physics
        return ph.rates_from_loads(X, U, self.spring_force(ph.flow_variables(X, U, air)), vehicle)

    def jacobian_sparsity(self) -> np.ndarray:
        """Structural non-zeros (2n, 2n + 1) of [A B]: banded, used to colour complex-step columns."""
        n = self.n_masses
        S = np.zeros((2 * n, 2 * n + 1), dtype=bool)
        i = np.arange(n)
        S[i, n + i] = True
        for off in (-1, 0, 1):
            j = i + off
            ok = (j >= 0) & (j < n)
            S[n + i[ok], j[ok]] = True
            S[n + i[ok], n + j[ok]] = True
        S[2 * n - 1, 2 * n] = True
        return S

    def jacobians_exact(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form A (N, 2n, 2n) and B (N, 2n, 1) of eq. 14."""
        X, U = self.check_batch(X, U)
        N, n = X.shape[0], self.n_masses
        e, _ = self._elongations(X)
        k = self.spring_stiffness(e)                           # (N, n): k_i = F_i'(e_i)
        c = self.damping * np.ones(n)
        A = np.zeros((N, 2 * n, 2 * n), dtype=np.result_type(X, float))
        idx = np.arange(n)
        A[:, idx, n + idx] = 1.0
        # K block: row i: d/dx_i = -(k_i + k_{i+1}), d/dx_{i-1} = k_i, d/dx_{i+1} = k_{i+1}
        k_next = np.concatenate([k[:, 1:], np.zeros((N, 1), dtype=k.dtype)], axis=1)
        c_next = np.concatenate([c[1:], [0.0]])
        A[:, n + idx, idx] = -(k + k_next) / self.mass_kg
        A[:, n + idx[1:], idx[:-1]] = k[:, 1:] / self.mass_kg
        A[:, n + idx[:-1], idx[1:]] = k[:, 1:] / self.mass_kg
        A[:, n + idx, n + idx] = -(c + c_next) / self.mass_kg
        A[:, n + idx[1:], n + idx[:-1]] = c[1:] / self.mass_kg
        A[:, n + idx[:-1], n + idx[1:]] = c[1:] / self.mass_kg
        B = np.zeros((N, 2 * n, 1))
        B[:, -1, 0] = 1.0 / self.mass_kg
        return A, B
