"""The lockstep floor of ``benchmarks/node.py``: the cheapest rclpy node with sim_node's lockstep interfaces.

    python benchmarks/_rclpy_echo.py --ros-args -r __ns:=/some_ns

A node named ``sim_node`` with the same QoS (reliable, keep-last 10, volatile) that does no
simulation: its ``~/step`` (std_srvs/Trigger) publishes one nav_msgs/Odometry on ``odom`` and
answers; every std_msgs/Float64MultiArray on ``fin_cmd`` publishes one Odometry. One process,
one SingleThreadedExecutor, as ``rclpy.spin`` runs it. The round trips a client measures against
it are what rclpy and the middleware cost on this host, so that sim_node's lockstep figures can be
judged against a floor measured in the same run.
"""
from __future__ import annotations

import sys

import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger


class EchoNode(Node):
    """Publishes one Odometry per ``~/step`` call or ``fin_cmd`` message; nothing else."""

    def __init__(self) -> None:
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
    rclpy.init(args=args)
    node = EchoNode()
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
