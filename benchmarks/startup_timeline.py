"""Where sim_node's start-up goes: a timeline from launch to the first odometry received.

    python benchmarks/startup_timeline.py [--repeats 5] [--json out.json] [--talker-delays 0 0.3]

Each start is launched like ``benchmarks/node.py``'s ``startup_s`` (a listener in this process,
subscribed before the launch, in a domain of its own), but through this file, which runs the
console script's code (hsv_rom_sim.ros.entry.sim_node) with time stamps (CLOCK_MONOTONIC,
shared by all processes) at each stage, in the node and in the stepping process:

    launch             this process calls Popen
    proc_start         the node's interpreter runs its first line
    stepper_spawned    the stepping process started (entry.early_stepper)
    participant_made   rclpy initialised and the DDS participant made (entry.early_participant)
    imports_done       hsv_rom_sim.ros.sim_node imported (rclpy, messages, numpy, the package)
    rclpy_init         rclpy.init returned in main (the code before issue 15: no early participant)
    node_created       rclpy's Node constructed (parameters not yet declared)
    params_declared    the typed parameters declared and validated
    dynamics_loaded    the numpy dynamics loaded in the node (model file)
    publishers_made    odom & co created (the DDS writers exist from here)
    stepper_configured the configuration sent to the stepping process
    stepper_ready      the stepper's first record in shared memory (wait_ready returned)
    setup_done         SimNode constructed ("running" logged)
    first_publish      the first odometry written by the node
    node_sees_match    the node's odom writer first counts a subscriber (polled every 1 ms)
    listener_sees_node  this process's graph first lists the launched node (its participant and
                       its ros_discovery_info known here)
    listener_sees_match this process's odom reader first counts a publisher
    first_receipt      this process receives the first odometry
  and in the stepping process:
    s_proc_start, s_imports_done, s_kernels_warm (numba cache loaded), s_config_read,
    s_dynamics_loaded, s_running (first record written)

The floor, interleaved with the node's starts: a trivial rclpy talker (its own process, the same
QoS, publishing odometry at 100 Hz from the moment its publisher exists) launched the same way to
the same listener, once per ``--talker-delays`` value (its rclpy.init that much later; 0.3 s puts
its participant about where sim_node's was before issue 15). Quote medians; the host is shared.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

_OUT = sys.stdout


def _stamp(name: str) -> None:
    _OUT.write(f"@@T {name} {time.monotonic():.6f}\n")
    _OUT.flush()


# ---------------------------------------------------------------------------------- node side
def _node_main(argv: list[str]) -> int:
    _stamp("proc_start")
    from hsv_rom_sim.ros import entry
    import hsv_rom_sim.realtime.spawn as spawn_mod
    real_popen = spawn_mod.subprocess.Popen

    def popen(cmd, *a, **k):                     # the stepping process through this file too
        i = cmd.index("hsv_rom_sim.realtime")
        cmd = [cmd[0], __file__, "--stepper"] + cmd[i + 1:]
        return real_popen(cmd, *a, **k)

    spawn_mod.subprocess.Popen = popen           # type: ignore[assignment]
    entry.quiet_signals()                        # what entry.sim_node does, stamped
    stepper = entry.early_stepper()
    spawn_mod.subprocess.Popen = real_popen      # type: ignore[assignment]
    _stamp("stepper_spawned")
    boot = None
    if hasattr(entry, "early_participant"):      # (absent before issue 15's change)
        boot = entry.early_participant([sys.argv[0]] + argv)
        _stamp("participant_made")
    import hsv_rom_sim.ros.sim_node as sn
    _stamp("imports_done")
    import rclpy
    from rclpy.node import Node
    real_init = rclpy.init

    def init(*a, **k):
        r = real_init(*a, **k)
        _stamp("rclpy_init")
        return r

    sn.rclpy.init = init                         # type: ignore[assignment]
    real_node_init = Node.__init__

    def node_init(self, *a, **k):
        real_node_init(self, *a, **k)
        _stamp("node_created")

    Node.__init__ = node_init                    # type: ignore[method-assign]

    def after(obj, name, label, first_only=True):
        real = getattr(obj, name)
        seen = [False]

        def f(*a, **k):
            r = real(*a, **k)
            if not (first_only and seen[0]):
                seen[0] = True
                _stamp(label)
            return r
        setattr(obj, name, f)

    def before(obj, name, label):
        real = getattr(obj, name)
        seen = [False]

        def f(*a, **k):
            if not seen[0]:
                seen[0] = True
                _stamp(label)
            return real(*a, **k)
        setattr(obj, name, f)

    after(sn.SimNode, "_declare_parameters", "params_declared")
    after(sn, "load_dynamics", "dynamics_loaded")
    after(sn.StepperProcess, "configure", "stepper_configured")
    after(sn, "wait_ready", "stepper_ready")

    real_make = sn.SimNode._make_publishers

    def make_publishers(self):
        real_make(self)
        _stamp("publishers_made")
        pub = self.pub_odom

        def poll():
            while True:
                try:
                    if pub.get_subscription_count() > 0:
                        _stamp("node_sees_match")
                        return
                except Exception:   # noqa: BLE001
                    return
                time.sleep(0.001)
        threading.Thread(target=poll, daemon=True).start()

    sn.SimNode._make_publishers = make_publishers     # type: ignore[method-assign]
    real_send = sn.SimNode._send
    sent = [False]

    def send(self, pub, msg, now_ns):
        real_send(self, pub, msg, now_ns)
        if not sent[0] and pub is self.pub_odom:
            sent[0] = True
            _stamp("first_publish")

    sn.SimNode._send = send                           # type: ignore[method-assign]
    after(sn.SimNode, "_make_inputs", "setup_done")
    sys.argv = [sys.argv[0]] + argv
    if boot is not None:
        return sn.main(stepper=stepper, boot=boot)
    return sn.main(stepper=stepper)


def _stepper_main(argv: list[str]) -> int:
    _stamp("s_proc_start")
    from hsv_rom_sim.realtime import process, loop
    import hsv_rom_sim.sim.dynamics as dyn_mod
    _stamp("s_imports_done")
    real_warm = process.warm_kernels

    def warm():
        real_warm()
        _stamp("s_kernels_warm")
    process.warm_kernels = warm                       # type: ignore[assignment]
    class Stdin:
        def __init__(self, f):
            self.f = f

        def readline(self):
            r = self.f.readline()
            _stamp("s_config_read")
            return r

        def read(self):
            return self.f.read()
    sys.stdin = Stdin(sys.stdin)                      # type: ignore[assignment]
    real_load = dyn_mod.load_dynamics

    def load(*a, **k):
        r = real_load(*a, **k)
        _stamp("s_dynamics_loaded")
        return r
    dyn_mod.load_dynamics = load                      # type: ignore[assignment]
    real_enter = loop.Stepper.enter_real_time

    def enter(self):
        real_enter(self)
        _stamp("s_running")
    loop.Stepper.enter_real_time = enter              # type: ignore[method-assign]
    return process.main(argv)


def _talker_main(argv: list[str]) -> int:
    """The floor: a trivial rclpy node publishing odometry at 100 Hz from its first moment."""
    _stamp("proc_start")
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    _stamp("imports_done")
    time.sleep(float(os.environ.get("TL_TALKER_DELAY", "0")))   # --talker-delays
    rclpy.init(args=argv)
    _stamp("rclpy_init")
    node = rclpy.create_node("talker")
    _stamp("node_created")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pub = node.create_publisher(Odometry, "odom", qos)
    _stamp("publishers_made")
    msg = Odometry()
    first = [True]

    def tick():
        pub.publish(msg)
        if first[0]:
            first[0] = False
            _stamp("first_publish")
    tick()
    node.create_timer(0.01, tick)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------------------- listener
def one_start(role: str, k: int, prewait: float = 0.3, delay: float = 0.0) -> dict[str, float]:
    from node import Client, stop_process            # benchmarks/node.py's listener and stop
    ns = f"/tl_{role}_{os.getpid()}_{k}"
    cli = Client(ns)
    sub = next(iter(cli.node.subscriptions))
    stamps: dict[str, float] = {}
    try:
        cli.spin_until(lambda: False, prewait)        # as node.py (0.3 s): the listener is up before the launch
        cmd = [sys.executable, __file__, f"--{role}", "--ros-args", "-r", f"__ns:={ns}", "-r", "/clock:=clock"]
        stamps["launch"] = time.monotonic()
        env = {**os.environ, "TL_TALKER_DELAY": str(delay)}
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                             start_new_session=True, env=env)

        def read():
            assert p.stdout is not None
            for line in p.stdout:
                if line.startswith("@@T "):
                    _, name, t = line.split()
                    stamps.setdefault(name, float(t))
        th = threading.Thread(target=read, daemon=True)
        th.start()

        last = [0.0]

        def cond() -> bool:
            now = time.monotonic()
            if "listener_sees_node" not in stamps and now - last[0] > 0.005:
                last[0] = now
                if any(n in ("sim_node", "talker") for n in cli.node.get_node_names()):
                    stamps["listener_sees_node"] = now
            if "listener_sees_match" not in stamps and sub.get_publisher_count() > 0:
                stamps["listener_sees_match"] = now
            return cli.odom_n > 0
        ok = cli.spin_until(cond, 60)
        if ok:
            stamps["first_receipt"] = cli.odom_t[0] - time.perf_counter() + time.monotonic()
        time.sleep(0.2)
        stop_process(p)
        th.join(2)
    finally:
        cli.close()
    t0 = stamps["launch"]
    return {k: v - t0 for k, v in sorted(stamps.items(), key=lambda kv: kv[1])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json")
    ap.add_argument("--talker-delays", type=float, nargs="*", default=[0.0, 0.3],
                    help="one trivial talker per value, its rclpy.init that much later (default 0 0.3: "
                         "the second makes its participant about when sim_node does); none: no floor")
    ap.add_argument("--prewait", type=float, default=0.3,
                    help="the listener's head start before each launch (node.py: 0.3 s)")
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(201 + os.getpid() % 30))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    roles = {"node": ("node", 0.0)}
    roles.update({f"talker_delay_{d:g}": ("talker", d) for d in a.talker_delays})
    runs: dict[str, list[dict[str, float]]] = {r: [] for r in roles}
    for k in range(a.repeats):                        # interleaved: node, talkers, node, talkers ...
        for r, (role, d) in roles.items():
            runs[r].append(one_start(role, k, a.prewait, d))
    import numpy as np
    res: dict = {"runs": runs, "median": {}}
    for r in roles:
        names: list[str] = []
        for run in runs[r]:
            names += [n for n in run if n not in names]
        med = {n: float(np.median([run[n] for run in runs[r] if n in run])) for n in names}
        res["median"][r] = dict(sorted(med.items(), key=lambda kv: kv[1]))
        print(f"\n{r}: median of {a.repeats} (s after launch)   runs")
        for n, v in res["median"][r].items():
            per = " ".join(f"{run.get(n, float('nan')):6.3f}" for run in runs[r])
            print(f"  {n:22s} {v:7.3f}   {per}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--node":
        sys.exit(_node_main(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "--stepper":
        sys.exit(_stepper_main(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "--talker":
        sys.exit(_talker_main(sys.argv[2:]))
    sys.exit(main())
