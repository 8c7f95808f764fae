"""The stepper of a lockstep run, in the node's own process (sim_node ``step_on_command: true``).

A lockstep run never paces to the wall clock: every step is a request (a fin command, ``~/step``,
``~/step_n``), so a stepping process of its own buys no timing and costs, per step, two pipe
wake-ups and a stepper whose caches went cold while it slept (on a 2-core host the request took
224-256 us of a 0.58-0.72-ms fin-command callback, 54-72 us in this process; the step itself
takes 12 us when warm: docs/architecture.md, Lockstep).
:class:`InlineStepper` runs the same :class:`~hsv_rom_sim.realtime.loop.Stepper` (the same fixed
step, ring records, envelope table and counters, the same kernels: the ahead-of-time build or
numba's) on the shared block, and :meth:`SharedSim.request` serves each request by calling it
(``serve``): the protocol, its fields and its acknowledgement stay those of the process. It has
the surface of :class:`~hsv_rom_sim.realtime.spawn.StepperProcess` that sim_node uses. It has no
loop to pace a run, so it refuses Op.RESUME (result -4) and asks for no low-latency scheduling.
"""
from __future__ import annotations

import os
import sys
import traceback
from typing import Any

from . import shm as S
from .loop import Stepper, StepperConfig
from .process import compiled_spec, load_kernels
from .spawn import StepperProcess, spawn_stepper

__all__ = ["InlineStepper", "stepper_for"]


class InlineStepper:
    """A stepper served in this process (module docstring); ``configure`` builds it."""

    wake = None                       # no pipes: requests are served by the call itself
    ack = None

    def __init__(self) -> None:
        self.stepper: Stepper | None = None
        self.shared: S.SharedSim | None = None
        self.configured = False
        self.returncode: int | None = None

    def configure(self, cfg: StepperConfig) -> None:
        """Attach to the block, load the compiled dynamics and write record 0, as the stepping
        process does (realtime/process.py, loop.run_stepper). A failure is reported as the
        process reports it: its message on stderr, ``ctl[STATUS]`` ERROR and exit code 2."""
        from ..sim.dynamics import load_dynamics
        cfg.parent_pid = os.getpid()
        self.configured = True
        sh = self.shared = S.SharedSim(S.Layout(**cfg.layout), name=cfg.shm_name, create=False)
        sh.ctl[S.PID] = os.getpid()
        try:
            st = Stepper(cfg, sh, load_dynamics(compiled_spec(cfg.dynamics, load_kernels())))
        except Exception as exc:   # reported, as the process reports it
            print(f"stepper: cannot start: {exc}", file=sys.stderr, flush=True)
            sh.ctl[S.STATUS] = S.Status.ERROR
            self.returncode = 2
            return
        st.paced = False
        st.start()
        self.stepper = st

    def serve(self, req: int) -> None:
        """Serve request ``req`` now (SharedSim.request's ``serve``). A stepper that fails ends
        as a failed process does: its traceback on stderr, ``ctl[STATUS]`` ERROR, exit code 1,
        and this request and every later one raise StepperGone."""
        if self.stepper is None:
            raise S.StepperGone("the in-process stepper is not running")
        try:
            self.stepper.serve(req)
        except Exception as exc:
            traceback.print_exc(file=sys.stderr)
            self.stepper = None
            self.returncode = 1
            if self.shared is not None and self.shared.ctl is not None:
                self.shared.ctl[S.STATUS] = S.Status.ERROR
            raise S.StepperGone(f"the in-process stepper failed: {exc!r}") from exc

    def poll(self) -> int | None:
        return self.returncode

    def shutdown(self, shared: Any) -> None:
        """End the run: the stepper writes its timing log (``timing_log``), stops serving and
        leaves the block (the node unlinks it)."""
        if self.shared is not None:
            if self.shared.ctl is not None and self.stepper is not None:
                self.shared.ctl[S.STATUS] = S.Status.EXITED
                self.stepper.write_log()
            self.shared.close()
        self.stepper = None
        if self.returncode is None:
            self.returncode = 0

    def dismiss(self, wait_s: float = 0.0) -> None:
        """End it unconfigured or not (StepperProcess' surface; nothing to wait for)."""
        self.shutdown(None)

    def close_pipes(self) -> None:
        """No pipes (StepperProcess' surface)."""


def stepper_for(lockstep: bool, early: StepperProcess | InlineStepper | None) -> StepperProcess | InlineStepper:
    """sim_node's stepper: with ``lockstep`` (``step_on_command``) one in this process, the
    process spawned before the parameters were known dismissed; else that process or a new one."""
    if not lockstep:
        return spawn_stepper() if early is None else early
    if isinstance(early, StepperProcess):
        early.dismiss(wait_s=0.0)
        early = None
    return InlineStepper() if early is None else early
