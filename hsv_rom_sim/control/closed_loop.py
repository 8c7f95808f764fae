"""Closed-loop flights offline: the autopilot on the fixed step, as autopilot_node flies it (no ROS).

One flight: sim step k at t_k = k dt; every ``control_every`` steps the autopilot reads the state
as the node receives it (the rigid states through the odometry message's conversions,
:func:`measured_rigid_state`) and the attitude references at t_k, and its command holds until the
next control step; the fixed step (sim.integrators.FixedStepSim: actuator, RK4) advances. This is
what sim_node's lockstep (``step_on_command``) with autopilot_node (``lockstep: true``) computes,
so the two agree bit for bit (a test).

``rate_source="imu"`` flies the rate feedback p, q, r on the measured gyro instead, as
autopilot_node with ``rate_source: imu`` does: sim_node's IMU error model
(:class:`hsv_rom_sim.sim.sensors.ImuModel`, seeded with sim_node's ``sensor_seed``, one sample per
published state, i.e. every step in lockstep, from the start-up state on) applied to the true body
rates in the message's axes (FLU for ``enu``, FRD for ``ned``), read back into FRD. The first
command is the trim state's in both (the node sends it before any state arrives), so the gyro
enters from the first control step after t = 0; the attitude stays the odometry's.

Attitude steps are written ``axis,t_on_s,t_off_s,amplitude_deg`` (``t_off_s`` ``none``: held to the
end), axis phi (roll), theta (pitch, about the trim attitude) or psi (yaw); several steps add.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..frames import (RIGID_STATE_NAMES, euler321_to_quat, flu_to_frd, odom_to_rigid_state,
                      quat_to_euler321, rigid_state_to_odom)
from ..sim.actuator import IDEAL_ACTUATOR, FinActuator
from ..sim.integrators import FixedStepSim, StepStatus
from ..sim.sensors import ImuErrorSpec, ImuModel
from .autopilot import Autopilot, AutopilotGains
from ..util.validate import csv_items

__all__ = ["AttitudeStep", "parse_steps", "references", "measured_rigid_state", "ClosedLoopFlight",
           "fly_closed_loop", "AXES", "RATE_SOURCES"]

AXES = ("phi", "theta", "psi")
#: Where fly_closed_loop's rate feedback comes from: the odometry (truth) or the measured gyro.
RATE_SOURCES = ("odometry", "imu")


@dataclass(frozen=True)
class AttitudeStep:
    """A reference step on ``axis`` of ``amplitude_rad`` from ``t_on_s`` until ``t_off_s`` [s]."""

    axis: str
    t_on_s: float
    t_off_s: float
    amplitude_rad: float


def parse_steps(items: Sequence[str], label: str = "attitude_steps") -> list[AttitudeStep]:
    """``["theta,1.0,none,1.5", ...]`` (degrees) -> steps; errors name the item and the field."""
    out = []
    for where, parts in csv_items(items, label):
        if len(parts) != 4:
            raise ValueError(f"{where}: expected 'axis,t_on_s,t_off_s,amplitude_deg'")
        axis, on, off, amp = parts
        if axis not in AXES:
            raise ValueError(f"{where}: axis must be one of {list(AXES)}, got {axis!r}")
        try:
            t_on = float(on)
            t_off = math.inf if off.lower() in ("none", "inf", "") else float(off)
            a = float(amp)
        except ValueError:
            raise ValueError(f"{where}: t_on_s, t_off_s and amplitude_deg must be numbers") from None
        if not (math.isfinite(t_on) and t_on >= 0):
            raise ValueError(f"{where}: t_on_s must be >= 0 s, got {on}")
        if not t_off > t_on:
            raise ValueError(f"{where}: t_off_s must be > t_on_s ({t_on}), got {off}")
        if not (math.isfinite(a) and abs(a) <= 90.0):
            raise ValueError(f"{where}: amplitude_deg must be in [-90, 90], got {amp}")
        out.append(AttitudeStep(axis, t_on, t_off, math.radians(a)))
    return out


def references(steps: Sequence[AttitudeStep], t: np.ndarray | float) -> np.ndarray:
    """Attitude references (..., 3) [rad] (phi, theta over trim, psi) at times t [s]."""
    t = np.asarray(t, dtype=float)
    out = np.zeros(t.shape + (3,))
    for s in steps:
        on = (t >= s.t_on_s) & (t < s.t_off_s)
        out[..., AXES.index(s.axis)] += np.where(on, s.amplitude_rad, 0.0)
    return out


def measured_rigid_state(rigid: np.ndarray, convention: str = "enu") -> np.ndarray:
    """The rigid states (..., 12) as a subscriber of sim_node's odometry recovers them: through
    the message's frames and its attitude quaternion (``enu``: REP 103/105; ``ned``: the
    quaternion only)."""
    rigid = np.asarray(rigid, dtype=float)
    if convention == "ned":
        return np.concatenate([rigid[..., :9], quat_to_euler321(euler321_to_quat(rigid[..., 9:12]))], axis=-1)
    o = rigid_state_to_odom(rigid)
    return odom_to_rigid_state(o.position_enu, o.orientation_xyzw, o.linear_flu, o.angular_flu)


@dataclass
class ClosedLoopFlight:
    """t (K+1,) [s], states x (K+1, n), fins (K+1, m) and commands (K, m) [rad], the references
    (K+1, 3) [rad], how it ended (the last step's status) and, with ``rate_source="imu"``, the
    measured body rates p, q, r (K+1, 3) FRD [rad/s] of every state (else None)."""

    t: np.ndarray
    x: np.ndarray
    fins: np.ndarray
    commands: np.ndarray
    refs: np.ndarray
    status: StepStatus
    gyro: np.ndarray | None = None


def fly_closed_loop(dyn: Any, gains: AutopilotGains, steps: Sequence[AttitudeStep], t_final_s: float,
                    dt_s: float, control_every: int = 5, convention: str = "enu",
                    actuator: FinActuator = IDEAL_ACTUATOR, x0: np.ndarray | None = None,
                    rate_source: str = "odometry", imu: ImuErrorSpec | None = None,
                    imu_seed: int = 1) -> ClosedLoopFlight:
    """Fly the autopilot on ``dyn`` (a ROM or the reference plant) from its trim (or ``x0``);
    ``rate_source="imu"``: p, q, r from the gyro with the errors ``imu`` (None: perfect) drawn from
    ``imu_seed``, sampled every ``dt_s`` (module docstring)."""
    if not (isinstance(control_every, int) and control_every >= 1):
        raise ValueError(f"control_every: must be an integer >= 1, got {control_every!r}")
    if rate_source not in RATE_SOURCES:
        raise ValueError(f"rate_source: must be one of {list(RATE_SOURCES)}, got {rate_source!r}")
    names = list(dyn.state_names)
    ridx = np.array([names.index(s) for s in RIGID_STATE_NAMES])
    xt, ut = (np.asarray(a, dtype=float) for a in dyn.trim)
    x_start = xt if x0 is None else np.asarray(x0, dtype=float)
    sim = FixedStepSim(dyn, dt_s, x_start, ut, actuator=actuator)
    K = int(round(t_final_s / dt_s))
    X = np.empty((K + 1, x_start.size))
    F = np.empty((K + 1, ut.size))
    C = np.empty((K, ut.size))
    X[0], F[0] = sim.x, sim.fins
    ap = Autopilot(gains, 1)
    dt_ctrl = control_every * dt_s
    cmd = ut.copy()
    gyro = _Gyro(ImuErrorSpec.perfect() if imu is None else imu, dt_s, imu_seed, convention, K + 1) \
        if rate_source == "imu" else None
    status = StepStatus.OK
    k = 0
    for k in range(K):
        rig = sim.x[ridx]
        g_k = gyro.sample(k, rig) if gyro is not None else None
        if k % control_every == 0:
            tk = k * dt_s
            meas = measured_rigid_state(rig, convention)
            if g_k is not None and k > 0:
                meas[3:6] = g_k
            cmd = ap.command(meas, references(steps, tk), dt_ctrl)[0]
        C[k] = cmd
        status = sim.step(cmd)
        if status in (StepStatus.DIVERGED, StepStatus.HELD, StepStatus.STOPPED):
            break
        X[k + 1], F[k + 1] = sim.x, sim.fins
    else:
        k = K
    n = k + 1
    if gyro is not None and n == K + 1:
        gyro.sample(K, X[K, ridx])               # the last state's sample (after the last command)
    t = np.arange(n) * dt_s
    return ClosedLoopFlight(t, X[:n], F[:n], C[: n - 1], references(steps, t), status,
                            gyro.out[:n] if gyro is not None else None)


class _Gyro:
    """The measured body rates FRD (n, 3) [rad/s], one sample per state as sim_node publishes
    them: the true rates in the message's axes through :class:`ImuModel`, read back into FRD."""

    def __init__(self, spec: ImuErrorSpec, dt_s: float, seed: int, convention: str, n: int) -> None:
        self.model = ImuModel(spec, dt_s, [seed])
        self.enu = convention != "ned"
        self.out = np.full((n, 3), np.nan)
        self._accel = np.zeros((1, 1, 3))          # the specific force does not enter the gyro

    def sample(self, k: int, rigid: np.ndarray) -> np.ndarray:
        true = rigid_state_to_odom(rigid).angular_flu if self.enu else rigid[3:6]
        g = self.model.measure(np.asarray(true, dtype=float)[None, None], self._accel)[0][0, 0]
        self.out[k] = flu_to_frd(g) if self.enu else g
        return self.out[k]
