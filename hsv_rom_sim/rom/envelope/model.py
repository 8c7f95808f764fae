"""The envelope ROM: x' = g(x, u, L) with L = from_frame(s(W) C(xi), W), and its model file.

g, W, xi, s and the frame are the plant's declared exact part (plants/flow.py), rebuilt from the
file's ``physics`` spec (a built-in kind and its numbers: nothing in a file is executed); C are
Legendre polynomials of xi mapped to [-1, 1], one term set per parity class. The model offers the
same interface as the paper form's :class:`~hsv_rom_sim.rom.svd_rom.RomModel` (names, units, box,
trim, ``rate``, ``rates``, ``compiled``), so ``load_dynamics``, ``simulate`` and the sim node
use it unchanged, plus ``loads``, ``flow`` and the flow-variable guard (``flow_guard``).

File (``.npz``, ``allow_pickle=False``): ``header`` (JSON: format ``hsv_rom_sim.envelope_rom``,
names, units, physics spec, envelope, metrics), per class k ``outputs_k``, ``exponents_k``,
``coef_k``, ``scale_k``; ``center``, ``half_width``, ``box_lo``, ``box_hi``, ``trim_x0``,
``trim_u0`` and ``sha256`` over all of them (the same digest as rom/model_file.py).
"""
from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ...plants.base import SampleBox
from ...plants.flow import FlowPhysics, VehicleDispersion, physics_from_spec
from ...util.aot import compiled_choice
from .config import ResolvedEnvelope
from .fit import features, legendre_to_monomial

__all__ = ["EnvelopeModel", "FORMAT", "FORMAT_VERSION", "ParityClass"]

FORMAT = "hsv_rom_sim.envelope_rom"
FORMAT_VERSION = 1


class ParityClass:
    """One term set: ``outputs`` (k,) load indices, ``exponents`` (T, d), ``coef`` (k, T) in
    Legendre terms of unit-std outputs, ``scale`` (k,) the output standard deviations."""

    def __init__(self, outputs: np.ndarray, exponents: np.ndarray, coef: np.ndarray,
                 scale: np.ndarray) -> None:
        self.outputs = np.asarray(outputs, dtype=np.int64)
        self.exponents = np.asarray(exponents, dtype=np.int64)
        self.coef = np.asarray(coef, dtype=float)
        self.scale = np.asarray(scale, dtype=float)
        k, T = self.outputs.size, self.exponents.shape[0]
        if self.coef.shape != (k, T) or self.scale.shape != (k,):
            raise ValueError(f"class: coef {self.coef.shape} / scale {self.scale.shape} do not fit "
                             f"{k} outputs and {T} terms")

    def __call__(self, Z: np.ndarray) -> np.ndarray:
        return (features(self.exponents, Z) @ self.coef.T) * self.scale


class EnvelopeModel:
    """A trained envelope ROM (see the module docstring)."""

    form = "envelope"
    path: Path
    header: dict[str, Any]

    def __init__(self, *, plant_id: str, plant_spec: Mapping[str, Any], state_names: Sequence[str],
                 state_units: Sequence[str], input_names: Sequence[str], input_units: Sequence[str],
                 modal_state_names: Sequence[str], physics: Mapping[str, Any],
                 envelope: ResolvedEnvelope, box: SampleBox, center: np.ndarray,
                 half_width: np.ndarray, classes: Sequence[ParityClass],
                 trim: tuple[np.ndarray, np.ndarray], metrics: Mapping[str, Any] | None = None,
                 info: Mapping[str, Any] | None = None, compiled: bool | str | None = None) -> None:
        self.plant_id = str(plant_id)
        self.plant_spec = dict(plant_spec)
        self.state_names, self.state_units = tuple(state_names), tuple(state_units)
        self.input_names, self.input_units = tuple(input_names), tuple(input_units)
        self.modal_state_names = tuple(modal_state_names)
        self.n_states, self.n_inputs = len(self.state_names), len(self.input_names)
        self.physics_spec = {"kind": physics["kind"], "params": dict(physics["params"])}
        self.physics: FlowPhysics = physics_from_spec(self.physics_spec)
        self.envelope = envelope
        if box.names != self.state_names + self.input_names:
            raise ValueError("model: box must be over state_names + input_names in that order")
        self.box = box
        self.center = np.asarray(center, dtype=float)
        self.half_width = np.asarray(half_width, dtype=float)
        self.classes = list(classes)
        q = len(self.physics.load_names)
        seen = np.sort(np.concatenate([c.outputs for c in self.classes]))
        if not np.array_equal(seen, np.arange(q)):
            raise ValueError(f"model: the classes must cover the {q} loads once, got {seen.tolist()}")
        d = len(self.physics.poly_names)
        if self.center.shape != (d,) or self.half_width.shape != (d,) or np.any(self.half_width <= 0):
            raise ValueError(f"model: center and half_width must be ({d},) with half_width > 0")
        for c in self.classes:
            if c.exponents.shape[1] != d:
                raise ValueError(f"model: exponents must have {d} columns")
        self.trim = tuple(np.asarray(a, dtype=float).reshape(-1).copy() for a in trim)
        self.metrics = dict(metrics or {})
        self.info = dict(info or {})
        #: the variables the state-space guard checks (the flow guard adds V, alpha, beta, ...)
        flow_states = set(self.physics.flow_names) & set(self.state_names)
        self.poly_inputs = tuple(n for n in self.state_names + self.input_names
                                 if n in flow_states or n in envelope.inputs.names
                                 or (n in envelope.states.names and n not in envelope.unguarded))
        self.compression_tol = float(self.info.get("compression_tol", 0.0))
        self._want_compiled = compiled
        self._build()

    # --- evaluation ----------------------------------------------------------------------------
    def _build(self) -> None:
        n, m = self.n_states, self.n_inputs
        self.compiled: Any = None
        self.rate = self._rate_numpy
        want = self._want_compiled
        self.kernels: Any = None
        fits = self.physics.kind == "rigid_body_modal" and len(self.classes) == 2
        use, aot = compiled_choice(want) if fits else (False, None)   # aot: no numba loaded
        if use:
            from .records import env_rate
            from ...plants.ic3x.atmosphere import _LAYERS
            from ...plants.ic3x.rigid import FIN_MIX
            p = self.physics.params()
            prm = np.array([p["mass_kg"], *p["inertia_kgm2"], p["g_mps2"], p["thrust_n"],
                            p["omega_rad_s"], p["zeta"], p["generalized_mass"], p["h0_m"],
                            p["s_ref_m2"], p["l_ref_m"]])
            cls = []
            for c in self.classes:
                ex, mono = legendre_to_monomial(c.exponents, c.coef)
                cls.append((c.outputs, ex, mono * c.scale[:, None]))
            rec = env_rate(prm, np.array(_LAYERS), FIN_MIX, self.center, 1.0 / self.half_width, cls)
            if aot is not None and aot.supports(rec):
                self.kernels = aot
                point = functools.partial(aot.rate_point, tuple(rec))
            else:
                from .kernels import rate_point
                point = functools.partial(rate_point, rec)

            def rate_compiled(x: np.ndarray, u: np.ndarray) -> np.ndarray:
                """State rates (n,) at one state x (n,) and input u (m,): one compiled call."""
                return point(x, u)
            rate_compiled(self.trim[0], self.trim[1])          # compile (or load) now
            self.compiled = rec
            self.rate = rate_compiled
        self._nm = (n, m)

    def vehicle_record(self, vehicle: VehicleDispersion) -> Any:
        """A copy of the compiled record flying one dispersed vehicle (its packed row in the
        record's ``veh``; the model's own record stays nominal), or None without numba."""
        if self.compiled is None:
            return None
        from .records import vehicle_rows
        V = vehicle_rows(vehicle, len(self.physics.load_names))
        if V.shape[0] != 1:
            raise ValueError(f"vehicle: one vehicle for the single-point record, got {V.shape[0]}")
        return self.compiled._replace(veh=V[0].copy())

    def _rate_numpy(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.rates_numpy(np.asarray(x, dtype=float)[None, :], np.asarray(u, dtype=float)[None, :])[0]

    def flow(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None) -> np.ndarray:
        """Flow variables W (N, d) (the plant's, physics.flow_names)."""
        return self.physics.flow_variables(np.atleast_2d(X), np.atleast_2d(U), air)

    def coefficients(self, W: np.ndarray) -> np.ndarray:
        """Learned coefficients (N, q) in the learning frame at flow variables W (N, d)."""
        Z = (self.physics.poly_variables(W) - self.center) / self.half_width
        C = np.empty((W.shape[0], len(self.physics.load_names)))
        for c in self.classes:
            C[:, c.outputs] = c(Z)
        return C

    def loads_of_flow(self, W: np.ndarray) -> np.ndarray:
        """Loads (N, q) [SI] at flow variables W (N, d)."""
        ph = self.physics
        return ph.from_frame(self.coefficients(W) * ph.load_scale(W), W)

    def loads(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
              vehicle: VehicleDispersion | None = None) -> np.ndarray:
        W = self.flow(X, U, air)
        return self.physics.disperse_loads(self.loads_of_flow(W), W, vehicle)

    def rates(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
              vehicle: VehicleDispersion | None = None, chunk: int = 4096) -> np.ndarray:
        """State rates (N, n) for X (N, n), U (N, m); optional air (N, 9) and dispersion
        (plants/flow.py; one vehicle or one per row). Compiled (kernels.rates_batch: row by row,
        each row the same bits as :meth:`rate` there; a model stepping through the ahead-of-time
        build, ``compiled: "aot"``, the build's batch on one thread: the same bits, no numba) for
        real inputs, else :meth:`rates_numpy`."""
        if (self.compiled is not None and not np.iscomplexobj(X)
                and not np.iscomplexobj(U) and (air is None or not np.iscomplexobj(air))):
            from .records import batch_args, vehicle_rows
            X2, U2 = np.atleast_2d(X), np.atleast_2d(U)
            n, m = self.n_states, self.n_inputs
            if X2.ndim != 2 or X2.shape[1] != n or U2.shape != (X2.shape[0], m):
                raise ValueError(f"model: X must be (N, {n}) and U (N, {m}), got {X2.shape} and {U2.shape}")
            V = None if vehicle is None else vehicle_rows(vehicle, len(self.physics.load_names))
            if V is not None and V.shape[0] not in (1, X2.shape[0]):
                raise ValueError(f"vehicle: {V.shape[0]} runs for {X2.shape[0]} rows")
            if self.kernels is not None and self.kernels.supports_batch(self.compiled):
                return self.kernels.rates_batch(self.compiled, *batch_args(X2, U2, air, V))
            from .kernels import rates_batch
            return rates_batch(self.compiled, X2, U2, air, V)
        return self.rates_numpy(X, U, air, vehicle, chunk)

    def rates_numpy(self, X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None,
                    vehicle: VehicleDispersion | None = None, chunk: int = 4096) -> np.ndarray:
        """:meth:`rates` through numpy (Legendre features, complex-safe), batched in chunks."""
        X = np.atleast_2d(np.asarray(X))
        U = np.atleast_2d(np.asarray(U))
        n, m = self.n_states, self.n_inputs
        if X.ndim != 2 or X.shape[1] != n or U.shape != (X.shape[0], m):
            raise ValueError(f"model: X must be (N, {n}) and U (N, {m}), got {X.shape} and {U.shape}")
        out = np.empty(X.shape, dtype=np.result_type(X, U, float))
        for s in range(0, X.shape[0], chunk):
            sl = slice(s, s + chunk)
            a = None if air is None else np.atleast_2d(air)[sl] if np.ndim(air) == 2 else air
            v = None if vehicle is None else vehicle.rows(sl)
            out[sl] = self.physics.rates_from_loads(X[sl], U[sl], self.loads(X[sl], U[sl], a, v), v)
        return out

    # --- the guard in flow variables ---------------------------------------------------------------
    def flow_guard(self) -> tuple[SampleBox, SampleBox]:
        """(flow box, state/input box) the simulator checks: the flow variables of the envelope
        and the listed states (theta) and inputs (fins)."""
        env = self.envelope
        st = env.states.subset([n for n in env.states.names if n not in env.unguarded])
        names = st.names + env.inputs.names
        lo = np.concatenate([st.lo, env.inputs.lo])
        hi = np.concatenate([st.hi, env.inputs.hi])
        return env.flow, SampleBox(names, lo, hi, st.units + env.inputs.units)

    # --- description ---------------------------------------------------------------------------------
    @property
    def n_active_terms(self) -> int:
        return int(sum(c.exponents.shape[0] for c in self.classes))

    @property
    def coef_entries(self) -> int:
        return int(sum(c.coef.size for c in self.classes))

    def summary(self) -> str:
        tm = self.metrics.get("test", {})
        return (f"{self.plant_id} envelope form ({self.physics.kind}), {len(self.classes)} classes, "
                f"{self.n_active_terms} terms, test NRMSE max {tm.get('nrmse_max', float('nan')):.3g}")

    def __repr__(self) -> str:
        return f"EnvelopeModel({self.summary()})"

    # --- file ------------------------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        a: dict[str, np.ndarray] = {"center": self.center, "half_width": self.half_width,
                                    "box_lo": self.box.lo, "box_hi": self.box.hi,
                                    "trim_x0": self.trim[0], "trim_u0": self.trim[1]}
        for k, c in enumerate(self.classes):
            a[f"outputs_{k}"] = c.outputs
            a[f"exponents_{k}"] = c.exponents.astype(np.int16)
            a[f"coef_{k}"] = c.coef
            a[f"scale_{k}"] = c.scale
        return {k: np.ascontiguousarray(v) for k, v in a.items()}

    def header_fields(self) -> dict[str, Any]:
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "plant_id": self.plant_id,
                "plant_spec": self.plant_spec, "plant_hash": self.info.get("plant_hash"),
                "config_hash": self.info.get("config_hash"),
                "plant_derived": self.info.get("plant_derived", {}),
                "state_names": list(self.state_names), "state_units": list(self.state_units),
                "input_names": list(self.input_names), "input_units": list(self.input_units),
                "modal_state_names": list(self.modal_state_names), "box_units": list(self.box.units),
                "physics": self.physics_spec, "envelope": self.envelope.to_dict(),
                "n_classes": len(self.classes), "form": self.form,
                "n_active_terms": self.n_active_terms, "metrics": self.metrics, "info": self.info}

    @classmethod
    def from_file_parts(cls, header: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                        compiled: bool | str | None = None) -> EnvelopeModel:
        names = tuple(header["state_names"]) + tuple(header["input_names"])
        box = SampleBox(names, arrays["box_lo"], arrays["box_hi"], tuple(header["box_units"]))
        classes = [ParityClass(arrays[f"outputs_{k}"], arrays[f"exponents_{k}"], arrays[f"coef_{k}"],
                               arrays[f"scale_{k}"]) for k in range(int(header["n_classes"]))]
        for c in classes:
            if not (np.all(np.isfinite(c.coef)) and np.all(np.isfinite(c.scale))):
                raise ValueError("coefficients are not all finite")
            if np.any(c.exponents < 0):
                raise ValueError("negative exponents")
        return cls(plant_id=header["plant_id"], plant_spec=header["plant_spec"],
                   state_names=header["state_names"], state_units=header["state_units"],
                   input_names=header["input_names"], input_units=header["input_units"],
                   modal_state_names=header["modal_state_names"], physics=header["physics"],
                   envelope=ResolvedEnvelope.from_dict(header["envelope"]), box=box,
                   center=arrays["center"], half_width=arrays["half_width"], classes=classes,
                   trim=(arrays["trim_x0"], arrays["trim_u0"]), metrics=header.get("metrics", {}),
                   info=header.get("info", {}), compiled=compiled)
