"""IC3X-like flexible hypersonic vehicle: 16 states, 4 fin inputs (paper Tables 2 and 3).

States (paper Table 3 order, SI): u v w [m/s] body velocity (FRD); p q r [rad/s] body rates;
x y z [m] NED displacement from the start point, z positive down from the reference altitude h0
(altitude = h0 - z); phi theta psi [rad] 3-2-1 Euler angles; eta1 eta2 [-] lateral and
longitudinal bending amplitudes; eta1dot eta2dot [1/s]. Inputs fin1..fin4 [rad] (sign convention
in geometry.py / docs/plant-model.md: equal positive deflections pitch the nose up).

Flat-Earth 6-DOF in body axes, constant gravity, Ixz = 0, constant thrust T along the body x axis
through the CG (the thrust line's moment and modal work are omitted: a follower thrust at the
base would add T Phi(L) Phi'(L) = 0.2 % to the modal stiffness, docs/plant-model.md):

    u' = r v - q w - g sin(theta) + (X + T)/m
    v' = p w - r u + g cos(theta) sin(phi) + Y/m
    w' = q u - p v + g cos(theta) cos(phi) + Z/m
    p' = (L + (Iyy - Izz) q r)/Ixx,  q' = (M + (Izz - Ixx) r p)/Iyy,  r' = (N + (Ixx - Iyy) p q)/Izz
    phi' = p + (q sin(phi) + r cos(phi)) tan(theta),  theta' = q cos(phi) - r sin(phi)
    psi' = (q sin(phi) + r cos(phi)) / cos(theta),    [x' y' z'] = C_bn^T [u v w]
    eta_i'' = Q_i / M_gen - 2 zeta w eta_i' - w^2 eta_i       (mean axes, Waszak & Schmidt 1988)

x and y enter no rate (flat Earth); z enters only through the atmosphere at h0 - z. Loads F, M, Q:
aero.py (pressures, skin friction from viscous.py, fin-body interference from interference.py).
Not modelled: aerodynamic heating and the thermal and thermoelastic response of the structure (the
paper's UM/HSV has them), real-gas effects, propulsion-airframe coupling.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ...util.units import DEG
from ..base import Plant, SampleBox, Variable
from ..flow import LoadsPlant, VehicleDispersion, check_air
from .aero import Loads, PanelAero
from .atmosphere import G0, VALID_MAX_M, VALID_MIN_M, atmosphere
from .geometry import IC3XGeometry, MeshSpec, build_mesh
from .rigid import RigidBodyModal
from .structure import IXX, IYY, IZZ, MASS_KG, StructureSpec, build_modes

__all__ = ["IC3XPlant", "STATES", "INPUTS", "DEFAULT_ALTITUDE_M", "DEFAULT_SPEED_MPS",
           "DEFAULT_MESH_LEVEL", "DEFAULT_WALL_TEMPERATURE_K", "BOX_USER_UNITS"]

DEFAULT_ALTITUDE_M = 25_000.0
DEFAULT_SPEED_MPS = 1757.0
DEFAULT_MESH_LEVEL = 3
DEFAULT_WALL_TEMPERATURE_K = 900.0

STATES = (
    Variable("u", "m/s", "body axial velocity (x forward)"),
    Variable("v", "m/s", "body lateral velocity (y starboard)"),
    Variable("w", "m/s", "body vertical velocity (z down)"),
    Variable("p", "rad/s", "roll rate"),
    Variable("q", "rad/s", "pitch rate"),
    Variable("r", "rad/s", "yaw rate"),
    Variable("x", "m", "north displacement (NED) from the start point"),
    Variable("y", "m", "east displacement (NED) from the start point"),
    Variable("z", "m", "down displacement from the reference altitude h0 (altitude = h0 - z)"),
    Variable("phi", "rad", "roll angle (3-2-1 Euler)"),
    Variable("theta", "rad", "pitch angle (3-2-1 Euler)"),
    Variable("psi", "rad", "yaw angle (3-2-1 Euler)"),
    Variable("eta1", "1", "lateral bending amplitude (nose deflection / length, +y)", modal=True),
    Variable("eta2", "1", "longitudinal bending amplitude (nose deflection / length, +z)", modal=True),
    Variable("eta1dot", "1/s", "lateral bending rate", modal=True),
    Variable("eta2dot", "1/s", "longitudinal bending rate", modal=True),
)
INPUTS = tuple(Variable(f"fin{i}", "rad", f"fin {i} deflection ({c} clock position; + = nose-up share)")
               for i, c in zip(range(1, 5), ("45 deg upper-starboard", "135 deg lower-starboard",
                                             "225 deg lower-port", "315 deg upper-port")))

#: The default sampling box in user units (config/ic3x_ranges.yaml holds the same numbers):
#: paper Table 3 shifted about this plant's trim by the rule of paperbox.py (docs/plant-model.md,
#: "Sampling box"; a test re-derives it from the manoeuvre).
BOX_USER_UNITS: dict[str, tuple[float, float, str]] = {
    "u": (1744.0, 1770.0, "m/s"),
    "v": (-0.01, 0.01, "m/s"),
    "w": (186.0, 250.0, "m/s"),
    "p": (-0.6, 0.6, "deg/s"),
    "q": (-23.0, 29.0, "deg/s"),
    "r": (-0.6, 0.6, "deg/s"),
    "x": (0.0, 5400.0, "m"),
    "y": (-0.1, 0.1, "m"),
    "z": (-6.0, 9.0, "m"),
    "phi": (-0.6, 0.6, "deg"),
    "theta": (-1.2, 12.0, "deg"),
    "psi": (-0.6, 0.6, "deg"),
    "eta1": (-0.001, 0.001, "1"),
    "eta2": (-0.001, 0.001, "1"),
    "eta1dot": (-0.1, 0.1, "1/s"),
    "eta2dot": (-0.1, 0.1, "1/s"),
    "fin1": (14.85, 16.35, "deg"),
    "fin2": (14.85, 16.35, "deg"),
    "fin3": (14.85, 16.35, "deg"),
    "fin4": (14.85, 16.35, "deg"),
}


def _si(value: float, unit: str) -> float:
    return value * DEG if unit in ("deg", "deg/s") else value


class IC3XPlant(Plant, LoadsPlant):
    """IC3X-like flexible vehicle (see module docstring and docs/plant-model.md).

    ``mesh_level`` sets the panel mesh (MeshSpec.from_level); ``mesh`` (a MeshSpec mapping)
    overrides it. ``thrust_n`` None trims at (``trim_speed_mps``, ``altitude_m``) at construction
    and keeps that thrust. ``aerodynamics`` False gives the in-vacuo vehicle (tests of the modes).
    ``wall_temperature_k`` is the wall temperature of the skin-friction law [K]; ``viscous`` and
    ``interference`` False drop skin friction and fin-body interference (comparisons, tests).
    """

    plant_id = "ic3x"
    states = STATES
    inputs = INPUTS

    def __init__(self, mesh_level: int = DEFAULT_MESH_LEVEL, altitude_m: float = DEFAULT_ALTITUDE_M,
                 trim_speed_mps: float = DEFAULT_SPEED_MPS, thrust_n: float | None = None,
                 geometry: Mapping[str, Any] | None = None, structure: Mapping[str, Any] | None = None,
                 mesh: Mapping[str, Any] | None = None, aerodynamics: bool = True,
                 wall_temperature_k: float = DEFAULT_WALL_TEMPERATURE_K, viscous: bool = True,
                 interference: bool = True, chunk_rows: int = 128) -> None:
        if not (np.isfinite(altitude_m) and VALID_MIN_M + 1000 <= altitude_m <= VALID_MAX_M - 1000):
            raise ValueError(f"altitude_m: must be in [{VALID_MIN_M + 1000:.0f}, {VALID_MAX_M - 1000:.0f}] m "
                             f"(US 1976 layers modelled), got {altitude_m!r}")
        if not (np.isfinite(trim_speed_mps) and 1000.0 <= trim_speed_mps <= 2500.0):
            raise ValueError(f"trim_speed_mps: must be in [1000, 2500] m/s, got {trim_speed_mps!r}")
        if thrust_n is not None and not (np.isfinite(thrust_n) and thrust_n >= 0):
            raise ValueError(f"thrust_n: must be a finite number >= 0 or None (trim), got {thrust_n!r}")
        if not (np.isfinite(wall_temperature_k) and 200.0 <= wall_temperature_k <= 1500.0):
            raise ValueError(f"wall_temperature_k: must be in [200, 1500] K, got {wall_temperature_k!r}")
        if not isinstance(chunk_rows, (int, np.integer)) or chunk_rows < 1:
            raise ValueError(f"chunk_rows: must be an integer >= 1, got {chunk_rows!r}")
        geometry_args: dict[str, Any] = {k: (tuple(v) if k == "fin_clock_deg" else v)
                                         for k, v in dict(geometry or {}).items()}
        self.geometry = IC3XGeometry(**geometry_args)
        self.structure_spec = StructureSpec(**dict(structure or {}))
        self.mesh_level = int(mesh_level) if mesh is None else None
        self.mesh_spec = MeshSpec(**dict(mesh)) if mesh is not None else MeshSpec.from_level(mesh_level)
        self.altitude_m = float(altitude_m)
        self.trim_speed_mps = float(trim_speed_mps)
        self.aerodynamics = bool(aerodynamics)
        self.wall_temperature_k = float(wall_temperature_k)
        self.viscous, self.interference = bool(viscous), bool(interference)
        self.chunk_rows = int(chunk_rows)
        self.mass = MASS_KG
        self.inertia = np.array([IXX, IYY, IZZ])
        self.g = G0
        self.modes = build_modes(self.geometry, self.structure_spec)
        self.mesh = build_mesh(self.geometry, self.mesh_spec)
        g = self.geometry
        Phi_h, dPhi_h = self.modes.shape(np.array([g.hinge_xi_m]))
        self.aero = PanelAero(self.mesh, *self._modal_vectors(), length_m=g.length_m, cg_xi_m=g.cg_xi_m,
                              radius_m=g.radius_m, hinge_mode=(float(Phi_h[0]), float(dPhi_h[0])),
                              wall_temperature_k=self.wall_temperature_k, viscous=self.viscous,
                              interference=self.interference)
        self._trim_cache = None
        self._physics: RigidBodyModal | None = None
        self._thrust_declared = None if thrust_n is None else float(thrust_n)
        if thrust_n is None:
            from .trim import solve_trim
            self.thrust_n = 0.0
            res = solve_trim(self, speed_mps=self.trim_speed_mps, free_thrust=True)
            self.thrust_n = res.thrust_n
            self._trim_cache = res
        else:
            self.thrust_n = float(thrust_n)

    # --- set-up ----------------------------------------------------------------------------
    def _modal_vectors(self) -> tuple[np.ndarray, np.ndarray]:
        """psi (2, P, 3) panel displacement per unit eta and Omega (2, P, 3) section rotation."""
        m = self.mesh
        Phi, dPhi = self.modes.shape(m.xi)
        arm = m.r - m.sec                       # offset from the section centre on the axis
        P = m.n_panels
        omega = np.zeros((2, P, 3))
        omega[0, :, 2] = -dPhi                  # lateral: deflection +y, rotation about z
        omega[1, :, 1] = dPhi                   # longitudinal: deflection +z, rotation about y
        psi = np.zeros((2, P, 3))
        psi[0, :, 1] = Phi
        psi[1, :, 2] = Phi
        psi = psi + np.cross(omega, arm[None])
        return psi, omega

    @property
    def n_panels(self) -> int:
        return self.mesh.n_panels

    def config(self) -> dict[str, Any]:
        """Declared configuration: ``thrust_n`` is None when the thrust comes from the trim at
        construction (the computed value is in :meth:`derived`)."""
        cfg: dict[str, Any] = {
            "altitude_m": self.altitude_m, "trim_speed_mps": self.trim_speed_mps,
            "thrust_n": self._thrust_declared, "geometry": self.geometry.to_dict(),
            "structure": self.structure_spec.to_dict(), "aerodynamics": self.aerodynamics,
            "wall_temperature_k": self.wall_temperature_k, "viscous": self.viscous,
            "interference": self.interference}
        if self.mesh_level is not None:
            cfg["mesh_level"] = self.mesh_level
        else:
            cfg["mesh"] = dict(vars(self.mesh_spec))
        return cfg

    def derived(self) -> dict[str, Any]:
        """Computed at construction: the thrust [N] (the trim's when ``thrust_n`` is not declared)."""
        return {"thrust_n": float(self.thrust_n)}

    def default_box(self) -> SampleBox:
        names = self.state_names + self.input_names
        lo = np.array([_si(BOX_USER_UNITS[n][0], BOX_USER_UNITS[n][2]) for n in names])
        hi = np.array([_si(BOX_USER_UNITS[n][1], BOX_USER_UNITS[n][2]) for n in names])
        return SampleBox(names, lo, hi, tuple(v.unit for v in self.variables))

    @classmethod
    def air_reference(cls, config: Mapping[str, Any]) -> dict[str, float]:
        """The declared altitude, the span fin tip to fin tip (body diameter + 2 fin spans) and the
        body length [m] (sim/air.py's Dryden filters)."""
        args: dict[str, Any] = {k: (tuple(v) if k == "fin_clock_deg" else v)
                                for k, v in dict(config.get("geometry") or {}).items()}
        g = IC3XGeometry(**args)
        return {"altitude_m": float(config.get("altitude_m", DEFAULT_ALTITUDE_M)),
                "span_m": g.diameter_m + 2.0 * g.fin_span_m, "length_m": g.length_m}

    def validity_box(self) -> SampleBox:
        """Where this plant's physics holds: altitude inside the US 1976 layers it models
        (z = h0 - altitude) and forward speed in the hypersonic range of its panel methods."""
        return SampleBox(("u", "z"), np.array([900.0, self.altitude_m - (VALID_MAX_M - 100.0)]),
                         np.array([2800.0, self.altitude_m - (VALID_MIN_M + 100.0)]), ("m/s", "m"))

    # --- model -----------------------------------------------------------------------------
    def loads(self, X: np.ndarray, U: np.ndarray, fins: bool = True, carry: bool = True) -> Loads:
        """Aerodynamic loads (body axes, about the CG) for states X (N, 16), fins U (N, 4);
        ``fins`` False: the body's own share (no fin-borne term, no carry-over); ``carry``
        False: without the fin pressure carried onto the body (interference factors)."""
        X, U = self.check_batch(X, U)
        parts = [self._loads(X[s:s + self.chunk_rows], U[s:s + self.chunk_rows], fins, carry)
                 for s in range(0, X.shape[0], self.chunk_rows)]
        return Loads(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("F", "M", "Q")))

    def _loads(self, X, U, fins: bool = True, carry: bool = True) -> Loads:
        atm = atmosphere(self.altitude_m - X[:, 8])
        return self.aero.loads(X[:, 0:3], X[:, 3:6], X[:, 12:14], X[:, 14:16], U, atm.rho, atm.a, atm.T,
                               fins=fins, carry=carry)

    def f(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
          vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """State rates (N, 16) for X (N, 16), U (N, 4); real or complex (complex step).
        ``air`` (N, 9) gusts and wind (plants/flow.py: they enter the loads through the
        air-relative velocity and rates), ``vehicle`` a dispersed vehicle; None: still air,
        nominal vehicle."""
        return self._rates(X, U, self.thrust_n, air, vehicle)

    def _rates(self, X, U, thrust, air=None, vehicle=None) -> np.ndarray:
        N = X.shape[0]
        a = check_air(air, N)
        dtype = np.result_type(X, U, float) if a is None else np.result_type(X, U, a, float)
        out = np.empty((N, 16), dtype=dtype)
        thrust = np.broadcast_to(np.asarray(thrust), (N,))
        for s in range(0, N, self.chunk_rows):
            sl = slice(s, s + self.chunk_rows)
            out[sl] = self._rates_chunk(X[sl], U[sl], thrust[sl], None if a is None else a[sl],
                                          None if vehicle is None else vehicle.rows(sl))
        return out

    def _rates_chunk(self, X, U, thrust, air=None, vehicle=None):
        ph = self.flow_physics()
        if self.aerodynamics:
            L = self._loads_array(ph.air_relative(X, air), U)
            if vehicle is not None and vehicle.has_coefficients:
                L = ph.disperse_loads(L, ph.flow_variables(X, U, air), vehicle)
        else:
            L = np.zeros((X.shape[0], 8), dtype=X.dtype)
        return ph.rates_thrust(X, U, L, thrust, vehicle)

    def _loads_array(self, X, U) -> np.ndarray:
        ld = self._loads(X, U)
        return np.concatenate([ld.F, ld.M, ld.Q], axis=1)

    # --- the loads contract (plants/flow.py) ---------------------------------------------------
    def flow_physics(self) -> RigidBodyModal:
        """The exact part: this plant's rigid-body and modal equations and constants."""
        ph = self._physics
        if ph is None or ph.thrust != self.thrust_n:
            g = self.geometry
            ph = RigidBodyModal(
                mass_kg=self.mass, inertia_kgm2=list(self.inertia), g_mps2=self.g,
                thrust_n=self.thrust_n, omega_rad_s=float(self.modes.omega),
                zeta=float(self.modes.zeta), generalized_mass=float(self.modes.generalized_mass),
                h0_m=self.altitude_m, s_ref_m2=float(np.pi * g.radius_m ** 2), l_ref_m=g.length_m)
            self._physics = ph
        return ph

    def loads_of_flow(self, W: np.ndarray) -> np.ndarray:
        """Loads (N, 8) [X Y Z L M N Q1 Q2] at flow variables W (N, 15) (rigid.py); complex-safe."""
        X, U = self.flow_physics().flow_to_state(W)
        ld = self.loads(X, U)
        return np.concatenate([ld.F, ld.M, ld.Q], axis=1)

    def aero_loads(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
                   vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """Loads (N, 8) at states X (N, 16), fins U (N, 4), optional air (N, 9) and dispersion:
        the loads ``f`` uses."""
        X, U = self.check_batch(X, U)
        ph = self.flow_physics()
        Xr = ph.air_relative(X, air)
        L = np.concatenate([self._loads_array(Xr[s:s + self.chunk_rows], U[s:s + self.chunk_rows])
                            for s in range(0, X.shape[0], self.chunk_rows)])
        if vehicle is not None and vehicle.has_coefficients:
            L = ph.disperse_loads(L, ph.flow_variables(X, U, air), vehicle)
        return L

    # --- trim --------------------------------------------------------------------------------
    def trim(self, speed_mps: float | None = None):
        """Steady wings-level level-flight trim at h0 (a :class:`TrimResult`).

        Without ``speed_mps``: the trim of this plant with its own thrust (the construction trim
        when the thrust came from it; otherwise Newton frees the speed). With ``speed_mps``:
        the free-thrust trim at that speed; its ``thrust_n`` is the thrust a plant needs there.
        """
        from .trim import solve_trim
        if speed_mps is None:
            if self._trim_cache is None:
                self._trim_cache = solve_trim(self, free_thrust=False)
            return self._trim_cache
        return solve_trim(self, speed_mps=float(speed_mps), free_thrust=True)
