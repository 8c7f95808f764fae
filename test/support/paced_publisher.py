"""The transport floor of a timing test: an ideal 100-Hz publisher in its own process.

    python paced_publisher.py TOPIC N PERIOD_NS [PRIORITY] [--ros-args ...]

Publishes N sensor_msgs/JointState on TOPIC (reliable, depth 1000) at t0 + k PERIOD_NS, paced as
replay_node paces (sleep to 1 ms before the deadline, then spin; SCHED_FIFO PRIORITY where
permitted), with nothing else to do: no bag, no decoding. What a subscriber measures from it is
what this host and its DDS deliver at best in the same run, against which a replay's timing is
judged when the host itself cannot deliver the figure (test_replay.py). Prints one JSON line:
``{"realtime": bool, "published": N}``.
"""
from __future__ import annotations

import json
import os
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState


def main() -> int:
    args = remove_ros_args(sys.argv)
    topic, n, period_ns = args[1], int(args[2]), int(args[3])
    priority = int(args[4]) if len(args) > 4 else 10
    realtime = False
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            realtime = True
        except (AttributeError, OSError):
            pass
    rclpy.init(args=sys.argv)
    node = rclpy.create_node(f"paced_publisher_{os.getpid()}")
    pub = node.create_publisher(JointState, topic, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    end = time.monotonic() + 20
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)
    time.sleep(0.5)                                  # as the replay it is the floor of: matched, --delay 0.5
    perf = time.perf_counter_ns
    t0 = perf() + 2_000_000
    msgs = []
    for k in range(n):
        m = JointState(name=["eta1", "eta2"], position=[float(k), 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
        msgs.append(m)
    for k, m in enumerate(msgs):
        deadline = t0 + k * period_ns
        now = perf()
        if deadline - now > 1_000_000:
            time.sleep((deadline - now - 1_000_000) * 1e-9)
        while perf() < deadline:
            pass
        pub.publish(m)
    time.sleep(0.5)                                  # the last messages delivered (reliable)
    print(json.dumps({"realtime": realtime, "published": n}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
