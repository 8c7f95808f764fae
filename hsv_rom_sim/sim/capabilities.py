"""What a dynamics object takes (no ROS, no numba): a compiled rate record, the air, a dispersed vehicle.

The fixed step (sim/integrators.py), campaigns and sessions ask these before they fly; each
refusal is a ValueError naming the parameters. Re-exported by sim.integrators.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..plants.flow import VehicleDispersion
from .air import AirSource, AirSpec

__all__ = ["RateFn", "compiled_rate", "compiled_kernels", "accepts_air", "check_air", "check_air_spec",
           "accepts_vehicle", "vehicle_rates"]

RateFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def compiled_rate(dyn: Any) -> Any:
    """The dynamics' compiled rate record (rom/kernels.py's protocol), or None: a model loaded
    with numba offers one as ``compiled``; plants, bare callables and the numpy path do not."""
    return getattr(dyn, "compiled", None)


def compiled_kernels(dyn: Any) -> Any:
    """The ahead-of-time build that steps the dynamics' record (util/aot.py's AotKernels: ``step``
    and ``rate_point`` as sim/kernels.py's), or None: numba's JIT (sim/kernels.py) does."""
    return getattr(dyn, "kernels", None)


def accepts_air(dyn: Any) -> bool:
    """Whether the dynamics take the air (sim/air.py) in their rates: ``rate(x, u, air=a (9,))``,
    ``rates(X, U, air=A (N, 9))``; they say so with ``accepts_air = True``."""
    return bool(getattr(dyn, "accepts_air", False))


def check_air(dyn: Any, air: AirSource | None) -> AirSource | None:
    """``air`` when it moves and the dynamics take it; None for still air (today's step, bit for
    bit); a ValueError naming the parameters when the air moves and the dynamics cannot take it."""
    if air is None or air.spec.still:
        return None
    check_air_spec(dyn, air.spec)
    return air


def check_air_spec(dyn: Any, spec: AirSpec) -> None:
    """ValueError naming the parameters when ``spec`` moves the air and ``dyn`` cannot take it."""
    if not spec.still and not accepts_air(dyn):
        form = getattr(dyn, "form", None) or type(dyn).__name__
        raise ValueError(f"turbulence, gusts, wind_ned_mps: the dynamics ({form}) take no air: their "
                         f"inputs are the states themselves (the paper's form); fly the envelope model "
                         f"(its flow variables see the air-relative motion) or plant:=reference")


def accepts_vehicle(dyn: Any) -> bool:
    """Whether the dynamics take a dispersed vehicle (plants/flow.py VehicleDispersion) in their
    rates, ``rates(X, U, air=..., vehicle=...)``; they say so with ``accepts_vehicle = True``."""
    return bool(getattr(dyn, "accepts_vehicle", False))


def vehicle_rates(dyn: Any, rates: RateFn, vehicle: VehicleDispersion | None, n_runs: int) -> RateFn:
    """``rates`` of N = ``n_runs`` runs flown with ``vehicle`` (one vehicle, or one per run):
    ``rates`` itself for None (today's step, bit for bit); a ValueError naming the fields when
    the dynamics cannot take a vehicle or the runs do not match."""
    if vehicle is None:
        return rates
    if not accepts_vehicle(dyn):
        form = getattr(dyn, "form", None) or type(dyn).__name__
        raise ValueError(f"vehicle (mass, inertia, CG, coefficient dispersions): the dynamics ({form}) "
                         f"have no exact rigid-body part to take them (the paper's form learns the rates "
                         f"themselves); fly the envelope model or the reference plant")
    if vehicle.n_runs not in (None, n_runs):
        raise ValueError(f"vehicle: {vehicle.n_runs} dispersed vehicles for {n_runs} runs")
    v = vehicle

    def rates_of_vehicle(X: np.ndarray, U: np.ndarray, air: np.ndarray | None = None) -> np.ndarray:
        return rates(X, U, air=air, vehicle=v)  # type: ignore[call-arg]
    return rates_of_vehicle
