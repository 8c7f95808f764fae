"""sim_node's services and step requests (``~/step``, ``~/step_n``, ``~/pause``, ``~/reset``).

A mixin of :class:`hsv_rom_sim.ros.sim_node.SimNode`: each request goes to the stepper (its
process, or with ``step_on_command`` the node's own: realtime/inline.py) through the shared
block and the reply says what happened; the states it produced are published before the reply.
"""
from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any

from std_msgs.msg import UInt32
from std_srvs.srv import SetBool, Trigger

from ..realtime import shm as S
from ..sim.commands import CommandGate
from ..sim.config import SimConfig

__all__ = ["SimServices"]


class SimServices:
    """The request handlers; the node provides the attributes below and the publishing methods."""

    shared: S.SharedSim | None
    cfg: SimConfig
    dyn: Any
    gate: CommandGate
    _last_t: float
    _status_seen: int
    _user_paused: bool
    _last_reset: str

    if TYPE_CHECKING:                 # provided by SimNode and rclpy's Node (not defined here:
        # a definition in this base would shadow Node's)
        def _publish_new(self, force_all: bool = False) -> None: ...
        def _publish_last(self, drain: bool = True) -> None: ...
        def _status_changed(self, st: int) -> None: ...
        def _outside_text(self) -> str: return ""
        def _reset_counters(self) -> None: ...
        def get_logger(self) -> Any: ...

    def _step(self, n: int) -> int:
        """Advance ``n`` steps (paused); publish the grid states and the last one. Returns the
        stepper's result (StepStatus of the last step, or < 0 if not paused)."""
        assert self.shared is not None
        self._publish_new()
        r = self.shared.request(S.Op.STEP, n)
        self._publish_new(force_all=n == 1)
        self._publish_last(drain=False)          # the request is acknowledged: no record comes after
        st = self.shared.status
        if st != self._status_seen:
            self._status_changed(st)
        return r

    def _step_on_command(self) -> None:
        """The step of an accepted fin command (``step_on_command``). A stepper that has gone
        (StepperGone, a TimeoutError) is logged here; the publish timer then ends the run (exit 4)."""
        try:
            self._step(1)
        except TimeoutError as exc:
            self.get_logger().error(f"step not taken: {exc}", throttle_duration_sec=1.0)

    def _on_step(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        assert self.shared is not None
        st = self.shared.status
        if st not in (S.Status.PAUSED, S.Status.HELD, S.Status.DIVERGED):
            res.success = False
            res.message = f"not paused ({S.Status.NAMES.get(st, st)}): call ~/pause with data: true first"
            return res
        try:
            r = self._step(1)
        except TimeoutError as exc:
            res.success, res.message = False, str(exc)
            return res
        if r in (2, 4):     # StepStatus.HELD / DIVERGED: nothing was stepped
            why = f"it would leave the {self.dyn.envelope_kind} ({self._outside_text()})" if r == 2 \
                else "non-finite state"
            res.success = False
            res.message = f"step not taken: {why}; state held at t = {self._last_t:.6f} s"
            return res
        res.success = True
        res.message = (f"t = {self._last_t:.9f} s, commands accepted {self.gate.accepted}, "
                       f"rejected {self.gate.rejected}")
        return res

    def _on_step_n(self, msg: UInt32) -> None:
        assert self.shared is not None
        if self.shared.status not in (S.Status.PAUSED, S.Status.HELD, S.Status.DIVERGED):
            self.get_logger().warning("~/step_n ignored: not paused (call ~/pause with data: true first)",
                                      throttle_duration_sec=1.0)
            return
        if msg.data > 0:
            self._step(int(msg.data))

    def _on_pause(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        assert self.shared is not None
        st = self.shared.status
        if st in (S.Status.STOPPED, S.Status.FINISHED):
            res.success, res.message = False, f"the run has ended ({S.Status.NAMES[st]}); ~/reset first"
            return res
        try:
            r = self.shared.request(S.Op.PAUSE if req.data else S.Op.RESUME)
        except TimeoutError as exc:
            res.success, res.message = False, str(exc)
            return res
        if r < 0:                       # the stepper refused to resume (loop.Stepper.handle)
            res.success = False
            res.message = ("step_on_command is true: the run advances only by fin commands, ~/step and "
                           "~/step_n (lockstep, stepped in this process), never in real time" if r == -4 else
                           f"cannot resume from {S.Status.NAMES.get(self.shared.status, self.shared.status)}")
            return res
        self._user_paused = bool(req.data)
        self._publish_new()
        t = self.shared.ack_k * self.cfg.dt            # the step the stepper stopped (or resumed) at
        res.success = True
        res.message = f"{'paused' if req.data else 'running'} at t = {t:.6f} s"
        return res

    def _on_reset(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        assert self.shared is not None
        paused = self._user_paused
        self.gate.reset()
        self.shared.write_command(self.gate.cmd)
        try:
            self.shared.request(S.Op.RESET, 1 if paused else 0)
        except TimeoutError as exc:
            res.success, res.message = False, str(exc)
            return res
        self._status_seen = self.shared.status
        self._reset_counters()
        self.shared.dropped = 0
        self._last_reset = datetime.now().isoformat(timespec="milliseconds")
        self._publish_new(force_all=True)
        res.success = True
        res.message = (f"reset to the initial condition at t = 0 ({'paused' if paused else 'running'}); "
                       f"counters restarted at {self._last_reset}")
        return res
