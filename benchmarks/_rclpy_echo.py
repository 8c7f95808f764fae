"""The lockstep floor of ``benchmarks/node.py``: the cheapest rclpy node with sim_node's lockstep interfaces.

    python benchmarks/_rclpy_echo.py [--stream-hz F] --ros-args -r __ns:=/some_ns

A node named ``sim_node`` with the same QoS (reliable, keep-last 10, volatile) that does no
simulation: its ``~/step`` (std_srvs/Trigger) publishes one nav_msgs/Odometry on ``odom`` and
answers; every std_msgs/Float64MultiArray on ``fin_cmd`` publishes one Odometry. One process,
one SingleThreadedExecutor, as ``rclpy.spin`` runs it. The round trips a client measures against
it are what rclpy and the middleware cost on this host, so that sim_node's lockstep figures can be
judged against a floor measured in the same run. With ``--stream-hz F`` it also publishes an
Odometry F times a second from the start (as sim_node does at its publish rate): the start-up
floor, launch to the first odometry a waiting subscriber receives.
"""
from __future__ import annotations

import argparse
import sys

import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger


class EchoNode(Node):
    """Publishes one Odometry per ``~/step`` call or ``fin_cmd`` message; nothing else."""

    def __init__(self, stream_hz: float = 0.0) -> None:
        super().__init__("sim_node")
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.pub = self.create_publisher(Odometry, "odom", qos)
        self.msg = Odometry()
        self.msg.header.frame_id = "world"
        self.k = 0
        self.create_service(Trigger, "~/step", self._on_step)
        self.create_subscription(Float64MultiArray, "fin_cmd", self._on_cmd,
                                 QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                                            reliability=ReliabilityPolicy.RELIABLE))
        if stream_hz > 0:
            self.create_timer(1.0 / stream_hz, self._publish)

    def _publish(self) -> None:
        self.k += 1
        self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(self.k * 1_000_000, 1_000_000_000)
        self.pub.publish(self.msg)

    def _on_step(self, req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self._publish()
        res.success = True
        return res

    def _on_cmd(self, msg: Float64MultiArray) -> None:
        self._publish()


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    ap = argparse.ArgumentParser(description="the rclpy floor of benchmarks/node.py")
    ap.add_argument("--stream-hz", type=float, default=0.0, help="also publish Odometry at this rate (Hz)")
    a = ap.parse_args(remove_ros_args(argv)[1:])
    if not 0.0 <= a.stream_hz <= 10_000.0:
        ap.error(f"--stream-hz {a.stream_hz}: must be in [0, 10000] Hz")
    rclpy.init(args=argv)
    node = EchoNode(a.stream_hz)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
