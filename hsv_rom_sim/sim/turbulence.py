"""Atmospheric disturbances: Dryden turbulence, discrete 1-cos gusts, steady wind (no ROS).

**Dryden turbulence** (MIL-F-8785C section 3.7; MIL-HDBK-1797 appendix A). With Taylor's frozen
field the spatial spectra become temporal ones at airspeed V; one-sided power spectral densities
over omega [rad/s] (the integral over [0, inf) is the variance):

    Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)
    Phi_v(w) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2   (w_g alike)
    Phi_p(w) = sigma_w^2 0.8 (pi L_w / (4 b))^(1/3) / (V L_w (1 + (4 b w / (pi V))^2))
    q_g = -(1/V) dw_g/dt / (1 + 4 b_q s / (pi V)),   r_g = +(1/V) dv_g/dt / (1 + 3 b_q s / (pi V))

(MIL-F-8785C's definitions of the scale lengths: MIL-HDBK-1797 writes the v and w spectra with
2 L_v and 2 L_w.) The shaping filters H with Phi = |H(j w)|^2 are driven by independent white
noises of intensity pi (E[n(t) n(t + tau)] = pi delta(tau)); q_g shares w_g's noise and r_g v_g's.
Signs: a vertical gust growing along the path (the nose meets it first) pitches the air nose
down relative to the body, q_air = q - q_g with q_g = -(1/V) dw_g/dt; likewise r_g = +(1/V)
dv_g/dt. Above 2,000 ft the turbulence is isotropic (sigma_u = sigma_v = sigma_w) with
L_u = L_v = L_w = 1,750 ft (533.4 m); sigma by altitude and probability of exceedance from
MIL-F-8785C Figure 7 (:data:`EXCEEDANCE_SIGMA_FPS`), held at its 80,000-ft value above 80,000 ft
(the figure's top; this vehicle flies at 82,000 ft). b is the vehicle's span; b_q, the length
the pitch and yaw gradients are averaged over, is b in MIL-F-8785C (written for wings) and the
body length for a slender body (``DrydenSpec.gradient_length_m``): the IC3X's fins span 0.55 m
tip to tip on a 4.6-m body.

**Discretisation**: exact for the zero-order-held noise-free part and exact in distribution for
the noise: x_k+1 = Phi x_k + G w_k, Phi = exp(A dt), Cov(G w_k) = int_0^dt e^(A t) B Qc B^T e^(A^T t) dt
(Van Loan, IEEE TAC 23(3), 1978), G its symmetric square root, w_k ~ N(0, I) from a seeded
``numpy.random.Generator``. One step is elementwise arithmetic on (N, state) arrays (no BLAS), so
a run's gusts are the same bit for bit whether it is stepped alone or in a batch, offline, in a
campaign or in sim_node.

**Discrete gust** (1-cos): v(x) = A/2 (1 - cos(2 pi x / L)) for 0 <= x <= L of distance x = V (t -
t0) into it, along a body axis (u, v, w) or a body rate; ``hold=True`` is MIL-F-8785C 3.7.5's
ramp to A over L/2 that then stays. **Steady wind**: a constant velocity of the air in NED.

The outputs are body-axis gust velocities and rates (u_g, v_g, w_g, p_g, q_g, r_g) [m/s, rad/s];
they enter the loads through the air-relative velocity and rates (the dynamics' ``wind``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..util.validate import csv_items

__all__ = ["EXCEEDANCE_PROBABILITIES", "EXCEEDANCE_ALTITUDES_FT", "EXCEEDANCE_SIGMA_FPS", "LEVELS",
           "sigma_by_exceedance", "DrydenSpec", "DrydenFilter", "Turbulence", "DiscreteGust",
           "GUST_AXES", "FT", "NOISE_BLOCKS", "parse_gusts"]

FT = 0.3048
#: MIL-F-8785C Figure 7: RMS intensity [ft/s] of medium/high-altitude turbulence at these altitudes
#: [ft] for each probability of exceedance.
EXCEEDANCE_ALTITUDES_FT = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0,
                           55000.0, 65000.0, 75000.0, 80000.0)
EXCEEDANCE_PROBABILITIES = (1e-1, 2e-2, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
EXCEEDANCE_SIGMA_FPS = (
    (3.2, 2.2, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (4.2, 3.6, 3.3, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),
    (8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0),
    (11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1),
    (15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1),
    (18.7, 21.5, 28.4, 30.2, 30.7, 31.0, 25.2, 23.1, 17.5, 10.7, 8.4, 7.2),
)
#: MIL-F-8785C's names: light 1e-2, moderate 1e-3, severe 1e-5 (and 1e-6, the figure's last curve).
LEVELS = {"light": 1e-2, "moderate": 1e-3, "severe": 1e-5, "extreme": 1e-6}
#: Medium/high-altitude scale length of the Dryden form [m] (1,750 ft).
HIGH_ALTITUDE_SCALE_M = 1750.0 * FT
GUST_AXES = ("u", "v", "w", "p", "q", "r")


def sigma_by_exceedance(altitude_m: float, probability: float | str) -> float:
    """RMS gust intensity [m/s] at ``altitude_m`` for a probability of exceedance (one of
    :data:`EXCEEDANCE_PROBABILITIES`, or light / moderate / severe); linear in altitude between
    the figure's points, held beyond its ends."""
    p = LEVELS.get(probability, probability) if isinstance(probability, str) else probability
    if isinstance(probability, str) and probability not in LEVELS:
        raise ValueError(f"turbulence level: one of {list(LEVELS)} or a probability in "
                         f"{list(EXCEEDANCE_PROBABILITIES)}, got {probability!r}")
    matches = [i for i, q in enumerate(EXCEEDANCE_PROBABILITIES) if math.isclose(float(p), q, rel_tol=1e-9)]
    if not matches:
        raise ValueError(f"turbulence probability of exceedance: one of {list(EXCEEDANCE_PROBABILITIES)} "
                         f"(MIL-F-8785C Figure 7), got {probability!r}")
    row = EXCEEDANCE_SIGMA_FPS[matches[0]]
    return float(np.interp(altitude_m / FT, EXCEEDANCE_ALTITUDES_FT, row)) * FT


@dataclass(frozen=True)
class DrydenSpec:
    """Intensities sigma [m/s], scale lengths L [m], the vehicle's span b [m] (p_g) and the
    length b_q [m] the pitch and yaw gradients are averaged over (the lags of q_g and r_g;
    MIL-F-8785C uses the wing span, None here means the span; a slender body whose span is much
    smaller than its length takes its length), and the airspeed V [m/s] the frozen field is
    convected at (the filters are built for this V)."""

    sigma_u: float
    sigma_v: float
    sigma_w: float
    airspeed_mps: float
    span_m: float
    length_u_m: float = HIGH_ALTITUDE_SCALE_M
    length_v_m: float = HIGH_ALTITUDE_SCALE_M
    length_w_m: float = HIGH_ALTITUDE_SCALE_M
    gradient_length_m: float | None = None

    @property
    def b_q(self) -> float:
        """The length [m] in the q_g and r_g lags (``gradient_length_m``, else the span)."""
        return self.span_m if self.gradient_length_m is None else self.gradient_length_m

    def __post_init__(self) -> None:
        for k in ("sigma_u", "sigma_v", "sigma_w"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"turbulence.{k}: must be a finite number >= 0 m/s, got {v!r}")
        for k in ("airspeed_mps", "span_m", "length_u_m", "length_v_m", "length_w_m", "gradient_length_m"):
            v = getattr(self, k)
            if v is None and k == "gradient_length_m":
                continue
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"turbulence.{k}: must be a finite number > 0, got {v!r}")

    @classmethod
    def high_altitude(cls, altitude_m: float, airspeed_mps: float, span_m: float,
                      level: float | str = "severe", gradient_length_m: float | None = None
                      ) -> DrydenSpec:
        """Isotropic turbulence above 2,000 ft at a probability of exceedance (MIL-F-8785C 3.7.2)."""
        s = sigma_by_exceedance(altitude_m, level)
        return cls(s, s, s, airspeed_mps, span_m, gradient_length_m=gradient_length_m)

    def psd(self, axis: str, omega: np.ndarray) -> np.ndarray:
        """The analytic one-sided PSD of ``axis`` (u, v, w, p; q and r: the filtered gradients) at
        omega [rad/s] ((m/s)^2/(rad/s), or (rad/s)^2/(rad/s) for the rates)."""
        w = np.asarray(omega, dtype=float)
        V, b = self.airspeed_mps, self.span_m
        if axis == "u":
            L = self.length_u_m
            return self.sigma_u ** 2 * (2 * L / (math.pi * V)) / (1 + (L * w / V) ** 2)
        if axis in ("v", "w"):
            L, s = (self.length_v_m, self.sigma_v) if axis == "v" else (self.length_w_m, self.sigma_w)
            x = (L * w / V) ** 2
            return s ** 2 * (L / (math.pi * V)) * (1 + 3 * x) / (1 + x) ** 2
        if axis == "p":
            Lw = self.length_w_m
            return (self.sigma_w ** 2 * 0.8 * (math.pi * Lw / (4 * b)) ** (1 / 3)
                    / (V * Lw * (1 + (4 * b * w / (math.pi * V)) ** 2)))
        if axis == "q":
            return (w / V) ** 2 / (1 + (4 * self.b_q * w / (math.pi * V)) ** 2) * self.psd("w", w)
        if axis == "r":
            return (w / V) ** 2 / (1 + (3 * self.b_q * w / (math.pi * V)) ** 2) * self.psd("v", w)
        raise ValueError(f"axis: one of {GUST_AXES}, got {axis!r}")


def _second_order(sigma: float, L: float, V: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of K (1 + sqrt(3) T s) / (1 + T s)^2, T = L / V, K = sigma sqrt(L / (pi V))."""
    T = L / V
    K = sigma * math.sqrt(L / (math.pi * V))
    A = np.array([[0.0, 1.0], [-1.0 / T ** 2, -2.0 / T]])
    return A, np.array([0.0, 1.0]), np.array([K / T ** 2, K * math.sqrt(3.0) / T])


@dataclass
class DrydenFilter:
    """The six gust outputs as one linear system: x' = A x + B n, y = C x (8 states, 4 noises
    n_u, n_v, n_w, n_p of intensity pi), and its exact discretisation at ``dt``."""

    spec: DrydenSpec
    dt: float
    A: np.ndarray = field(init=False)
    B: np.ndarray = field(init=False)
    C: np.ndarray = field(init=False)
    Phi: np.ndarray = field(init=False)
    G: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt: must be a finite number of seconds > 0, got {self.dt!r}")
        s, V, b = self.spec, self.spec.airspeed_mps, self.spec.span_m
        A = np.zeros((8, 8))
        B = np.zeros((8, 4))
        C = np.zeros((6, 8))
        # u: first order, state 0
        a = V / s.length_u_m
        A[0, 0], B[0, 0] = -a, 1.0
        C[0, 0] = s.sigma_u * math.sqrt(2 * s.length_u_m / (math.pi * V)) * a
        # v: states 1-2, w: states 3-4
        for (i, n, sig, L) in ((1, 1, s.sigma_v, s.length_v_m), (3, 2, s.sigma_w, s.length_w_m)):
            a2, b2, c2 = _second_order(sig, L, V)
            A[i:i + 2, i:i + 2], B[i:i + 2, n] = a2, b2
            C[1 if i == 1 else 2, i:i + 2] = c2
        # p: first order, state 5, its own noise
        tp = 4 * b / (math.pi * V)
        A[5, 5], B[5, 3] = -1.0 / tp, 1.0
        C[3, 5] = s.sigma_w * math.sqrt(0.8 / V) * (math.pi / (4 * b)) ** (1 / 6) / s.length_w_m ** (1 / 3) / tp
        # q: state 6, tau q' = -q - (1/V) w_g'  with w_g' = C_w (A x + B n)
        # r: state 7, tau r' = -r + (1/V) v_g'
        bq = s.b_q
        for (i, tau, sign, row) in ((6, 4 * bq / (math.pi * V), -1.0, 2), (7, 3 * bq / (math.pi * V), 1.0, 1)):
            A[i, i] = -1.0 / tau
            A[i, :] += sign / (V * tau) * (C[row] @ A)
            B[i, :] += sign / (V * tau) * (C[row] @ B)
            C[4 if i == 6 else 5, i] = 1.0
        self.A, self.B, self.C = A, B, C
        # exact discretisation per noise block (u; v with r_g; w with q_g; p): exact zeros across
        # blocks, and each block's covariance square root on its own
        self.Phi, self.G = np.zeros((8, 8)), np.zeros((8, 8))
        for idx in NOISE_BLOCKS:
            ix = np.ix_(idx, idx)
            Phi_b, Q_b = _van_loan(A[ix], B[idx] * math.sqrt(math.pi), self.dt)
            w, U = np.linalg.eigh(0.5 * (Q_b + Q_b.T))
            self.Phi[ix] = Phi_b
            self.G[ix] = (U * np.sqrt(np.clip(w, 0.0, None))) @ U.T

    def stationary_covariance(self) -> np.ndarray:
        """Covariance (8, 8) of the discrete state in steady state (Phi P Phi^T + G G^T = P)."""
        from scipy.linalg import solve_discrete_lyapunov
        P = solve_discrete_lyapunov(self.Phi, self.G @ self.G.T)
        return 0.5 * (P + P.T)

    def stationary_root(self) -> np.ndarray:
        """S (8, 8) with S S^T the stationary covariance, block by block (zeros across blocks)."""
        P = self.stationary_covariance()
        S = np.zeros((8, 8))
        for idx in NOISE_BLOCKS:
            ix = np.ix_(idx, idx)
            w, U = np.linalg.eigh(P[ix])
            S[ix] = (U * np.sqrt(np.clip(w, 0.0, None))) @ U.T
        return S


#: State indexes of the four independent noise blocks: u; v (2) with r_g; w (2) with q_g; p.
NOISE_BLOCKS = ([0], [1, 2, 7], [3, 4, 6], [5])


def _van_loan(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(exp(A dt), int_0^dt e^(A t) B B^T e^(A^T t) dt) (Van Loan 1978)."""
    from scipy.linalg import expm
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


class Turbulence:
    """Seeded Dryden gusts for N runs, produced in blocks of steps.

    Run i has its own ``numpy.random.Generator`` (PCG64 seeded with ``seeds[i]``), starts in the
    filters' stationary distribution (8 normals) and then draws 8 normals per step in step order;
    a generator's stream does not depend on how many values one call draws, and every filter
    operation is elementwise per run in a fixed order, so run i's gusts are the same bit for bit
    whatever N is and however the steps are grouped into blocks (one step in sim_node, thousands
    offline). ``block(K)`` returns the gusts (N, K, 6) of the next K steps: row k is held over
    step k (u_g, v_g, w_g [m/s], p_g, q_g, r_g [rad/s], body axes).
    """

    def __init__(self, filt: DrydenFilter, seeds: Sequence[int] | np.ndarray,
                 compiled: bool | None = None, kernels: Any = None) -> None:
        self.f = filt
        self.seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
        if np.any(self.seeds < 0):
            raise ValueError(f"turbulence.seed: must be integers >= 0, got {self.seeds[self.seeds < 0][:3]}")
        self.n = int(self.seeds.size)
        self.rngs = [np.random.Generator(np.random.PCG64(int(s))) for s in self.seeds]
        S = filt.stationary_root()
        z = self._normals(1)[:, 0, :]                           # (N, 8)
        self.x = np.zeros((self.n, 8))
        _dryden_numpy(np.zeros((8, 8)), S, filt.C, np.zeros((self.n, 8)), z[:, None, :], None, self.x)
        self.steps = 0
        #: an ahead-of-time build with ``dryden_block`` (util/aot.py: the same bits, no numba), or None
        self.kernels = kernels if kernels is not None and hasattr(kernels, "dryden_block") else None
        if self.kernels is not None:
            self.compiled = True
        else:
            from ..util.jit import jit_available
            self.compiled = jit_available() if compiled is None else bool(compiled)

    def _normals(self, k: int) -> np.ndarray:
        """(N, k, 8) standard normals, row i from run i's generator."""
        return np.stack([g.standard_normal((k, 8)) for g in self.rngs], axis=0)

    def block(self, k: int) -> np.ndarray:
        """The gusts (N, k, 6) of the next ``k`` steps; the filters advance k steps."""
        if k < 0:
            raise ValueError(f"steps: must be >= 0, got {k}")
        y = np.empty((self.n, k, 6))
        w = self._normals(k)
        xn = np.empty_like(self.x)
        if self.kernels is not None:
            self.kernels.dryden_block(self.f.Phi, self.f.G, self.f.C, self.x, w, y, xn)
        elif self.compiled:
            from .kernels import dryden_block
            dryden_block(self.f.Phi, self.f.G, self.f.C, self.x, w, y, xn)
        else:
            _dryden_numpy(self.f.Phi, self.f.G, self.f.C, self.x, w, y, xn)
        self.x = xn
        self.steps += k
        return y

    def step(self) -> np.ndarray:
        """The gusts (N, 6) of this step; the filters advance one step."""
        return self.block(1)[:, 0, :]


def _dryden_numpy(Phi: np.ndarray, G: np.ndarray, C: np.ndarray, x0: np.ndarray, w: np.ndarray,
                  y: np.ndarray | None, xn: np.ndarray) -> None:
    """The filter recursion y_k = C x_k, x_k+1 = Phi x_k + G w_k over w (N, K, 8), vectorised over
    runs, operation for operation as the compiled ``sim.kernels.dryden_block`` (sums over
    columns in index order, zero entries skipped): the two are bit-identical."""
    x = x0.T.copy()                                             # (8, N)
    for k in range(w.shape[1]):
        if y is not None:
            y[:, k, :] = _matvec_cols(C, x).T
        s = _matvec_cols(Phi, x)
        wk = w[:, k, :].T
        for i in range(8):
            for j in range(8):
                if G[i, j] != 0.0:
                    s[i] += G[i, j] * wk[j]
        x = s
    xn[...] = x.T


def _matvec_cols(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    """M (p, q) @ X (q, N) by explicit sums over q in index order, zeros skipped (no BLAS: a
    column's result does not depend on N)."""
    out = np.zeros((M.shape[0], X.shape[1]))
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if M[i, j] != 0.0:
                out[i] += M[i, j] * X[j]
    return out


@dataclass(frozen=True)
class DiscreteGust:
    """A 1-cos gust of ``amplitude`` [m/s, or rad/s for p, q, r] along body ``axis`` over
    ``length_m`` of flown distance, starting at ``start_s``; ``hold``: ramp and stay
    (MIL-F-8785C 3.7.5) instead of up and back down."""

    axis: str
    amplitude: float
    length_m: float
    start_s: float
    hold: bool = False

    def __post_init__(self) -> None:
        if self.axis not in GUST_AXES:
            raise ValueError(f"gust.axis: one of {list(GUST_AXES)}, got {self.axis!r}")
        if not math.isfinite(self.amplitude):
            raise ValueError(f"gust.amplitude: must be finite, got {self.amplitude!r}")
        if not (math.isfinite(self.length_m) and self.length_m > 0):
            raise ValueError(f"gust.length_m: must be > 0 m, got {self.length_m!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"gust.start_s: must be >= 0 s, got {self.start_s!r}")

    def value(self, t: np.ndarray, airspeed_mps: float) -> np.ndarray:
        """The gust at times t [s] (any shape) flown at ``airspeed_mps``."""
        x = airspeed_mps * (np.asarray(t, dtype=float) - self.start_s)
        if self.hold:
            ramp = 0.5 * self.amplitude * (1 - np.cos(2 * math.pi * np.clip(x, 0, None) / self.length_m))
            return np.where(x < 0, 0.0, np.where(x < 0.5 * self.length_m, ramp, self.amplitude))
        inside = (x >= 0) & (x <= self.length_m)
        return np.where(inside, 0.5 * self.amplitude * (1 - np.cos(2 * math.pi * x / self.length_m)), 0.0)


def parse_gusts(items: Sequence[str], label: str = "gusts") -> list[DiscreteGust]:
    """``["w,3.0,150,1.0", "q,0.01,300,2.0,hold"]`` -> gusts (axis, amplitude [m/s or rad/s],
    length [m], start [s], optional ``hold``); errors name the item."""
    out = []
    for where, parts in csv_items(items, label):
        if len(parts) not in (4, 5) or (len(parts) == 5 and parts[4] != "hold"):
            raise ValueError(f"{where}: expected 'axis,amplitude,length_m,start_s[,hold]'")
        try:
            amp, length, start = (float(p) for p in parts[1:4])
        except ValueError:
            raise ValueError(f"{where}: amplitude, length_m and start_s must be numbers") from None
        try:
            out.append(DiscreteGust(parts[0], amp, length, start, hold=len(parts) == 5))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    return out
