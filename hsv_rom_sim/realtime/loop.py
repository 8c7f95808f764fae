"""The stepping loop of sim_node: fixed dt on a steady clock, shared memory in and out (no ROS).

Schedule: step j after the last (re)start runs at deadline t0 + j P with P = dt / rtf on
``time.perf_counter_ns`` (CLOCK_MONOTONIC); it sleeps until ~``spin_us`` before the deadline and
busy-waits the rest (realtime/sched.py). A late loop does not sleep, so it catches up back to
back, at most ``max_catchup_steps`` behind; beyond that the schedule moves on and the skipped
slots count as missed steps. A step that starts more than one period late counts as an overrun.
Sim time is k dt, so the trajectory depends only on the command each step reads, never on
wall-clock jitter. ``rtf = 0`` runs as fast as possible. While halted (paused, held, diverged,
finished) the loop sleeps on the wake pipe, so a request is served within a wake-up (~20 us).

The step itself is :class:`hsv_rom_sim.sim.integrators.FixedStepSim` (the package's one fixed
step: actuator, RK4, finiteness, envelope; compiled when the model offers a compiled rate), so a
lockstep run equals the offline integration bit for bit.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import shm as S
from .sched import request_low_latency, set_realtime_priority, sleep_until
from .spawn import Wake

__all__ = ["StepperConfig", "Stepper", "run_stepper"]


@dataclass
class StepperConfig:
    """Everything the stepping process needs (JSON-able). Units SI; rates in Hz."""

    shm_name: str
    layout: dict[str, int]
    dynamics: dict[str, Any]
    dt: float
    real_time_factor: float = 1.0
    x0: list[float] = field(default_factory=list)
    fins0: list[float] = field(default_factory=list)
    actuator: dict[str, float] = field(default_factory=dict)
    envelope_policy: str = "warn"
    envelope_ignore: list[str] = field(default_factory=list)
    envelope_tolerance: float = 0.0
    max_catchup_steps: int = 250
    start_paused: bool = False
    max_steps: int = 0              # 0: no limit
    spin_us: float = 200.0
    timing_log: str = ""            # .npz with per-step k, step_us, lateness_us at exit
    parent_pid: int = 0
    priority: int = 0               # > 0: SCHED_FIFO at this priority (real-time runs only)
    slice_us: float = 100.0         # EEVDF slice asked for (real-time runs; 0 = kernel default)
    warm_cache: bool = True         # one throw-away step (FixedStepSim.warm) in each busy-wait
    air: dict[str, Any] = field(default_factory=dict)   # sim.air.air_spec_from_config's arguments


_HALTED = {S.Status.PAUSED, S.Status.HELD, S.Status.STOPPED, S.Status.DIVERGED, S.Status.FINISHED}


class Stepper:
    """The loop's state: the shared block, the simulator, the schedule and the counters."""

    def __init__(self, cfg: StepperConfig, shared: S.SharedSim, dyn: Any) -> None:
        from ..sim.actuator import FinActuator
        from ..sim.envelope import make_envelope
        from ..sim.integrators import FixedStepSim, StepStatus
        self.cfg, self.shared, self.dyn = cfg, shared, dyn
        lay = shared.layout
        self.env = make_envelope(dyn, dyn.state_names, dyn.input_names, cfg.envelope_policy,
                                 cfg.envelope_ignore, cfg.envelope_tolerance)
        if (len(dyn.state_names), len(dyn.input_names), self.env.dim) != (lay.n, lay.m, lay.d):
            raise ValueError(f"stepper: dynamics sizes (n, m, d) = "
                             f"{(len(dyn.state_names), len(dyn.input_names), self.env.dim)} differ "
                             f"from the shared layout {(lay.n, lay.m, lay.d)}")
        self.x0 = np.asarray(cfg.x0, dtype=float)
        self.fins0 = np.asarray(cfg.fins0, dtype=float)
        act = FinActuator(**cfg.actuator) if cfg.actuator else FinActuator()
        from ..sim.air import AirSource, air_spec_from_config, reference_of
        spec = air_spec_from_config(**cfg.air)
        air = None if spec.still else AirSource(spec, reference_of(dyn), cfg.dt,
                                                kernels=getattr(dyn, "kernels", None))
        self.sim = FixedStepSim(dyn, cfg.dt, self.x0, self.fins0, act, self.env, air)
        self.StepStatus = StepStatus
        self.status_of = {int(StepStatus.HELD): S.Status.HELD,
                          int(StepStatus.STOPPED): S.Status.STOPPED,
                          int(StepStatus.DIVERGED): S.Status.DIVERGED}
        self.accepted = (StepStatus.OK, StepStatus.OUTSIDE, StepStatus.STOPPED)
        self.cols = lay.cols
        self.idx = -1
        self.epoch = 0
        self.rtf = cfg.real_time_factor
        self.period = self._period(self.rtf)
        self.clock = time.perf_counter_ns
        self.t0 = self.clock()
        self.j = 0
        self.status = S.Status.STARTING
        #: whether a loop paces this stepper (run()); False in the node's process (realtime/inline.py)
        self.paced = True
        self.low_latency = False
        self.log = np.empty((4096, 3)) if cfg.timing_log else None
        self.log_n = 0
        self.stop = False

    def _period(self, rtf: float) -> int:
        return int(round(self.cfg.dt / rtf * 1e9)) if rtf > 0 else 0

    # --- records ---------------------------------------------------------------------------
    def write(self, status: int, step_us: float, late_us: float, cmdseq: int, cmd: np.ndarray) -> None:
        """Seal one record into the ring (see realtime/shm.py) and update the envelope table."""
        sh, sim = self.shared, self.sim
        self.idx += 1
        idx = self.idx
        slot = idx % sh.layout.ring_size
        sh.ring_seq[slot] = -1
        row = sh.ring[slot]
        row[S.C_IDX] = idx
        row[S.C_K] = sim.k
        row[S.C_T] = sim.t
        row[S.C_EPOCH] = self.epoch
        row[S.C_STATUS] = status
        row[S.C_STEP_US] = step_us
        row[S.C_LATE_US] = late_us
        row[S.C_CMDSEQ] = cmdseq
        nout = sim.n_outside
        row[S.C_NOUT] = nout
        c = self.cols
        row[c["x"]] = sim.x
        row[c["fins"]] = sim.fins
        row[c["fin_rate"]] = sim.fin_rate
        row[c["cmd"]] = cmd
        row[c["xdot"]] = sim.state_rate()
        sh.ring_seq[slot] = idx
        ctl = sh.ctl
        ctl[S.HEAD] = idx
        ctl[S.STEP_K] = sim.k
        d = sh.layout.d
        if d:
            sh.env[0, :d] = sim.env_status
            if nout:
                sh.env[1, :d] += sim.env_status != 0
                ctl[S.OUT_STEPS] += 1

    def one_step(self, late_ns: int) -> int:
        """Read the command, take one step, record it; returns the StepStatus."""
        cmd, cseq = S.read_command(self.shared.cmd)
        clock = self.clock
        t_a = clock()
        st = self.sim.step(cmd)
        step_ns = clock() - t_a
        self.shared.ctl[S.STEPS] += 1
        if st in self.accepted:
            self.write(int(st), step_ns * 1e-3, late_ns * 1e-3, cseq, cmd)
        elif self.shared.layout.d:     # held: show the variables the rejected step would have left
            self.shared.env[0, :self.shared.layout.d] = self.sim.env_status
        if self.log is not None:
            if self.log_n == self.log.shape[0]:
                self.log = np.concatenate([self.log, np.empty_like(self.log)])
            self.log[self.log_n] = (self.sim.k, step_ns * 1e-3, late_ns * 1e-3)
            self.log_n += 1
        return int(st)

    def enter_real_time(self) -> None:
        """Low-latency wake-ups, once, when the run first paces to the wall clock (at start-up,
        or when Op.CONFIGURE turns an as-fast-as-possible run into a real-time one)."""
        if self.rtf > 0 and self.paced and not self.low_latency:
            self.low_latency = True
            err = request_low_latency(self.cfg.slice_us)
            if err:
                print(f"stepper: {err}", file=sys.stderr, flush=True)

    # --- control -----------------------------------------------------------------------------
    def start(self) -> None:
        """Record 0 (the initial state), the starting status and the run's start time: what the
        loop does first, and an in-process stepper (realtime/inline.py) once configured."""
        ctl = self.shared.ctl
        self.write(0, 0.0, 0.0, 0, self.fins0)
        self.status = S.Status.PAUSED if self.cfg.start_paused else S.Status.RUNNING
        ctl[S.STATUS] = self.status
        self.t0 = self.clock()
        ctl[S.RUN_START_NS] = self.t0

    def serve(self, req: int) -> int:
        """Serve the pending request ``req`` (``ctl[REQ_SEQ]``) and acknowledge it in ``ctl``:
        its status, result, serve time and sequence (the node's :meth:`SharedSim.request` waits
        for the sequence; Op.EXIT is acknowledged without a result). Returns the op served."""
        ctl = self.shared.ctl
        t_req = self.clock()
        op, arg = int(ctl[S.REQ_OP]), int(ctl[S.REQ_ARG])
        res = 0 if op == S.Op.EXIT else self.handle(op, arg)
        ctl[S.STATUS] = self.status
        ctl[S.ACK_RES] = res
        ctl[S.SERVE_NS] = self.clock() - t_req
        ctl[S.ACK_SEQ] = req
        return op

    def handle(self, op: int, arg: int) -> int:
        """Serve one control op; returns its result code (see SharedSim.request)."""
        st, Stat = self.status, S.Status
        res = 0
        ctl = self.shared.ctl
        if op == S.Op.PAUSE:
            if st == Stat.RUNNING:
                self.status = Stat.PAUSED
        elif op == S.Op.RESUME:
            if not self.paced:
                res = -4                                # no loop here to run it
            elif st in (Stat.PAUSED, Stat.HELD, Stat.DIVERGED):
                self.status = Stat.RUNNING
                self.t0, self.j = self.clock(), 0     # a new schedule: no catch-up for the pause
            elif st != Stat.RUNNING:
                res = -2
        elif op == S.Op.STEP:
            if st in (Stat.PAUSED, Stat.HELD, Stat.DIVERGED):
                for _ in range(max(arg, 1)):
                    r = self.one_step(0)
                    res = r
                    if r in self.status_of:
                        self.status = self.status_of[r]
                        break
                    self.status = Stat.PAUSED
            else:
                res = -1                                # not paused
        elif op == S.Op.RESET:
            self.reset(stay_paused=bool(arg))
        elif op == S.Op.CONFIGURE:
            res = self.configure(arg)
        ctl[S.ACK_K] = self.sim.k
        return res

    def reset(self, stay_paused: bool) -> None:
        """Back to the initial condition at t = 0; every counter the node reports restarts."""
        sh, ctl = self.shared, self.shared.ctl
        self.sim.reset(self.x0, self.fins0)
        self.epoch += 1
        ctl[S.EPOCH] = self.epoch
        for k in (S.OVERRUNS, S.MISSED, S.STEPS, S.OUT_STEPS, S.LATE_MAX_US):
            ctl[k] = 0
        ctl[S.RESET_WALL_NS] = time.time_ns()
        if sh.layout.d:
            sh.env[1, :sh.layout.d] = 0
        cmd, cseq = S.read_command(sh.cmd)
        self.write(0, 0.0, 0.0, cseq, cmd)
        if self.status in (S.Status.HELD, S.Status.STOPPED, S.Status.DIVERGED, S.Status.FINISHED):
            self.status = S.Status.PAUSED if stay_paused else S.Status.RUNNING
        self.t0, self.j = self.clock(), 0

    def configure(self, mask: int) -> int:
        """New run-time settings from ``prm`` (Op.CONFIGURE): 0 applied, -3 refused (nothing
        changed)."""
        from ..sim.actuator import FinActuator
        from ..sim.envelope import make_envelope
        prm, cfg, sim = self.shared.prm, self.cfg, self.sim
        try:
            rtf = self.rtf
            if mask & S.CFG_RTF:
                rtf = float(prm[S.P_RTF])
                if not (np.isfinite(rtf) and rtf >= 0) or (rtf == 0 and cfg.priority > 0):
                    return -3
            act = sim.actuator
            if mask & S.CFG_ACTUATOR:
                act = FinActuator(float(prm[S.P_POS_LIMIT]), float(prm[S.P_RATE_LIMIT]),
                                  float(prm[S.P_TAU]))
            env = self.env
            if mask & S.CFG_ENVELOPE:
                code = int(prm[S.P_POLICY])
                if not 0 <= code < len(S.POLICY_CODES):
                    return -3
                env = make_envelope(self.dyn, self.dyn.state_names, self.dyn.input_names,
                                    S.POLICY_CODES[code], list(cfg.envelope_ignore),
                                    float(prm[S.P_TOLERANCE]))
                if env.names != self.env.names:
                    return -3
        except (ValueError, TypeError):
            return -3
        if mask & S.CFG_RTF:
            self.rtf = rtf
            self.period = self._period(rtf)
            self.t0, self.j = self.clock(), 0          # a fresh schedule at the new rate
            self.enter_real_time()
        sim.actuator = act
        if mask & S.CFG_ENVELOPE:
            self.env = sim.envelope = env
            sim.env_status = env.status(sim.x, sim.fins)
            sim.n_outside = int(np.count_nonzero(sim.env_status))
            d = self.shared.layout.d
            if d:
                self.shared.env[0, :d] = sim.env_status
        return 0

    # --- the loop --------------------------------------------------------------------------
    def run(self) -> int:
        """Step until Op.EXIT, SIGTERM or the node's death; returns the exit code."""
        cfg, sh = self.cfg, self.shared
        ctl = sh.ctl
        if cfg.priority > 0 and self.rtf > 0:
            err = set_realtime_priority(cfg.priority)
            if err:
                print(f"stepper: {err}; running at normal priority", file=sys.stderr, flush=True)
        self.enter_real_time()
        signal.signal(signal.SIGTERM, self._on_term)
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # the terminal's Ctrl-C is the node's to handle
        self.start()
        ppid = cfg.parent_pid or os.getppid()
        next_check = self.t0
        exit_code = 0
        spin = int(cfg.spin_us * 1000)
        catch = int(cfg.max_catchup_steps)
        max_steps = int(cfg.max_steps)
        warm = self.sim.warm if cfg.warm_cache else None
        wake = sh.wake
        clock = self.clock
        while True:
            req = ctl[S.REQ_SEQ]
            if req != ctl[S.ACK_SEQ]:
                if wake is not None:
                    wake.drain()
                op = self.serve(int(req))
                if sh.ack is not None:
                    sh.ack.poke()
                if op == S.Op.EXIT:
                    break
            if self.stop:
                break
            now = clock()
            if now >= next_check:                 # orphaned? (the node died without telling us)
                next_check = now + 250_000_000
                if os.getppid() != ppid:
                    exit_code = 3
                    break
            if self.status in _HALTED:
                if wake is not None:
                    wake.wait(0.25)
                else:
                    time.sleep(0.0003)
                continue
            # --- pacing ----------------------------------------------------------------------
            self.j += 1
            late = 0
            period = self.period
            if period:
                deadline = self.t0 + self.j * period
                if now < deadline:
                    now = sleep_until(deadline, spin, clock, warm)
                late = now - deadline
                behind = late // period
                if behind > catch:                  # too far behind: give up the oldest slots
                    skip = behind - catch
                    self.j += skip
                    ctl[S.MISSED] += skip
                    deadline = self.t0 + self.j * period
                    late = now - deadline
                if late > period:
                    ctl[S.OVERRUNS] += 1
                    if late > ctl[S.LATE_MAX_US] * 1000:
                        ctl[S.LATE_MAX_US] = late // 1000
            ctl[S.LAST_STEP_NS] = now
            st = self.one_step(late)
            if st in self.status_of:
                self.status = self.status_of[st]
                ctl[S.STATUS] = self.status
            elif max_steps and self.sim.k >= max_steps:
                self.status = S.Status.FINISHED
                ctl[S.STATUS] = self.status
        ctl[S.STATUS] = S.Status.EXITED
        self.write_log()
        return exit_code

    def _on_term(self, signum: int, frame: Any) -> None:
        self.stop = True

    def write_log(self) -> None:
        """The per-step timings to ``cfg.timing_log`` (.npz), if asked for: at the end of the run."""
        if self.log is None:
            return
        lg, ctl = self.log[:self.log_n], self.shared.ctl
        np.savez(self.cfg.timing_log, k=lg[:, 0], step_us=lg[:, 1], lateness_us=lg[:, 2],
                 missed_steps=int(ctl[S.MISSED]), overruns=int(ctl[S.OVERRUNS]),
                 run_start_ns=int(ctl[S.RUN_START_NS]), last_step_ns=int(ctl[S.LAST_STEP_NS]),
                 dt=self.cfg.dt, real_time_factor=self.rtf, final_k=self.sim.k)


def run_stepper(cfg: StepperConfig, wake: Wake | None = None, ack: Wake | None = None,
                dyn: Any = None) -> int:
    """Attach, build the dynamics (unless ``dyn``: built from ``cfg.dynamics`` already) and the
    step, run; returns the process exit code (0 done, 2 could not start, 3 orphaned)."""
    from ..sim.dynamics import load_dynamics
    layout = S.Layout(**cfg.layout)
    shared = S.SharedSim(layout, name=cfg.shm_name, create=False, wake=wake, ack=ack)
    shared.ctl[S.PID] = os.getpid()
    try:
        stepper = Stepper(cfg, shared, load_dynamics(cfg.dynamics) if dyn is None else dyn)
    except Exception as exc:   # report and exit: the node shows the reason
        print(f"stepper: cannot start: {exc}", file=sys.stderr, flush=True)
        shared.ctl[S.STATUS] = S.Status.ERROR
        shared.close()
        return 2
    code = stepper.run()
    name = shared.name
    shared.close()
    if code == 3:                        # orphaned: the node cannot unlink its block any more
        S.unlink_block(name)
    return code
