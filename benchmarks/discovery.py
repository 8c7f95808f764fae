"""DDS discovery on this host: how long a new process's publisher takes to be seen (issue #15).

    python benchmarks/discovery.py [--repeats 10] [--age-s 0.3] [--json out.json]

sim_node's start-up to the first odometry a subscriber receives (benchmarks/node.py ``startup_s``)
contains the time the subscriber's process needs to discover the node's participant and its
publisher. This measures that part alone, with no hsv_rom_sim code in the new process: a node in
this process, created ``--age-s`` before each launch (0.3 s as in node.py; a long-running graph
is older), waits for a plain rclpy publisher of a new ``python -c`` process on a fresh topic;
per launch the seconds from the launch until ``count_publishers`` > 0 (the new process's own
imports and rclpy.init included: ``probe_ready_s`` is when its publisher existed, by its own
clock). ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST here, as in the suite.

Reports ``discovery_s`` (each launch), its median, and how many launches took over 1.5 s.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

CHILD = """
import sys, time
t0 = time.perf_counter()
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("discovery_probe")
pub = node.create_publisher(String, sys.argv[1], 10)
print(f"ready {time.perf_counter() - t0:.3f}", flush=True)
time.sleep(float(sys.argv[2]))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--age-s", type=float, default=0.3, help="age of this process's node at each launch [s]")
    ap.add_argument("--timeout-s", type=float, default=10.0)
    ap.add_argument("--json")
    a = ap.parse_args()
    for name, v, lo in (("--repeats", a.repeats, 1), ("--age-s", a.age_s, 0.0), ("--timeout-s", a.timeout_s, 0.5)):
        if not v >= lo:
            raise SystemExit(f"{name}: must be >= {lo}, got {v}")
    os.environ.setdefault("ROS_DOMAIN_ID", str(181 + os.getpid() % 20))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    out: list[float] = []
    ready: list[float] = []
    for k in range(a.repeats):
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node(f"discovery_bench_{os.getpid()}", context=ctx)
        try:
            time.sleep(a.age_s)
            topic = f"/discovery_bench_{os.getpid()}_{k}"
            t0 = time.perf_counter()
            p = subprocess.Popen([sys.executable, "-c", CHILD, topic, str(a.timeout_s)], stdout=subprocess.PIPE,
                                 text=True)
            while node.count_publishers(topic) == 0 and time.perf_counter() - t0 < a.timeout_s:
                time.sleep(0.002)
            out.append(time.perf_counter() - t0 if node.count_publishers(topic) else float("nan"))
            p.kill()
            line = p.communicate()[0].split()
            ready.append(float(line[1]) if len(line) > 1 else float("nan"))
        finally:
            node.destroy_node()
            rclpy.shutdown(context=ctx)
        print(f"launch {k}: publisher seen after {out[-1]:.3f} s (its process ready after {ready[-1]:.3f} s)",
              flush=True)
    res = {"discovery_s": out, "probe_ready_s": ready, "discovery_s_median": float(np.nanmedian(out)),
           "launches_over_1_5_s": int(np.sum(np.asarray(out) > 1.5)), "repeats": a.repeats, "age_s": a.age_s,
           "discovery_range": os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}
    print(f"discovery_s median {res['discovery_s_median']:.3f} s, {res['launches_over_1_5_s']} of {a.repeats} "
          f"launches over 1.5 s ({res['discovery_range']})")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
