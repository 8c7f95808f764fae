"""sim_node timing: 500 Hz and 1 kHz on the shipped model against the host's own floor.

    python benchmarks/node.py --json out.json [--seconds 60] [--no-consumer]

For each step rate it first runs the floor (the stepper's own sleep-until pacing with no model
and no ROS, :func:`hsv_rom_sim.realtime.sched.floor_loop`) for ``--seconds``, then sim_node
(the full node: stepping process, rclpy process publishing at 100 Hz, a consumer subscribed to
odom/imu/fin_state/modal_states in this process) for ``--seconds`` of sim time, and reads the
stepper's per-step timing log:

- step_us_p50/p99: compute time of one step (actuator, RK4 of the ROM, envelope) [us];
- lateness_us_p50/p90/p99: step start minus its deadline on the absolute schedule [us];
- missed_steps: schedule slots abandoned (never executed) beyond the catch-up bound;
- rtf: sim time / wall time of the whole run (first deadline to last step);
- floor_lateness_us_p50/p90/p99: the same for the bare loop.
Then ``rtf_max``: sim_node as fast as possible (real_time_factor 0) at the default 500 Hz.
``consumer_received`` counts the states the in-process subscriber got (6001 expected per minute).
``--priority N`` runs the stepper and the floor loop under SCHED_FIFO N (needs CAP_SYS_NICE).
The floor loop asks for the same unprivileged low-latency settings as the stepper (1 ns timer
slack, the node's default 100 us scheduler slice), so both are paced alike.

Start-up and lockstep (issue #15):

- startup_s: launch of ``sim_node`` (the console script, as ``ros2 run`` runs it) to the first
  odometry received here, median of 5 cold-process starts with the kernel cache warm;
  startup_first_s: the same with an empty cache (the first start after installation compiles);
  startup_ready_s: launch to sim_node's own "| running" line (its first state published; from the
  stamp rcutils writes on that line), median of the same 5 starts: the node's part of startup_s;
  startup_floor_s: launch to the first odometry received from benchmarks/_rclpy_echo.py, a
  Python rclpy node streaming odometry at 100 Hz from its start, median of 5: the floor of
  launching any Python rclpy publisher here. The subscriber's participant exists before each
  launch, as an engineer's ``ros2 topic echo`` would; with Fast DDS a fraction of the starts
  then match only at that participant's next periodic discovery resend (~3.6 s after it was
  made, ~3.3 s after the launch here; the floor node too), so startup_s is bimodal: startup_runs_s and
  startup_floor_runs_s keep every start; startup_quick_discovery_s: the 5 starts again from a new
  process whose participant announces every 0.5 s (config/fastdds_quick_discovery.xml, given to
  the waiting subscriber only: the node runs as shipped);
- lockstep_step_ms_p50: one ``~/step`` round trip (request, step, state published, response, and
  the new odometry received here), median of 500, shipped model, a lockstep node
  (``step_on_command``: stepped in its own process, realtime/inline.py);
  lockstep_step_paused_ms_p50: the same to a real-time node started paused (``start_paused``),
  whose steps go to its stepping process and back through two pipe wake-ups;
- lockstep_rtf_1khz: a controller in the loop at 1 kHz: every step this process publishes a fin
  command, the lockstep node advances one step, and this process receives the new
  state before it sends the next command; sim time over wall time of 3,000 such steps (the same
  node, after its ~/step round trips);
- lockstep_floor_step_ms_p50, lockstep_floor_rtf_1khz (and their p90/p99/loop keys): the first two
  measurements against benchmarks/_rclpy_echo.py, an rclpy node with the same interfaces and QoS
  that simulates nothing (one Odometry per request or command): what rclpy and the middleware
  cost on this host in this run; lockstep_step_over_floor and lockstep_rtf_1khz_over_floor are
  sim_node's figures over that floor.

Targets (issue #6): missed_steps 0 and |rtf - 1| <= 0.002 at both rates, step_us_p99 <= 10% of
the period at 1 kHz, lateness_us_p90 <= 2 x floor p90 + 100 us, rtf_max >= 20; (issue #15)
startup_s <= 1.5, lockstep_step_ms_p50 <= 0.7, lockstep_rtf_1khz >= 1. The host is shared and
pauses processes (up to ~150 ms); compare lateness only with the floor of the same run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from hsv_rom_sim.realtime.sched import floor_loop  # noqa: E402


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if a.size else float("nan")


class Consumer:
    """A subscriber to the node's state topics (the load a real consumer adds)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, JointState
        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("bench_consumer", context=self.ctx)
        self.count = {"/odom": 0, "/imu": 0, "/fin_state": 0, "/modal_states": 0}
        for t, cls in (("/odom", Odometry), ("/imu", Imu), ("/fin_state", JointState),
                       ("/modal_states", JointState)):
            self.node.create_subscription(cls, t, lambda m, t=t: self._inc(t), 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.stop = False
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _inc(self, t: str) -> None:
        self.count[t] += 1

    def _spin(self) -> None:
        while not self.stop and self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:   # noqa: BLE001
                break

    def reset(self) -> None:
        for k in self.count:
            self.count[k] = 0

    def close(self) -> None:
        self.stop = True
        self.th.join(timeout=5)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def run_node(rate_hz: float, sim_seconds: float, rtf: float, tmp: Path, tag: str, priority: int = 0) -> dict:
    log = tmp / f"timing_{tag}.npz"
    cmd = [sys.executable, "-m", "hsv_rom_sim.ros.sim_node", "--ros-args",
           "-p", f"step_rate_hz:={float(rate_hz)}", "-p", "publish_rate_hz:=100.0",
           "-p", f"real_time_factor:={float(rtf)}", "-p", f"duration_s:={float(sim_seconds)}",
           "-p", f"timing_log:={log}", "-p", f"stepper_priority:={priority if rtf > 0 else 0}"]
    t0 = time.monotonic()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=sim_seconds / max(rtf, 1.0) * 3 + 120)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        raise RuntimeError(f"sim_node failed ({p.returncode}):\n{p.stdout[-3000:]}{p.stderr[-3000:]}")
    d = np.load(log)
    su, late = d["step_us"], d["lateness_us"]
    run_s = (int(d["last_step_ns"]) - int(d["run_start_ns"])) * 1e-9
    K = int(d["final_k"])
    return {"step_us_p50": _pct(su, 50), "step_us_p99": _pct(su, 99), "step_us_max": float(su.max()),
            "lateness_us_p50": _pct(late, 50), "lateness_us_p90": _pct(late, 90),
            "lateness_us_p99": _pct(late, 99), "lateness_us_max": float(late.max()),
            "missed_steps": int(d["missed_steps"]), "overruns": int(d["overruns"]), "steps": K,
            "rtf": K * float(d["dt"]) / run_s if run_s > 0 else float("nan"), "process_wall_s": wall}


class Client:
    """This process's rclpy node for the start-up and lockstep figures (its own namespace)."""

    def __init__(self, ns: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from nav_msgs.msg import Odometry
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.rclpy, self.ns = rclpy, ns
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("bench_client", namespace=ns + "_client", context=self.ctx)
        self.qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.odom_t: list[float] = []
        self.odom_n = 0
        self.node.create_subscription(Odometry, f"{ns}/odom", self._on_odom, self.qos)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _on_odom(self, msg) -> None:
        self.odom_n += 1
        self.odom_t.append(time.perf_counter())

    def spin_until(self, cond, timeout: float) -> bool:
        end = time.perf_counter() + timeout
        while not cond():
            if time.perf_counter() > end:
                return False
            self.ex.spin_once(timeout_sec=min(0.05, max(0.0, end - time.perf_counter())))
        return True

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def _launch(ns: str, params: list[str], env: dict | None = None, floor: bool = False,
            log: Any = None, stream_hz: float = 0.0) -> subprocess.Popen:
    """sim_node in namespace ``ns`` (or, with ``floor``, benchmarks/_rclpy_echo.py in its place,
    publishing odometry at ``stream_hz`` if > 0); its output to ``log`` (an open file) or nowhere."""
    exe = Path(sys.executable).parent / "sim_node"                 # the console script (ros2 run)
    if floor:
        cmd = [sys.executable, str(Path(__file__).with_name("_rclpy_echo.py"))]
        cmd += [f"--stream-hz={stream_hz:g}"] if stream_hz > 0 else []
    else:
        cmd = ([str(exe)] if exe.exists() else [sys.executable, "-m", "hsv_rom_sim.ros.sim_node"])
    cmd += ["--ros-args", "-r", f"__ns:={ns}", "-r", "/clock:=clock"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.Popen(cmd, stdout=log if log is not None else subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            env=env or os.environ.copy(), start_new_session=True)


def stop_process(p: subprocess.Popen) -> None:
    """SIGINT, then SIGKILL after 30 s (a launched node)."""
    import signal
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
    try:
        p.wait(30)
    except subprocess.TimeoutExpired:
        p.kill()


#: the words of sim_node's start-up line once its first state is published (``... | running``)
_READY = re.compile(r"\[INFO\] \[(\d+\.\d+)\] \[[^\]]*sim_node\]: .*\| running")


def ready_time(log_text: str) -> float | None:
    """The wall-clock time (s since the epoch, rcutils' stamp) of sim_node's "| running" line."""
    m = _READY.search(log_text)
    return float(m.group(1)) if m else None


def measure_startup(repeats: int, cold: bool, floor: bool = False) -> dict[str, list[float]]:
    """Per start: ``received`` (s from launch to the first odometry received here) and, for
    sim_node, ``ready`` (s from launch to its "| running" line: its first state published, if a
    subscriber is matched by then). ``floor``: benchmarks/_rclpy_echo.py streaming odometry at
    100 Hz in its place (no ``ready``): what launching a Python rclpy publisher and the
    middleware's discovery cost on this host (see the module docstring)."""
    out: dict[str, list[float]] = {"received": [], "ready": []}
    for k in range(repeats):
        ns = f"/bench_start_{os.getpid()}_{int(cold)}{'f' if floor else ''}_{k}"
        cli = Client(ns)
        env = os.environ.copy()
        td = tempfile.TemporaryDirectory() if cold else None
        if td is not None:
            env["NUMBA_CACHE_DIR"] = td.name                      # an empty kernel cache
        try:
            with tempfile.TemporaryFile("w+") as log:
                cli.spin_until(lambda: False, 0.3)                # this node is known before the launch
                t0, w0 = time.perf_counter(), time.time()
                p = _launch(ns, [], env, floor=floor, log=log, stream_hz=100.0)
                ok = cli.spin_until(lambda: cli.odom_n > 0, 120)
                out["received"].append(cli.odom_t[0] - t0 if ok else float("nan"))
                stop_process(p)
                log.seek(0)
                w_ready = ready_time(log.read())
            if not floor:
                out["ready"].append(w_ready - w0 if w_ready is not None else float("nan"))
        finally:
            cli.close()
            if td is not None:
                td.cleanup()
    return out


def startup_with_quick_discovery() -> dict:
    """The 5 warm starts again from a new process whose participant (the waiting subscriber)
    announces every 0.5 s (config/fastdds_quick_discovery.xml; the node's own settings do not
    change): its ``startup_s`` and ``startup_runs_s``."""
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "quick.json"
        env = {**os.environ, "FASTRTPS_DEFAULT_PROFILES_FILE": str(REPO / "config" / "fastdds_quick_discovery.xml")}
        subprocess.run([sys.executable, __file__, "--only", "startup", "--startup-warm-only", "--json", str(out)],
                       env=env, check=True, stdout=subprocess.DEVNULL, timeout=900)
        return json.loads(out.read_text())


def _step_round_trips(cli: Client, ns: str, n_step: int) -> np.ndarray:
    """``n_step`` ~/step round trips (ms) to the node in ``ns``, each until the response and the
    new odometry are both here (20 more first, not kept)."""
    from std_srvs.srv import Trigger
    srv = cli.node.create_client(Trigger, f"{ns}/sim_node/step")
    assert srv.wait_for_service(timeout_sec=120), "sim_node did not come up"
    rt = []
    for _ in range(n_step + 20):
        n0 = cli.odom_n
        t = time.perf_counter()
        fut = srv.call_async(Trigger.Request())
        cli.spin_until(lambda: fut.done() and cli.odom_n > n0, 10)
        rt.append(time.perf_counter() - t)
    return np.array(rt[20:]) * 1e3


def measure_lockstep(n_step: int = 500, n_loop: int = 3000, floor: bool = False) -> dict:
    """~/step round trips (ms) and the 1-kHz controller-in-the-loop real-time factor of a
    lockstep node (``step_on_command``), then ~/step round trips of a paused real-time node
    (``start_paused``: its stepping process); with ``floor``, the first two against
    benchmarks/_rclpy_echo.py (keys ``lockstep_floor_*``)."""
    from std_msgs.msg import Float64MultiArray
    res: dict = {}
    tag = "floor_" if floor else ""
    ns = f"/bench_loop_{tag}{os.getpid()}"
    cli = Client(ns)
    p = _launch(ns, ["step_on_command:=true", "step_rate_hz:=1000.0", "fin_cmd_mode:=trim_offset"], floor=floor)
    try:
        pub = cli.node.create_publisher(Float64MultiArray, f"{ns}/fin_cmd", cli.qos)
        assert cli.spin_until(lambda: pub.get_subscription_count() > 0, 120), "sim_node did not come up"
        cli.spin_until(lambda: False, 0.5)
        rt_ms = _step_round_trips(cli, ns, n_step)
        res.update({f"lockstep_{tag}step_ms_p50": _pct(rt_ms, 50), f"lockstep_{tag}step_ms_p90": _pct(rt_ms, 90),
                    f"lockstep_{tag}step_ms_p99": _pct(rt_ms, 99)})
        msg = Float64MultiArray(data=[0.0] * 4)
        per = []
        t_start = time.perf_counter()
        for k in range(n_loop):
            n0 = cli.odom_n
            t = time.perf_counter()
            msg.data = [0.001 * np.sin(0.01 * k)] * 4               # a controller's output
            pub.publish(msg)
            if not cli.spin_until(lambda: cli.odom_n > n0, 10):
                raise RuntimeError(f"no state after command {k}")
            per.append(time.perf_counter() - t)
        wall = time.perf_counter() - t_start
        per_ms = np.array(per) * 1e3
        res.update({f"lockstep_{tag}rtf_1khz": n_loop * 1e-3 / wall, f"lockstep_{tag}loop_ms_p50": _pct(per_ms, 50),
                    f"lockstep_{tag}loop_ms_p99": _pct(per_ms, 99), f"lockstep_{tag}loop_steps": n_loop})
    finally:
        stop_process(p)
        cli.close()
    if floor:
        return res
    ns = f"/bench_lock_{os.getpid()}"
    cli = Client(ns)
    p = _launch(ns, ["start_paused:=true", "step_rate_hz:=1000.0"])
    try:
        rt_ms = _step_round_trips(cli, ns, n_step)
        res.update({"lockstep_step_paused_ms_p50": _pct(rt_ms, 50), "lockstep_step_paused_ms_p90": _pct(rt_ms, 90),
                    "lockstep_step_paused_ms_p99": _pct(rt_ms, 99)})
    finally:
        stop_process(p)
        cli.close()
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each run (default 60)")
    ap.add_argument("--rates", type=float, nargs="+", default=[500.0, 1000.0])
    ap.add_argument("--no-consumer", action="store_true", help="no subscriber in this process")
    ap.add_argument("--priority", type=int, default=0,
                    help="SCHED_FIFO priority for the stepper and the floor loop (0 = normal scheduling)")
    ap.add_argument("--only", choices=["startup", "lockstep", "timing"], nargs="+",
                    help="run only these parts (default: all)")
    ap.add_argument("--startup-warm-only", action="store_true",
                    help="start-up: only the 5 starts with a warm cache (no empty-cache start, no floor)")
    a = ap.parse_args(argv)
    parts = set(a.only or ["startup", "lockstep", "timing"])
    # a domain of its own, above the 1-200 the test suite draws from, so no other run's /odom counts
    os.environ.setdefault("ROS_DOMAIN_ID", str(201 + os.getpid() % 30))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from hsv_rom_sim.rom.model_file import default_model_path
    res: dict = {"seconds": a.seconds, "model": str(default_model_path().name), "priority": a.priority,
                 "host": {"cpus": os.cpu_count(), "platform": platform.platform(),
                          "python": platform.python_version(), "loadavg_start": os.getloadavg()},
                 "rates": {}}
    if "startup" in parts:
        print("start-up: 1 start with an empty kernel cache, then 5 with the cache warm ...", flush=True)
        first = {"received": [float("nan")]} if a.startup_warm_only else measure_startup(1, cold=True)
        warm = measure_startup(5, cold=False)
        res.update({"startup_first_s": first["received"][0], "startup_s": float(np.median(warm["received"])),
                    "startup_runs_s": warm["received"], "startup_ready_s": float(np.median(warm["ready"])),
                    "startup_ready_runs_s": warm["ready"],
                    "subscriber_profile": os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")})
        if not a.startup_warm_only:
            print("start-up floor: 5 starts of benchmarks/_rclpy_echo.py streaming odometry ...", flush=True)
            fl = measure_startup(5, cold=False, floor=True)
            res.update({"startup_floor_s": float(np.median(fl["received"])), "startup_floor_runs_s": fl["received"]})
            print("start-up, this process's participant with config/fastdds_quick_discovery.xml ...", flush=True)
            q = startup_with_quick_discovery()
            res.update({"startup_quick_discovery_s": q["startup_s"],
                        "startup_quick_discovery_runs_s": q["startup_runs_s"]})
    if "lockstep" in parts:
        print("lockstep: ~/step round trips, then a 1-kHz controller loop ...", flush=True)
        res.update(measure_lockstep())
        print("lockstep floor: the same against benchmarks/_rclpy_echo.py ...", flush=True)
        res.update(measure_lockstep(floor=True))
        res["lockstep_step_over_floor"] = res["lockstep_step_ms_p50"] / res["lockstep_floor_step_ms_p50"]
        res["lockstep_rtf_1khz_over_floor"] = res["lockstep_rtf_1khz"] / res["lockstep_floor_rtf_1khz"]
    consumer = None if (a.no_consumer or "timing" not in parts) else Consumer()
    try:
        with tempfile.TemporaryDirectory() as td:
            tmp = Path(td)
            for rate in (a.rates if "timing" in parts else []):
                print(f"floor  {rate:6.0f} Hz for {a.seconds:g} s ...", flush=True)
                fl = floor_loop(rate, a.seconds, priority=a.priority)
                print(f"node   {rate:6.0f} Hz for {a.seconds:g} s ...", flush=True)
                if consumer:
                    consumer.reset()
                r = run_node(rate, a.seconds, 1.0, tmp, f"{rate:g}", a.priority)
                fl_late = fl["lateness_us"]
                r.update({"floor_lateness_us_p50": _pct(fl_late, 50), "floor_lateness_us_p90": _pct(fl_late, 90),
                          "floor_lateness_us_p99": _pct(fl_late, 99), "floor_missed_steps": fl["missed_steps"]})
                if consumer:
                    r["consumer_received"] = dict(consumer.count)
                res["rates"][f"{rate:g}"] = r
            if "timing" in parts:
                afap_s = max(10.0, 5.0 * a.seconds)
                print(f"node   as fast as possible at 500 Hz for {afap_s:g} s of sim time ...", flush=True)
                m = run_node(500.0, afap_s, 0.0, tmp, "afap")
                res["rtf_max"] = m["rtf"]
                res["afap"] = {"step_us_p50": m["step_us_p50"], "step_us_p99": m["step_us_p99"],
                               "steps": m["steps"]}
    finally:
        if consumer:
            consumer.close()
    res["host"]["loadavg_end"] = os.getloadavg()
    # targets
    tg = {}
    for key, r in res["rates"].items():
        rate = float(key)
        tg[f"{key}_missed_steps_0"] = r["missed_steps"] == 0
        tg[f"{key}_rtf_within_0.002"] = abs(r["rtf"] - 1.0) <= 0.002
        tg[f"{key}_lateness_p90_le_2floor_plus_100us"] = r["lateness_us_p90"] <= 2 * r["floor_lateness_us_p90"] + 100
        if rate == 1000.0:
            tg["1000_step_p99_le_10pct_period"] = r["step_us_p99"] <= 0.1 * 1e6 / rate
    if "rtf_max" in res:
        tg["rtf_max_ge_20"] = res["rtf_max"] >= 20
    if "startup_s" in res:
        tg["startup_s_le_1.5"] = res["startup_s"] <= 1.5
    if "lockstep_step_ms_p50" in res:
        tg["lockstep_step_ms_p50_le_0.7"] = res["lockstep_step_ms_p50"] <= 0.7
        tg["lockstep_rtf_1khz_ge_1"] = res["lockstep_rtf_1khz"] >= 1.0
    res["targets"] = tg
    # table
    cols = ["step_us_p50", "step_us_p99", "lateness_us_p50", "lateness_us_p90", "lateness_us_p99",
            "floor_lateness_us_p50", "floor_lateness_us_p90", "floor_lateness_us_p99", "missed_steps",
            "overruns", "rtf"]
    print()
    print(f"{'':24s}" + "".join(f"{k + ' Hz':>14s}" for k in res["rates"]))
    for c in cols:
        row = "".join(f"{res['rates'][k][c]:14.4f}" if c == "rtf" else f"{res['rates'][k][c]:14.1f}"
                      for k in res["rates"])
        print(f"{c:24s}{row}")
    if "rtf_max" in res:
        print(f"{'rtf_max (500 Hz, AFAP)':24s}{res['rtf_max']:14.1f}")
    for k in ("startup_s", "startup_first_s", "startup_ready_s", "startup_floor_s", "startup_quick_discovery_s",
              "lockstep_step_ms_p50", "lockstep_step_ms_p99", "lockstep_step_paused_ms_p50",
              "lockstep_step_paused_ms_p99", "lockstep_rtf_1khz", "lockstep_loop_ms_p50", "lockstep_loop_ms_p99",
              "lockstep_floor_step_ms_p50", "lockstep_floor_step_ms_p99", "lockstep_floor_rtf_1khz",
              "lockstep_floor_loop_ms_p50", "lockstep_step_over_floor", "lockstep_rtf_1khz_over_floor"):
        if k in res:
            print(f"{k:30s}{res[k]:14.3f}")
    print(f"load average start/end: {res['host']['loadavg_start']} / {res['host']['loadavg_end']}")
    print("targets: " + ", ".join(f"{k} {'ok' if v else 'MISSED'}" for k, v in tg.items()))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
