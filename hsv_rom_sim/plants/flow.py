"""The loads contract: an optional extension of the Plant interface for the envelope ROM form.

A plant whose rates are *known physics driven by a few unknown loads* declares so by providing
:meth:`LoadsPlant.flow_physics` (an object of a :class:`FlowPhysics` kind) and
:meth:`LoadsPlant.loads_of_flow` (the loads as a function of the flow variables). Then

    x' = f(x, u) = rates_from_loads(x, u, L),   L = loads_of_flow(W),   W = flow_variables(x, u)

and the envelope form (rom/envelope_rom.py) learns only ``loads_of_flow``, as nondimensional
coefficients ``C = to_frame(L, W) / load_scale(W)`` of the polynomial inputs
``xi = poly_variables(W)``, keeping the rest exact. What a :class:`FlowPhysics` declares:

=====================  ======================================================================
``load_names/units``   the q loads the ROM learns (IC3X: X Y Z [N], L M N [N m], Q1 Q2 [N m])
``flow_names/units``   the d flow variables W the loads depend on; the envelope guard checks them
``flow_variables``     W (N, d) from states X (N, n), inputs U (N, m) and optional ``air``; complex-safe
``flow_to_state``      a right inverse (X, U) of W (states no load sees are 0): samples in flow space
``poly_names``         the polynomial inputs xi = ``poly_variables(W)`` (default xi = W)
``poly_parity``        +1 / -1 per polynomial input under the plant's mirror symmetry (None: none)
``load_parity``        +1 / -1 per load (frame loads) under the same symmetry
``load_scale``         (N, q) scale s(W): C = L / s (default 1)
``to_frame/from_frame`` an orthogonal rotation of the loads that depends on W (default identity)
``rates_from_loads``   the exact part: x' given the loads (contract: equals f at the plant's loads)
``params``             JSON numbers that rebuild the object (``physics_from_spec``): the model file
                       stores them, so the ROM runs without constructing the plant
=====================  ======================================================================

**Air** (issue 19 hook), ``air`` (N, 9) columns :data:`AIR_NAMES`: body-axis gust velocities
u_g, v_g, w_g [m/s], gust rates p_g, q_g, r_g [rad/s], steady wind north, east, down [m/s]. The air
moves; the vehicle's air-relative velocity is (u, v, w) - (u_g, v_g, w_g) - C_bn wind and its
air-relative rates (p, q, r) - (p_g, q_g, r_g) (sim/turbulence.py's signs). Air enters *only* the
flow variables; ``air=None`` and zero air give the same numbers bit for bit (the relative
velocity is not formed at all without air).

**Vehicle dispersion** (:class:`VehicleDispersion`): mass and inertia scale factors and a CG offset
enter ``rates_from_loads`` (the moments are transferred to the shifted CG: M' = M - d x F);
per-load coefficient scales and biases enter the loads (L' = k L + b s(W) in the frame of
``to_frame``). None is the nominal vehicle.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numpy as np

__all__ = ["AIR_NAMES", "AIR_UNITS", "VehicleDispersion", "FlowPhysics", "LoadsPlant",
           "check_air", "wind_body", "physics_from_spec", "register_physics", "PHYSICS_KINDS",
           "check_rates_contract"]

AIR_NAMES = ("u_g", "v_g", "w_g", "p_g", "q_g", "r_g", "wind_n", "wind_e", "wind_d")
AIR_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s", "m/s", "m/s", "m/s")


def check_air(air: np.ndarray | None, N: int) -> np.ndarray | None:
    """``air`` as an (N, 9) array (one row (9,) is broadcast), or None; raises naming the shape."""
    if air is None:
        return None
    a = np.asarray(air)
    if a.ndim == 1:
        a = np.broadcast_to(a, (N, a.shape[0]))
    if a.shape != (N, len(AIR_NAMES)):
        raise ValueError(f"air: expected shape ({N}, {len(AIR_NAMES)}) with columns "
                         f"{list(AIR_NAMES)}, got {np.shape(air)}")
    return a


def wind_body(euler: np.ndarray, wind_ned: np.ndarray) -> np.ndarray:
    """NED wind (N, 3) [m/s] in body axes (N, 3) for 3-2-1 Euler angles (N, 3) [rad]: C_bn w."""
    sa, ca = np.sin(euler), np.cos(euler)
    sf, st, sp = sa[:, 0], sa[:, 1], sa[:, 2]
    cf, ct, cp = ca[:, 0], ca[:, 1], ca[:, 2]
    wn, we, wd = wind_ned[:, 0], wind_ned[:, 1], wind_ned[:, 2]
    ub = ct * cp * wn + ct * sp * we - st * wd
    vb = (sf * st * cp - cf * sp) * wn + (sf * st * sp + cf * cp) * we + sf * ct * wd
    wb = (cf * st * cp + sf * sp) * wn + (cf * st * sp - sf * cp) * we + cf * ct * wd
    return np.stack([ub, vb, wb], axis=1)


@dataclass(frozen=True, eq=False)
class VehicleDispersion:
    """A dispersed vehicle: ``mass_scale`` [-], ``inertia_scale`` on Ixx, Iyy, Izz [-],
    ``cg_offset_m`` body-axis shift of the CG from the reference point of the loads [m],
    ``coeff_scale`` / ``coeff_bias`` per load (empty: 1 and 0; bias in coefficient units, i.e.
    times ``load_scale``).

    One vehicle: ``mass_scale`` a number, the others (3,), (3,) and (q,). A batch of N runs
    (row i of X is run i): any field may carry a leading run axis instead, ``mass_scale`` (N,),
    ``inertia_scale`` / ``cg_offset_m`` (N, 3), ``coeff_*`` (N, q); every batched field has the
    same N (:attr:`n_runs`), and :meth:`rows` selects runs. Stored as read-only float arrays.
    """

    mass_scale: Any = 1.0
    inertia_scale: Any = (1.0, 1.0, 1.0)
    cg_offset_m: Any = (0.0, 0.0, 0.0)
    coeff_scale: Any = ()
    coeff_bias: Any = ()

    def __post_init__(self) -> None:
        runs: set[int] = set()
        for name, ndim, width in _VEHICLE_FIELDS:
            try:
                a = np.array(getattr(self, name), dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"vehicle.{name}: expected numbers, got {getattr(self, name)!r}") from None
            if a.ndim not in (ndim, ndim + 1) or (width is not None and a.shape[-1:] != (width,)):
                one = "a number" if ndim == 0 else f"({width if width else 'q'},)"
                raise ValueError(f"vehicle.{name}: expected {one} or one per run (N, ...), got shape {a.shape}")
            if a.size and not np.all(np.isfinite(a)):
                raise ValueError(f"vehicle.{name}: must be finite, got {a.tolist()}")
            if name in ("mass_scale", "inertia_scale") and np.any(a <= 0):
                raise ValueError(f"vehicle.{name}: must be > 0, got {a.tolist()}")
            if _per_run(a, ndim):
                runs.add(a.shape[0])
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if len(runs) > 1:
            raise ValueError(f"vehicle: the per-run fields have different numbers of runs {sorted(runs)}")
        k, b = self.coeff_scale, self.coeff_bias
        if k.size and b.size and k.shape[-1] != b.shape[-1]:
            raise ValueError(f"vehicle.coeff_scale/coeff_bias: {k.shape[-1]} and {b.shape[-1]} loads")

    @property
    def n_runs(self) -> int | None:
        """N when a field has a run axis, else None (one vehicle for every row)."""
        for name, ndim, _ in _VEHICLE_FIELDS:
            a = getattr(self, name)
            if _per_run(a, ndim):
                return int(a.shape[0])
        return None

    def rows(self, idx: Any) -> VehicleDispersion:
        """The vehicles of runs ``idx`` (a slice or indexes) of a batch; one vehicle is itself."""
        if self.n_runs is None:
            return self
        return VehicleDispersion(*(getattr(self, name)[idx] if _per_run(getattr(self, name), ndim)
                                   else getattr(self, name) for name, ndim, _ in _VEHICLE_FIELDS))

    @property
    def has_coefficients(self) -> bool:
        return bool(self.coeff_scale.size or self.coeff_bias.size)

    @property
    def has_cg_offset(self) -> bool:
        return bool(np.any(self.cg_offset_m != 0))


#: VehicleDispersion's fields in order: (name, dimensions of one vehicle's value, its width or None).
_VEHICLE_FIELDS = (("mass_scale", 0, None), ("inertia_scale", 1, 3), ("cg_offset_m", 1, 3),
                   ("coeff_scale", 1, None), ("coeff_bias", 1, None))


def _per_run(a: np.ndarray, ndim: int) -> bool:
    """Whether a field's array carries a run axis (one more dimension than one vehicle's)."""
    return a.ndim == ndim + 1 and a.size > 0


class FlowPhysics(ABC):
    """The exact part of a loads-form plant (see the module docstring for each declaration)."""

    kind: ClassVar[str] = ""
    load_names: tuple[str, ...] = ()
    load_units: tuple[str, ...] = ()
    flow_names: tuple[str, ...] = ()
    flow_units: tuple[str, ...] = ()
    #: the polynomial inputs (default: the flow variables)
    poly_names: tuple[str, ...] = ()
    poly_parity: np.ndarray | None = None
    load_parity: np.ndarray | None = None
    #: flow variables computed from the inputs (sampled through the inputs, not bounded)
    input_flow_names: tuple[str, ...] = ()
    #: whether ``flow_variables`` takes the air (gusts and wind; sim/air.py)
    takes_air: ClassVar[bool] = True

    @abstractmethod
    def params(self) -> dict[str, Any]:
        """JSON numbers that rebuild this object (``type(self)(**params())``)."""

    @abstractmethod
    def flow_variables(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None) -> np.ndarray:
        """Flow variables W (N, d) of states X (N, n), inputs U (N, m), optional air (N, 9)."""

    @abstractmethod
    def flow_to_state(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(X (N, n), U (N, m)) whose flow variables are W (N, d) in still air."""

    @abstractmethod
    def rates_from_loads(self, X: np.ndarray, U: np.ndarray, L: np.ndarray,
                         vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """Exact rates (N, n) from states, inputs and the loads L (N, q)."""

    def flow_point(self, x: np.ndarray, u: np.ndarray) -> list[float]:
        """Flow variables (d,) of one point in still air, as floats (the guard's per-step path;
        a kind may give a faster scalar version)."""
        return [float(v) for v in self.flow_variables(x[None, :], u[None, :])[0]]

    def poly_variables(self, W: np.ndarray) -> np.ndarray:
        """Polynomial inputs xi (N, len(poly_names)) of W (N, d); default W itself."""
        return W

    def load_scale(self, W: np.ndarray) -> np.ndarray:
        """Scale s (N, q): the learned coefficients are C = to_frame(L) / s; default 1."""
        return np.ones((W.shape[0], len(self.load_names)), dtype=W.dtype)

    def to_frame(self, L: np.ndarray, W: np.ndarray) -> np.ndarray:
        """Loads (N, q) rotated into the learning frame (orthogonal, W-dependent); default I."""
        return L

    def from_frame(self, C: np.ndarray, W: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_frame`."""
        return C

    def disperse_loads(self, L: np.ndarray, W: np.ndarray,
                       vehicle: VehicleDispersion | None) -> np.ndarray:
        """Loads (N, q) with the coefficient scales and biases of ``vehicle`` applied (in the
        learning frame); the nominal vehicle returns L itself."""
        if vehicle is None or not vehicle.has_coefficients:
            return L
        q = len(self.load_names)
        k = vehicle.coeff_scale if vehicle.coeff_scale.size else np.ones(q)
        b = vehicle.coeff_bias if vehicle.coeff_bias.size else np.zeros(q)
        for name, a in (("coeff_scale", k), ("coeff_bias", b)):
            if a.shape[-1] != q or a.ndim == 2 and a.shape[0] != L.shape[0]:
                raise ValueError(f"vehicle.{name}: expected ({q},) or ({L.shape[0]}, {q}) (loads "
                                 f"{list(self.load_names)}), got {a.shape}")
        La = self.to_frame(L, W)
        return self.from_frame(La * k + b * self.load_scale(W), W)

    def auto_bounds(self, W: np.ndarray, L: np.ndarray, names: tuple[str, ...],
                    margin: float) -> dict[str, tuple[float, float]]:
        """Bounds of the flow variables ``names`` declared ``auto`` (e.g. bending states "as far
        as the plant goes"), from loads L (N, q) at rigid-envelope points W (N, d)."""
        raise ValueError(f"envelope: {self.kind} physics has no 'auto' bounds (for {list(names)})")

    def spec(self) -> dict[str, Any]:
        return {"kind": self.kind, "params": self.params()}


#: The kinds of exact part a model file may name: kind -> class (built into the package only).
PHYSICS_KINDS: dict[str, type[FlowPhysics]] = {}


def register_physics(cls: type[FlowPhysics]) -> type[FlowPhysics]:
    """Class decorator: make ``cls.kind`` loadable by :func:`physics_from_spec`."""
    if not cls.kind:
        raise ValueError(f"{cls.__name__}: a FlowPhysics needs a kind")
    PHYSICS_KINDS[cls.kind] = cls
    return cls


def physics_from_spec(spec: Mapping[str, Any]) -> FlowPhysics:
    """A FlowPhysics from ``{"kind": ..., "params": {...}}`` (a model file's): only built-in
    kinds (nothing a file names is imported), the parameters bound to the constructor."""
    import inspect
    if not isinstance(spec, Mapping) or not isinstance(spec.get("kind"), str):
        raise ValueError(f"physics: expected {{'kind': str, 'params': {{...}}}}, got {spec!r}")
    # the built-in kinds register when their modules are imported
    from .ic3x import rigid  # noqa: F401
    from . import chain  # noqa: F401
    cls = PHYSICS_KINDS.get(spec["kind"])
    if cls is None:
        raise ValueError(f"physics.kind: {spec['kind']!r} is not one of {sorted(PHYSICS_KINDS)}")
    params = spec.get("params") or {}
    if not isinstance(params, Mapping):
        raise ValueError("physics.params: expected a mapping")
    try:
        inspect.signature(cls).bind(**params)
    except TypeError as exc:
        raise ValueError(f"physics.params: {cls.__name__}: {exc}") from None
    return cls(**params)


class LoadsPlant(ABC):
    """Mixin for a :class:`~hsv_rom_sim.plants.base.Plant` that declares the loads contract."""

    @abstractmethod
    def flow_physics(self) -> FlowPhysics:
        """The plant's exact part (its own equations and constants)."""

    @abstractmethod
    def loads_of_flow(self, W: np.ndarray) -> np.ndarray:
        """The plant's loads (N, q) at flow variables W (N, d): what the ROM learns; complex-safe."""

    def aero_loads(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
                   vehicle: VehicleDispersion | None = None) -> np.ndarray:
        """Loads (N, q) at states X, inputs U (and air, vehicle dispersion)."""
        ph = self.flow_physics()
        W = ph.flow_variables(X, U, air)
        return ph.disperse_loads(self.loads_of_flow(W), W, vehicle)

    def rates_from_loads(self, X: np.ndarray, U: np.ndarray, L: np.ndarray,
                         vehicle: VehicleDispersion | None = None) -> np.ndarray:
        return self.flow_physics().rates_from_loads(X, U, L, vehicle)


def check_rates_contract(plant: Any, X: np.ndarray, U: np.ndarray,
                         air: np.ndarray | None = None) -> float:
    """Largest |rates_from_loads(X, U, aero_loads(X, U)) - f(X, U)| relative to max |f|, 1
    (the contract test: 0 up to round-off)."""
    f = plant.f(X, U) if air is None else plant.f(X, U, air=air)
    g = plant.rates_from_loads(X, U, plant.aero_loads(X, U, air))
    return float(np.max(np.abs(g - f)) / max(float(np.max(np.abs(f))), 1.0))
