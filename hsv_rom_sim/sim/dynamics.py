"""Adapters that give a plant and a ROM the same simulation interface.

A :class:`Dynamics` has named states and inputs (SI units), the modal states, a training or
default box over ``state_names + input_names``, the ``envelope_box`` a simulator checks (a ROM:
its training box over the variables the model takes, so it is told before it extrapolates; the
plant itself: where its physics holds, ``Plant.validity_box``), with ``envelope_kind`` saying
which, a trim ``(x0, u0)`` and two rate functions:
``rates(X (N, n), U (N, m)) -> (N, n)`` batched and ``rate(x (n,), u (m,)) -> (n,)`` for one
point (the fixed-step stepper's fast path). Integrators and the sim node see only this.

``load_dynamics(spec)`` rebuilds one from a JSON-able mapping, which is how the stepping process
(which must not import ROS) gets the same dynamics as the node:

    {"kind": "rom", "model_path": "..."}                         the SVD ROM
    {"kind": "reference", "model_path": "..." | None, "plant": spec | None}
        the full plant in the loop; box and trim from the model when one is given so that
        ROM and reference runs share them, the plant from ``plant`` or the model's plant_spec.
    {"kind": "plant", "plant": spec}                              any Plant, its own box and trim

Any of them may add ``"envelope_box": {name: {min, max, unit}}`` (SI; ``SampleBox.to_dict``), the
envelope to check instead of the default one (e.g. a plant flown inside a box of the user's), and
``"plant_modules": [...]``: modules the user trusts at run time for a plant
spec that is not built in (the node's ``plant_modules`` parameter). A plant spec read from a model
file imports nothing else (``plants.base.resolve_plant_class``). ``"compiled"`` picks a ROM's rate:
None (numba's JIT when there), False (numpy), "aot" (this host's ahead-of-time build when there
is one, util/aot.py: the stepping process's start-up without numba; else as None).
"""
from __future__ import annotations

from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

from ..plants.base import Plant, SampleBox, load_plant

__all__ = ["Dynamics", "PlantDynamics", "RomDynamics", "load_dynamics", "DYNAMICS_KINDS"]

DYNAMICS_KINDS = ("rom", "reference", "plant")


@runtime_checkable
class Dynamics(Protocol):
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_units: tuple[str, ...]
    modal_state_names: tuple[str, ...]
    box: SampleBox
    envelope_box: SampleBox
    envelope_kind: str
    trim: tuple[np.ndarray, np.ndarray]

    def rate(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def rates(self, X: np.ndarray, U: np.ndarray) -> np.ndarray: ...


def _plant_trim(plant: Plant) -> tuple[np.ndarray, np.ndarray] | None:
    """The plant's trim (x0, u0) if it offers one (method ``trim()`` or attribute ``trim``)."""
    t = getattr(plant, "trim", None)
    if t is None:
        return None
    if callable(t):
        t = t()
    if hasattr(t, "x0") and hasattr(t, "u0"):
        t = (t.x0, t.u0)
    x0, u0 = t
    return np.asarray(x0, dtype=float).copy(), np.asarray(u0, dtype=float).copy()


class PlantDynamics:
    """A :class:`Plant` as dynamics: ``rate`` is ``f`` on a batch of one.

    trim: (x0, u0); default the plant's trim if it has one, else zeros.
    box: default the plant's ``default_box()``.
    """

    def __init__(self, plant: Plant, trim: tuple[np.ndarray, np.ndarray] | None = None,
                 box: SampleBox | None = None, compiled: Any = None,
                 envelope_kind: str = "plant validity") -> None:
        p = self.plant = plant
        self.compiled = compiled                  # a plant has no compiled rate
        self.envelope_kind = envelope_kind
        self.state_names: tuple[str, ...] = p.state_names
        self.input_names: tuple[str, ...] = p.input_names
        self.state_units = tuple(v.unit for v in p.states)
        self.input_units = tuple(v.unit for v in p.inputs)
        self.modal_state_names: tuple[str, ...] = p.modal_state_names
        self.box: SampleBox = p.default_box() if box is None else box
        vb = p.validity_box()
        self.envelope_box = vb if vb is not None else SampleBox((), np.zeros(0), np.zeros(0))
        if trim is None:
            trim = _plant_trim(p) or (np.zeros(p.n_states), np.zeros(p.n_inputs))
        x0, u0 = (np.asarray(a, dtype=float).reshape(-1) for a in trim)
        if x0.shape != (p.n_states,) or u0.shape != (p.n_inputs,):
            raise ValueError(f"trim: expected x0 ({p.n_states},) and u0 ({p.n_inputs},), "
                             f"got {x0.shape} and {u0.shape}")
        self.trim: tuple[np.ndarray, np.ndarray] = (x0, u0)

    def __repr__(self) -> str:
        return f"PlantDynamics(plant={self.plant!r}, envelope_kind={self.envelope_kind!r})"

    @property
    def accepts_air(self) -> bool:
        """A plant of the loads contract (plants/flow.py) takes the air in its flow variables."""
        from ..plants.flow import LoadsPlant
        return isinstance(self.plant, LoadsPlant) and self.plant.flow_physics().takes_air

    @property
    def accepts_vehicle(self) -> bool:
        """A plant of the loads contract takes a dispersed vehicle (plants/flow.py)."""
        from ..plants.flow import LoadsPlant
        return isinstance(self.plant, LoadsPlant)

    @property
    def load_names(self) -> tuple[str, ...]:
        """The loads of the plant's loads contract (coefficient dispersions name them), or ()."""
        return tuple(self.plant.flow_physics().load_names) if self.accepts_vehicle else ()  # type: ignore[attr-defined]

    def rates(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
              vehicle: Any = None) -> np.ndarray:
        # only what is given is passed on: a plain Plant's f(X, U) takes neither
        kw: dict[str, Any] = {} if air is None else {"air": np.atleast_2d(air)}
        if vehicle is not None:
            kw["vehicle"] = vehicle
        return self.plant.f(np.atleast_2d(X), np.atleast_2d(U), **kw)

    def rate(self, x: np.ndarray, u: np.ndarray, air: np.ndarray | None = None) -> np.ndarray:
        if air is None:
            return self.plant.f(x[None, :], u[None, :])[0]
        return self.plant.f(x[None, :], u[None, :], air=np.asarray(air)[None, :])[0]  # type: ignore[call-arg]


class RomDynamics:
    """A trained model (``rom.model_file.RomModel``) as dynamics; delegates to the model."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.state_names = tuple(model.state_names)
        self.input_names = tuple(model.input_names)
        self.state_units = tuple(getattr(model, "state_units", ("",) * len(self.state_names)))
        self.input_units = tuple(getattr(model, "input_units", ("",) * len(self.input_names)))
        self.modal_state_names = tuple(getattr(model, "modal_state_names", ()))
        self.box = model.box
        #: the training box over the model's polynomial inputs (the others enter no rate, e.g.
        #: flat-Earth x and y: they are not checked)
        used = set(getattr(model, "poly_inputs", self.box.names))
        self.envelope_box = self.box.subset([v for v in self.box.names if v in used])
        self.envelope_kind = "training box"
        trim = getattr(model, "trim", None)
        if trim is None:
            x0 = np.zeros(len(self.state_names))
            u0 = np.zeros(len(self.input_names))
        else:
            x0, u0 = (np.asarray(a, dtype=float).reshape(-1).copy() for a in trim)
        self.trim = (x0, u0)
        self.rate: Callable[[np.ndarray, np.ndarray], np.ndarray] = model.rate
        self.rates: Callable[[np.ndarray, np.ndarray], np.ndarray] = model.rates
        #: the compiled-rate record (rom/kernels.py) or None: FixedStepSim's compiled step
        self.compiled = getattr(model, "compiled", None)
        #: the ahead-of-time build that steps the record (util/aot.py), or None: numba's JIT
        self.kernels = getattr(model, "kernels", None)
        #: the plant the model was trained on (its declared spec) and the model's form; a form
        #: whose inputs are flow variables takes the air (sim/air.py): ``accepts_air``, its
        #: ``rates(X, U, air=A (N, 9))``
        self.plant_spec = getattr(model, "plant_spec", None)
        self.form = str(getattr(model, "form", "paper"))
        physics = getattr(model, "physics", None)
        self.accepts_air = self.form == "envelope" and bool(getattr(physics, "takes_air", False))
        #: an envelope-form model takes a dispersed vehicle (mass, inertia, CG, coefficients) in
        #: its exact part: ``rates(X, U, air=..., vehicle=VehicleDispersion)``
        self.accepts_vehicle = self.form == "envelope" and physics is not None
        #: the loads the model learns (coefficient dispersions name them); () for the paper form
        self.load_names: tuple[str, ...] = tuple(physics.load_names) if physics is not None and \
            self.accepts_vehicle else ()
        #: ``vehicle_record(vehicle)``: a copy of the compiled record flying that vehicle (or None)
        self.vehicle_record = getattr(model, "vehicle_record", None)
        #: an envelope-form model's guard in flow variables: (flow(X, U), flow names, flow box,
        #: state/input box, flow_point(x, u)) for sim.envelope.make_envelope; None for the paper form
        self.flow_guard: tuple[Any, ...] | None = None
        if callable(getattr(model, "flow_guard", None)):
            fbox, sbox = model.flow_guard()
            self.flow_guard = (model.flow, tuple(model.physics.flow_names), fbox, sbox,
                               model.physics.flow_point)


def _load_model(path: str | None, plant_modules: tuple[str, ...] = (),
                compiled: bool | str | None = None) -> Any:
    from ..rom import model_file   # imported lazily: the sim core works without a ROM
    return model_file.load_model(model_file.shipped_model_path(path), plant_modules=plant_modules,
                                 compiled=compiled)


def load_dynamics(spec: Mapping[str, Any]) -> PlantDynamics | RomDynamics:
    """Build dynamics from a JSON-able spec (see the module docstring)."""
    dyn = _load_dynamics(spec)
    if spec.get("envelope_box"):
        dyn.envelope_box = SampleBox.from_dict(spec["envelope_box"])
        dyn.envelope_kind = "given box"
        if isinstance(dyn, RomDynamics):
            dyn.flow_guard = None
    return dyn


def _load_dynamics(spec: Mapping[str, Any]) -> PlantDynamics | RomDynamics:
    kind = spec.get("kind", "rom")
    trusted = tuple(spec.get("plant_modules") or ())
    compiled = spec.get("compiled")           # None: when numba is there; False: numpy only; "aot"
    if kind not in DYNAMICS_KINDS:
        raise ValueError(f"plant: must be one of {list(DYNAMICS_KINDS)}, got {kind!r}")
    if kind == "rom":
        return RomDynamics(_load_model(spec.get("model_path"), trusted, compiled))
    if kind == "plant":
        if not spec.get("plant"):
            raise ValueError("dynamics spec: kind 'plant' needs a 'plant' spec")
        return PlantDynamics(load_plant(spec["plant"], trusted_modules=trusted))
    # reference: the full plant, sharing the model's box and trim when a model is at hand
    model = None
    if spec.get("model_path") is not None or not spec.get("plant"):
        model = _load_model(spec.get("model_path"), trusted, False)   # box and trim only
    plant_spec = spec.get("plant") or getattr(model, "plant_spec", None) or "ic3x"
    plant = load_plant(plant_spec, trusted_modules=trusted)
    if model is None:
        return PlantDynamics(plant)
    if tuple(model.state_names) != plant.state_names or tuple(model.input_names) != plant.input_names:
        raise ValueError(f"plant=reference: plant {plant.plant_id!r} states/inputs "
                         f"{plant.state_names + plant.input_names} differ from the model's "
                         f"{tuple(model.state_names) + tuple(model.input_names)}")
    rom = RomDynamics(model)
    return PlantDynamics(plant, trim=rom.trim if getattr(model, "trim", None) is not None else None,
                         box=model.box)
