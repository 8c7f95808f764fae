"""autopilot_node: a three-axis rate damper with attitude hold flying sim_node closed loop.

    ros2 run hsv_rom_sim autopilot_node --ros-args -p attitude_steps:="['theta,1.0,none,1.5']"
    ros2 run hsv_rom_sim autopilot_node --ros-args -p lockstep:=true   # with sim_node step_on_command

The law and its gains are :mod:`hsv_rom_sim.control.autopilot`'s: the gains come from the model
(``model_path``, default the shipped one) linearised at its trim and are logged at start-up.

- in  ``odom`` (nav_msgs/Odometry) or ``imu`` (sensor_msgs/Imu: orientation and angular velocity),
  ``source``; frames as sim_node's ``frame_convention``. ``rate_source`` takes the rate feedback
  (p, q, r) from another of the two: ``imu`` flies on sim_node's measured gyro (its ``imu_gyro_*``
  noise, bias and scale factor) with the attitude from ``odom``. Two messages are joined on their
  stamps: a state is used once both of its step have arrived (sim_node publishes both per state).
- in  ``~/attitude_ref`` geometry_msgs/Vector3Stamped: x = phi, y = theta over trim, z = psi [rad];
  replaces the ``attitude_steps`` schedule from then on.
- out ``fin_cmd`` std_msgs/Float64MultiArray: absolute fin angles [rad] (sim_node's
  ``fin_cmd_mode: absolute``), trim +- ``fin_limit_deg``.

Free-running, a timer at ``rate_hz`` on the node's clock (sim time with ``use_sim_time``) sends the
command for the newest state. With ``lockstep: true`` (sim_node ``step_on_command: true``) every
received state gets one command, a new one every ``sim_step_rate_hz / rate_hz`` states (held
between): exactly :func:`hsv_rom_sim.control.closed_loop.fly_closed_loop`, bit for bit (with
``rate_source: imu``, its ``rate_source="imu"`` with sim_node's ``imu_gyro_*`` and ``sensor_seed``).
The first command is the one for the model's trim, which the simulation starts from. ``duration_s`` > 0:
exit 0 once that much sim time has been flown. Exit codes: 0 done or stopped, 2 bad parameters.
"""
from __future__ import annotations

import sys
import time
from typing import Any, Sequence

import numpy as np
import rclpy
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray

from ..control.autopilot import Autopilot, gains_for
from ..control.closed_loop import parse_steps, references
from ..control.config import AUTOPILOT_PARAMETERS, AutopilotConfig, validate_autopilot_config
from ..frames import (RIGID_STATE_NAMES, enu_flu_quat_to_ned_frd, flu_to_frd, odom_to_rigid_state,
                      quat_to_euler321)
from ..util.validate import ConfigError
from .args import split_ros_args
from .params import coerce_callback, declare_table, given_parameters, int_to_double

__all__ = ["AutopilotNode", "main"]


def _rigid_from_odom(msg: Odometry, convention: str) -> np.ndarray:
    """The rigid states (12,) FRD/NED from sim_node's odometry (frames.odom_to_rigid_state)."""
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    pos = np.array([p.x, p.y, p.z])
    quat = np.array([q.x, q.y, q.z, q.w])
    lin = np.array([tw.linear.x, tw.linear.y, tw.linear.z])
    ang = np.array([tw.angular.x, tw.angular.y, tw.angular.z])
    if convention == "ned":
        return np.concatenate([lin, ang, pos, quat_to_euler321(quat)])
    return odom_to_rigid_state(pos, quat, lin, ang)


def _rigid_from_imu(msg: Imu, convention: str) -> np.ndarray:
    """Rigid states (12,) with only p, q, r and phi, theta, psi filled (what the law reads)."""
    q, w = msg.orientation, msg.angular_velocity
    quat = np.array([q.x, q.y, q.z, q.w])
    ang = np.array([w.x, w.y, w.z])
    x = np.zeros(12)
    if convention == "ned":
        x[3:6], x[9:12] = ang, quat_to_euler321(quat)
    else:
        x[3:6], x[9:12] = flu_to_frd(ang), quat_to_euler321(enu_flu_quat_to_ned_frd(quat))
    return x


class AutopilotNode(Node):
    """Reads the vehicle's state, publishes fin commands (module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("autopilot_node", automatically_declare_parameters_from_overrides=True, **node_kwargs)
        given = given_parameters(self)
        raw = int_to_double(AUTOPILOT_PARAMETERS, given)
        self.cfg: AutopilotConfig = validate_autopilot_config(raw)
        declare_table(self, AUTOPILOT_PARAMETERS, raw, given)
        self.add_pre_set_parameters_callback(coerce_callback(AUTOPILOT_PARAMETERS))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        cfg = self.cfg
        from ..sim.dynamics import load_dynamics
        # "aot": linearised through the ahead-of-time build where there is one (util/aot.py: no
        # numba to load, ~1.5 s less start-up; the same bits as numba's JIT), else the JIT
        dyn = load_dynamics({"kind": "rom", "model_path": cfg.model_path or None, "compiled": "aot"})
        x_trim, u_trim = (np.asarray(a, dtype=float) for a in dyn.trim)
        self.gains = gains_for(dyn, cfg.design)
        ridx = [list(dyn.state_names).index(s) for s in RIGID_STATE_NAMES]
        self.rigid_trim = x_trim[ridx]
        self.ap = Autopilot(self.gains, 1)
        self.steps = list(cfg.steps)
        self.live_ref: np.ndarray | None = None
        self.cmd = u_trim.copy()
        self.rigid: np.ndarray | None = None
        self.t_state = 0.0
        self.k_last = -1
        self._linked_at: float | None = None   # lockstep: when both directions were first seen
        self.sent = 0
        self.done = False
        g = self.gains.table()
        self.get_logger().info(
            "gains (from the model linearised at trim): " + ", ".join(f"{k} {v:.4g}" for k, v in g.items()))
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.pub = self.create_publisher(Float64MultiArray, "fin_cmd", qos)
        self.msg = Float64MultiArray()
        # the messages a state needs: the attitude's (source) and the rates' (rate_source)
        self._pending: dict[str, dict[int, np.ndarray]] = {k: {} for k in (cfg.source, cfg.rate_source)}
        subs = []
        if "odometry" in self._pending:
            subs.append(self.create_subscription(Odometry, "odom", self._on_odom, qos))
        if "imu" in self._pending:
            subs.append(self.create_subscription(Imu, "imu", self._on_imu, qos))
        self.state_topics = [sub.topic_name for sub in subs]
        self.create_subscription(Vector3Stamped, "~/attitude_ref", self._on_ref, qos)
        if cfg.lockstep:
            self.kick = self.create_timer(0.05, self._kick_lockstep)
        else:
            self.timer = self.create_timer(1.0 / cfg.rate_hz, self._on_timer)
        self.get_logger().info(
            f"flying {'lockstep' if cfg.lockstep else f'at {cfg.rate_hz:g} Hz'} on {cfg.source}"
            + (f" with the rates from {cfg.rate_source}" if cfg.rate_source != cfg.source else "") + ", "
            f"{len(self.steps)} attitude step(s)" + (f", for {cfg.duration_s:g} s" if cfg.duration_s else ""))

    # ------------------------------------------------------------------ inputs
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name == "attitude_steps":
                try:
                    self.steps = parse_steps(list(p.value))
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_ref(self, msg: Vector3Stamped) -> None:
        v = np.array([msg.vector.x, msg.vector.y, msg.vector.z])
        if np.all(np.isfinite(v)):
            self.live_ref = v
        else:
            self.get_logger().warning("~/attitude_ref ignored: not finite", throttle_duration_sec=1.0)

    def _on_odom(self, msg: Odometry) -> None:
        self._arrived("odometry", _rigid_from_odom(msg, self.cfg.frame_convention), msg.header.stamp)

    def _on_imu(self, msg: Imu) -> None:
        self._arrived("imu", _rigid_from_imu(msg, self.cfg.frame_convention), msg.header.stamp)

    def _arrived(self, kind: str, rigid: np.ndarray, stamp: Any) -> None:
        """One message of a state: the state itself when it needs one message, else joined with
        the other message of the same stamp (attitude from ``source``, p, q, r from
        ``rate_source``) once both are here; older unmatched halves are dropped."""
        if len(self._pending) == 1:
            self._on_state(rigid, stamp)
            return
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        other = "imu" if kind == "odometry" else "odometry"
        mate = self._pending[other].pop(ns, None)
        if mate is None:
            buf = self._pending[kind]
            buf[ns] = rigid
            if len(buf) > 100:                 # the other topic is silent: keep the newest
                del buf[min(buf)]
            return
        for buf in self._pending.values():
            for old in [t for t in buf if t < ns]:
                del buf[old]
        att, rates = (rigid, mate) if kind == self.cfg.source else (mate, rigid)
        x = att.copy()
        x[3:6] = rates[3:6]
        self._on_state(x, stamp)

    def _on_state(self, rigid: np.ndarray, stamp: Any) -> None:
        t = stamp.sec + 1e-9 * stamp.nanosec
        self.rigid, self.t_state = rigid, t
        if self.cfg.lockstep:
            k = int(round(t * self.cfg.sim_step_rate_hz))
            if k > self.k_last:
                self._command_for(k, rigid)

    # ------------------------------------------------------------------ commands out
    def _ref(self, t: float) -> np.ndarray:
        return self.live_ref if self.live_ref is not None else references(self.steps, t)

    def _command_for(self, k: int, rigid: np.ndarray) -> None:
        """Lockstep: the command for state k (new every control_every states)."""
        cfg = self.cfg
        t = k / cfg.sim_step_rate_hz
        if cfg.duration_s and t >= cfg.duration_s - 0.5 / cfg.sim_step_rate_hz:
            self._finish()
            return
        if k % cfg.control_every == 0:
            self.cmd = self.ap.command(rigid, self._ref(t), cfg.control_every / cfg.sim_step_rate_hz)[0]
        self.k_last = k
        self._send()

    def _kick_lockstep(self) -> None:
        """Lockstep start: once sim_node listens to our commands and we see its state publisher
        (then 0.2 s more for the endpoints to match: a state published before our subscription
        matched would be lost and the loop would wait for it forever), the command for the trim
        state it starts at."""
        if self.k_last >= 0:
            return
        if self.pub.get_subscription_count() == 0 or \
                any(self.count_publishers(t) == 0 for t in self.state_topics):
            self._linked_at = None
            return
        now = time.monotonic()
        if self._linked_at is None:
            self._linked_at = now
        if now - self._linked_at < 0.2:
            return
        self.destroy_timer(self.kick)
        from ..control.closed_loop import measured_rigid_state
        self._command_for(0, measured_rigid_state(self.rigid_trim, self.cfg.frame_convention))

    def _on_timer(self) -> None:
        if self.rigid is None:
            return
        cfg = self.cfg
        if cfg.duration_s and self.t_state >= cfg.duration_s:
            self._finish()
            return
        self.cmd = self.ap.command(self.rigid, self._ref(self.t_state), 1.0 / cfg.rate_hz)[0]
        self._send()

    def _send(self) -> None:
        self.msg.data = self.cmd.tolist()
        self.pub.publish(self.msg)
        self.sent += 1

    def _finish(self) -> None:
        if not self.done:
            self.done = True
            self.get_logger().info(f"done: {self.sent} commands, t = {self.t_state:.3f} s")


def main(args: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    _, ros_args = split_ros_args(argv[1:])
    rclpy.init(args=[argv[0], *ros_args])
    node: AutopilotNode | None = None
    try:
        node = AutopilotNode()
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
        return 0
    except ConfigError as exc:
        print(f"autopilot_node: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
