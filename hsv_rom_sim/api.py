"""The short public entry points (``import hsv_rom_sim as hs``), in the spirit of scipy's
``solve_ivp(method=)`` and PySINDy's fit/predict.

    model = hs.load_model()                                    # the shipped IC3X ROM
    x0, u0 = model.trim
    tr = hs.simulate(model, x0, hs.paper_pitch_tophat(u0), dt=1e-3, t_final=3.0)

- :func:`simulate` flies a model, a plant, any :class:`~hsv_rom_sim.sim.dynamics.Dynamics` or a
  bare ``rate(x, u)`` with the package's fixed step (``method="rk4"``; batched when x0 is 2-D) or
  adaptively (``"rk45"`` and scipy's other methods, through ``solve_ivp``).
- :func:`train` runs the Figure 1 loop from a YAML config, a mapping or a TrainConfig.
- :func:`fit` builds a ROM from arrays (X, U, Xdot) for users with data but no Plant.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .plants.base import Plant, SampleBox
from .rom.model_file import load_model
from .rom.svd_rom import RomModel
from .sim.actuator import IDEAL_ACTUATOR, FinActuator
from .sim.dynamics import PlantDynamics
from .sim.envelope import Envelope
from .sim.integrators import Trajectory, integrate_rk45, simulate_rk4, simulate_rk4_batch
from .sim.maneuvers import paper_pitch_tophat

__all__ = ["load_model", "simulate", "train", "fit", "paper_pitch_tophat", "DATA_PLANT_SPEC"]

#: The plant spec of a model fitted from arrays: there is no plant to rebuild (plant=reference
#: refuses it, naming why); loading the model imports nothing.
DATA_PLANT_SPEC: dict[str, Any] = {"class": "hsv_rom_sim.plants.base:Plant", "args": {"fitted_from": "arrays"}}

_FIXED = ("rk4",)
_ADAPTIVE = ("rk45", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")


def _dynamics(obj: Any) -> Any:
    if isinstance(obj, Plant):
        return PlantDynamics(obj)
    return obj


def simulate(dynamics: Any, x0: np.ndarray, inputs: Any = None, dt: float = 1e-3,
             t_final: float = 1.0, method: str = "rk4", *, fins0: np.ndarray | None = None,
             actuator: FinActuator = IDEAL_ACTUATOR, envelope: Envelope | None = None,
             air: Any = None, vehicle: Any = None, **options: Any) -> Trajectory:
    """Fly ``dynamics`` from ``x0`` for ``t_final`` seconds.

    dynamics: a :class:`RomModel`, a :class:`Plant`, any object with ``rate``/``rates`` (and
    ``trim``), or a callable ``rate(x (n,), u (m,)) -> (n,)``.
    x0: (n,) one run, or (N, n) N runs stepped as one batch (fixed step only).
    inputs: fin commands: a callable u(t) (a :mod:`hsv_rom_sim.sim.maneuvers` schedule), an array
    (K, m) of per-step commands, a constant (m,), or None (the trim fins / ``fins0``).
    method: ``"rk4"`` the package's fixed step (actuator, then classical RK4 with the fins held;
    what sim_node and campaigns step), or an adaptive ``solve_ivp`` method (``"rk45"``,
    ``"DOP853"``, ...; ``dt`` then sets the output spacing, ``options`` go to solve_ivp).
    air: a :class:`hsv_rom_sim.sim.air.AirSource` (turbulence, gusts, wind; one seed per run) and
    vehicle: a :class:`hsv_rom_sim.plants.flow.VehicleDispersion` (one, or one per run), for
    dynamics that take them (the envelope model, the reference plant); fixed step only.
    Returns a :class:`~hsv_rom_sim.sim.integrators.Trajectory` (t, x, fins, ...).
    """
    dyn = _dynamics(dynamics)
    x0 = np.asarray(x0, dtype=float)
    if fins0 is None and getattr(dyn, "trim", None) is None and inputs is not None:
        # no trim to start the fins from: start them at the first command
        first = np.asarray(inputs(0.0) if callable(inputs) else inputs, dtype=float)
        fins0 = first[0] if first.ndim > 1 else first
    if method in _FIXED:
        if x0.ndim == 2:
            return simulate_rk4_batch(dyn, x0, inputs, dt, t_final, fins0=fins0, actuator=actuator,
                                      envelope=envelope, air=air, vehicle=vehicle)
        return simulate_rk4(dyn, x0, inputs, dt, t_final, fins0=fins0, actuator=actuator,
                            envelope=envelope, air=air, vehicle=vehicle)
    if method in _ADAPTIVE and (air is not None or vehicle is not None):
        raise ValueError(f"air, vehicle: for the fixed step (method 'rk4'), not {method!r}")
    if method in _ADAPTIVE:
        if x0.ndim != 1:
            raise ValueError(f"x0: an adaptive method flies one run (n,), got shape {x0.shape}")
        u0 = fins0 if fins0 is not None else getattr(dyn, "trim", (None, None))[1]
        schedule = _as_schedule(inputs, u0)
        n_out = int(round(t_final / dt)) + 1
        return integrate_rk45(dyn, x0, schedule, t_final, fins0=fins0, actuator=actuator,
                              t_eval=np.linspace(0.0, t_final, n_out),
                              method="RK45" if method == "rk45" else method, **options)
    raise ValueError(f"method: one of {list(_FIXED + _ADAPTIVE)}, got {method!r}")


def _as_schedule(inputs: Any, u0: Any) -> Callable[[Any], np.ndarray]:
    if callable(inputs):
        return inputs
    if inputs is None:
        if u0 is None:
            raise ValueError("inputs: needed when the dynamics have no trim (give inputs or fins0)")
        inputs = u0
    c = np.asarray(inputs, dtype=float)
    if c.ndim != 1:
        raise ValueError(f"inputs: an adaptive method takes u(t) or a constant (m,), got shape {c.shape}")
    return lambda t: c if np.ndim(t) == 0 else np.broadcast_to(c, np.shape(t) + c.shape)


def train(config: str | Path | Mapping[str, Any] | Any, plant: Plant | None = None,
          plant_modules: Sequence[str] = (), **overrides: Any) -> RomModel:
    """The Figure 1 training loop (rom/training.py): a YAML path, a mapping or a TrainConfig, with
    ``overrides`` of its fields; returns the trained model (``model.metrics`` says whether it met
    the tolerance). ``plant``: a ready Plant instead of the config's."""
    from .rom.training import TrainConfig, load_train_config
    from .rom.training import train as _train
    cfg = config if isinstance(config, TrainConfig) else load_train_config(config, overrides or None,
                                                                           plant_modules)
    return _train(cfg, plant=plant).model


def fit(X: np.ndarray, U: np.ndarray, Xdot: np.ndarray, *, order: int = 3,
        state_names: Sequence[str] | None = None, input_names: Sequence[str] | None = None,
        box: SampleBox | None = None, basis: str = "legendre", rank: int | None = None,
        compression_tol: float = 0.0, ridge: float = 1e-12,
        trim: tuple[np.ndarray, np.ndarray] | None = None) -> RomModel:
    """A 1-step SVD ROM (eqs. 6-13) of x_dot = f(x, u) from samples X (N, n), U (N, m), Xdot (N, n).

    The polynomial inputs are every state and input that varies in the data; the box (where the
    model may be trusted) is the data's range unless given. ``rank`` truncates the SVD, and
    ``compression_tol`` drops terms below that fraction of each rate's range (section III.E).
    The model predicts with ``rates(X, U)`` / ``rate(x, u)``, flies with :func:`simulate` and
    saves with ``rom.model_file.save_model``.
    """
    from . import metrics
    from .rom.basis import BASIS_KINDS, PolynomialBasis
    from .rom.svd_rom import Gram, compress, solve_svd_rom
    X, U, Y = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (X, U, Xdot))
    if X.shape != Y.shape or U.shape[0] != X.shape[0]:
        raise ValueError(f"fit: X {X.shape}, U {U.shape} and Xdot {Y.shape} must be (N, n), (N, m), (N, n)")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U)) and np.all(np.isfinite(Y))):
        raise ValueError("fit: X, U and Xdot must be finite")
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 6:
        raise ValueError(f"order: an integer in 1..6, got {order!r}")
    if basis not in BASIS_KINDS:
        raise ValueError(f"basis: one of {BASIS_KINDS}, got {basis!r}")
    N, n = X.shape
    m = U.shape[1]
    sn = tuple(state_names or (f"x{i + 1}" for i in range(n)))
    un = tuple(input_names or (f"u{i + 1}" for i in range(m)))
    if len(sn) != n or len(un) != m:
        raise ValueError(f"fit: {n} states and {m} inputs, got names {sn} and {un}")
    Z = np.concatenate([X, U], axis=1)
    names = sn + un
    if box is None:
        lo, hi = Z.min(axis=0), Z.max(axis=0)
        flat = ~(hi > lo)
        lo, hi = np.where(flat, lo - 0.5, lo), np.where(flat, hi + 0.5, hi)
        box = SampleBox(names, lo, hi)
    poly = tuple(v for v, j in zip(names, range(Z.shape[1])) if np.ptp(Z[:, j]) > 0)
    pidx = [names.index(v) for v in poly]
    pbox = box.subset(poly)
    pb = PolynomialBasis(len(poly), order, basis)
    if N < pb.n_terms:
        raise ValueError(f"fit: {N} samples for {pb.n_terms} terms of order {order} in {len(poly)} "
                         f"variables; give more samples or a lower order")
    gram = Gram(pb, n)
    gram.add(pbox.to_unit(Z[:, pidx]), Y)
    scale = metrics.normalizers(Y)
    sol = solve_svd_rom(Y.T, gram, [order], output_scale=scale, ridge=ridge)
    C = sol.coefficients(pb.n_terms, rank)
    keep = compress(C, compression_tol, scale)
    model = RomModel(plant_id="data", plant_spec=DATA_PLANT_SPEC, state_names=sn,
                     state_units=("",) * n, input_names=un, input_units=("",) * m,
                     modal_state_names=(), box=box, form="1step", basis_kind=basis, order=order,
                     poly_inputs=poly, terms=np.flatnonzero(keep), coef=C[:, keep], rank=rank,
                     compression_tol=compression_tol, output_scale=scale, trim=trim)
    pred = model.rates(X, U)
    model.metrics = {"train": metrics.error_report(sn, Y, pred).to_dict(), "n_train": N,
                     "n_terms_dense": int(C.shape[1]), "n_terms_active": int(keep.sum())}
    return model
