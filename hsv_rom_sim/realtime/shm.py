"""The shared-memory protocol between sim_node and its stepping process (no ROS, no model).

One ``multiprocessing.shared_memory`` block holds:

- ``cmd``  (float64, 1 + m): fin commands under a seqlock (the node is the only writer: it makes
  the sequence odd, writes, makes it even; the stepper retries a read that saw an odd or a
  changed sequence). The stepper reads it once at the start of every step.
- ``ctl``  (int64): request/acknowledge pair for control operations (:class:`Op`), status,
  counters (overruns, missed steps, steps, steps outside the envelope), the ring's head, the step
  a pause stopped at, the time of the last reset.
- ``ring`` (float64, R x W) with per-slot sequence numbers ``ring_seq`` (int64): one record per
  step (global index, step k, sim time, epoch, status, step compute time, lateness, the applied
  command's sequence, envelope count, state, fins, fin rates, the command). The writer sets the
  slot's sequence to -1, writes, then sets it to the record's index; a reader keeps a copied row
  only when the sequence equals the index before and after the copy.
- ``env`` (int64, 2 x d): per envelope variable the current status (-1, 0, +1) and the number of
  steps spent outside (since the last reset).
- ``prm`` (float64): run-time settings for ``Op.CONFIGURE`` (real-time factor, actuator limits,
  envelope policy and tolerance); the node writes them, then requests the op with a bit mask.

Control requests wake a stepper that waits (paused) through a pipe, and the stepper's
acknowledgement wakes the node through another (:class:`Wake`), so a lockstep round trip costs
two pipe wake-ups (~20 us each), not a polling period; a stepper in the node's own process
(realtime/inline.py, lockstep runs) serves each request within the call (``serve``). Blocks are named
``hsv_rom_sim_<creator pid>_<random>`` and kept out of Python's resource tracker (it would print
"leaked shared_memory objects" when a node dies by SIGKILL): the owner unlinks at close, an
orphaned stepper unlinks its dead node's block, and :func:`sweep_stale_blocks` the rest.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import Any, Callable, Sequence

import numpy as np

from .spawn import Wake

__all__ = ["Op", "Status", "StepperGone", "Layout", "SharedSim", "Wake", "sweep_stale_blocks", "unlink_block",
           "SHM_PREFIX", "SHM_DIR", "read_command", "POLICY_CODES"]


class StepperGone(TimeoutError):
    """The stepping process ended before it acknowledged a request (its end of the ack pipe is
    closed): what a request that would never be answered raises at once, instead of waiting
    out its timeout (a service manager's SIGTERM to the node's group reaches the stepper too)."""


class Op:
    """Control operations (``ctl[REQ_OP]``)."""

    NONE = 0
    PAUSE = 1
    RESUME = 2
    STEP = 3         # arg: number of steps (while paused)
    RESET = 4        # arg: 1 = stay paused
    EXIT = 5
    CONFIGURE = 6    # arg: bit mask of CFG_* fields to take from ``prm``


class Status:
    STARTING = 0
    RUNNING = 1
    PAUSED = 2
    HELD = 3        # envelope policy hold: paused at the last state inside the envelope
    STOPPED = 4     # envelope policy stop: left the envelope, run ended
    DIVERGED = 5    # a step gave a non-finite state: paused at the last finite one
    FINISHED = 6    # reached max_steps
    EXITED = 7
    ERROR = 8
    NAMES = {0: "starting", 1: "running", 2: "paused", 3: "held", 4: "stopped", 5: "diverged",
             6: "finished", 7: "exited", 8: "error"}


# ctl indices (int64)
REQ_SEQ, REQ_OP, REQ_ARG, ACK_SEQ, ACK_RES = 0, 1, 2, 3, 4
STATUS, HEAD, OVERRUNS, MISSED, STEPS, EPOCH, PID, LATE_MAX_US = 5, 6, 7, 8, 9, 10, 11, 12
STEP_K, RUN_START_NS, LAST_STEP_NS, SIM_START_K, OUT_STEPS = 14, 15, 16, 17, 18
ACK_K, RESET_WALL_NS = 19, 20          # the step k an op left the run at; wall time of the last reset
SERVE_NS = 21                          # the stepper's time from seeing the last request to its ack
CTL_LEN = 32

# prm indices (float64) and the Op.CONFIGURE mask bits
P_RTF, P_POS_LIMIT, P_RATE_LIMIT, P_TAU, P_POLICY, P_TOLERANCE = range(6)
PRM_LEN = 8
CFG_RTF, CFG_ACTUATOR, CFG_ENVELOPE = 1, 2, 4
#: envelope policy <-> code in prm[P_POLICY]
POLICY_CODES = ("warn", "hold", "stop")

# ring record columns (float64)
C_IDX, C_K, C_T, C_EPOCH, C_STATUS, C_STEP_US, C_LATE_US, C_CMDSEQ, C_NOUT = range(9)
HEADER_COLS = 9

#: Shared blocks of this package are named ``hsv_rom_sim_<creator pid>_<random>``.
SHM_PREFIX = "hsv_rom_sim_"
#: Where Linux keeps POSIX shared memory (one file per block).
SHM_DIR = "/dev/shm"


@dataclass(frozen=True)
class Layout:
    """Sizes of the shared block: n states, m inputs, d envelope variables, R ring slots."""

    n: int
    m: int
    d: int
    ring_size: int = 4096

    @property
    def width(self) -> int:
        return HEADER_COLS + 2 * self.n + 3 * self.m

    @property
    def cols(self) -> dict[str, slice]:
        """Ring row columns after the header: x (n), fins, fin_rate, cmd (m each) and xdot (n),
        the state rates at (x, fins) with the air of the step taken (the IMU's specific force)."""
        n, m, h = self.n, self.m, HEADER_COLS
        return {"x": slice(h, h + n), "fins": slice(h + n, h + n + m),
                "fin_rate": slice(h + n + m, h + n + 2 * m), "cmd": slice(h + n + 2 * m, h + n + 3 * m),
                "xdot": slice(h + n + 3 * m, h + 2 * n + 3 * m)}

    def _sizes(self) -> list[tuple[str, Any, tuple[int, ...]]]:
        return [("ctl", np.int64, (CTL_LEN,)), ("ring_seq", np.int64, (self.ring_size,)),
                ("env", np.int64, (2, max(self.d, 1))), ("cmd", np.float64, (1 + self.m,)),
                ("prm", np.float64, (PRM_LEN,)), ("ring", np.float64, (self.ring_size, self.width))]

    @property
    def nbytes(self) -> int:
        return sum(int(np.prod(s)) * np.dtype(t).itemsize for _, t, s in self._sizes())

    def views(self, buf: memoryview) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        off = 0
        for name, dt, shape in self._sizes():
            cnt = int(np.prod(shape))
            out[name] = np.ndarray(shape, dtype=dt, buffer=buf, offset=off)
            off += cnt * np.dtype(dt).itemsize
        return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale_blocks() -> list[str]:
    """Unlink the blocks of this package whose creator is dead (a node killed with its stepper,
    e.g. SIGKILL to the process group); returns their names. Linux only (no-op elsewhere)."""
    removed: list[str] = []
    if not os.path.isdir(SHM_DIR):
        return removed
    for entry in os.listdir(SHM_DIR):
        if not entry.startswith(SHM_PREFIX):
            continue
        pid = entry[len(SHM_PREFIX):].split("_", 1)[0]
        if pid.isdigit() and not _pid_alive(int(pid)):
            try:
                os.unlink(os.path.join(SHM_DIR, entry))
                removed.append(entry)
            except OSError:
                pass
    return removed


def unlink_block(name: str) -> None:
    """Remove a block by name without the resource tracker (which never tracked it here)."""
    try:
        os.unlink(os.path.join(SHM_DIR, name))
    except FileNotFoundError:
        pass


def _untrack(shm: shared_memory.SharedMemory) -> None:
    """Keep Python's resource tracker out of this block's life (see the module docstring).
    POSIX names carry the leading slash that ``shm.name`` omits."""
    if not os.path.isdir(SHM_DIR):
        return                                   # not Linux: let the tracker clean up
    from multiprocessing import resource_tracker
    resource_tracker.unregister("/" + shm.name, "shared_memory")


def read_command(c: np.ndarray) -> tuple[np.ndarray, int]:
    """(command (m,), sequence number) from the seqlocked ``cmd`` view."""
    while True:
        s1 = c[0]
        if int(s1) % 2 == 0:
            vals = c[1:].copy()
            if c[0] == s1:
                return vals, int(s1) // 2


class SharedSim:
    """One side of the shared block (the node creates it; the stepper attaches).

    ``wake``/``ack``: the :class:`Wake` pipes (node -> stepper, stepper -> node); without them
    requests are polled. ``serve``: a stepper in this process (realtime/inline.py), called with
    each request's sequence once it is written: it serves and acknowledges it at once.
    """

    def __init__(self, layout: Layout, name: str | None = None, create: bool = True,
                 wake: Wake | None = None, ack: Wake | None = None,
                 serve: Callable[[int], Any] | None = None) -> None:
        self.layout = layout
        if create:
            sweep_stale_blocks()
            name = name or f"{SHM_PREFIX}{os.getpid()}_{os.urandom(4).hex()}"
            self.shm = shared_memory.SharedMemory(create=True, size=layout.nbytes, name=name)
            _untrack(self.shm)
            self._buf()[:layout.nbytes] = bytes(layout.nbytes)
        else:
            self.shm = shared_memory.SharedMemory(name=name, create=False)
            _untrack(self.shm)
        self.owner = create
        self.wake, self.ack, self.serve = wake, ack, serve
        v = layout.views(self._buf())
        self.ctl, self.ring_seq, self.env, self.cmd, self.ring = (
            v["ctl"], v["ring_seq"], v["env"], v["cmd"], v["ring"])
        self.prm = v["prm"]
        if create:
            self.ctl[HEAD] = -1
            self.ring_seq[:] = -2
        self.cols = layout.cols
        self._next = 0
        self.dropped = 0
        self._req = 0

    def _buf(self) -> memoryview:
        """The block's memory (SharedMemory.buf is None only once the block is closed)."""
        buf = self.shm.buf
        if buf is None:
            raise ValueError(f"shared block {self.shm.name}: closed")
        return buf

    @property
    def name(self) -> str:
        return self.shm.name

    def connect(self, proc: Any) -> SharedSim:
        """Use the wake and acknowledgement pipes of a spawned stepper (realtime/spawn.py)."""
        self.wake, self.ack = proc.wake, proc.ack
        return self

    # --- commands (the node is the only writer) --------------------------------------------
    def write_command(self, cmd: Sequence[float] | np.ndarray) -> int:
        """Publish a fin command (m,) to the stepper; returns its sequence number (1, 2, ...)."""
        c = self.cmd
        s = int(c[0])
        c[0] = s + 1                    # odd: writing
        c[1:] = cmd
        c[0] = s + 2                    # even: done
        return (s + 2) // 2

    # --- control -----------------------------------------------------------------------------
    def request(self, op: int, arg: int = 0, timeout_s: float = 2.0) -> int:
        """Send a control op and wait for its acknowledgement; returns the stepper's result.

        Raises TimeoutError when the stepper does not answer within ``timeout_s``.
        """
        ctl = self.ctl
        self._req = int(ctl[REQ_SEQ]) + 1
        ctl[REQ_OP] = op
        ctl[REQ_ARG] = arg
        ctl[REQ_SEQ] = self._req
        if self.serve is not None:
            self.serve(self._req)                # in this process: acknowledged on return
        elif self.wake is not None:
            self.wake.poke()
        end = time.monotonic() + timeout_s
        spins = 0
        while ctl[ACK_SEQ] != self._req:
            spins += 1
            if spins > 200:                      # ~20 us of spinning, then sleep on the pipe
                if self.ack is not None:
                    self.ack.wait(0.01)
                    if self.ack.writer_gone and ctl[ACK_SEQ] != self._req:
                        raise StepperGone(f"stepper did not acknowledge op {op}: the stepping process "
                                          "has ended")
                else:
                    time.sleep(0.0001)
                if time.monotonic() > end:
                    raise TimeoutError(f"stepper did not acknowledge op {op} within {timeout_s} s "
                                       f"(status {Status.NAMES.get(int(ctl[STATUS]), ctl[STATUS])})")
        if self.ack is not None:
            self.ack.drain()
        return int(ctl[ACK_RES])

    def configure(self, real_time_factor: float | None = None,
                  actuator: dict[str, float] | None = None, envelope_policy: str | None = None,
                  envelope_tolerance: float | None = None, timeout_s: float = 2.0) -> int:
        """Change run-time settings between two steps (None: unchanged); returns the stepper's
        result (0 applied, -3 refused: a value it cannot take, nothing changed).

        ``actuator``: ``FinActuator.to_dict()`` (SI; inf = no limit). The policy and the tolerance
        go together (give both or neither). A new real-time factor starts a fresh schedule.
        """
        mask = 0
        p = self.prm
        if real_time_factor is not None:
            p[P_RTF] = float(real_time_factor)
            mask |= CFG_RTF
        if actuator is not None:
            p[P_POS_LIMIT] = float(actuator["position_limit_rad"])
            p[P_RATE_LIMIT] = float(actuator["rate_limit_rad_s"])
            p[P_TAU] = float(actuator["time_constant_s"])
            mask |= CFG_ACTUATOR
        if envelope_policy is not None or envelope_tolerance is not None:
            if envelope_policy is None or envelope_tolerance is None:
                raise ValueError("configure: give envelope_policy and envelope_tolerance together")
            p[P_POLICY] = float(POLICY_CODES.index(envelope_policy))
            p[P_TOLERANCE] = float(envelope_tolerance)
            mask |= CFG_ENVELOPE
        if not mask:
            return 0
        return self.request(Op.CONFIGURE, mask, timeout_s=timeout_s)

    @property
    def status(self) -> int:
        return int(self.ctl[STATUS])

    @property
    def ack_k(self) -> int:
        """The step k at which the last acknowledged op left the run (a pause: where it stopped)."""
        return int(self.ctl[ACK_K])

    @property
    def serve_s(self) -> float:
        """The stepper's own time [s] for the last acknowledged op: from seeing the request to
        writing its ack (a STEP: the steps, their rates and ring records). A request's round
        trip less this is what the wake-ups and the protocol add."""
        return int(self.ctl[SERVE_NS]) * 1e-9

    def counters(self) -> dict[str, int]:
        c = self.ctl
        return {"overruns": int(c[OVERRUNS]), "missed_steps": int(c[MISSED]),
                "steps": int(c[STEPS]), "epoch": int(c[EPOCH]), "k": int(c[STEP_K]),
                "steps_outside": int(c[OUT_STEPS]), "head": int(c[HEAD]),
                "reset_wall_ns": int(c[RESET_WALL_NS])}

    def envelope_status(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.layout.d
        return self.env[0, :d].copy(), self.env[1, :d].copy()

    # --- states out --------------------------------------------------------------------------
    def drain(self, max_records: int | None = None) -> np.ndarray:
        """Records written since the last drain, oldest first (K, W); skips overwritten ones."""
        head = int(self.ctl[HEAD])
        R = self.layout.ring_size
        start = self._next
        if head < start:
            return np.zeros((0, self.layout.width))
        if head == start and max_records != 0:   # one record (a lockstep step): no index arrays
            slot = head % R
            seq = int(self.ring_seq[slot])
            row = self.ring[slot].copy()
            self._next = head + 1
            if seq == head and int(self.ring_seq[slot]) == head:
                return row[None, :]
            self.dropped += 1
            return np.zeros((0, self.layout.width))
        if head - start + 1 > R - 8:              # the writer lapped us: keep the newest
            new_start = head - (R - 8) + 1
            self.dropped += new_start - start
            start = new_start
        if max_records is not None and head - start + 1 > max_records:
            head = start + max_records - 1
        idx = np.arange(start, head + 1)
        slots = idx % R
        s1 = self.ring_seq[slots].copy()
        rows = self.ring[slots].copy()
        s2 = self.ring_seq[slots]
        ok = (s1 == idx) & (s2 == idx)
        if not ok.all():          # HEAD moves after a slot is sealed, so a bad slot was lapped
            self.dropped += int(np.count_nonzero(~ok))
            rows = rows[ok]
        self._next = head + 1
        return rows

    def close(self) -> None:
        for a in ("ctl", "ring_seq", "env", "cmd", "prm", "ring"):
            setattr(self, a, None)
        try:
            self.shm.close()
        except BufferError:
            pass
        if self.owner:
            if os.path.isdir(SHM_DIR):
                unlink_block(self.shm.name)
            else:
                try:
                    self.shm.unlink()
                except FileNotFoundError:
                    pass
