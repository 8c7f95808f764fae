"""The plant interface: named, unit-carrying states and inputs and a batched rate function.

A plant is x_dot = f(x, u) (paper eq. 2). ``f`` takes a batch of states X of shape (N, n) and
inputs U of shape (N, m), real or complex, and returns X_dot of shape (N, n) with no Python loop
over the N samples. Complex inputs must propagate analytically (complex step, eq. 3), so plant
code avoids abs, sign, arctan2, norm and float casts on possibly complex arrays.
"""
from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["Variable", "SampleBox", "Plant", "PlantShapeError", "load_plant", "plant_spec"]

DEG = np.pi / 180.0

#: Units a user may write at the file boundary, mapped to (SI unit, factor to SI).
USER_UNITS: dict[str, tuple[str, float]] = {
    "deg": ("rad", DEG),
    "deg/s": ("rad/s", DEG),
    "deg/s^2": ("rad/s^2", DEG),
    "km": ("m", 1000.0),
}


class PlantShapeError(ValueError):
    """A plant or a caller passed arrays of the wrong shape."""


@dataclass(frozen=True)
class Variable:
    """One state or input: name, SI unit, description; ``modal`` marks elastic mode states."""

    name: str
    unit: str
    description: str = ""
    modal: bool = False


@dataclass(frozen=True)
class SampleBox:
    """An axis-aligned box over named variables, bounds in SI units.

    ``lo`` and ``hi`` have shape (d,). Every bound is finite and lo < hi, checked at creation
    with an error that names the variable.
    """

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    units: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        names = tuple(self.names)
        lo = np.asarray(self.lo, dtype=float).reshape(-1)
        hi = np.asarray(self.hi, dtype=float).reshape(-1)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"sample box: duplicate variable names {dup}")
        if lo.shape != (len(names),) or hi.shape != (len(names),):
            raise ValueError(
                f"sample box: {len(names)} names but lo {lo.shape} and hi {hi.shape} bounds")
        for i, name in enumerate(names):
            if not np.isfinite(lo[i]) or not np.isfinite(hi[i]):
                raise ValueError(
                    f"ranges.{name}: bounds must be finite numbers, got min={lo[i]!r}, max={hi[i]!r}")
            if not lo[i] < hi[i]:
                raise ValueError(
                    f"ranges.{name}: min must be < max, got min={lo[i]!r} >= max={hi[i]!r}")
        units = tuple(self.units) if self.units else ("",) * len(names)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "units", units)
        lo.setflags(write=False)
        hi.setflags(write=False)

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def center(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def half_width(self) -> np.ndarray:
        return 0.5 * (self.hi - self.lo)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"variable {name!r} is not in the box (has {list(self.names)})") from None

    def subset(self, names: Sequence[str]) -> "SampleBox":
        idx = [self.index(n) for n in names]
        return SampleBox(tuple(names), self.lo[idx], self.hi[idx],
                         tuple(self.units[i] for i in idx))

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        """Map points (N, d) affinely from the box to [-1, 1]^d."""
        return (np.asarray(points) - self.center) / self.half_width

    def from_unit(self, z: np.ndarray) -> np.ndarray:
        """Map points (N, d) from [-1, 1]^d to the box."""
        return self.center + np.asarray(z) * self.half_width

    def from_unit01(self, z: np.ndarray) -> np.ndarray:
        """Map points (N, d) from [0, 1]^d to the box."""
        return self.lo + np.asarray(z) * (self.hi - self.lo)

    def contains(self, points: np.ndarray, rtol: float = 0.0) -> np.ndarray:
        """Boolean (N,) mask of points inside the box (tolerance ``rtol`` of each width)."""
        p = np.atleast_2d(points)
        tol = rtol * (self.hi - self.lo)
        return np.all((p >= self.lo - tol) & (p <= self.hi + tol), axis=1)

    def to_dict(self) -> dict[str, Any]:
        return {n: {"min": float(a), "max": float(b), "unit": u}
                for n, a, b, u in zip(self.names, self.lo, self.hi, self.units)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Mapping[str, Any]]) -> "SampleBox":
        names = tuple(d)
        return cls(names, np.array([float(d[n]["min"]) for n in names]),
                   np.array([float(d[n]["max"]) for n in names]),
                   tuple(str(d[n].get("unit", "")) for n in names))


def _to_si(value: Any, unit: str | None, var: Variable, field_name: str) -> float:
    """Convert one user bound to SI; ``unit`` None or the variable's SI unit means SI."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{field_name}: expected a number, got {value!r}") from None
    if unit is None or unit == var.unit:
        return v
    if unit in USER_UNITS and USER_UNITS[unit][0] == var.unit:
        return v * USER_UNITS[unit][1]
    allowed = [var.unit] + [u for u, (si, _) in USER_UNITS.items() if si == var.unit]
    raise ValueError(f"{field_name}: unit {unit!r} does not fit {var.name} (allowed: {allowed})")


class Plant(ABC):
    """A dynamic system x_dot = f(x, u) with named states and inputs (paper eq. 2).

    Subclasses set ``plant_id``, ``states`` and ``inputs`` and implement :meth:`f` and
    :meth:`default_box`; :meth:`config` returns the JSON-serialisable parameters that identify
    the model (hashed into trained ROM files).
    """

    plant_id: str = "plant"
    states: tuple[Variable, ...] = ()
    inputs: tuple[Variable, ...] = ()
    #: False for plants that cannot take complex input (use finite differences then).
    supports_complex: bool = True

    # --- names -------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def variables(self) -> tuple[Variable, ...]:
        return tuple(self.states) + tuple(self.inputs)

    @property
    def modal_state_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.states if v.modal)

    # --- the model ---------------------------------------------------------------------
    @abstractmethod
    def f(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """State rates X_dot (N, n) for states X (N, n) and inputs U (N, m); real or complex."""

    @abstractmethod
    def default_box(self) -> SampleBox:
        """Default sampling box over ``state_names + input_names`` in SI units."""

    def config(self) -> dict[str, Any]:
        """JSON-serialisable parameters that define this plant instance."""
        return {}

    def jacobian_sparsity(self) -> np.ndarray | None:
        """Structural non-zeros (n, n + m) of [A B], or None if unknown (dense).

        Where given, complex-step columns that touch disjoint rows share one evaluation.
        """
        return None

    def jacobians_exact(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form A (N, n, n) and B (N, n, m), where the plant has them."""
        raise NotImplementedError(f"plant {self.plant_id!r} has no closed-form Jacobians")

    # --- checked evaluation ------------------------------------------------------------
    def check_batch(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return X, U as 2-D arrays of widths (n, m) with the same N, or raise naming the field."""
        X = np.asarray(X)
        U = np.asarray(U)
        if X.ndim == 1:
            X = X[None, :]
        if U.ndim == 1:
            U = U[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_states:
            raise PlantShapeError(
                f"{self.plant_id}: states X must have shape (N, {self.n_states}), got {X.shape}")
        if U.ndim != 2 or U.shape[1] != self.n_inputs:
            raise PlantShapeError(
                f"{self.plant_id}: inputs U must have shape (N, {self.n_inputs}), got {U.shape}")
        if X.shape[0] != U.shape[0]:
            raise PlantShapeError(
                f"{self.plant_id}: X has {X.shape[0]} rows but U has {U.shape[0]}")
        return X, U

    def evaluate(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """:meth:`f` with shapes checked on the way in and on the way out."""
        X, U = self.check_batch(X, U)
        out = np.asarray(self.f(X, U))
        if out.shape != X.shape:
            raise PlantShapeError(
                f"{self.plant_id}: f returned shape {out.shape}, expected {X.shape} "
                f"(N={X.shape[0]} rows of {self.n_states} state rates)")
        return out

    # --- boxes from user files -----------------------------------------------------------
    def box_from_ranges(self, ranges: Mapping[str, Any] | None,
                        base: SampleBox | None = None) -> SampleBox:
        """Sampling box from a YAML ``ranges`` mapping ``{name: {min, max, unit?}}``.

        Unlisted variables keep ``base`` (default: :meth:`default_box`) bounds. Units may be
        the variable's SI unit or a user unit (deg, deg/s, km) converted to SI here.
        """
        base = base or self.default_box()
        lo = base.lo.copy()
        hi = base.hi.copy()
        by_name = {v.name: v for v in self.variables}
        for name, spec in (ranges or {}).items():
            if name not in by_name:
                raise ValueError(
                    f"ranges.{name}: unknown variable for plant {self.plant_id!r} "
                    f"(known: {', '.join(by_name)})")
            if not isinstance(spec, Mapping) or "min" not in spec or "max" not in spec:
                raise ValueError(f"ranges.{name}: expected a mapping with 'min' and 'max', got {spec!r}")
            unknown = set(spec) - {"min", "max", "unit"}
            if unknown:
                raise ValueError(f"ranges.{name}: unknown keys {sorted(unknown)} (allowed: min, max, unit)")
            unit = spec.get("unit")
            i = base.index(name)
            lo[i] = _to_si(spec["min"], unit, by_name[name], f"ranges.{name}.min")
            hi[i] = _to_si(spec["max"], unit, by_name[name], f"ranges.{name}.max")
        return SampleBox(base.names, lo, hi, base.units)

    def spec(self) -> dict[str, Any]:
        """``{"class": "module:Class", "args": config()}``, enough to rebuild the plant."""
        return {"class": f"{type(self).__module__}:{type(self).__qualname__}", "args": self.config()}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config()})"


def load_plant(spec: str | Mapping[str, Any], **kwargs: Any) -> Plant:
    """Build a plant from ``"package.module:Class"`` (plus keyword args) or a spec mapping.

    Built-in short names: ``chain`` and ``ic3x``.
    """
    if isinstance(spec, Mapping):
        kwargs = {**dict(spec.get("args", {}) or {}), **kwargs}
        spec = str(spec["class"])
    aliases = {
        "chain": "hsv_rom_sim.plants.chain:SpringMassChain",
        "ic3x": "hsv_rom_sim.plants.ic3x:IC3XPlant",
    }
    target = aliases.get(spec, spec)
    if ":" not in target:
        raise ValueError(f"plant: expected 'package.module:Class' or one of {list(aliases)}, got {spec!r}")
    mod_name, cls_name = target.split(":", 1)
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ValueError(f"plant: cannot import module {mod_name!r}: {exc}") from exc
    try:
        cls = getattr(mod, cls_name)
    except AttributeError:
        raise ValueError(f"plant: module {mod_name!r} has no {cls_name!r}") from None
    plant = cls(**kwargs)
    if not isinstance(plant, Plant):
        raise ValueError(f"plant: {target!r} is not a hsv_rom_sim.plants.base.Plant")
    return plant


def plant_spec(plant: Plant) -> dict[str, Any]:
    return plant.spec()
