"""autopilot_node's parameters: one table (names, kinds, ranges, units), its validation (no ROS)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from ..sim.config import Param
from ..util.validate import ConfigError, check_fields
from .autopilot import AutopilotDesign
from .closed_loop import AttitudeStep, parse_steps

__all__ = ["AUTOPILOT_PARAMETERS", "AutopilotConfig", "validate_autopilot_config", "RATE_SOURCES",
           "DESIGN_PARAMETERS", "design_of"]

_FIX = "the gains and the subscriptions are made at start-up"
#: ``rate_source`` choices: ``source`` follows ``source`` (the attitude's message).
RATE_SOURCES = ("source", "odometry", "imu")


def _p(name: str, kind: Any, default: Any, description: str, **kw: Any) -> Param:
    return Param(name=name, kind=kind, default=default, description=description,
                 fixed_why=kw.pop("fixed_why", _FIX), **kw)


_D = AutopilotDesign()
#: Every parameter of autopilot_node.
AUTOPILOT_PARAMETERS: tuple[Param, ...] = (
    _p("model_path", "str", "", "model linearised at its trim for the gains; empty: the shipped model"),
    _p("rate_hz", "float", 200.0, "commands per second (free-running: on the node's clock)", lo=1.0,
       hi=1000.0, unit="Hz"),
    _p("source", "str", "odometry", "the feedback: odometry (odom) or imu (imu: attitude and rates)",
       choices=("odometry", "imu")),
    _p("rate_source", "str", "source", "where the rate feedback p, q, r comes from: source (the same "
       "message as the attitude), odometry (odom: the truth) or imu (imu angular_velocity: with "
       "sim_node's gyro errors, imu_gyro_*); two messages are joined on their stamps",
       choices=RATE_SOURCES),
    _p("frame_convention", "str", "enu", "sim_node's frame_convention (enu: REP 103/105; ned)",
       choices=("enu", "ned")),
    _p("lockstep", "bool", False, "lockstep with sim_node step_on_command: one command per received "
       "state, a new one every sim_step_rate_hz / rate_hz states"),
    _p("sim_step_rate_hz", "float", 1000.0, "sim_node's step_rate_hz (lockstep)", lo=1.0, hi=20000.0, unit="Hz"),
    _p("attitude_steps", "str_list", [""], "reference steps 'axis,t_on_s,t_off_s,amplitude_deg' (axis "
       "phi, theta (about trim) or psi; t_off_s none: held); ~/attitude_ref overrides", runtime=True),
    _p("duration_s", "float", 0.0, "exit after this much sim time; 0: run until stopped", lo=0.0,
       hi=1e6, unit="s"),
    _p("fin_limit_deg", "float", 5.0, "fins clipped to trim +- this", lo=0.0, lo_open=True, hi=30.0, unit="deg"),
    _p("pitch_yaw_omega_rad_s", "float", _D.pitch_yaw_omega_rad_s, "pitch and yaw closed-loop frequency",
       lo=0.1, hi=100.0, unit="rad/s"),
    _p("pitch_yaw_zeta", "float", _D.pitch_yaw_zeta, "pitch and yaw closed-loop damping", lo=0.05, hi=2.0),
    _p("integral_pole_rad_s", "float", _D.integral_pole_rad_s, "the attitude integrators' pole",
       lo=0.01, hi=50.0, unit="rad/s"),
    _p("roll_omega_rad_s", "float", _D.roll_omega_rad_s, "roll closed-loop frequency", lo=0.1, hi=100.0,
       unit="rad/s"),
    _p("roll_zeta", "float", _D.roll_zeta, "roll closed-loop damping", lo=0.05, hi=2.0),
)


@dataclass(frozen=True)
class AutopilotConfig:
    """A validated autopilot_node configuration (SI; the fin limit converted from degrees);
    ``rate_source`` resolved to odometry or imu."""

    model_path: str
    rate_hz: float
    source: str
    rate_source: str
    frame_convention: str
    lockstep: bool
    sim_step_rate_hz: float
    steps: tuple[AttitudeStep, ...]
    duration_s: float
    design: AutopilotDesign
    control_every: int


#: The design parameters of the table (closed-loop campaigns declare the same fields).
DESIGN_PARAMETERS: tuple[Param, ...] = tuple(p for p in AUTOPILOT_PARAMETERS if p.name in (
    "fin_limit_deg", "pitch_yaw_omega_rad_s", "pitch_yaw_zeta", "integral_pole_rad_s", "roll_omega_rad_s",
    "roll_zeta"))


def design_of(v: Mapping[str, Any]) -> AutopilotDesign:
    """The :class:`AutopilotDesign` of checked values of :data:`DESIGN_PARAMETERS` (fin limit in deg)."""
    import math
    return AutopilotDesign(v["pitch_yaw_omega_rad_s"], v["pitch_yaw_zeta"], v["integral_pole_rad_s"],
                           v["roll_omega_rad_s"], v["roll_zeta"], math.radians(v["fin_limit_deg"]))


def validate_autopilot_config(raw: Mapping[str, Any]) -> AutopilotConfig:
    """Check every parameter (errors name it and the range) and the combinations."""
    v = check_fields(AUTOPILOT_PARAMETERS, dict(raw))
    try:
        steps = parse_steps(v["attitude_steps"])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    ratio = v["sim_step_rate_hz"] / v["rate_hz"]
    every = int(round(ratio))
    if v["lockstep"] and (every < 1 or abs(ratio - every) > 1e-9 * ratio):
        raise ConfigError(f"rate_hz: must divide sim_step_rate_hz={v['sim_step_rate_hz']:g} in lockstep, "
                          f"got {v['rate_hz']:g}")
    design = design_of(v)
    rate_source = v["source"] if v["rate_source"] == "source" else v["rate_source"]
    return AutopilotConfig(v["model_path"], v["rate_hz"], v["source"], rate_source, v["frame_convention"],
                           v["lockstep"], v["sim_step_rate_hz"], tuple(steps), v["duration_s"], design,
                           max(every, 1))
