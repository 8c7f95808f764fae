"""The stepping process alone (realtime/, no ROS): lockstep, pacing, catch-up after a stall, missed
steps, the wake pipes, standing by before a configuration."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from hsv_rom_sim.plants.chain import SpringMassChain
from hsv_rom_sim.realtime import loop as L, process as P, sched, shm as S
from hsv_rom_sim.realtime.inline import InlineStepper
from hsv_rom_sim.sim.actuator import FinActuator
from hsv_rom_sim.sim.dynamics import PlantDynamics
from hsv_rom_sim.sim.envelope import Envelope
from hsv_rom_sim.sim.integrators import simulate_rk4

PLANT = SpringMassChain(n_masses=3, order=3)
DYN = PlantDynamics(PLANT)
ENV = Envelope(DYN.box, DYN.state_names, DYN.input_names)
X0 = np.zeros(6)
X0[2] = 0.4


def _config(dt=0.002, rtf=1.0, paused=True, catch=250, actuator=None, policy="warn", x0=X0, log="",
            ring=2048, dynamics=None, serve=None):
    """A new block (its command 0) and the stepper configuration for it."""
    lay = S.Layout(n=6, m=1, d=ENV.dim, ring_size=ring)
    sh = S.SharedSim(lay, serve=serve)
    sh.write_command([0.0])
    dynamics = dynamics or {"kind": "plant", "plant": PLANT.spec(), "envelope_box": DYN.box.to_dict()}
    cfg = L.StepperConfig(shm_name=sh.name, layout=dict(n=6, m=1, d=ENV.dim, ring_size=ring),
                          dynamics=dynamics, dt=dt, real_time_factor=rtf,
                          x0=list(x0), fins0=[0.0], actuator=(actuator or FinActuator()).to_dict(),
                          envelope_policy=policy, max_catchup_steps=catch, start_paused=paused,
                          timing_log=log)
    return sh, cfg


def _start(**kw):
    sh, cfg = _config(**kw)
    proc = P.start_stepper(cfg)
    sh.connect(proc)
    P.wait_ready(sh, proc, timeout_s=60)
    return sh, proc


def _stop(sh, proc):
    try:
        if proc.poll() is None:
            sh.request(S.Op.EXIT)
        proc.wait(10)
    finally:
        sh.close()


def test_drain_one_record_at_a_time_equals_drain_in_bulk_and_drops_a_lapped_slot():
    """SharedSim.drain's one-record path (a lockstep step) gives what the bulk path gives, and a
    slot whose sequence is not the record's (overwritten while read) is dropped and counted."""
    lay = S.Layout(n=2, m=1, d=0, ring_size=32)
    sh_one, sh_bulk = S.SharedSim(lay), S.SharedSim(lay)
    try:
        rows = np.random.default_rng(5).normal(size=(10, lay.width))
        got = []
        for k, row in enumerate(rows):
            for sh in (sh_one, sh_bulk):
                sh.ring[k], sh.ring_seq[k], sh.ctl[S.HEAD] = row, k, k
            one = sh_one.drain()
            assert one.shape == (1, lay.width)
            got.append(one[0])
        np.testing.assert_array_equal(np.array(got), sh_bulk.drain())
        assert sh_one.drain().shape == (0, lay.width) and sh_one.dropped == 0
        sh_one.ring_seq[10], sh_one.ctl[S.HEAD] = 42, 10        # slot 10 already holds record 42
        assert sh_one.drain().shape == (0, lay.width) and sh_one.dropped == 1
    finally:
        for sh in (sh_one, sh_bulk):
            sh.close()                                      # the owner unlinks the block


def test_lockstep_is_bit_identical_to_offline():
    act = FinActuator(position_limit_rad=0.8, rate_limit_rad_s=50.0, time_constant_s=0.01)
    sh, proc = _start(actuator=act)
    try:
        cmds = np.random.default_rng(3).uniform(-1, 1, (60, 1))
        for c in cmds:
            sh.write_command(c)
            assert sh.request(S.Op.STEP) == 0
        rows = sh.drain()
        assert rows.shape[0] == 61 and rows[0, S.C_K] == 0
        tr = simulate_rk4(DYN, X0, cmds, 0.002, n_steps=60, fins0=[0.0], actuator=act)
        c = sh.layout.cols
        np.testing.assert_array_equal(rows[:, c["x"]], tr.x)
        np.testing.assert_array_equal(rows[:, c["fins"]], tr.fins)
        np.testing.assert_array_equal(rows[1:, c["cmd"]], cmds)
        np.testing.assert_array_equal(rows[:, S.C_T], np.arange(61) * 0.002)
        np.testing.assert_array_equal(rows[1:, S.C_CMDSEQ], np.arange(2, 62))
        # reset: back to x0 at k = 0, new epoch, still paused
        sh.request(S.Op.RESET, 1)
        r = sh.drain()
        assert r.shape[0] == 1 and r[0, S.C_K] == 0 and r[0, S.C_EPOCH] == 1
        np.testing.assert_array_equal(r[0, c["x"]], X0)
        assert sh.status == S.Status.PAUSED
        assert sh.request(S.Op.RESUME) == 0 and sh.status == S.Status.RUNNING
        assert sh.request(S.Op.STEP) == -1              # not paused: refused
    finally:
        _stop(sh, proc)


def test_an_in_process_stepper_takes_the_steps_of_the_process_bit_for_bit(tmp_path):
    """realtime/inline.py (sim_node's step_on_command): the same records as the stepping
    process for the same requests, served by the request itself; no real time (RESUME -4);
    its timing log written at the end, as the process writes it."""
    act = FinActuator(position_limit_rad=0.8, rate_limit_rad_s=50.0, time_constant_s=0.01)
    cmds = np.random.default_rng(4).uniform(-1, 1, (40, 1))
    sh_p, proc = _start(actuator=act)
    inline = InlineStepper()
    log = tmp_path / "inline_timing.npz"
    sh_i, cfg = _config(actuator=act, serve=inline.serve, log=str(log))
    inline.configure(cfg)
    try:
        P.wait_ready(sh_i, inline, timeout_s=5)
        assert sh_i.status == S.Status.PAUSED and inline.poll() is None
        assert int(sh_i.ctl[S.PID]) == os.getpid()
        for c in cmds:
            for sh in (sh_p, sh_i):
                sh.write_command(c)
                assert sh.request(S.Op.STEP) == 0
        assert sh_i.request(S.Op.STEP, 5) == 0                   # several steps in one request
        assert sh_p.request(S.Op.STEP, 5) == 0
        assert sh_i.serve_s > 0
        rp, ri = sh_p.drain(), sh_i.drain()
        assert ri.shape == rp.shape == (46, sh_i.layout.width)
        for col in ("x", "fins", "fin_rate", "cmd", "xdot"):
            np.testing.assert_array_equal(ri[:, sh_i.cols[col]], rp[:, sh_p.cols[col]], err_msg=col)
        np.testing.assert_array_equal(ri[:, S.C_T], rp[:, S.C_T])
        assert sh_i.request(S.Op.RESUME) == -4 and sh_i.status == S.Status.PAUSED
        sh_i.request(S.Op.RESET, 1)
        r = sh_i.drain()
        assert r.shape[0] == 1 and r[0, S.C_K] == 0 and r[0, S.C_EPOCH] == 1
        np.testing.assert_array_equal(r[0, sh_i.cols["x"]], X0)
    finally:
        _stop(sh_p, proc)
        inline.shutdown(sh_i)
    assert inline.poll() == 0
    d = np.load(log)
    assert d["k"].tolist() == list(range(1, 46)) and d["step_us"].size == 45
    with pytest.raises(S.StepperGone):
        sh_i.request(S.Op.STEP)
    sh_i.close()


def test_an_in_process_stepper_that_fails_ends_as_a_failed_process(capfd):
    inline = InlineStepper()
    sh, cfg = _config(serve=inline.serve)
    inline.configure(cfg)
    try:
        assert sh.request(S.Op.STEP) == 0
        assert inline.stepper is not None

        def broken(op, arg):
            raise FloatingPointError("injected")
        inline.stepper.handle = broken
        with pytest.raises(S.StepperGone, match="injected"):
            sh.request(S.Op.STEP)
        assert inline.poll() == 1 and sh.status == S.Status.ERROR
        assert "FloatingPointError: injected" in capfd.readouterr().err
        with pytest.raises(S.StepperGone):
            sh.request(S.Op.STEP)
    finally:
        inline.shutdown(sh)
        sh.close()
    assert inline.poll() == 1


def test_an_in_process_stepper_that_cannot_start_reports_as_the_process_does(capfd):
    inline = InlineStepper()
    sh, cfg = _config(dynamics={"kind": "rom", "model_path": "/nonexistent/model.npz"}, serve=inline.serve)
    try:
        inline.configure(cfg)
        assert inline.poll() == 2 and sh.status == S.Status.ERROR
        with pytest.raises(RuntimeError, match="exit code 2"):
            P.wait_ready(sh, inline, timeout_s=5)
        assert "stepper: cannot start" in capfd.readouterr().err
    finally:
        inline.shutdown(sh)
        sh.close()


def test_real_time_pacing_and_catch_up_after_a_stall():
    sh, proc = _start(paused=False)
    try:
        time.sleep(0.6)
        os.kill(proc.pid, signal.SIGSTOP)            # a host pause of ~150 ms
        time.sleep(0.15)
        os.kill(proc.pid, signal.SIGCONT)
        time.sleep(0.6)
        c = sh.counters()
        rows = sh.drain()
        t_sim = rows[-1, S.C_T]
        wall = (time.perf_counter_ns() - int(sh.ctl[S.RUN_START_NS])) * 1e-9
        assert c["missed_steps"] == 0
        assert c["overruns"] >= 40, c                # the stall left ~75 steps late
        # sim time follows the wall clock again after the catch-up (within a few host hiccups)
        assert abs(t_sim - wall) < 0.06, (t_sim, wall)
        late = rows[1:, S.C_LATE_US]
        assert late.max() > 100_000                  # the first step after the stall
        assert np.median(late) < 1000
    finally:
        _stop(sh, proc)


def test_a_stall_beyond_the_catch_up_bound_misses_steps():
    sh, proc = _start(paused=False, catch=10)
    try:
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGCONT)
        time.sleep(0.3)
        c = sh.counters()
        # 0.3 s = 150 steps behind, 10 caught up, the rest missed (minus scheduler slack)
        assert 100 <= c["missed_steps"] <= 200, c
        rows = sh.drain()
        assert rows[-1, S.C_LATE_US] < 50_000
    finally:
        _stop(sh, proc)


def test_as_fast_as_possible_and_timing_log(tmp_path):
    log = tmp_path / "timing.npz"
    sh, proc = _start(paused=False, rtf=0.0, log=str(log), ring=4096)
    try:
        time.sleep(0.5)
    finally:
        _stop(sh, proc)
    d = np.load(log)
    # Nothing paces the steps: they follow each other back to back, so the stepper spends most
    # of the wall time between its first and last step stepping (paced at dt = 2 ms it would
    # step a fraction step_us / 2 ms of it), and it runs faster than real time. Judged by the
    # run's own step times, not by a step count that depends on the host's speed.
    span_us = (int(d["last_step_ns"]) - int(d["run_start_ns"])) * 1e-3
    busy = float(np.sum(d["step_us"])) / span_us
    sim_over_wall = d["k"].size * float(d["dt"]) * 1e6 / span_us
    print(f"{d['k'].size} steps in {span_us * 1e-3:.0f} ms: stepping {busy:.0%} of the time, "
          f"median step {np.median(d['step_us']):.0f} us, {sim_over_wall:.1f}x real time")
    assert d["k"].size > 100 and busy > 0.5
    assert sim_over_wall > 1.0 or np.median(d["step_us"]) > 1e6 * float(d["dt"])
    assert d["k"].size == int(d["final_k"])
    assert float(d["real_time_factor"]) == 0.0 and np.all(d["step_us"] > 0)


def test_envelope_hold_pauses_at_the_last_state_inside():
    x0 = np.zeros(6)
    x0[2] = 1.45                                       # last mass at the 1.5 m edge
    sh, proc = _start(paused=False, policy="hold", x0=x0)
    try:
        sh.write_command([1.0])
        end = time.monotonic() + 10
        while sh.status != S.Status.HELD and time.monotonic() < end:
            time.sleep(0.01)
        assert sh.status == S.Status.HELD
        rows = sh.drain()
        st, steps = sh.envelope_status()
        assert np.any(st != 0)
        x = rows[-1, sh.layout.cols["x"]]
        assert ENV.inside(x, rows[-1, sh.layout.cols["fins"]])
        assert sh.request(S.Op.STEP) == 2              # StepStatus.HELD: still refused
    finally:
        _stop(sh, proc)


def test_orphaned_stepper_exits():
    """A stepper whose parent is gone (here: it is told its parent is pid 1) exits with code 3."""
    import json
    import subprocess
    import sys
    from dataclasses import asdict
    lay = S.Layout(n=6, m=1, d=ENV.dim, ring_size=256)
    sh = S.SharedSim(lay)
    cfg = L.StepperConfig(shm_name=sh.name, layout=dict(n=6, m=1, d=ENV.dim, ring_size=256),
                          dynamics={"kind": "plant", "plant": PLANT.spec(), "envelope_box": DYN.box.to_dict()},
                          dt=0.002, x0=list(X0),
                          fins0=[0.0], start_paused=True)
    cfg.parent_pid = 1
    p = subprocess.Popen([sys.executable, "-m", "hsv_rom_sim.realtime", "--stdin", "--no-warm"], stdin=subprocess.PIPE)
    p.stdin.write(json.dumps(asdict(cfg)).encode())
    p.stdin.close()
    try:
        assert p.wait(30) == 3
    finally:
        sh.close()


def test_a_request_to_a_stepper_that_has_ended_fails_at_once():
    """Its end of the ack pipe closed: StepperGone (a TimeoutError) at once, not after the
    request's timeout (what kept a node stopped by a group SIGTERM waiting 5 s)."""
    sh, proc = _start()
    try:
        proc.terminate()                                # SIGTERM: the stepper ends its loop
        assert proc.wait(10) == 0
        t = time.monotonic()
        with pytest.raises(S.StepperGone, match="has ended"):
            sh.request(S.Op.STEP, 1, timeout_s=5.0)
        assert time.monotonic() - t < 1.0
    finally:
        sh.close()


def test_floor_loop():
    f = sched.floor_loop(1000.0, 0.3)
    assert f["lateness_us"].size == 300 and f["missed_steps"] == 0
    assert np.median(f["lateness_us"]) < 1000


def test_low_latency_request_sets_the_slice_and_floor_loop_restores_it():
    before = sched.low_latency_state()
    if before is None:
        pytest.skip("sched_getattr not available here")
    f = sched.floor_loop(1000.0, 0.05, slice_us=250.0)
    assert f["ticks"] == 50
    assert sched.low_latency_state() == before          # the benchmark process is left as it was
    code = ("import sys; from hsv_rom_sim.realtime import sched as S; err = S.request_low_latency(300.0); "
            "st = S.low_latency_state(); print(err, st[0], st[1])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    err, slack, slice_ns = out.stdout.split()
    assert slack == "1"                               # timer slack 1 ns
    if err == "None":                                 # a kernel that honours the request
        assert int(slice_ns) == 300_000


def test_a_stepper_standing_by_ends_quietly_when_dismissed_and_ignores_sigint():
    """Spawned before the node reads its parameters (realtime/spawn.py): EOF on its stdin (the
    node refused its parameters, or was stopped) ends it with code 0 once it reads it, and one
    still loading the compiled step 0.2 s later is ended by SIGTERM, so a dismissal is prompt;
    SIGINT (a terminal's Ctrl-C to the process group) does not touch it, also while it is still
    importing."""
    from hsv_rom_sim.realtime.spawn import spawn_stepper
    sp = spawn_stepper(stderr=subprocess.PIPE)
    time.sleep(0.05)
    os.kill(sp.pid, signal.SIGINT)                    # during its imports
    time.sleep(0.5)
    assert sp.poll() is None
    t = time.monotonic()
    sp.dismiss()
    assert time.monotonic() - t < 2.0
    assert sp.returncode in (0, -signal.SIGTERM)
    assert b"Traceback" not in sp.proc.stderr.read()
    sp = spawn_stepper(stderr=subprocess.PIPE)        # standing by, its kernels loaded: EOF ends it, code 0
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and _wait_channel(sp.pid) not in ("pipe", "unknown"):
        time.sleep(0.05)
    seen = _wait_channel(sp.pid)
    sp.dismiss()
    if seen == "pipe":                                # where the kernel says what a process waits on
        assert sp.returncode == 0
    assert b"Traceback" not in sp.proc.stderr.read()


def _wait_channel(pid: int) -> str:
    """"pipe" while the process blocks reading a pipe (its stdin: the kernels loaded), "other",
    or "unknown" where /proc/PID/wchan says nothing (hidden or absent)."""
    try:
        with open(f"/proc/{pid}/wchan") as fh:
            w = fh.read().strip()
    except OSError:
        return "unknown"
    return "unknown" if w in ("", "0") else ("pipe" if "pipe" in w else "other")


_ECHO = """
import sys
from hsv_rom_sim.realtime.spawn import Wake
wake, ack = Wake(int(sys.argv[1]), None), Wake(None, int(sys.argv[2]))
while True:
    wake.wait(1.0)
    wake.drain()
    ack.poke()
"""


class _Echo:
    """A process that answers every wake-up at once through the stepper's own pipes and calls
    (Wake: select, drain, poke), with no work and no shared block: one round trip is the
    host's floor for a request to another process and its answer (two wake-ups)."""

    def __init__(self) -> None:
        a_r, a_w = os.pipe()
        b_r, b_w = os.pipe()
        self._child = subprocess.Popen([sys.executable, "-c", _ECHO, str(a_r), str(b_w)],
                                       pass_fds=(a_r, b_w))
        os.close(a_r)
        os.close(b_w)
        from hsv_rom_sim.realtime.spawn import Wake
        self._wake, self._ack = Wake(None, a_w), Wake(b_r, None)

    def round_trip_s(self) -> float:
        t = time.perf_counter()
        self._wake.poke()
        assert self._ack.wait(5.0)
        self._ack.drain()
        return time.perf_counter() - t

    def close(self) -> None:
        self._child.kill()
        self._child.wait(10)
        os.close(self._wake.w)
        os.close(self._ack.r)


def _step_latency_try(n: int = 200) -> tuple[float, float, float, float]:
    """One try: n interleaved pairs of (echo round trip, STEP request to a paused stepper), so
    both see the same host. The stepper reports its own time for each request (from seeing it
    to its ack: the step, its rates, the ring record; SharedSim.serve_s). Returns the medians
    [s] of the STEP round trip, the echo and the stepper's work, and the median of the per-pair
    excess STEP - echo - work (what the wake-ups and the request protocol add)."""
    echo = _Echo()
    sh, proc = _start(dt=0.002, rtf=1.0, paused=True)
    try:
        rows = []
        for i in range(n + 20):
            rt = echo.round_trip_s()
            t = time.perf_counter()
            assert sh.request(S.Op.STEP) == 0
            rows.append((time.perf_counter() - t, rt, sh.serve_s))
        a = np.array(rows[20:])
        assert np.all(a[:, 2] > 0)
        step, rt, work = np.median(a, axis=0)
        return float(step), float(rt), float(work), float(np.median(a[:, 0] - a[:, 1] - a[:, 2]))
    finally:
        _stop(sh, proc)
        echo.close()


def test_a_paused_stepper_answers_a_request_within_a_wake_up():
    """Lockstep latency: a STEP request to a paused stepper is acknowledged through the pipes
    in well under the old 0.3-ms polling period (median of 200 round trips). On a slow host it
    is judged against the same run's floor, measured interleaved with the requests: two
    wake-ups (a pipe round trip to an echoing process) plus the stepper's own time for it (as
    it reports it), plus at most 0.2 ms (median of the per-request excess). A polling stepper
    adds half its period on average to every request. Up to three tries: a host that stalls one
    try does not decide the test, a stepper that is slow in all three does."""
    for attempt in range(3):
        step, rt, work, excess = _step_latency_try()
        print(f"try {attempt + 1}: STEP round trip median {step * 1e6:.0f} us; floor: pipe round "
              f"trip {rt * 1e6:.0f} us, step work {work * 1e6:.0f} us; excess median {excess * 1e6:.0f} us")
        if step < 300e-6 or excess < 200e-6:
            return
    pytest.fail(f"STEP round trip median {step * 1e6:.0f} us, {excess * 1e6:.0f} us above the same "
                "run's floor (pipe round trip + step work) in three tries (allowed: 300 us, or 200 us "
                "above the floor)")
