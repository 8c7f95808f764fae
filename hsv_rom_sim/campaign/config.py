"""Monte Carlo campaign definition (YAML in config/, degrees allowed at this boundary).

::

    model: default                 # model file path, or default | envelope | paper (shipped IC3X ROMs)
    dynamics: rom                  # rom | reference (the full plant, for checks)
    runs: 1000
    seed: 1
    sampling: lhs                  # lhs | random
    step_rate_hz: 1000             # fixed-step RK4 rate
    decimation: 10                 # keep every 10th step of the time series
    maneuver: {type: tophat, amplitude_deg: 1.0, start_s: 0.5, width_s: 1.0, duration_s: 3.0}
    dispersions:                   # offsets about trim (states), biases on fins, command timing
      w:             {dist: normal, sigma: 0.5, unit: m/s}
      theta:         {dist: uniform, min: -0.05, max: 0.05, unit: deg}
      fin_bias:      {dist: normal, sigma: 0.02, unit: deg}       # every fin, independently
      common_fin_bias: {dist: normal, sigma: 0.02, unit: deg}     # one bias shared by all fins (pitch)
      fin2:          {dist: normal, sigma: 0.01, unit: deg}       # one fin's bias
      command_delay: {dist: uniform, min: 0.0, max: 0.02, unit: s}
      command_scale: {dist: normal, mean: 1.0, sigma: 0.05}       # manoeuvre amplitude factor
      mass_scale:    {dist: normal, sigma: 0.02}                  # vehicle mass factor (mean 1)
      iyy_scale:     {dist: normal, sigma: 0.03}                  # also inertia_scale, ixx_, izz_
      cg_x:          {dist: normal, sigma: 5, unit: mm}           # CG offset, body axes (cg_y, cg_z)
      coeff_scale:   {dist: normal, sigma: 0.03}                  # every load coefficient, one factor
      coeff_scale:M: {dist: normal, sigma: 0.05}                  # one load's (X Y Z L M N Q1 Q2)
      coeff_bias:N:  {dist: normal, sigma: 1e-5}                  # a bias in coefficient units
    closed_loop:                   # instead of the manoeuvre: the autopilot (control/autopilot.py) flies
      steps: ["theta,0.5,none,1.0", "phi,1.0,2.0,10.0"]   # attitude steps 'axis,t_on,t_off,deg'
      duration_s: 3.0
      control_every: 5             # a command every 5 steps (200 Hz at 1 kHz), held between
      rate_source: imu             # odometry (the truth) | imu (the gyro with sensors.imu's errors)
    sensors:
      imu: {gyro_noise_density: 1.0e-4, gyro_bias_sigma: 1.0e-3}   # sim_node's imu_* errors, SI
    reference_check: {runs: 5}     # fly a random subset on the reference plant and compare
    output: campaigns/paper
    batch_size: 1000               # runs flown together in one task (memory ~ batch_size)
    keep_traces: 100               # decimated traces kept for the first K runs (and reference runs)
    executor: {type: local}        # local (this process) | dask: {type: dask, workers: 2, address: tcp://...}
    air:                           # the air every run flies through (sim/air.py); default still
      turbulence: severe           # none | light | moderate | severe | extreme (MIL-F-8785C)
      gusts: ["w,3.0,150,1.0"]     # 1-cos gusts 'axis,amplitude,length_m,start_s[,hold]'
      wind_ned_mps: [0, 10, 0]     # steady wind [m/s]

Distributions: ``normal`` (mean default 0, sigma > 0, optional ``clip`` in sigmas) and
``uniform`` (min < max). A state name disperses the initial state about trim; an input name or
``fin_bias`` adds a constant bias to the fin commands (independently per fin;
``common_fin_bias`` one bias shared by all fins, i.e. a pitch-trim error); ``command_delay`` shifts the manoeuvre in
time (s, >= 0 after sampling); ``command_scale`` scales its amplitude.

Vehicle dispersions (no retraining: they enter the exact part of a loads-form model, the
envelope ROM or the reference plant; plants/flow.py ``VehicleDispersion``): ``mass_scale``,
``inertia_scale`` (Ixx, Iyy and Izz together) and ``ixx_scale`` / ``iyy_scale`` / ``izz_scale``
(factors, mean default 1, multiplied), ``cg_x`` / ``cg_y`` / ``cg_z`` (CG offset from the loads'
reference point in body axes, m), ``coeff_scale`` (one factor on every aerodynamic load
coefficient), ``coeff_scale:<load>`` and ``coeff_bias:<load>`` (one load's factor and bias in
coefficient units; loads X Y Z L M N Q1 Q2 for the IC3X). The paper's form learns the rates
themselves and refuses them by name.

Batches and executors: the dispersions of all ``runs`` are drawn once (LHS or random over all
runs), then the runs are flown in batches of ``batch_size`` (the last one shorter), each batch a
task of ``campaign/batches.py``. ``executor.type: local`` flies the batches in order in this
process; ``dask`` sends them to a Dask cluster (the scheduler at ``address``, else a LocalCluster of
``workers`` single-threaded processes, 0 = one per core; needs ``pip install .[dask]``). Results
are identical bit for bit on either. Memory holds the per-run scalars of every run, the traces of
one batch per worker and of the ``keep_traces`` kept runs; the time series of all runs are
summarised by per-time count, sum, sum of squares, min and max over the valid runs.

Closed loop (``closed_loop:``, instead of ``maneuver``): every run is flown by the autopilot of
control/autopilot.py, gains designed once from the campaign's model at its trim (the nominal
vehicle), as autopilot_node does, through control/closed_loop.AutopilotLoop (the law, the
odometry conversions and the gyro sampling of ``fly_closed_loop`` and of sim_node in lockstep);
``fin_bias`` adds to its commands (an offset it does not know), ``command_delay`` and
``command_scale`` belong to the open-loop manoeuvre and are refused. With ``rate_source: imu``
the rate feedback is the gyro with the errors of ``sensors.imu`` (sim/sensors.py: noise, bias,
bias spread and walk, scale factor), run i's drawn from its own seed ``run_seeds(seed, i,
stream=1)``; the realised initial gyro biases of every run (message axes) join the samples as
``imu:gyro_bias_x|y|z``, so the sensitivity ranks them beside the dispersions.

Air: each run's turbulence comes from its own seed (``batches.run_seeds``: campaign seed and run
index), so a run flies the same gusts whatever batch or worker flies it, and the same as one
offline run with that seed. The model must take the air (the envelope model, or ``dynamics:
reference``); the paper's form refuses a moving air by name.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..control.config import AUTOPILOT_PARAMETERS, DESIGN_PARAMETERS
from ..util.units import USER_UNITS
from ..util.validate import Field, check_fields
from ..util.yamlio import read_config

__all__ = ["Dispersion", "CampaignConfig", "ExecutorConfig", "load_campaign_config", "SPECIAL_DISPERSIONS",
           "EXECUTOR_TYPES", "CLOSED_LOOP_FIELDS", "VEHICLE_DISPERSIONS", "VEHICLE_LOAD_PREFIXES",
           "is_vehicle_dispersion"]

SPECIAL_DISPERSIONS = ("fin_bias", "common_fin_bias", "command_delay", "command_scale")
#: The vehicle dispersions (campaign/flight.py vehicle_of) and their SI units ("" a factor).
VEHICLE_DISPERSIONS: dict[str, str] = {"mass_scale": "", "inertia_scale": "", "ixx_scale": "", "iyy_scale": "",
                                       "izz_scale": "", "cg_x": "m", "cg_y": "m", "cg_z": "m", "coeff_scale": ""}
_POSITIVE = ("mass_scale", "inertia_scale", "ixx_scale", "iyy_scale", "izz_scale")
#: Per-load vehicle dispersions: ``coeff_scale:<load>``, ``coeff_bias:<load>``.
VEHICLE_LOAD_PREFIXES = ("coeff_scale:", "coeff_bias:")
#: Names a user may try for mass properties, answered with the names above.
MASS_PROPERTY_NAMES = ("mass", "mass_kg", "ixx", "iyy", "izz", "cg", "inertia", "cg_offset")


def is_vehicle_dispersion(name: str) -> bool:
    """Whether ``name`` disperses the vehicle (mass properties or load coefficients)."""
    return name in VEHICLE_DISPERSIONS or name.startswith(VEHICLE_LOAD_PREFIXES)
EXECUTOR_TYPES = ("local", "dask")


@dataclass(frozen=True)
class ExecutorConfig:
    """Where the batches fly: ``local`` (in this process, in order) or ``dask`` (a cluster).

    workers: LocalCluster worker processes for ``dask`` without an address (0 = one per core);
    ignored by ``local`` and when ``address`` names a running scheduler.
    """

    type: str = "local"
    workers: int = 0
    address: str | None = None


@dataclass(frozen=True)
class Dispersion:
    """One dispersed quantity in SI: ``normal(mean, sigma)`` (optionally clipped) or ``uniform(lo, hi)``."""

    name: str
    dist: str
    mean: float = 0.0
    sigma: float = 0.0
    lo: float = 0.0
    hi: float = 0.0
    clip_sigma: float = math.inf

    def transform(self, u01: np.ndarray) -> np.ndarray:
        """Map uniform [0, 1) samples (N,) to this distribution (inverse CDF)."""
        if self.dist == "uniform":
            return self.lo + u01 * (self.hi - self.lo)
        from scipy.special import ndtri
        eps = 0.5 / max(u01.size, 1) * 1e-6
        z = ndtri(np.clip(u01, eps, 1 - eps))
        if math.isfinite(self.clip_sigma):
            z = np.clip(z, -self.clip_sigma, self.clip_sigma)
        return self.mean + self.sigma * z


def _num(field_name: str, v: Any) -> float:
    """A finite number (a dispersion parameter); the error names the field."""
    return float(Field(field_name, "float").check(v))


def _parse_dispersion(name: str, spec: Any, si_unit: str | None) -> Dispersion:
    f = f"dispersions.{name}"
    if not isinstance(spec, Mapping):
        raise ValueError(f"{f}: expected a mapping with 'dist', got {spec!r}")
    dist = spec.get("dist")
    allowed = {"normal": {"dist", "mean", "sigma", "unit", "clip"},
               "uniform": {"dist", "min", "max", "unit"}}
    if dist not in allowed:
        raise ValueError(f"{f}.dist: must be 'normal' or 'uniform', got {dist!r}")
    unknown = set(spec) - allowed[dist]
    if unknown:
        raise ValueError(f"{f}: unknown keys {sorted(unknown)} for {dist} (allowed: {sorted(allowed[dist])})")
    unit = spec.get("unit")
    scale = 1.0
    if unit is not None and si_unit is not None and unit != si_unit:
        if unit in USER_UNITS and USER_UNITS[unit][0] == si_unit:
            scale = USER_UNITS[unit][1]
        else:
            ok = [si_unit] + [u for u, (si, _) in USER_UNITS.items() if si == si_unit]
            raise ValueError(f"{f}.unit: {unit!r} does not fit {name} (allowed: {ok})")
    if dist == "normal":
        sigma = _num(f"{f}.sigma", spec.get("sigma"))
        if sigma <= 0:
            raise ValueError(f"{f}.sigma: must be > 0, got {sigma}")
        clip = spec.get("clip")
        clip_v = math.inf if clip is None else _num(f"{f}.clip", clip)
        if clip_v <= 0:
            raise ValueError(f"{f}.clip: must be > 0 sigmas, got {clip_v}")
        mean_default = 1.0 if name == "command_scale" or name.endswith("_scale") \
            or name.startswith("coeff_scale") else 0.0
        return Dispersion(name, "normal", mean=_num(f"{f}.mean", spec.get("mean", mean_default)) * scale,
                          sigma=sigma * scale, clip_sigma=clip_v)
    lo = _num(f"{f}.min", spec.get("min"))
    hi = _num(f"{f}.max", spec.get("max"))
    if not lo < hi:
        raise ValueError(f"{f}: min must be < max, got min={lo} >= max={hi}")
    return Dispersion(name, "uniform", lo=lo * scale, hi=hi * scale)


#: A normal draw's reach without ``clip``: |z| <= this (Dispersion.transform's eps for 10^7 runs).
_NORMAL_REACH_SIGMAS = 8.5


def _check_positive(d: Dispersion) -> Dispersion:
    """Mass and inertia factors must stay > 0 over every value the distribution can draw."""
    lowest = d.lo if d.dist == "uniform" else d.mean - d.sigma * min(d.clip_sigma, _NORMAL_REACH_SIGMAS)
    if lowest <= 0:
        raise ValueError(f"dispersions.{d.name}: a mass or inertia factor must stay > 0, but this distribution "
                         f"reaches {lowest:.3g} (give min > 0, or a smaller sigma or a clip in sigmas)")
    return d


@dataclass
class CampaignConfig:
    """A validated campaign; dispersions in SI units."""

    model: str = "default"
    dynamics: str = "rom"
    runs: int = 1000
    seed: int = 1
    sampling: str = "lhs"
    step_rate_hz: float = 1000.0
    decimation: int = 10
    maneuver: dict[str, Any] = field(default_factory=lambda: {"type": "tophat"})
    dispersions: list[Dispersion] = field(default_factory=list)
    reference_runs: int = 0
    output: str | None = None
    envelope_rtol: float = 0.0
    batch_size: int = 1000
    keep_traces: int = 100
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    air: dict[str, Any] = field(default_factory=dict)   # sim.air.air_spec_from_config's arguments
    closed_loop: dict[str, Any] = field(default_factory=dict)   # CLOSED_LOOP_FIELDS, checked; {}: open loop
    sensors: dict[str, Any] = field(default_factory=dict)       # {"imu": ImuErrorSpec mapping (SI)}

    def imu_spec(self) -> Any:
        """The closed loop's :class:`hsv_rom_sim.sim.sensors.ImuErrorSpec` (perfect when none)."""
        from ..sim.sensors import ImuErrorSpec
        return ImuErrorSpec.from_mapping(self.sensors.get("imu"), "sensors.imu.")

    def air_spec(self) -> Any:
        """The campaign's :class:`hsv_rom_sim.sim.air.AirSpec` (seeds per run, not this one's)."""
        from ..sim.air import air_spec_from_config
        return air_spec_from_config(**self.air, label="air.gusts")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (SI units), stored with the campaign's outputs; :meth:`from_dict` inverts it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CampaignConfig:
        d = dict(d)
        d["dispersions"] = [Dispersion(**x) for x in d.get("dispersions", [])]
        d["executor"] = ExecutorConfig(**d.get("executor", {}))
        return cls(**d)

    @property
    def n_batches(self) -> int:
        """Number of batches: ceil(runs / batch_size)."""
        return -(-self.runs // self.batch_size)

    def validate_for(self, dyn: Any) -> None:
        """:meth:`validate_names` for dynamics ``dyn`` (its names, loads and whether it takes a
        vehicle, sim/integrators.accepts_vehicle)."""
        from ..sim.integrators import accepts_vehicle
        self.validate_names(dyn.state_names, dyn.input_names, tuple(getattr(dyn, "load_names", ())),
                            accepts_vehicle(dyn))

    def validate_names(self, state_names: Sequence[str], input_names: Sequence[str],
                       load_names: Sequence[str] = (), accepts_vehicle: bool = False) -> None:
        """Every dispersion must name a state, an input, a special quantity or (dynamics that
        take a vehicle, with loads ``load_names``) a vehicle dispersion."""
        known = set(state_names) | set(input_names) | set(SPECIAL_DISPERSIONS) | set(VEHICLE_DISPERSIONS)
        vehicle = [f"{n}" for n in VEHICLE_DISPERSIONS] + [f"{p}<load>" for p in VEHICLE_LOAD_PREFIXES]
        for d in self.dispersions:
            if d.name.lower() in MASS_PROPERTY_NAMES:
                raise ValueError(f"dispersions.{d.name}: mass properties are dispersed as {vehicle}")
            if d.name.startswith(VEHICLE_LOAD_PREFIXES):
                load = d.name.split(":", 1)[1]
                if accepts_vehicle and load not in load_names:
                    raise ValueError(f"dispersions.{d.name}: unknown load {load!r} (allowed: {list(load_names)})")
            elif d.name not in known:
                raise ValueError(f"dispersions.{d.name}: unknown quantity (allowed: states "
                                 f"{list(state_names)}, inputs {list(input_names)}, {list(SPECIAL_DISPERSIONS)}, "
                                 f"vehicle {vehicle})")
            if is_vehicle_dispersion(d.name) and not accepts_vehicle:
                raise ValueError(f"dispersions.{d.name}: the model takes no vehicle dispersion (the paper's "
                                 f"form learns the rates themselves, with the nominal mass properties "
                                 f"inside); fly the envelope model (model: envelope) or dynamics: reference")


#: The top-level fields of a campaign file (util/validate.py: one validator for every config).
FIELDS: tuple[Field, ...] = (
    Field("model", "str", "default", "model file path, or a shipped model: default / envelope (the "
          "whole flight envelope) or paper (the paper's Table 3 box)"),
    Field("dynamics", "str", "rom", "rom, or reference (the full plant, for checks)", choices=("rom", "reference")),
    Field("runs", "int", 1000, "number of dispersed runs", lo=1),
    Field("seed", "int", 1, "seed of the dispersion draw", lo=0),
    Field("sampling", "str", "lhs", "how the dispersions are drawn", choices=("lhs", "random")),
    Field("step_rate_hz", "float", 1000.0, "fixed-step RK4 rate", lo=1.0, hi=1e5, unit="Hz"),
    Field("decimation", "int", 10, "keep every k-th step of the time series", lo=1),
    Field("maneuver", "mapping", {"type": "tophat"}, "the commanded profile (sim/maneuvers.py)"),
    Field("dispersions", "mapping", {}, "dispersed quantities (see the module docstring)", optional=True),
    Field("reference_check", "mapping", {}, "{runs: N}: fly N runs on the reference plant too", optional=True),
    Field("output", "str", None, "output directory", optional=True),
    Field("envelope_rtol", "float", 0.0, "fraction of each envelope width tolerated outside it", lo=0.0),
    Field("batch_size", "int", 1000, "runs flown together in one task (memory grows with it)", lo=1),
    Field("keep_traces", "int", 100, "decimated traces kept for the first K runs", lo=0),
    Field("executor", "mapping", {}, "{type: local|dask, workers: N, address: tcp://...}", optional=True),
    Field("air", "mapping", {}, "{turbulence: level, gusts: [...], wind_ned_mps: [n, e, d]}", optional=True),
    Field("closed_loop", "mapping", {}, "fly the autopilot instead of the manoeuvre: {steps, duration_s, "
          "control_every, rate_source, ...}", optional=True),
    Field("sensors", "mapping", {}, "{imu: {gyro_noise_density: ..., ...}}: the errors of the closed "
          "loop's gyro feedback (rate_source: imu)", optional=True),
)

#: The fields of ``closed_loop:`` (the autopilot's design: autopilot_node's own parameters).
CLOSED_LOOP_FIELDS: tuple[Field, ...] = (
    Field("steps", "str_list", None, "attitude steps 'axis,t_on_s,t_off_s,amplitude_deg'"),
    Field("duration_s", "float", None, "flight time", lo=0.0, lo_open=True, hi=3600.0, unit="s"),
    Field("control_every", "int", 5, "a new command every k steps, held between", lo=1),
    Field("rate_source", "str", "odometry", "rate feedback from the odometry (truth) or the gyro",
          choices=("odometry", "imu")),
    *(p for p in AUTOPILOT_PARAMETERS if p.name == "frame_convention"),
    *DESIGN_PARAMETERS,
)

#: The fields of ``executor:``.
EXECUTOR_FIELDS: tuple[Field, ...] = (
    Field("type", "str", "local", "local: batches in order in this process; dask: tasks on a cluster",
          choices=EXECUTOR_TYPES),
    Field("workers", "int", 0, "LocalCluster worker processes for dask (0 = one per core)", lo=0),
    Field("address", "str", None, "scheduler address of a running Dask cluster (tcp://host:port)", optional=True),
)


def _executor(raw: Any) -> ExecutorConfig:
    if isinstance(raw, str):
        raw = {"type": raw}
    ex = check_fields(EXECUTOR_FIELDS, Field("executor", "mapping").check(raw), "executor.")
    if ex["address"] is not None and ex["type"] != "dask":
        raise ValueError(f"executor.address: only for type 'dask', got type {ex['type']!r}")
    return ExecutorConfig(type=ex["type"], workers=int(ex["workers"]), address=ex["address"])


def load_campaign_config(source: str | Path | Mapping[str, Any],
                         units: Mapping[str, str] | None = None,
                         overrides: Mapping[str, Any] | None = None) -> CampaignConfig:
    """Parse a campaign YAML (path) or mapping; ``units`` maps quantity names to SI units.

    ``overrides`` (None values skipped) replace top-level fields before validation (the command
    line's flags); an ``executor`` override is merged into the file's ``executor`` mapping.
    """
    overrides = dict(overrides or {})
    ex_over = overrides.pop("executor", None)
    raw, _ = read_config(source, [f.name for f in FIELDS], overrides)
    if ex_over:
        base = raw.get("executor") or {}
        if isinstance(base, str):
            base = {"type": base}
        if isinstance(base, Mapping):          # else left for the validator to refuse
            raw["executor"] = {**base, **{k: v for k, v in ex_over.items() if v is not None}}
    cfg = check_fields(FIELDS, raw)
    units = dict(units or {})
    units.update({"fin_bias": "rad", "common_fin_bias": "rad", "command_delay": "s", "command_scale": ""})
    units.update(VEHICLE_DISPERSIONS)
    units.update({str(k): "" for k in (cfg["dispersions"] or {}) if str(k).startswith(VEHICLE_LOAD_PREFIXES)})
    runs = cfg["runs"]
    ref = cfg["reference_check"] or {}
    if set(ref) - {"runs"}:
        raise ValueError(f"reference_check: expected {{runs: N}}, got {ref!r}")
    ref_runs = Field("runs", "int", 0, lo=0, hi=runs).check(ref.get("runs", 0), "reference_check.")
    disp = cfg["dispersions"] or {}
    return CampaignConfig(
        model=str(cfg["model"]), dynamics=cfg["dynamics"], runs=runs, seed=cfg["seed"],
        sampling=cfg["sampling"], step_rate_hz=cfg["step_rate_hz"], decimation=cfg["decimation"],
        maneuver=dict(cfg["maneuver"]),
        dispersions=[_check_positive(d) if d.name in _POSITIVE else d
                     for d in (_parse_dispersion(str(k), v, units.get(str(k))) for k, v in disp.items())],
        reference_runs=int(ref_runs), output=cfg["output"], envelope_rtol=cfg["envelope_rtol"],
        batch_size=cfg["batch_size"], keep_traces=cfg["keep_traces"], executor=_executor(cfg["executor"] or {}),
        air=_air(cfg["air"] or {}), closed_loop=_closed_loop(cfg["closed_loop"] or {}, raw),
        sensors=_sensors(cfg["sensors"] or {}, cfg["closed_loop"] or {}))


AIR_FIELDS: tuple[Field, ...] = (
    Field("turbulence", "str", "none", "Dryden turbulence level (MIL-F-8785C)",
          choices=("none", "light", "moderate", "severe", "extreme")),
    Field("gusts", "str_list", [], "1-cos gusts 'axis,amplitude,length_m,start_s[,hold]'", optional=True),
    Field("wind_ned_mps", "float_list", [0.0, 0.0, 0.0], "steady wind north, east, down [m/s]",
          lo=-200.0, hi=200.0, unit="m/s"),
)


def _air(raw: Any) -> dict[str, Any]:
    """The ``air`` section, checked (the turbulence seed is per run: batches.run_seeds)."""
    a = check_fields(AIR_FIELDS, Field("air", "mapping").check(raw), "air.")
    out = {"turbulence": a["turbulence"], "gusts": list(a["gusts"] or []),
           "wind_ned_mps": [float(v) for v in a["wind_ned_mps"]]}
    from ..sim.air import air_spec_from_config
    air_spec_from_config(**out, label="air.gusts")          # gust strings and wind length checked
    return out


def _closed_loop(raw: Any, top: Mapping[str, Any]) -> dict[str, Any]:
    """The ``closed_loop`` section, checked ({} when absent); it replaces ``maneuver``."""
    if not raw:
        return {}
    c = check_fields(CLOSED_LOOP_FIELDS, Field("closed_loop", "mapping").check(raw), "closed_loop.")
    for name in ("steps", "duration_s"):
        if c[name] is None:
            raise ValueError(f"closed_loop.{name}: required")
    if "maneuver" in top:
        raise ValueError("maneuver, closed_loop: give one (the closed loop's autopilot flies instead of the "
                         "open-loop manoeuvre)")
    from ..control.closed_loop import parse_steps
    parse_steps(list(c["steps"]), "closed_loop.steps")
    disp = top.get("dispersions") or {}
    for name in ("command_delay", "command_scale"):
        if name in disp:
            raise ValueError(f"dispersions.{name}: shapes the open-loop manoeuvre; a closed_loop campaign "
                             f"has none (fin_bias adds to the autopilot's commands)")
    return dict(c)


def _sensors(raw: Any, closed_loop: Mapping[str, Any]) -> dict[str, Any]:
    """The ``sensors`` section: ``{imu: {...}}`` checked by sim/sensors.py (SI)."""
    s = Field("sensors", "mapping").check(raw)
    if set(s) - {"imu"}:
        raise ValueError(f"sensors: unknown keys {sorted(set(s) - {'imu'})} (allowed: ['imu'])")
    if not s:
        return {}
    from ..sim.sensors import ImuErrorSpec
    spec = ImuErrorSpec.from_mapping(s.get("imu"), "sensors.imu.")
    if not spec.is_perfect and (closed_loop or {}).get("rate_source") != "imu":
        raise ValueError("sensors.imu: the IMU errors enter a campaign only through the closed loop's gyro "
                         "feedback; set closed_loop.rate_source: imu")
    return {"imu": spec.to_mapping()}
