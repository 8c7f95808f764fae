"""The air a run flies through, step by step: Dryden turbulence, 1-cos gusts and a steady wind (no ROS).

One row of air per fixed step k, held over the step like the fin command (the fixed-step
convention of :mod:`.integrators`):

    air_k = (u_g, v_g, w_g [m/s], p_g, q_g, r_g [rad/s]  body axes: turbulence + discrete gusts,
             wind_N, wind_E, wind_D [m/s]                 the steady wind in NED)      (9,)

(:data:`AIR_COLUMNS`). The dynamics take it in their flow variables (air-relative velocity
v_b - R_nb^T wind - (u_g, v_g, w_g) and rates (p - p_g, q - q_g, r - r_g)); a model form
that cannot (the paper's form, whose inputs are the states themselves) refuses a non-still
:class:`AirSpec` by name. The Dryden filters are built for the run's reference airspeed and
altitude (the trim's; :func:`reference_of`) and discretised exactly at dt (:mod:`.turbulence`);
each run draws from its own seeded generator, so a run's air depends on its seed and the step
index only: the same bits offline, in a campaign batch and in sim_node's stepping process,
whatever the batch size or the block length.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .turbulence import LEVELS, DiscreteGust, DrydenFilter, DrydenSpec, Turbulence, parse_gusts

__all__ = ["AIR_COLUMNS", "AirSpec", "AirReference", "AirSource", "reference_of", "air_spec_from_config",
           "describe_text", "dryden_spec"]

#: The columns of an air row.
AIR_COLUMNS = ("u_g", "v_g", "w_g", "p_g", "q_g", "r_g", "wind_n", "wind_e", "wind_d")
_GUST_COL = {"u": 0, "v": 1, "w": 2, "p": 3, "q": 4, "r": 5}


@dataclass(frozen=True)
class AirSpec:
    """What the air does: turbulence level (``none``, a MIL-F-8785C name of :data:`LEVELS` or a
    probability of exceedance), its seed, 1-cos ``gusts`` and a steady ``wind_ned_mps`` (3,)."""

    turbulence: str | float = "none"
    seed: int = 1
    gusts: tuple[DiscreteGust, ...] = ()
    wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        t = self.turbulence
        if isinstance(t, str) and t != "none" and t not in LEVELS:
            raise ValueError(f"turbulence: one of {['none', *LEVELS]} or a probability of exceedance, got {t!r}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"turbulence_seed: must be an integer >= 0, got {self.seed!r}")
        w = tuple(float(v) for v in self.wind_ned_mps)
        if len(w) != 3 or not all(math.isfinite(v) for v in w):
            raise ValueError(f"wind_ned_mps: expected 3 finite numbers (north, east, down) [m/s], got "
                             f"{self.wind_ned_mps!r}")
        object.__setattr__(self, "wind_ned_mps", w)
        object.__setattr__(self, "gusts", tuple(self.gusts))

    @property
    def has_turbulence(self) -> bool:
        return not (isinstance(self.turbulence, str) and self.turbulence == "none")

    @property
    def still(self) -> bool:
        """No turbulence, no gust, no wind: the air of a run without disturbances."""
        return not self.has_turbulence and not self.gusts and not any(self.wind_ned_mps)


def air_spec_from_config(turbulence: str | float = "none", seed: int = 1, gusts: Sequence[str] = (),
                         wind_ned_mps: Sequence[float] = (0.0, 0.0, 0.0), label: str = "gusts") -> AirSpec:
    """An :class:`AirSpec` from configuration values (gust strings as :func:`parse_gusts` reads them)."""
    return AirSpec(turbulence, int(seed), tuple(parse_gusts(list(gusts), label)),
                   tuple(float(v) for v in wind_ned_mps))  # type: ignore[arg-type]


@dataclass(frozen=True)
class AirReference:
    """The flight condition the Dryden filters are built for: airspeed [m/s], altitude [m], the
    vehicle's span [m] (p_g) and length [m] (the q_g / r_g gradient length of a slender body)."""

    airspeed_mps: float
    altitude_m: float
    span_m: float
    length_m: float


def reference_of(dyn: Any) -> AirReference:
    """The dynamics' reference for the air: the trim airspeed |(u, v, w)| and the plant's declared
    altitude, span and length (``Plant.air_reference``); dynamics may state it themselves as an
    ``air_reference`` attribute (an :class:`AirReference`)."""
    own = getattr(dyn, "air_reference", None)
    if isinstance(own, AirReference):
        return own
    from ..plants.base import air_reference_of_spec
    spec = getattr(dyn, "plant_spec", None)          # a model's plant (its declared spec)
    plant = getattr(dyn, "plant", None)
    if spec is None and plant is not None:          # the plant itself
        from ..plants.base import plant_spec
        spec = plant_spec(plant)
    if spec is None:
        raise ValueError("turbulence: the dynamics name no plant, so no altitude and size for the air")
    ref = air_reference_of_spec(spec)
    x0 = np.asarray(dyn.trim[0], dtype=float)
    return AirReference(float(np.linalg.norm(x0[:3])), ref["altitude_m"], ref["span_m"], ref["length_m"])


def dryden_spec(spec: AirSpec, reference: AirReference) -> DrydenSpec | None:
    """The Dryden turbulence of ``spec`` at ``reference`` (None without turbulence): MIL-F-8785C
    intensity by altitude and level (light and moderate are zero above 65,000 ft)."""
    if not spec.has_turbulence:
        return None
    r = reference
    return DrydenSpec.high_altitude(r.altitude_m, r.airspeed_mps, r.span_m, spec.turbulence, r.length_m)


@dataclass
class AirSource:
    """The air of N runs, step by step: ``block(K) -> (N, K, 9)`` (rows of :data:`AIR_COLUMNS`),
    ``at_step()`` one step, ``restart()`` back to step 0 with the same seeds.

    seeds (N,): one per run (a campaign's ``run_seeds``; sim_node and offline runs: ``[spec.seed]``).
    """

    spec: AirSpec
    reference: AirReference
    dt: float
    seeds: np.ndarray | None = None
    #: the ahead-of-time build whose Dryden block the turbulence runs (util/aot.py), or None: numba's
    kernels: Any = None
    k: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt: must be a finite number of seconds > 0, got {self.dt!r}")
        self.seeds = np.asarray([self.spec.seed] if self.seeds is None else self.seeds, dtype=np.int64).reshape(-1)
        ds = dryden_spec(self.spec, self.reference)
        self._filter = None if ds is None else DrydenFilter(ds, self.dt)
        self.restart()

    @property
    def n(self) -> int:
        assert self.seeds is not None
        return int(self.seeds.size)

    def restart(self) -> None:
        """Back to step 0: the same air again."""
        self.k = 0
        self._turb = None if self._filter is None else \
            Turbulence(self._filter, self.seeds, kernels=self.kernels)  # type: ignore[arg-type]

    def block(self, K: int) -> np.ndarray:
        """The air (N, K, 9) of the next K steps (row k held over step self.k + k)."""
        out = np.zeros((self.n, K, 9))
        if self._turb is not None:
            out[:, :, :6] = self._turb.block(K)
        if self.spec.gusts:
            t = (self.k + np.arange(K)) * self.dt
            for g in self.spec.gusts:
                out[:, :, _GUST_COL[g.axis]] += g.value(t, self.reference.airspeed_mps)[None, :]
        out[:, :, 6:] = self.spec.wind_ned_mps
        self.k += K
        return out

    def at_step(self) -> np.ndarray:
        """The air (N, 9) of the next step."""
        return self.block(1)[:, 0, :]


def describe_text(sp: AirSpec, reference: AirReference) -> str:
    """One log line: what the air does (checks the turbulence's parameters, builds no filter)."""
    parts = []
    ds = dryden_spec(sp, reference)
    if ds is not None:
        parts.append(f"Dryden turbulence {sp.turbulence} (sigma {ds.sigma_w:.3g} m/s at "
                     f"{reference.altitude_m:.0f} m, seed {sp.seed})")
    parts += [f"1-cos gust {g.axis} {g.amplitude:g} over {g.length_m:g} m at {g.start_s:g} s" for g in sp.gusts]
    if any(sp.wind_ned_mps):
        parts.append("steady wind NED (" + ", ".join(f"{v:g}" for v in sp.wind_ned_mps) + ") m/s")
    return "air: " + ("; ".join(parts) if parts else "still")

