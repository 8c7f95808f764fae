"""Batched flights: N dispersed runs stepped together, one batched rate call per RK4 stage.

Each step follows the fixed-step convention of :mod:`hsv_rom_sim.sim.integrators` (actuator to
the step's command, then RK4 with the fins held), on arrays X (N, n) and F (N, m), so a batch of
N identical runs equals N single runs. Runs that leave the training box are flagged with the time
and variables of the first exit; runs whose state turns non-finite are frozen and flagged as
diverged. Everything here is elementwise over runs, so the initial conditions and commands of a
subset of runs equal the same rows of the whole campaign's.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from ..plants.flow import VehicleDispersion
from ..sim.actuator import IDEAL_ACTUATOR, FinActuator
from ..sim.envelope import Envelope, make_envelope
from ..sim.integrators import step_batch, vehicle_rates
from ..sim.maneuvers import schedule_from_config
from ..util.threads import single_blas_thread

__all__ = ["FlightBatch", "fly_batch", "envelope_for", "initial_conditions", "Commands", "flight_plan",
           "vehicle_of", "campaign_rates", "ClosedLoopCommands", "plan_steps", "sensor_samples"]


@dataclass
class FlightBatch:
    """Decimated trajectories of a batch: t (T,), x (T, N, n), fins (T, N, m), and per-run flags."""

    t: np.ndarray
    x: np.ndarray
    fins: np.ndarray
    final_x: np.ndarray
    peak_abs_dev: np.ndarray          # (N, n) max |x(t) - x(0)| over the run
    left_box: np.ndarray              # (N,) bool
    first_exit_s: np.ndarray          # (N,) nan where the run stayed inside
    exit_variables: list[list[str]]   # per run, variables outside at the first exit
    exit_flags: np.ndarray            # (N, d) bool, the same over the envelope's d variables
    diverged: np.ndarray              # (N,) bool
    wall_s: float


def fly_batch(rates: Callable[[np.ndarray, np.ndarray], np.ndarray], X0: np.ndarray, F0: np.ndarray,
              command: Callable[[int, float, np.ndarray], np.ndarray], n_steps: int, dt: float, decimation: int,
              envelope: Envelope | None = None, actuator: FinActuator = IDEAL_ACTUATOR,
              progress: Callable[[int, int, str], None] | None = None, air: Any = None) -> FlightBatch:
    """Step N runs for ``n_steps`` steps; ``command(k, t_k, X_k)`` gives the (N, m) commands of
    step k (X_k (N, n) the states then: a closed loop reads them); ``air`` an
    :class:`hsv_rom_sim.sim.air.AirSource` of the N runs (None: still air)."""
    X = np.array(X0, dtype=float)
    F = np.array(F0, dtype=float)
    N, n = X.shape
    T = n_steps // decimation + 1
    xs = np.empty((T, N, n))
    fs = np.empty((T, N, F.shape[1]))
    xs[0], fs[0] = X, F
    x_init = X.copy()
    peak = np.zeros((N, n))
    diverged = np.zeros(N, dtype=bool)
    left = np.zeros(N, dtype=bool)
    first_exit = np.full(N, np.nan)
    flags = np.zeros((N, len(envelope.names) if envelope is not None else 0), dtype=bool)
    if envelope is not None:
        _note_exits(envelope, X, F, 0.0, left, first_exit, flags)
    t0 = time.perf_counter()
    every = max(1, n_steps // 100)
    with single_blas_thread():
        for k in range(n_steps):
            a = None if air is None else air.at_step()
            Xn, F, ok = step_batch(rates, X, F, command(k, k * dt, X), dt, actuator, a)
            bad = ~ok
            if bad.any() or diverged.any():
                diverged |= bad
                Xn[diverged] = X[diverged]
            X = Xn
            np.maximum(peak, np.abs(X - x_init), out=peak)
            if envelope is not None:
                _note_exits(envelope, X, F, (k + 1) * dt, left, first_exit, flags)
            if (k + 1) % decimation == 0:
                xs[(k + 1) // decimation], fs[(k + 1) // decimation] = X, F
            if progress and (k + 1) % every == 0:
                progress(k + 1, n_steps, "")
    wall = time.perf_counter() - t0
    names = envelope.names if envelope is not None else ()
    exit_vars = [[names[j] for j in np.flatnonzero(row)] for row in flags]
    return FlightBatch(t=np.arange(T) * decimation * dt, x=xs, fins=fs, final_x=X.copy(), peak_abs_dev=peak,
                       left_box=left, first_exit_s=first_exit, exit_variables=exit_vars, exit_flags=flags,
                       diverged=diverged, wall_s=wall)


def _note_exits(env: Envelope, X: np.ndarray, F: np.ndarray, t: float, left: np.ndarray,
                first_exit: np.ndarray, flags: np.ndarray) -> None:
    inside = env.inside(X, F)
    new = ~inside & ~left
    if new.any():
        flags[new] = env.status(X[new], F[new]) != 0
        first_exit[new] = t
        left |= new


def envelope_for(dyn: Any, rtol: float) -> Envelope:
    """The dynamics' envelope: a ROM's training box over the variables it takes (x, y, which
    enter no rate, are not checked), the plant's own validity for the plant."""
    return make_envelope(dyn, policy="warn", rtol=rtol)


def initial_conditions(dyn: Any, samples: Mapping[str, np.ndarray], n_runs: int):
    """(x0 (n,), u0 (m,), X0 (R, n), bias (R, m), delay (R,), scale (R,)) of R runs from their
    dispersion samples (R,) per quantity; trim where a quantity is not dispersed."""
    x0, u0 = (np.asarray(a, dtype=float) for a in dyn.trim)
    X0 = np.tile(x0, (n_runs, 1))
    bias = np.zeros((n_runs, u0.size))
    for name, vals in samples.items():
        if name in dyn.state_names:
            X0[:, dyn.state_names.index(name)] += vals
        elif name in dyn.input_names:
            bias[:, dyn.input_names.index(name)] += vals
        elif name.startswith("fin_bias:"):
            bias[:, dyn.input_names.index(name.split(":", 1)[1])] += vals
        elif name == "common_fin_bias":
            bias += vals[:, None]
    delay = samples.get("command_delay", np.zeros(n_runs))
    scale = samples.get("command_scale", np.ones(n_runs))
    return x0, u0, X0, bias, delay, scale


def vehicle_of(dyn: Any, samples: Mapping[str, np.ndarray], n_runs: int) -> VehicleDispersion | None:
    """The dispersed vehicles of R runs (one per run) from their samples (R,) per quantity
    (campaign/config.py's vehicle names), or None when no vehicle quantity is dispersed.
    Factors multiply (``inertia_scale`` x ``iyy_scale``; ``coeff_scale`` x ``coeff_scale:M``)."""
    from .config import is_vehicle_dispersion
    if not any(is_vehicle_dispersion(k) for k in samples):
        return None
    one = np.ones(n_runs)
    inertia = np.ones((n_runs, 3)) * samples.get("inertia_scale", one)[:, None]
    cg = np.zeros((n_runs, 3))
    for j, axis in enumerate("xyz"):
        inertia[:, j] *= samples.get(f"i{axis}{axis}_scale", one)
        cg[:, j] = samples.get(f"cg_{axis}", 0.0)
    loads = tuple(getattr(dyn, "load_names", ()))
    scale = np.ones((n_runs, len(loads))) * samples.get("coeff_scale", one)[:, None]
    bias = np.zeros((n_runs, len(loads)))
    for name, vals in samples.items():
        if name.startswith("coeff_scale:"):
            scale[:, loads.index(name.split(":", 1)[1])] *= vals
        elif name.startswith("coeff_bias:"):
            bias[:, loads.index(name.split(":", 1)[1])] += vals
    coeffs = any(k.startswith(("coeff_scale", "coeff_bias")) for k in samples)
    return VehicleDispersion(samples.get("mass_scale", one), inertia, cg, scale if coeffs else (),
                             bias if coeffs else ())


def campaign_rates(dyn: Any, samples: Mapping[str, np.ndarray], n_runs: int) -> Callable[..., np.ndarray]:
    """``dyn.rates`` of R runs with their dispersed vehicles bound (itself when none is dispersed)."""
    return vehicle_rates(dyn, dyn.rates, vehicle_of(dyn, samples, n_runs), n_runs)


@dataclass
class Commands:
    """The fin commands of R runs: trim base + per-run bias + delayed, scaled manoeuvre shape."""

    schedule: Any
    bias: np.ndarray      # (R, m) rad
    delay: np.ndarray     # (R,) s
    scale: np.ndarray     # (R,)

    def __call__(self, k: int, t: float, X: np.ndarray | None = None) -> np.ndarray:
        shape = self.schedule.shape(t - self.delay) * self.scale
        return self.schedule.base + self.bias + shape[:, None] * self.schedule.amplitude

    def rows(self, idx: np.ndarray) -> Commands:
        """The commands of a subset of these runs (positions ``idx``)."""
        return Commands(self.schedule, self.bias[idx], self.delay[idx], self.scale[idx])


@dataclass
class ClosedLoopCommands:
    """The commands of R runs flown by the autopilot (control/closed_loop.AutopilotLoop) plus each
    run's fin bias (R, m) [rad], an offset the autopilot does not know."""

    loop: Any
    bias: np.ndarray

    def __call__(self, k: int, t: float, X: np.ndarray | None = None) -> np.ndarray:
        if X is None:
            raise ValueError("closed loop: the commands need the states")
        return self.loop.command(k, X) + self.bias


def sensor_samples(cfg: Any, sensor_seeds: Callable[[], np.ndarray]) -> dict[str, np.ndarray]:
    """The realised initial gyro biases (R,) per axis of runs with ``sensor_seeds()`` (R,), in the
    message's axes [rad/s] (``imu:gyro_bias_x|y|z``), for the sensitivity; {} unless the closed
    loop feeds back a gyro whose bias spreads from run to run (``gyro_bias_sigma`` > 0)."""
    cl = getattr(cfg, "closed_loop", None)
    if not cl or cl["rate_source"] != "imu":
        return {}
    spec = cfg.imu_spec()
    if not np.any(spec.gyro_bias_sigma):
        return {}
    from ..sim.sensors import ImuModel
    b = ImuModel(spec, 1.0 / cfg.step_rate_hz, sensor_seeds()).bias_gyro     # (R, 3)
    return {f"imu:gyro_bias_{a}": b[:, j].copy() for j, a in enumerate("xyz") if spec.gyro_bias_sigma[j] > 0}


def plan_steps(cfg: Any, u0: np.ndarray) -> tuple[int, float]:
    """(n_steps, dt [s]) of campaign ``cfg`` about trim fins u0 (m,): the manoeuvre's or the
    closed loop's duration."""
    dt = 1.0 / cfg.step_rate_hz
    cl = getattr(cfg, "closed_loop", None)
    duration = cl["duration_s"] if cl else schedule_from_config(cfg.maneuver, u0).duration_s
    return int(round(duration / dt)), dt


def flight_plan(cfg: Any, dyn: Any, samples: Mapping[str, np.ndarray], n_runs: int,
                sensor_seeds: np.ndarray | None = None):
    """(X0 (R, n), F0 (R, m), commands, n_steps, dt) of R runs of campaign ``cfg`` on ``dyn``;
    ``sensor_seeds`` (R,) seed the closed loop's gyro errors (batches.run_seeds stream 1)."""
    _, u0, X0, bias, delay, scale = initial_conditions(dyn, samples, n_runs)
    n_steps, dt = plan_steps(cfg, u0)
    cl = getattr(cfg, "closed_loop", None)
    if cl:
        from ..control.autopilot import gains_for
        from ..control.closed_loop import AutopilotLoop, parse_steps
        from ..control.config import design_of
        design = design_of(cl)
        seeds = np.zeros(n_runs, dtype=np.int64) if sensor_seeds is None else np.asarray(sensor_seeds)
        loop = AutopilotLoop(dyn.state_names, gains_for(dyn, design), parse_steps(list(cl["steps"]),
                             "closed_loop.steps"), dt, n_runs, int(cl["control_every"]), cl["frame_convention"],
                             cl["rate_source"], cfg.imu_spec(), seeds, u_start=u0)
        return X0, u0 + bias, ClosedLoopCommands(loop, bias), n_steps, dt
    schedule = schedule_from_config(cfg.maneuver, u0)
    return X0, schedule.base + bias, Commands(schedule, bias, delay, scale), n_steps, dt
