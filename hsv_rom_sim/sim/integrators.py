"""Time integration: fixed-step RK4 (single and batched) and adaptive RK45 (scipy solve_ivp).

Fixed-step convention (the sim node's stepper and the offline runs use the same code, so a
lockstep run reproduces an offline run bit for bit): at step k, t_k = k dt,

    cmd_k      = schedule(t_k)                     (or the k-th row of a command sequence)
    fins_k+1   = actuator.step(fins_k, cmd_k, dt)  (limits and lag, :mod:`.actuator`)
    x_k+1      = RK4(f, x_k, fins_k+1, dt)         (fins held over the step)

t_k is computed as k * dt, never accumulated, so long runs do not drift. RK4 is the classical
4-stage scheme: k1 = f(x, u), k2 = f(x + dt/2 k1, u), k3 = f(x + dt/2 k2, u), k4 = f(x + dt k3, u),
x+ = x + dt/6 (k1 + 2 k2 + 2 k3 + k4).

The adaptive path integrates x' = f(x, u(t)) with continuous u (no hold) through
``scipy.integrate.solve_ivp``, restarting at the schedule's discontinuities; with a lagged
actuator (tau > 0) the fins are extra ODE states.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Callable, Sequence

import numpy as np

from ..plants.flow import VehicleDispersion
from .actuator import IDEAL_ACTUATOR, FinActuator
from .air import AirSource
from .capabilities import (RateFn, accepts_air, accepts_vehicle, check_air, check_air_spec, compiled_kernels,
                           compiled_rate, vehicle_rates)
from .envelope import Envelope, FlowEnvelope
from .records import StepParams

__all__ = ["rk4_step", "rk4_step_batch", "step_batch", "StepStatus", "FixedStepSim", "Trajectory",
           "simulate_rk4", "simulate_rk4_batch", "integrate_rk45", "step_params", "compiled_rate",
           "accepts_air", "check_air", "check_air_spec", "accepts_vehicle", "vehicle_rates"]

@functools.cache
def _kernels() -> Any:
    """sim/kernels.py (the compiled step), imported once on first use: it imports numba, which a
    run without the compiled path never loads; an import statement in each call cost ~3.5 us."""
    from . import kernels
    return kernels


def step_params(actuator: FinActuator, envelope: Envelope | None, dt: float, n: int, m: int,
                flow_names: Sequence[str] | None = None) -> Any:
    """The :class:`sim.records.StepParams` of an actuator, an envelope (or None) and ``dt``.

    A :class:`FlowEnvelope` is checked by the compiled step when ``flow_names`` (the flow
    variables the rate record's ``flow_into`` computes, rom.kernels.record_flow_names) holds its
    flow variables; else its state and input box only (the caller checks the flow)."""
    L, lag, r = actuator.kernel_params(dt)
    fcol, flo, fhi, nflow = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), 0
    if envelope is None:
        lo_all, hi_all = np.full(n + m, -np.inf), np.full(n + m, np.inf)
        lo = hi = np.zeros(0)
        eidx = np.zeros(0, dtype=np.int64)
    elif isinstance(envelope, FlowEnvelope):     # the box part here; the status is the caller's
        lo_all, hi_all = envelope.lo_all, envelope.hi_all
        lo = hi = np.zeros(0)
        eidx = np.zeros(0, dtype=np.int64)
        if flow_names is not None:
            fcol, flo, fhi = envelope.flow_checks(flow_names)
            nflow = len(flow_names)
    else:
        lo_all, hi_all, lo, hi = envelope.lo_all, envelope.hi_all, envelope.lo, envelope.hi
        eidx = np.asarray(envelope.point_index, dtype=np.int64)
    c = np.ascontiguousarray
    return StepParams(float(dt), L, lag, r, c(lo_all, dtype=float), c(hi_all, dtype=float),
                      c(lo, dtype=float), c(hi, dtype=float), c(eidx), c(fcol, dtype=np.int64),
                      c(flo, dtype=float), c(fhi, dtype=float), int(nflow))


def rk4_step(rate: RateFn, x: np.ndarray, u: np.ndarray, dt: float, k1: np.ndarray | None = None) -> np.ndarray:
    """One classical RK4 step of x' = rate(x, u) with u held.

    Shape-agnostic: x (n,), u (m,) with a single-point ``rate``, or a batch X (N, n), U (N, m)
    with a batched ``rates`` (N, n) -> (N, n). ``k1``: rate(x, u) when the caller has it already.
    """
    h2 = 0.5 * dt
    if k1 is None:
        k1 = rate(x, u)
    k2 = rate(x + h2 * k1, u)
    k3 = rate(x + h2 * k2, u)
    k4 = rate(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


#: The batched step is the same arithmetic on (N, n) arrays.
rk4_step_batch = rk4_step


def step_batch(rates: RateFn, X: np.ndarray, F: np.ndarray, cmd: np.ndarray, dt: float,
               actuator: FinActuator = IDEAL_ACTUATOR, air: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One fixed step of N trajectories by the package's convention (see the module docstring):
    fins F (N, m) through the actuator toward ``cmd`` (N, m) or (m,), then RK4 of states X (N, n)
    with the new fins held. Returns (X', F', finite (N,) bool); a run with a non-finite X' row has
    diverged. The single-trajectory form is :meth:`FixedStepSim.step` (compiled: sim/kernels.py);
    offline batches (:func:`simulate_rk4_batch`) and campaigns step through this function.
    ``air`` (N, 9): the air of this step (sim/air.py), held over it like the fins; rates then
    take ``air=`` (dynamics with ``accepts_air``)."""
    F1 = actuator.step(F, cmd, dt)
    if air is not None:
        a = air

        def rates_in_air(x: np.ndarray, u: np.ndarray) -> np.ndarray:
            return rates(x, u, air=a)  # type: ignore[call-arg]
        X1 = rk4_step_batch(rates_in_air, X, F1, dt)
    else:
        X1 = rk4_step_batch(rates, X, F1, dt)
    return X1, F1, np.isfinite(X1).all(axis=-1)


class StepStatus(IntEnum):
    """Outcome of one fixed step."""

    OK = 0          # accepted, inside the envelope (or no envelope)
    OUTSIDE = 1     # accepted, outside the envelope (policy warn)
    HELD = 2        # rejected, it would leave the envelope (policy hold); state unchanged
    STOPPED = 3     # accepted, left the envelope (policy stop); the run ends
    DIVERGED = 4    # rejected, non-finite state; state unchanged


def _trim_fins(dyn: Any) -> np.ndarray | None:
    """The trim fins of dynamics that have a trim, else None."""
    trim = getattr(dyn, "trim", None)
    return None if trim is None else trim[1]


def _rate_of(dyn: Any, batched: bool) -> RateFn:
    if callable(dyn) and not hasattr(dyn, "rate"):
        return dyn
    return dyn.rates if batched else dyn.rate


class FixedStepSim:
    """Fixed-step simulator of one trajectory: actuator, then RK4 with the fins held.

    rate: ``rate(x (n,), u (m,)) -> (n,)`` or dynamics with ``.rate`` (and, for a model loaded
    with numba, ``.compiled``: then each step is one compiled call, sim/kernels.py, bit-identical
    to the generic step).
    x0 (n,), fins0 (m,): initial state and fin positions [SI].
    envelope: optional :class:`Envelope`; its policy decides what a step that leaves it does.
    air: optional :class:`AirSource` of one run (sim/air.py): its row k is held over step k;
    still air is no air (the same bits), moving air needs dynamics that take it (:func:`check_air`).
    vehicle: optional dispersed vehicle (plants/flow.py, one vehicle) for dynamics with
    ``accepts_vehicle``; a compiled record that takes one (field ``veh``, packed by the dynamics'
    ``vehicle_record``) gets a private copy, the generic step passes ``vehicle=`` to the rates.
    Attributes after each step: ``k``, ``t`` (= k dt), ``x``, ``fins``, ``fin_rate`` ((fins_k+1 -
    fins_k) / dt), ``env_status`` (int8 per envelope variable), ``n_outside`` (how many are
    outside), ``status``.
    """

    def __init__(self, rate: RateFn | Any, dt: float, x0: np.ndarray, fins0: np.ndarray,
                 actuator: FinActuator = IDEAL_ACTUATOR, envelope: Envelope | None = None,
                 air: AirSource | None = None, vehicle: VehicleDispersion | None = None) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: must be a finite number of seconds > 0, got {dt!r}")
        self.air = check_air(rate, air)
        self.vehicle = vehicle
        if self.air is not None and (self.air.n != 1 or not math.isclose(self.air.dt, dt, rel_tol=1e-12)):
            raise ValueError(f"air: expected the air of one run at dt = {dt} s, got {self.air.n} runs "
                             f"at {self.air.dt} s")
        self.rate = _rate_of(rate, batched=False)
        #: in moving air: the batched rates with ``air=`` (single-point fast paths take no air)
        self._rates_air: Any = _rate_of(rate, batched=True) if self.air is not None else None
        self._rec = compiled_rate(rate)            # the whole step in one compiled call
        if vehicle is not None:                    # (vehicle_rates checks it is one vehicle)
            vrates = vehicle_rates(rate, _rate_of(rate, batched=True), vehicle, 1)
            self.rate = lambda x, u: vrates(x[None, :], u[None, :])[0]
            if self.air is not None:
                self._rates_air = vrates
            make = getattr(rate, "vehicle_record", None)
            self._rec = make(vehicle) if self._rec is not None and callable(make) else None
        # a compiled record that takes the air reads it from its field ``air`` (9,): this run gets
        # its own copy of the record (the model's stays still) and writes each step's air into it
        self._rec_air = None
        if self.air is not None and self._rec is not None:
            if hasattr(self._rec, "air") and hasattr(self._rec, "_replace"):
                self._rec = self._rec._replace(air=np.zeros(len(self._rec.air)))
                self._rec_air = self._rec.air
            else:
                self._rec = None                   # the generic step passes air= to the rates
        self._rec_t = None                         # the record as the compiled entries take it
        #: the compiled step and rate: numba's (sim/kernels.py) or the dynamics' ahead-of-time build
        self._K: Any = None
        if self._rec is not None:
            from ..rom.records import record_args
            self._rec_t = record_args(self._rec)
            self._K = compiled_kernels(rate) or _kernels()
        self._act_key: tuple | None = None
        self._flow_compiled = False
        self.dt = float(dt)
        self.actuator = actuator
        self.envelope = envelope
        self.reset(x0, fins0)

    @property
    def compiled_record(self) -> Any:
        """The compiled-rate record this run steps with (its own copy with air or a vehicle), or None."""
        return self._rec

    @property
    def flow_guard_compiled(self) -> bool:
        """Whether the compiled step checks the envelope's flow guard itself (a FlowEnvelope on a
        record that computes its flow variables), instead of Python after it."""
        self._params()
        return self._flow_compiled

    def reset(self, x0: np.ndarray, fins0: np.ndarray) -> None:
        """Back to t = 0 at (x0, fins0), fin rates zero."""
        x0 = np.array(x0, dtype=float).reshape(-1)
        fins0 = np.array(fins0, dtype=float).reshape(-1)
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(fins0))):
            raise ValueError("initial condition: states and fins must be finite")
        self.x = x0
        self.fins = fins0
        self.fin_rate = np.zeros_like(fins0)
        self.k = 0
        self.t = 0.0
        self.status = StepStatus.OK
        self._air_k: np.ndarray | None = None       # the air row of the pending step (k)
        self._air_last: np.ndarray | None = None    # ... and of the last step taken (None at t = 0)
        self._rate_memo: tuple | None = None          # (rate, x, fins, x_dot) of the last state_rate
        if self._rec_air is not None:
            self._rec_air[:] = 0.0                  # state_rate at t = 0: still air
        if self.air is not None:
            self.air.restart()
        if self.envelope is not None:
            self.env_status = self.envelope.status(x0, fins0)
        else:
            self.env_status = np.zeros(0, dtype=np.int8)
        self.n_outside = int(np.count_nonzero(self.env_status))

    def step(self, cmd: np.ndarray) -> StepStatus:
        """Advance one step with fin command ``cmd`` (m,) [rad]; returns the step's status."""
        a = self._pending_air()
        if self._rec is not None:
            if a is not None:
                self._rec_air[:] = a  # type: ignore[index]
            return self._step_compiled(cmd)
        dt = self.dt
        fins = self.actuator.step(self.fins, cmd, dt)
        if a is None:
            x = rk4_step(self.rate, self.x, fins, dt, self._memo_rate(self.x, fins))
        else:
            rates, a2 = self._rates_air, a[None, :]

            def rate_in_air(x: np.ndarray, u: np.ndarray) -> np.ndarray:
                return rates(x[None, :], u[None, :], air=a2)[0]
            x = rk4_step(rate_in_air, self.x, fins, dt)
        if not math.isfinite(x.sum()):          # any NaN or Inf (or overflow) in the state
            self.status = StepStatus.DIVERGED
            return self.status
        env = self.envelope
        if env is None or env.inside_point(x, fins):
            return self._take(x, fins, (fins - self.fins) / dt, None, 0)
        st = env.status(x, fins)
        return self._take(x, fins, (fins - self.fins) / dt, st, int(np.count_nonzero(st)))

    def run(self, cmds: np.ndarray, X: np.ndarray | None = None, F: np.ndarray | None = None,
            FR: np.ndarray | None = None) -> tuple[StepStatus, int]:
        """Steps with the command rows ``cmds`` (K, m) [rad] in order, until a step is held,
        stopped or diverges. Rows 1.. of X (K+1, n), F and FR (K+1, m) receive the state, fins and
        fin rates after each step taken (row 0: before; None: not kept). Returns (status, steps
        taken): the ending step's status (HELD, DIVERGED: not taken; STOPPED: taken), else
        OUTSIDE when a step left the envelope, else OK. A compiled model without an envelope or
        air takes them in one compiled call (sim/kernels.run: :meth:`step`'s arithmetic)."""
        cmds = np.ascontiguousarray(cmds, dtype=float)
        K, n, m = cmds.shape[0], self.x.size, self.fins.size
        X = np.empty((K + 1, n)) if X is None else X
        F = np.empty((K + 1, m)) if F is None else F
        FR = np.empty((K + 1, m)) if FR is None else FR
        if self._rec_t is not None and self.envelope is None and self.air is None and hasattr(self._K, "run"):
            k = self._K.run(self._rec_t, self._params(), self.x, self.fins, self.fin_rate, cmds, X, F, FR)
            if k:
                self.x, self.fins, self.fin_rate = X[k].copy(), F[k].copy(), FR[k].copy()
                self.k += k
                self.t = self.k * self.dt
            self.status = StepStatus.OK if k == K else StepStatus.DIVERGED
            return self.status, k
        X[0], F[0], FR[0] = self.x, self.fins, self.fin_rate
        status = StepStatus.OK
        for k in range(K):
            st = self.step(cmds[k])
            if st in (StepStatus.HELD, StepStatus.DIVERGED):
                return st, k
            X[k + 1], F[k + 1], FR[k + 1] = self.x, self.fins, self.fin_rate
            if st == StepStatus.STOPPED:
                return st, k + 1
            if st == StepStatus.OUTSIDE:
                status = st
        return status, K

    def state_rate(self) -> np.ndarray:
        """x_dot (n,) at the current (x, fins) by the dynamics this run steps: its compiled record
        (with the air and vehicle it holds) or its rates, in the air of the last step taken."""
        if self._rec is not None:
            return self._K.rate_point(self._rec_t, self.x, self.fins)
        if self.air is not None and self._air_last is not None:
            return self._rates_air(self.x[None, :], self.fins[None, :], air=self._air_last[None, :])[0]
        xd = np.asarray(self.rate(self.x, self.fins), dtype=float)
        if self.air is None:
            # the next step's first RK4 stage when its fins are these (a held command): a
            # stepper that records x_dot every step evaluates a numpy plant 4 times a step, not 5
            self._rate_memo = (self.rate, self.x.copy(), self.fins.copy(), xd.copy())
        return xd

    def _memo_rate(self, x: np.ndarray, fins: np.ndarray) -> np.ndarray | None:
        """rate(x, fins) from the last :meth:`state_rate` when it was taken at exactly this x and
        these fins by this rate (the same call: the same bits), else None."""
        m = self._rate_memo
        if m is None or m[0] is not self.rate or not (np.array_equal(m[1], x) and np.array_equal(m[2], fins)):
            return None
        return m[3]                                   # (rk4_step only reads its k1)

    def _pending_air(self) -> np.ndarray | None:
        """The air row (9,) of step k (drawn once per step index: a held or diverged step that is
        retried sees the same air)."""
        if self.air is None:
            return None
        if self._air_k is None:
            self._air_k = self.air.at_step()[0]
        return self._air_k

    def _params(self) -> Any:
        act, env = self.actuator, self.envelope
        key = self._act_key
        if key is None or key[0] is not act or key[1] is not env:   # swapped by the stepper
            names = self._compiled_flow(env)
            self._flow_compiled = names is not None
            checked = env if env is None or env.compiled_check or names is not None else None
            # kept as the plain tuple the compiled calls take (sim/kernels.step, run)
            self._prm = tuple(step_params(act, checked, self.dt, self.x.size, self.fins.size, names))
            self._act_key = (act, env)
        return self._prm

    def _compiled_flow(self, env: Envelope | None) -> tuple[str, ...] | None:
        """The flow variables of the record when the compiled step checks ``env``'s flow guard
        (the record computes them, rom.kernels.flow_into, from the inertial velocities as
        :meth:`FlowEnvelope.inside_point` does, in moving air too), else None."""
        if not isinstance(env, FlowEnvelope) or self._rec is None:
            return None
        from ..rom.records import record_flow_names
        names = record_flow_names(self._rec)
        return names if names is not None and env.checks_flow_of(names) else None

    def _step_compiled(self, cmd: np.ndarray) -> StepStatus:
        """:meth:`step` through the compiled step (sim/kernels.py): the same arithmetic,
        envelope status included, in one call."""
        env = self.envelope
        x, fins, fin_rate, code, st, nout = self._K.step(self._rec_t, self._params(), self.x, self.fins,
                                                         np.asarray(cmd, dtype=float))
        if code == 2:
            self.status = StepStatus.DIVERGED
            return self.status
        if env is not None and not env.compiled_check:        # the flow guard: the compiled
            # step's verdict when it checked it (then code 1 is outside), else checked here
            if (code == 0) if self._flow_compiled else env.inside_point(x, fins):
                return self._take(x, fins, fin_rate, None, 0)
            st = env.status(x, fins)
            return self._take(x, fins, fin_rate, st, int(np.count_nonzero(st)))
        return self._take(x, fins, fin_rate, st if code == 1 and env is not None else None, nout)

    def warm(self) -> None:
        """Evaluate a step from the current state and discard it (brings the model's code and
        arrays back into the caches before a timed step; the stepper calls it while waiting)."""
        if self._rec is None:
            self.rate(self.x, self.fins)
        else:
            self._K.step(self._rec_t, self._params(), self.x, self.fins, self.fins)

    def _take(self, x: np.ndarray, fins: np.ndarray, fin_rate: np.ndarray,
              outside: np.ndarray | None, n_outside: int) -> StepStatus:
        """Apply the envelope policy to a finite step and take it. ``outside``: the envelope
        status (int8 per variable) when the step leaves the envelope, else None."""
        status = StepStatus.OK
        env = self.envelope
        if outside is None:
            if self.n_outside:
                self.env_status = np.zeros(0 if env is None else env.dim, dtype=np.int8)
                self.n_outside = 0
        else:
            assert env is not None                  # an envelope status comes from an envelope
            self.env_status = outside
            self.n_outside = n_outside
            if env.policy == "hold":
                self.status = StepStatus.HELD
                return self.status
            status = StepStatus.STOPPED if env.policy == "stop" else StepStatus.OUTSIDE
        self.fin_rate = fin_rate
        self.x = x
        self.fins = fins
        self._air_last, self._air_k = self._air_k, None
        self.k += 1
        self.t = self.k * self.dt
        self.status = status
        return status


@dataclass
class Trajectory:
    """A simulated run: t (K+1,), x (K+1, n), fins (K+1, m); cmd (K, m) per step (fixed step)."""

    t: np.ndarray
    x: np.ndarray
    fins: np.ndarray
    cmd: np.ndarray | None = None
    fin_rate: np.ndarray | None = None
    status: StepStatus = StepStatus.OK
    info: dict[str, Any] = field(default_factory=dict)


def _commands(schedule: Callable[[Any], np.ndarray] | np.ndarray | None, n_steps: int, dt: float,
              m: int, default: np.ndarray) -> np.ndarray:
    if schedule is None:
        return np.broadcast_to(default, (n_steps, m)).copy()
    if callable(schedule):
        cmds = np.asarray(schedule(np.arange(n_steps) * dt), dtype=float)
    else:
        cmds = np.asarray(schedule, dtype=float)
    if cmds.ndim == 1 and cmds.size == m:          # one constant command
        cmds = np.broadcast_to(cmds, (n_steps, m))
    if cmds.shape[0] != n_steps or cmds.shape[-1] != m:
        raise ValueError(f"commands: expected {n_steps} rows of {m} fin commands, got {cmds.shape}")
    return cmds


def _n_steps(t_final: float | None, dt: float, n_steps: int | None) -> int:
    if n_steps is not None:
        if int(n_steps) < 0:
            raise ValueError(f"n_steps: must be >= 0, got {n_steps!r}")
        return int(n_steps)
    if t_final is None or not (math.isfinite(t_final) and t_final >= 0):
        raise ValueError(f"t_final: must be a finite number of seconds >= 0, got {t_final!r}")
    return int(round(t_final / dt))


def simulate_rk4(dyn: Any, x0: np.ndarray, schedule: Any, dt: float, t_final: float | None = None,
                 n_steps: int | None = None, fins0: np.ndarray | None = None,
                 actuator: FinActuator = IDEAL_ACTUATOR, envelope: Envelope | None = None,
                 air: AirSource | None = None, vehicle: VehicleDispersion | None = None) -> Trajectory:
    """Fixed-step run from x0; ``schedule`` is u(t) (callable), a command array (K, m) or None;
    ``air`` the run's :class:`AirSource` (None or still: no disturbance); ``vehicle`` a dispersed
    vehicle (plants/flow.py; None: nominal) for dynamics with ``accepts_vehicle``.

    Runs ``n_steps`` (or round(t_final / dt)) steps, ending early when a step is held, stopped
    or diverges (the trajectory then ends at the last accepted state).
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    if fins0 is None:
        fins0 = _trim_fins(dyn)
        if fins0 is None:
            raise ValueError("fins0: needed when the dynamics have no trim")
    fins0 = np.asarray(fins0, dtype=float).reshape(-1)
    K = _n_steps(t_final, dt, n_steps)
    cmds = _commands(schedule, K, dt, fins0.size, fins0)
    sim = FixedStepSim(dyn, dt, x0, fins0, actuator, envelope, air, vehicle)
    X = np.empty((K + 1, x0.size))
    F = np.empty((K + 1, fins0.size))
    FR = np.empty((K + 1, fins0.size))
    status, k = sim.run(cmds, X, F, FR)
    n = k + 1
    return Trajectory(t=np.arange(n) * dt, x=X[:n], fins=F[:n], cmd=cmds[:n - 1], fin_rate=FR[:n],
                      status=status, info={"dt": dt, "steps": k})


def simulate_rk4_batch(dyn: Any, X0: np.ndarray, schedule: Any, dt: float,
                       t_final: float | None = None, n_steps: int | None = None,
                       fins0: np.ndarray | None = None, actuator: FinActuator = IDEAL_ACTUATOR,
                       envelope: Envelope | None = None, air: AirSource | None = None,
                       vehicle: VehicleDispersion | None = None) -> Trajectory:
    """Fixed-step runs of N trajectories at once (same convention as :func:`simulate_rk4`).
    ``air``: an :class:`AirSource` of N runs (one seed per row), or None; ``vehicle``: a
    dispersed vehicle (plants/flow.py: one for all runs or one per run), or None (nominal).

    X0 (N, n); fins0 (m,) or (N, m); ``schedule`` callable u(t) -> (m,)/(K, m), or commands
    (K, m) or (K, N, m). Returns t (K+1,), x (K+1, N, n), fins (K+1, N, m); with an envelope,
    ``info['inside']`` (K+1, N) marks states inside it (no policy is applied in batch runs).
    """
    X0 = np.atleast_2d(np.asarray(X0, dtype=float))
    N, n = X0.shape
    rates = vehicle_rates(dyn, _rate_of(dyn, batched=True), vehicle, N)
    if fins0 is None:
        fins0 = _trim_fins(dyn)
        if fins0 is None:
            raise ValueError("fins0: needed when the dynamics have no trim")
    F0 = np.broadcast_to(np.asarray(fins0, dtype=float), (N, np.shape(fins0)[-1])).copy()
    m = F0.shape[1]
    K = _n_steps(t_final, dt, n_steps)
    if schedule is None:
        cmds = np.broadcast_to(F0, (K, N, m))
    else:
        c = np.asarray(schedule(np.arange(K) * dt) if callable(schedule) else schedule, dtype=float)
        if c.ndim == 2:
            c = c[:, None, :]
        if c.shape[0] != K or c.shape[-1] != m:
            raise ValueError(f"commands: expected {K} rows of {m} fin commands, got {c.shape}")
        cmds = np.broadcast_to(c, (K, N, m))
    src = check_air(dyn, air)
    if src is not None:
        if src.n != N:
            raise ValueError(f"air: expected the air of {N} runs (one seed per row), got {src.n}")
        src.restart()
    X = np.empty((K + 1, N, n))
    F = np.empty((K + 1, N, m))
    X[0], F[0] = X0, F0
    for k in range(K):
        a = None if src is None else src.at_step()
        X[k + 1], F[k + 1], _ = step_batch(rates, X[k], F[k], cmds[k], dt, actuator, a)
    info: dict[str, Any] = {"dt": dt, "steps": K}
    if envelope is not None:
        info["inside"] = envelope.inside(X, F)
    return Trajectory(t=np.arange(K + 1) * dt, x=X, fins=F, cmd=np.asarray(cmds), info=info)


def integrate_rk45(dyn: Any, x0: np.ndarray, schedule: Callable[[Any], np.ndarray], t_final: float,
                   fins0: np.ndarray | None = None, actuator: FinActuator = IDEAL_ACTUATOR,
                   rtol: float = 1e-8, atol: float | np.ndarray = 1e-10,
                   t_eval: np.ndarray | None = None, max_step: float = math.inf,
                   method: str = "RK45") -> Trajectory:
    """Adaptive run of x' = f(x, fins(t)) over [0, t_final] via ``solve_ivp``.

    The integration restarts at ``schedule.breakpoints()`` so no step straddles a jump; on each
    piece the command is the piece's left-continuous value. Ideal-lag actuators (tau = 0) pass
    the position-limited command; tau > 0 adds the fins as states (rate limit included). An
    actuator with a rate limit but no lag has no continuous form and is rejected.
    """
    rate = _rate_of(dyn, batched=False)
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    n = x0.size
    lagged = actuator.time_constant_s > 0
    if not lagged and math.isfinite(actuator.rate_limit_rad_s):
        raise ValueError("integrate_rk45: a rate-limited actuator needs time_constant_s > 0 "
                         "(use simulate_rk4 for the discrete actuator)")
    if lagged:
        if fins0 is None:
            fins0 = _trim_fins(dyn)
        fins0 = np.asarray(fins0, dtype=float).reshape(-1)
    if not (math.isfinite(t_final) and t_final > 0):
        raise ValueError(f"t_final: must be > 0 s, got {t_final!r}")
    bps = getattr(schedule, "breakpoints", lambda: np.zeros(0))()
    edges = np.unique(np.concatenate([[0.0], bps[(bps > 0) & (bps < t_final)], [t_final]]))
    if t_eval is None:
        t_eval = np.linspace(0.0, t_final, 301)
    t_eval = np.asarray(t_eval, dtype=float)
    y = np.concatenate([x0, fins0]) if lagged else x0.copy()
    ts: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    nfev = 0
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        b_left = np.nextafter(b, a)

        def u_of(t: float, a=a, b_left=b_left) -> np.ndarray:
            return schedule(min(max(t, a), b_left))

        if lagged:
            def fun(t: float, yy: np.ndarray, u_of=u_of) -> np.ndarray:
                d = yy[n:]
                return np.concatenate([rate(yy[:n], d), actuator.derivative(d, u_of(t))])
        else:
            def fun(t: float, yy: np.ndarray, u_of=u_of) -> np.ndarray:
                return rate(yy, actuator.limit(u_of(t)))
        last = i == len(edges) - 2
        keep = (t_eval >= a) & ((t_eval < b) | (last & (t_eval <= b)))
        sel = t_eval[keep]
        t_solve = np.union1d(sel, [b])          # always land on b to start the next piece
        from scipy.integrate import solve_ivp     # only the adaptive path needs scipy
        sol = solve_ivp(fun, (a, b), y, method=method, rtol=rtol, atol=atol, t_eval=t_solve,
                        max_step=max_step)
        nfev += sol.nfev
        if not sol.success:
            raise RuntimeError(f"integrate_rk45: solver failed on [{a}, {b}] s: {sol.message}")
        want = np.isin(sol.t, sel)
        ts.append(sol.t[want])
        ys.append(sol.y.T[want])
        y = sol.y[:, -1]
    t = np.concatenate(ts)
    Y = np.concatenate(ys) if ys else np.zeros((0, y.size))
    if lagged:
        fins = Y[:, n:]
    else:
        fins = actuator.limit(schedule(t)) if t.size else np.zeros((0, 0))
    return Trajectory(t=t, x=Y[:, :n], fins=np.asarray(fins), info={"nfev": nfev, "method": method,
                                                                    "breakpoints": edges[1:-1]})
