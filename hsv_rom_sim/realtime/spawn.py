"""Spawning the stepping process, importing nothing but the standard library.

So that sim_node can start the stepper first thing (``hsv_rom_sim.ros.entry``), before it imports
numpy or rclpy: the child's imports (numpy, the compiled step) then overlap the node's.
"""
from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict
from typing import Any, Callable

__all__ = ["Wake", "StepperProcess", "spawn_stepper"]


class Wake:
    """A one-way wake-up: ``poke()`` on the writing end, ``wait(timeout)`` on the reading end
    (a pipe whose bytes carry no data). Each process holds one end (``r`` or ``w``, the other
    None); non-blocking; :meth:`drain` empties it."""

    def __init__(self, r: int | None, w: int | None) -> None:
        self.r, self.w = r, w
        self.writer_gone = False          # the reading end saw end-of-file: the writer has exited
        for fd in (r, w):
            if fd is not None:
                os.set_blocking(fd, False)

    @classmethod
    def new(cls) -> Wake:
        r, w = os.pipe()
        return cls(r, w)

    def poke(self) -> None:
        if self.w is None:
            return
        try:
            os.write(self.w, b"\0")
        except OSError:
            pass                          # full (the reader is awake anyway) or gone

    def drain(self) -> None:
        if self.r is None:
            return
        try:
            while os.read(self.r, 4096):
                pass
            self.writer_gone = True       # b"": end of file, every writing end is closed
        except OSError:
            pass                          # EAGAIN: empty, the writer still there

    def wait(self, timeout_s: float) -> bool:
        """True if poked (or the writer is gone: then :attr:`writer_gone`) within ``timeout_s``;
        the pokes are drained."""
        if self.r is None:
            time.sleep(min(timeout_s, 0.0003))
            return False
        try:
            ready = select.select([self.r], [], [], timeout_s)[0]
        except (OSError, ValueError):
            return False
        if ready:
            self.drain()
        return bool(ready)

    def keep(self, end: str) -> None:
        """Close the other end (``end`` is "r" or "w": the one this process keeps)."""
        other = "w" if end == "r" else "r"
        fd = getattr(self, other)
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass
            setattr(self, other, None)

    def close(self) -> None:
        for fd in (self.r, self.w):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.r = self.w = None


class StepperProcess:
    """A started stepping process (standing by until :meth:`configure`)."""

    #: requests reach it through the wake pipe (realtime/inline.py serves them in the caller)
    serve: Callable[[int], Any] | None = None

    def __init__(self, proc: subprocess.Popen, wake: Wake, ack: Wake) -> None:
        self.proc, self.wake, self.ack = proc, wake, ack
        self.configured = False

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def configure(self, cfg: Any) -> None:
        """Send the configuration (the child then attaches, loads the dynamics and starts)."""
        cfg.parent_pid = os.getpid()
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write((json.dumps(asdict(cfg)) + "\n").encode())
            self.proc.stdin.close()
        except BrokenPipeError:
            pass                              # it died: wait_ready reports the exit code
        self.configured = True

    def dismiss(self, wait_s: float = 0.2) -> None:
        """End a stepper that was never configured (the node stops during start-up, or steps in
        its own process): end of file on its stdin ends it once it reads it, i.e. after loading
        the compiled step (up to seconds on a busy host), so one that has not gone within
        ``wait_s`` gets SIGTERM: standing by, it holds nothing (no shared memory; numba writes
        its cache files whole, by rename)."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
        self._end(first_wait_s=wait_s)
        self.close_pipes()

    def _end(self, first_wait_s: float) -> None:
        """Wait ``first_wait_s`` for the process to go, then SIGTERM, then SIGKILL after 5 s."""
        try:
            self.proc.wait(timeout=first_wait_s)
            return
        except subprocess.TimeoutExpired:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def close_pipes(self) -> None:
        self.wake.close()
        self.ack.close()

    def shutdown(self, shared: Any) -> None:
        """End the run: dismissed if never configured, else asked to exit through ``shared``
        (a SharedSim, or None) and given 10 s to go; terminated at once if it is still loading
        its dynamics (not yet in its loop, where it would see Op.EXIT: SIGTERM meets its loop's
        handler or, before it, the default action; the node owns the shared block) or does not
        answer (StepperGone included); killed if it does not go. The pipes stay open
        (close_pipes once the shared memory is closed)."""
        if not self.configured:
            self.dismiss()
            return
        if self.proc.poll() is not None:
            return
        from .shm import Op, Status
        first_wait_s = 0.0
        if shared is not None and shared.status != Status.STARTING:
            try:
                shared.request(Op.EXIT, timeout_s=5.0)
                first_wait_s = 10.0
            except TimeoutError:
                pass
        self._end(first_wait_s)

    # subprocess.Popen-like surface used by the node
    def wait(self, timeout: float | None = None) -> int:
        return self.proc.wait(timeout=timeout)

    def terminate(self) -> None:
        self.proc.terminate()

    def kill(self) -> None:
        self.proc.kill()

    @property
    def returncode(self) -> int | None:
        return self.proc.returncode


def spawn_stepper(python: str | None = None, stderr: Any = None, warm: bool = True) -> StepperProcess:
    """Start a stepping process that stands by for its configuration (see the module docstring).

    ``warm``: load the compiled step (numba's disk cache) while standing by. The child starts
    with SIGINT ignored (inherited through exec, so also during its imports): a terminal's Ctrl-C
    reaches the whole process group, and stopping is the node's business (it sends Op.EXIT).
    """
    wake_r, wake_w = os.pipe()               # the child's ends: it reads wakes, writes acks
    ack_r, ack_w = os.pipe()
    wake, ack = Wake(wake_r, wake_w), Wake(ack_r, ack_w)
    cmd = [python or sys.executable, "-m", "hsv_rom_sim.realtime", "--stdin",
           "--wake-fd", str(wake_r), "--ack-fd", str(ack_w)] + ([] if warm else ["--no-warm"])
    main_thread = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=stderr, pass_fds=(wake_r, ack_w))
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, old)
    wake.keep("w")                           # this process pokes the stepper ...
    ack.keep("r")                            # ... and waits for its acknowledgements
    return StepperProcess(proc, wake, ack)


