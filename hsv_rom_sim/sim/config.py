"""The simulator's run configuration: one table of parameters, their validation and SimConfig.

:data:`PARAMETERS` is the single source of truth for sim_node's parameters: name, kind, default,
range or choices, unit, description, and whether it may change while the node runs (and why
not). The node declares its ROS parameters from it (typed descriptors with ranges, read-only
where fixed), :func:`validate_config` checks a whole configuration with it, and
:func:`params_yaml` writes config/sim.yaml's documented defaults from it. No ROS here.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..util.validate import ConfigError, Field, check_fields

__all__ = ["Param", "PARAMETERS", "DEFAULTS", "RUNTIME_PARAMETERS", "SimConfig", "ParameterError",
           "validate_config", "params_yaml", "FIN_CMD_MODES", "dynamics_spec"]

FIN_CMD_MODES = ("absolute", "trim_offset")


class ParameterError(ConfigError):
    """A parameter value the node refuses; the message names the parameter and the reason."""


@dataclass(frozen=True)
class Param(Field):
    """A sim_node parameter: a :class:`Field` that is either changeable at run time or fixed
    at start-up, with the reason (``fixed_why``) a refused change gives."""

    runtime: bool = False
    fixed_why: str = ""


def _p(name: str, kind: Any, default: Any, description: str, **kw: Any) -> Param:
    return Param(name=name, kind=kind, default=default, description=description, **kw)


_DIST = "the disturbance filters are built and seeded at start-up"
_SENS = "the sensor model is built and seeded at start-up"
#: Every parameter of sim_node (config/sim.yaml is generated from this table; a test keeps it so).
PARAMETERS: tuple[Param, ...] = (
    _p("model_path", "str", "", "trained model file (.npz), or a shipped one by name: envelope (the "
       "default: the whole flight envelope) or paper (the paper's Table 3 box); empty: the default",
       fixed_why="the stepping process has loaded the model"),
    _p("plant", "str", "rom", "rom: the SVD ROM; reference: the full plant (slow; for comparisons)",
       choices=("rom", "reference"), fixed_why="the stepping process has loaded the dynamics"),
    _p("reference_plant", "str", "", "plant spec for plant=reference, e.g. ic3x; empty: the model's plant",
       fixed_why="the stepping process has loaded the dynamics"),
    _p("plant_modules", "str_list", [""], "modules (or packages) you trust for a plant that is not "
       "built in (a model file adds none)", fixed_why="the stepping process has loaded the dynamics"),
    _p("step_rate_hz", "float", 500.0, "integration steps per second of sim time (dt = 1/step_rate_hz)",
       lo=0.0, lo_open=True, hi=20000.0, unit="Hz", fixed_why="dt fixes the trajectory and the "
       "shared-memory schedule"),
    _p("publish_rate_hz", "float", 100.0, "published states per second of sim time; must divide "
       "step_rate_hz", lo=0.0, lo_open=True, hi=20000.0, unit="Hz", runtime=True),
    _p("real_time_factor", "float", 1.0, "sim seconds per wall second; 0 = as fast as possible",
       lo=0.0, hi=1000.0, runtime=True),
    _p("publish_clock", "bool", True, "publish rosgraph_msgs/Clock on /clock",
       fixed_why="the /clock publisher is made at start-up"),
    _p("frame_convention", "str", "enu", "enu: REP 103/105 ENU/FLU; ned: NED/FRD with _ned/_frd "
       "frame ids", choices=("enu", "ned"), fixed_why="subscribers and the bag expect one frame "
       "convention per run"),
    _p("odom_frame_id", "str", "", "frame of the pose; empty: odom (enu) or odom_ned (ned)",
       fixed_why="subscribers and the bag expect one frame id per run"),
    _p("base_frame_id", "str", "", "frame of the twist and IMU; empty: base_link (enu) or "
       "base_link_frd (ned)", fixed_why="subscribers and the bag expect one frame id per run"),
    _p("fin_cmd_mode", "str", "absolute", "absolute: fin_cmd is the fin angles [rad]; trim_offset: "
       "deflections about the trim fins [rad] (0 holds trim)", choices=FIN_CMD_MODES,
       fixed_why="command publishers expect one meaning of fin_cmd per run"),
    _p("step_on_command", "bool", False, "lockstep driven by the controller: each accepted fin "
       "command advances exactly one step, stepped in the node's process (never in real time: "
       "~/pause false is refused)",
       fixed_why="it fixes how sim time advances for the whole run"),
    _p("fin_position_limit_deg", "float", 20.0, "fin deflection limit |fin| [deg]; 0 = none",
       lo=0.0, hi=90.0, unit="deg", runtime=True),
    _p("fin_rate_limit_deg_s", "float", 300.0, "fin rate limit [deg/s]; 0 = none",
       lo=0.0, hi=1e6, unit="deg/s", runtime=True),
    _p("fin_time_constant_s", "float", 0.0, "first-order fin lag [s]; 0 = ideal",
       lo=0.0, hi=10.0, unit="s", runtime=True),
    _p("envelope_policy", "str", "warn", "when the state leaves the model's envelope: warn | hold | "
       "stop", choices=("warn", "hold", "stop"), runtime=True),
    _p("envelope_tolerance", "float", 0.0, "fraction of each envelope width tolerated outside it",
       lo=0.0, hi=10.0, runtime=True),
    _p("envelope_ignore", "str_list", [""], "envelope variables not checked (those the model does "
       "not take are never checked)", fixed_why="the shared envelope table is sized at start-up"),
    _p("record", "bool", False, "record every published and received message to a bag", runtime=True),
    _p("bag_directory", "str", "bags", "parent folder of the bags (bags/<run>/metadata.yaml + MCAP)",
       runtime=True),
    _p("bag_name", "str", "", "run folder name; empty: sim_<date>_<time>", runtime=True),
    _p("diagnostics_rate_hz", "float", 1.0, "diagnostics publications per wall second",
       lo=0.0, lo_open=True, hi=100.0, unit="Hz", runtime=True),
    _p("duration_s", "float", 0.0, "stop after this much sim time; 0 = run until shut down",
       lo=0.0, hi=1e7, unit="s", fixed_why="the stepping process counts the steps from start-up"),
    _p("start_paused", "bool", False, "start paused (use ~/step or ~/pause false)",
       fixed_why="it applies at start-up only (use ~/pause)"),
    _p("max_catchup_s", "float", 0.5, "sim time caught up back to back after a stall; beyond it "
       "steps are missed", lo=0.0, hi=60.0, unit="s",
       fixed_why="the stepping process fixes its catch-up bound at start-up"),
    _p("spin_us", "float", 200.0, "busy-wait before each deadline [us] (lower lateness, more CPU)",
       lo=0.0, hi=10000.0, unit="us", fixed_why="the stepping process fixes its busy-wait at start-up"),
    _p("stepper_priority", "int", 0, "SCHED_FIFO priority 1-99 of the stepping process (needs "
       "CAP_SYS_NICE); 0 = normal", lo=0, hi=99, fixed_why="the scheduling class is set once at start-up"),
    _p("stepper_slice_us", "float", 100.0, "scheduler time slice [us] asked by the stepping process "
       "(Linux 6.12+ EEVDF, unprivileged; 0 or 100-100000); 0 = kernel default", lo=0.0, hi=100000.0,
       unit="us", fixed_why="the scheduler slice is set once at start-up"),
    _p("timing_log", "str", "", "write per-step timings (.npz) here at exit",
       fixed_why="the stepping process opens its log at start-up"),
    # atmosphere (sim/turbulence.py): the model's flow variables see the air-relative motion
    _p("turbulence", "str", "none", "Dryden turbulence by MIL-F-8785C probability of exceedance: none, "
       "light (1e-2), moderate (1e-3), severe (1e-5) or extreme (1e-6)",
       choices=("none", "light", "moderate", "severe", "extreme"), fixed_why=_DIST),
    _p("turbulence_seed", "int", 1, "seed of the turbulence (the same seed, the same gusts)", lo=0,
       hi=2 ** 31 - 1, fixed_why=_DIST),
    _p("wind_ned_mps", "float_list", [0.0, 0.0, 0.0], "steady wind: the air's velocity north, east, down",
       lo=-200.0, hi=200.0, unit="m/s", fixed_why=_DIST),
    _p("gusts", "str_list", [""], "1-cos gusts 'axis,amplitude,length_m,start_s[,hold]' (axis u v w "
       "[m/s] or p q r [rad/s])", fixed_why=_DIST),
    # IMU errors (sim/sensors.py), every axis alike; imu_truth carries the error-free IMU
    *(_p(f"imu_{k}", "float", 0.0, f"IMU {d}", lo=lo, hi=hi, unit=u, fixed_why=_SENS)
      for k, d, u, lo, hi in (
          ("gyro_noise_density", "gyro white noise (angle random walk)", "rad/s/sqrt(Hz)", 0.0, 1.0),
          ("gyro_bias", "gyro fixed bias", "rad/s", -1.0, 1.0),
          ("gyro_bias_sigma", "gyro initial bias spread, drawn from sensor_seed", "rad/s", 0.0, 1.0),
          ("gyro_bias_walk", "gyro bias random walk", "rad/s^2/sqrt(Hz)", 0.0, 1.0),
          ("gyro_scale_factor", "gyro scale-factor error (fraction)", "1", -0.5, 0.5),
          ("accel_noise_density", "accelerometer white noise", "m/s^2/sqrt(Hz)", 0.0, 10.0),
          ("accel_bias", "accelerometer fixed bias", "m/s^2", -10.0, 10.0),
          ("accel_bias_sigma", "accelerometer initial bias spread", "m/s^2", 0.0, 10.0),
          ("accel_bias_walk", "accelerometer bias random walk", "m/s^3/sqrt(Hz)", 0.0, 10.0),
          ("accel_scale_factor", "accelerometer scale-factor error (fraction)", "1", -0.5, 0.5))),
    _p("sensor_seed", "int", 1, "seed of the IMU errors", lo=0, hi=2 ** 31 - 1, fixed_why=_SENS),
)

_BY_NAME = {p.name: p for p in PARAMETERS}
DEFAULTS: dict[str, Any] = {p.name: p.default for p in PARAMETERS}
RUNTIME_PARAMETERS: tuple[str, ...] = tuple(p.name for p in PARAMETERS if p.runtime)


@dataclass
class SimConfig:
    """Validated sim_node parameters (SI; degrees converted where a name says _deg)."""

    model_path: str
    plant: str
    reference_plant: str
    plant_modules: list[str]
    step_rate_hz: float
    publish_rate_hz: float
    real_time_factor: float
    publish_clock: bool
    frame_convention: str
    odom_frame_id: str
    base_frame_id: str
    fin_cmd_mode: str
    step_on_command: bool
    fin_position_limit_deg: float
    fin_rate_limit_deg_s: float
    fin_time_constant_s: float
    envelope_policy: str
    envelope_tolerance: float
    envelope_ignore: list[str]
    record: bool
    bag_directory: str
    bag_name: str
    diagnostics_rate_hz: float
    duration_s: float
    start_paused: bool
    max_catchup_s: float
    spin_us: float
    stepper_priority: int
    stepper_slice_us: float
    timing_log: str
    turbulence: str = "none"
    turbulence_seed: int = 1
    wind_ned_mps: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    gusts: list[str] = field(default_factory=list)
    imu_gyro_noise_density: float = 0.0
    imu_gyro_bias: float = 0.0
    imu_gyro_bias_sigma: float = 0.0
    imu_gyro_bias_walk: float = 0.0
    imu_gyro_scale_factor: float = 0.0
    imu_accel_noise_density: float = 0.0
    imu_accel_bias: float = 0.0
    imu_accel_bias_sigma: float = 0.0
    imu_accel_bias_walk: float = 0.0
    imu_accel_scale_factor: float = 0.0
    sensor_seed: int = 1
    initial_state: dict[str, float] = field(default_factory=dict)

    def imu_errors(self) -> dict[str, float]:
        """The IMU error parameters as sim.sensors.ImuErrorSpec.from_mapping takes them."""
        return {k[4:]: getattr(self, k) for k in self.__dataclass_fields__ if k.startswith("imu_")}

    @property
    def dt(self) -> float:
        return 1.0 / self.step_rate_hz

    @property
    def decimation(self) -> int:
        return int(round(self.step_rate_hz / self.publish_rate_hz))


def validate_config(raw: Mapping[str, Any]) -> SimConfig:
    """Check every parameter (the table, then the rules between them); raise
    :class:`ParameterError` naming the first bad one."""
    raw = dict(raw)
    init = raw.pop("initial_state", None) or {}
    try:
        v = check_fields(PARAMETERS, raw, label="parameter ")
    except ParameterError:
        raise
    except ConfigError as exc:
        msg = str(exc)
        if msg.startswith("unknown"):
            msg = msg.replace("unknown key(s)", "unknown parameter(s)").rstrip(")") + \
                " and initial_state.<state name>)"
        raise ParameterError(msg) from None
    step, pub = v["step_rate_hz"], v["publish_rate_hz"]
    if pub > step:
        raise ParameterError(f"parameter publish_rate_hz: must be in (0, step_rate_hz = {step:g}] Hz, "
                             f"got {pub!r}")
    ratio = step / pub
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ParameterError(f"parameter publish_rate_hz: step_rate_hz / publish_rate_hz must be a whole "
                             f"number so that published states fall on steps, got {step:g} / {pub:g}")
    slice_us = v["stepper_slice_us"]
    if 0 < slice_us < 100.0:
        raise ParameterError(f"parameter stepper_slice_us: must be 0 (kernel default) or in "
                             f"[100, 100000] us (the kernel's range), got {raw.get('stepper_slice_us')!r}")
    if v["stepper_priority"] and v["real_time_factor"] == 0:
        raise ParameterError("parameter stepper_priority: a real-time priority with real_time_factor 0 "
                             "(as fast as possible) would starve the host; use 0")
    if len(v["wind_ned_mps"]) != 3:
        raise ParameterError(f"parameter wind_ned_mps: expected 3 numbers (north, east, down) [m/s], got "
                             f"{raw.get('wind_ned_mps')!r}")
    for k in ("envelope_ignore", "plant_modules", "gusts"):
        v[k] = [s for s in v[k] if s]
    from .turbulence import parse_gusts
    try:
        parse_gusts(v["gusts"], "parameter gusts")
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    if v["record"] and not v["bag_directory"]:
        raise ParameterError("parameter bag_directory: must not be empty when record is true")
    name = v["bag_name"]
    if name and (os.sep in name or name in (".", "..")):
        raise ParameterError(f"parameter bag_name: must be a plain folder name, got {name!r}")
    if v["timing_log"] and not str(v["timing_log"]).endswith(".npz"):
        raise ParameterError(f"parameter timing_log: must end in .npz, got {v['timing_log']!r}")
    if not isinstance(init, Mapping):
        raise ParameterError(f"parameter initial_state: expected a mapping of state names, got {init!r}")
    for k, x in init.items():
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
            raise ParameterError(f"parameter initial_state.{k}: expected a finite number (SI), got {x!r}")
    ned = v["frame_convention"] == "ned"
    v["odom_frame_id"] = v["odom_frame_id"] or ("odom_ned" if ned else "odom")
    v["base_frame_id"] = v["base_frame_id"] or ("base_link_frd" if ned else "base_link")
    return SimConfig(**v, initial_state={k: float(x) for k, x in init.items()})


def _yaml_value(p: Param) -> str:
    d = p.default
    if p.kind == "bool":
        return "true" if d else "false"
    if p.kind == "str":
        return f'"{d}"'
    if p.kind == "str_list":
        return "[" + ", ".join(f"'{s}'" for s in d) + "]"
    if p.kind == "float_list":
        return "[" + ", ".join(repr(float(x)) for x in d) + "]"
    if p.kind == "float":
        return repr(float(d))
    return str(d)


def params_yaml() -> str:
    """config/sim.yaml: every parameter at its default, with its description, unit and range,
    keyed ``/**:`` so that it applies to any node name (``-r __node:=...``)."""
    lines = [
        "# sim_node parameters (ros2 run hsv_rom_sim sim_node --ros-args --params-file config/sim.yaml).",
        "# Generated from hsv_rom_sim/sim/config.py (PARAMETERS); a test keeps the two equal.",
        "# '/**:' applies the file to any node name (-r __node:=sim_rom) and namespace.",
        "# Units: SI, degrees only where a name says _deg. Override single states of the trim with",
        "#   initial_state: {q: 0.01, theta: 0.09}   (SI: m, m/s, rad, rad/s)",
        "# [rt] = may change while running (ros2 param set); the others are read-only after start-up.",
        "/**:",
        "  ros__parameters:",
    ]
    items = [f"    {p.name}: {_yaml_value(p)}" for p in PARAMETERS]
    width = max(len(i) for i in items) + 2
    for p, item in zip(PARAMETERS, items):
        rng = p.range_text()
        unit = f" {p.unit}" if p.unit and p.unit != "1" and f"[{p.unit}]" not in p.description else ""
        note = p.description + (f" {rng}{unit}" if rng and p.choices is None else "") + (" [rt]" if p.runtime else "")
        lines.append(f"{item:<{width}}# {note}")
    return "\n".join(lines) + "\n"


def dynamics_spec(cfg: SimConfig) -> dict[str, Any]:
    """The JSON spec both processes load the dynamics from (see sim.dynamics.load_dynamics)."""
    path = cfg.model_path or None
    mods = list(cfg.plant_modules)
    if cfg.plant == "rom":
        return {"kind": "rom", "model_path": path, "plant_modules": mods}
    if path is None and cfg.reference_plant:
        from ..rom.model_file import default_model_path
        if not default_model_path().exists():   # no model at hand: the plant's own box and trim
            return {"kind": "reference", "model_path": None, "plant": cfg.reference_plant,
                    "plant_modules": mods}
    from ..rom.model_file import shipped_model_path
    return {"kind": "reference", "model_path": str(shipped_model_path(path)),
            "plant": cfg.reference_plant or None, "plant_modules": mods}
