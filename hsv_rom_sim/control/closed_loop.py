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
import time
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
           "fly_closed_loop", "fly_steps", "AutopilotLoop", "AXES", "RATE_SOURCES"]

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


class AutopilotLoop:
    """The autopilot of N runs as the fixed step's command source (the module docstring's loop):
    :meth:`command` ``(k, X)`` gives the fins (N, m) [rad] of step k from the states X (N, n) at
    t_k = k dt: every ``control_every`` steps the autopilot reads the measured rigid states and
    the references at t_k, and its command holds between. With ``rate_source="imu"`` the gyro of
    run i (seed ``imu_seeds[i]``) is sampled at every step, as sim_node publishes in lockstep.

    ``steps``: the attitude steps of every run, or with ``per_run_steps`` one list per run.
    ``u_start`` (m,): the command before the first control step (default the gains' trim).
    ``keep_gyro``: keep the first ``keep_gyro`` gyro samples in ``gyro.out`` (keep_gyro, N, 3).
    Used by :func:`fly_closed_loop`, the manoeuvre suite (sim/suite.py) and closed-loop campaigns
    (campaign/flight.py), so one law and one sampling convention serve all three.
    """

    def __init__(self, state_names: Sequence[str], gains: AutopilotGains, steps: Sequence[Any], dt_s: float,
                 n_runs: int = 1, control_every: int = 5, convention: str = "enu",
                 rate_source: str = "odometry", imu: ImuErrorSpec | None = None,
                 imu_seeds: Sequence[int] | np.ndarray = (1,), u_start: np.ndarray | None = None,
                 per_run_steps: bool = False, keep_gyro: int = 0) -> None:
        if not (isinstance(control_every, int) and control_every >= 1):
            raise ValueError(f"control_every: must be an integer >= 1, got {control_every!r}")
        if rate_source not in RATE_SOURCES:
            raise ValueError(f"rate_source: must be one of {list(RATE_SOURCES)}, got {rate_source!r}")
        if per_run_steps and len(steps) != n_runs:
            raise ValueError(f"steps: expected one list per run ({n_runs}), got {len(steps)}")
        names = list(state_names)
        self.ridx = np.array([names.index(s) for s in RIGID_STATE_NAMES])
        self.steps, self.per_run = list(steps), per_run_steps
        self.dt_s, self.every, self.convention = float(dt_s), control_every, convention
        self.ap = Autopilot(gains, n_runs)
        u0 = gains.u_trim if u_start is None else np.asarray(u_start, dtype=float)
        self.cmd = np.tile(u0, (n_runs, 1))
        self.gyro = _Gyro(ImuErrorSpec.perfect() if imu is None else imu, dt_s, imu_seeds, convention,
                          keep_gyro) if rate_source == "imu" else None
        if self.gyro is not None and self.gyro.model.seeds.size != n_runs:
            raise ValueError(f"imu_seeds: expected one seed per run ({n_runs}), got {self.gyro.model.seeds.size}")

    def references(self, t: float) -> np.ndarray:
        """The references (N, 3) or (3,) [rad] at t [s]."""
        if self.per_run:
            return np.stack([references(s, t) for s in self.steps])
        return references(self.steps, t)

    def command(self, k: int, X: np.ndarray) -> np.ndarray:
        """The fins (N, m) [rad] of step k from the states X (N, n) at t_k (held between control steps)."""
        rig = X[:, self.ridx]
        g_k = self.gyro.sample(k, rig) if self.gyro is not None else None
        if k % self.every == 0:
            meas = measured_rigid_state(rig, self.convention)
            if g_k is not None and k > 0:
                meas[:, 3:6] = g_k
            self.cmd = self.ap.command(meas, self.references(k * self.dt_s), self.every * self.dt_s)
        return self.cmd

    def last_state(self, k: int, X: np.ndarray) -> None:
        """The gyro sample of the last state (index k, after the last command)."""
        if self.gyro is not None:
            self.gyro.sample(k, X[:, self.ridx])


def fly_closed_loop(dyn: Any, gains: AutopilotGains, steps: Sequence[AttitudeStep], t_final_s: float,
                    dt_s: float, control_every: int = 5, convention: str = "enu",
                    actuator: FinActuator = IDEAL_ACTUATOR, x0: np.ndarray | None = None,
                    rate_source: str = "odometry", imu: ImuErrorSpec | None = None,
                    imu_seed: int = 1) -> ClosedLoopFlight:
    """Fly the autopilot on ``dyn`` (a ROM or the reference plant) from its trim (or ``x0``);
    ``rate_source="imu"``: p, q, r from the gyro with the errors ``imu`` (None: perfect) drawn from
    ``imu_seed``, sampled every ``dt_s`` (module docstring)."""
    xt, ut = (np.asarray(a, dtype=float) for a in dyn.trim)
    K = int(round(t_final_s / dt_s))
    loop = AutopilotLoop(dyn.state_names, gains, steps, dt_s, 1, control_every, convention, rate_source, imu,
                         [imu_seed], u_start=ut, keep_gyro=K + 1)
    x_start = xt if x0 is None else np.asarray(x0, dtype=float)
    sim = FixedStepSim(dyn, dt_s, x_start, ut, actuator=actuator)
    X = np.empty((K + 1, x_start.size))
    F = np.empty((K + 1, ut.size))
    C = np.empty((K, ut.size))
    status, k, _ = fly_steps(loop, sim, K, X, F, C)
    n = k + 1
    if n == K + 1:
        loop.last_state(K, X[K][None])
    t = np.arange(n) * dt_s
    g = loop.gyro
    return ClosedLoopFlight(t, X[:n], F[:n], C[: n - 1], references(steps, t), status,
                            g.out[:n, 0] if g is not None and g.out is not None else None)


def fly_steps(loop: AutopilotLoop, sim: FixedStepSim, K: int, X: np.ndarray, F: np.ndarray,
              C: np.ndarray) -> tuple[StepStatus, int, float]:
    """K steps of one run's loop on ``sim`` from its state (row 0 of X (K+1, n), F (K+1, m)):
    the states and fins after each step in rows 1.., the commands in C (K, m). Returns the ending
    status, the steps taken and the wall time [s] of the fixed steps alone (the autopilot's
    excluded). The command holds between control steps, so without a per-step gyro the steps to
    the next control step are one :meth:`FixedStepSim.run` (one compiled call for a compiled
    model: the same arithmetic as step by step)."""
    X[0], F[0] = sim.x, sim.fins
    every = loop.every if loop.gyro is None else 1
    perf = time.perf_counter
    step_s = 0.0
    status = StepStatus.OK
    k = 0
    while k < K:
        C[k] = loop.command(k, sim.x[None])[0]
        n = min(every - k % every, K - k)              # to the next control step
        C[k + 1:k + n] = C[k]
        t0 = perf()
        status, taken = sim.run(C[k:k + n], X[k:k + n + 1], F[k:k + n + 1])
        step_s += perf() - t0
        k += taken
        if status in (StepStatus.DIVERGED, StepStatus.HELD, StepStatus.STOPPED):
            break
    return status, k, step_s


class _Gyro:
    """The measured body rates FRD (N, 3) [rad/s] of N runs, one sample per state as sim_node
    publishes them: the true rates in the message's axes through :class:`ImuModel`, read back
    into FRD; ``keep`` > 0 keeps the first ``keep`` samples in ``out`` (keep, N, 3)."""

    def __init__(self, spec: ImuErrorSpec, dt_s: float, seeds: Sequence[int] | np.ndarray, convention: str,
                 keep: int = 0) -> None:
        self.model = ImuModel(spec, dt_s, seeds)
        self.enu = convention != "ned"
        N = self.model.seeds.size
        self.out = np.full((keep, N, 3), np.nan) if keep else None
        self._accel = np.zeros((N, 1, 3))          # the specific force does not enter the gyro

    def sample(self, k: int, rigid: np.ndarray) -> np.ndarray:
        true = rigid_state_to_odom(rigid).angular_flu if self.enu else rigid[:, 3:6]
        g = self.model.measure(np.asarray(true, dtype=float)[:, None], self._accel)[0][:, 0]
        g = flu_to_frd(g) if self.enu else g
        if self.out is not None and k < self.out.shape[0]:
            self.out[k] = g
        return g
