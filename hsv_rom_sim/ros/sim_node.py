"""sim_node: the real-time ROS 2 simulation node (``ros2 run hsv_rom_sim sim_node``).

Two processes. The stepping process (:mod:`hsv_rom_sim.realtime`, no rclpy), started first thing so
that its imports overlap this node's set-up, integrates the model at a fixed step on a steady
clock; this rclpy process validates fin commands and writes them to shared memory, publishes the
states from the stepper's ring at the publish rate, serves the services, publishes diagnostics and
hands every message to a recording thread (:class:`hsv_rom_sim.bag.recorder.Recorder`).

Topics (relative names resolve in the node's namespace)
- in  ``fin_cmd``        std_msgs/Float64MultiArray: the model's inputs in order (fin1..fin4) [rad],
                         exactly that many finite values; ``fin_cmd_mode`` absolute (the angles) or
                         trim_offset (deflections about the trim fins: 0 holds trim).
- in  ``fin_cmd_joint``  sensor_msgs/JointState: ``name`` a subset of the fins, ``position`` [rad]
                         (same mode); partial updates keep the other fins' command.
  A rejected command (wrong length, NaN/Inf, unknown or duplicate name) is counted, logged and shown
  on /diagnostics; the last valid command holds. A command outside the model's fin range is warned
  about once (with the range and the trim in degrees) and counted. Initial command: the trim fins.
- in  ``~/step_n``       std_msgs/UInt32 (while paused): advance that many steps; every state on
                         the publish grid and the last one are published.
- out ``odom``, ``modal_states``, ``fin_state``, ``imu`` (REP 103/105/145; ``frame_convention``),
  ``/diagnostics`` (statuses named ``<node's fully qualified name>: timing|envelope|commands|
  recording``), ``/clock`` (``publish_clock``).
QoS: reliable, keep-last 10, volatile (commands keep the last 100).

Services: ``~/reset`` (std_srvs/Trigger: back to the initial condition at t = 0, command back to the
initial fins, every counter on /diagnostics restarts; a paused node stays paused), ``~/pause``
(std_srvs/SetBool: the reply gives the time of the step the stepper stopped at), ``~/step``
(std_srvs/Trigger: one step while paused; the new state is published before the response).
``step_on_command: true`` is lockstep driven by the controller: every accepted fin command advances
exactly one step, its state published at once; never in real time (``~/pause`` false is refused), so
the steps are taken in this process (realtime/inline.py: the same stepper, no process wake-ups).

Parameters: hsv_rom_sim/sim/config.py (``PARAMETERS``), documented in config/sim.yaml; each is
declared with its type, range and description, read-only unless it may change at run time. An
integer given for a double is converted. A bad value at start-up stops the node (exit code 2);
at run time set_parameters is validated as a whole and applied between two steps, or refused with
the reason. ``initial_state.<name>`` (SI) overrides single states of the trim. Exit codes: 0 done
(also on SIGINT/SIGTERM at any moment), 2 bad parameters, 3 envelope stop, 4 the stepping
process failed.
"""
from __future__ import annotations

import sys

if __name__ == "__main__":               # run as a program: what hsv_rom_sim.ros.entry does
    from hsv_rom_sim.ros.entry import quiet_signals, early_stepper, early_participant
    quiet_signals()                      # a signal during the imports: noted, exit 0 at main's start
    _EARLY_STEPPER = early_stepper()     # its imports overlap ours
    _BOOT = early_participant(sys.argv)  # discoverable before our imports

import time  # noqa: E402
import threading  # noqa: E402
from typing import TYPE_CHECKING, Any, Sequence  # noqa: E402

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult  # noqa: E402
from rclpy.clock import Clock as RosClock, ClockType  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.task import Future  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, UInt32  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from ..bag.cdr import cdr_bytes  # noqa: E402
from ..frames import RIGID_STATE_NAMES as RIGID  # noqa: E402
from ..realtime import shm as S  # noqa: E402
from ..realtime.inline import InlineStepper, stepper_for  # noqa: E402
from ..realtime.process import wait_ready  # noqa: E402
from ..realtime.spawn import StepperProcess, spawn_stepper  # noqa: E402
from .entry import init_rclpy, quiet_signals, stop_requested  # noqa: E402
from ..sim.commands import CommandGate, Verdict  # noqa: E402
from ..sim.sensors import ImuErrorSpec, ImuModel  # noqa: E402
from ..sim.session import RunSetup, refuse_change, runtime_changes  # noqa: E402
from ..sim.config import (DEFAULTS, PARAMETERS, ParameterError, SimConfig, dynamics_spec,  # noqa: E402
                          validate_config)
from ..sim.dynamics import load_dynamics  # noqa: E402
from ..sim.envelope import describe_status  # noqa: E402
from .params import coerce_callback, declare_table, given_parameters, int_to_double  # noqa: E402
from .sim_services import SimServices  # noqa: E402
from .sim_messages import (DiagnosticsInput, RateWindow, StateMessages, diagnostic_statuses,  # noqa: E402
                           output_publisher, state_arrays)

if TYPE_CHECKING:                        # imported when a recording starts (mcap: ~60 ms)
    from ..bag.recorder import Recorder

__all__ = ["SimNode", "main", "dynamics_spec", "DEFAULTS", "validate_config",
           "ParameterError", "RIGID", "STATE_QOS_DICT"]

#: Depth of the command subscriptions' queues (the other topics keep the last 10).
COMMAND_QUEUE_DEPTH = 100
#: QoS of every topic (reliable, keep-last 10, volatile), as the bag's offered_qos_profiles.
STATE_QOS_DICT = {"history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile"}


class StartupError(RuntimeError):
    """The stepping process could not start (exit code 4)."""


class SimNode(SimServices, Node):
    """The rclpy side of the simulator (see the module docstring)."""

    def __init__(self, stepper: StepperProcess | None = None, **node_kwargs: Any) -> None:
        super().__init__("sim_node", automatically_declare_parameters_from_overrides=True, **node_kwargs)
        self.fqn = self.get_fully_qualified_name()       # diagnostic status names carry it
        self.exit_code = 0
        self.done = Future()
        self._closed = False
        self._send_lock = threading.Lock()
        self.proc: StepperProcess | InlineStepper | None = stepper
        self.shared: S.SharedSim | None = None
        self.recorder: Recorder | None = None
        try:
            self._setup()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        cfg = self.cfg = self._declare_parameters()
        spec = dynamics_spec(cfg)
        try:                                   # numpy evaluation here (IMU); the stepper compiles
            self.dyn = load_dynamics({**spec, "compiled": False})
        except (ValueError, OSError) as exc:
            which = "model_path" if cfg.plant == "rom" or cfg.model_path else "reference_plant"
            raise ParameterError(f"parameter {which}: cannot load the dynamics: {exc}") from None
        run = self.run = RunSetup.from_config(cfg, self.dyn)
        self.state_names, self.input_names, self.rigid_idx = run.state_names, run.input_names, run.rigid_idx.tolist()
        self.x0, self.u0, self.trim_u0 = run.x0, run.u0, run.trim_fins
        self.actuator, self.envelope, self.g = run.actuator, run.envelope, run.g
        self.gate = CommandGate(self.input_names, self.trim_u0, cfg.fin_cmd_mode, run.fin_range, run.u0)
        self._reset_counters()
        self._make_publishers()
        self._start_stepper()
        if cfg.record:
            self.recorder = self._open_recorder(cfg)
        self._finish_setup(spec)
        self._make_inputs()

    def _declare_parameters(self) -> SimConfig:
        """Typed parameters from the table (sim/config.py): the overrides (-p, params files) come
        declared as given; each is checked and converted (1000 -> 1000.0), then declared again
        with its descriptor. Unknown names are refused."""
        given = given_parameters(self)
        init = {k.split(".", 1)[1]: v for k, v in given.items() if k.startswith("initial_state.")}
        raw = {k: v for k, v in given.items() if not k.startswith("initial_state.")}
        raw = int_to_double(PARAMETERS, raw)            # an integer for a double is that double
        cfg = validate_config({**raw, "initial_state": init})
        declare_table(self, PARAMETERS, raw, given)
        for k, v in init.items():
            name = f"initial_state.{k}"
            self.undeclare_parameter(name)
            self.declare_parameter(name, float(v), ParameterDescriptor(
                type=ParameterType.PARAMETER_DOUBLE, read_only=True,
                description=f"initial {k} (SI), overriding the trim"), ignore_override=True)
        self._raw = {p.name: raw.get(p.name, p.default) for p in PARAMETERS}
        self.add_pre_set_parameters_callback(coerce_callback(PARAMETERS))
        return cfg

    def _reset_counters(self) -> None:
        self.gate.reset()
        msgs = getattr(self, "msgs", None)
        if msgs is not None and msgs.imu_model is not None:      # the sensor errors start again
            m = msgs.imu_model
            msgs.add_imu_errors(ImuModel(m.spec, m.dt_s, m.seeds))
        self._nonfinite = self._published = self._skipped = 0
        self._window = RateWindow()

    def _make_publishers(self) -> None:
        cfg = self.cfg
        self.qos = qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                    durability=DurabilityPolicy.VOLATILE)
        self.pub_odom = output_publisher(self, Odometry, "odom", qos)     # no event handlers (sim_messages)
        self.pub_modal = output_publisher(self, JointState, "modal_states", qos)
        self.pub_fins = output_publisher(self, JointState, "fin_state", qos)
        self.pub_imu = output_publisher(self, Imu, "imu", qos)
        self.pub_diag = output_publisher(self, DiagnosticArray, "/diagnostics", qos)
        self.pub_clock = output_publisher(self, Clock, "/clock", qos) if cfg.publish_clock else None
        self.msgs = StateMessages.create(cfg.odom_frame_id, cfg.base_frame_id, self.state_names,
                                         self.dyn.modal_state_names, self.input_names)
        self.pub_imu_truth = None
        spec = ImuErrorSpec.from_mapping(cfg.imu_errors(), label="parameter imu_")
        if not spec.is_perfect:               # IMU errors: imu measured, imu_truth without them
            self.msgs.add_imu_errors(ImuModel(spec, 1.0 / cfg.publish_rate_hz, [cfg.sensor_seed]))
            self.pub_imu_truth = output_publisher(self, Imu, "imu_truth", qos)
        self.m_diag = DiagnosticArray()
        self._outputs = [(p, k) for p, k in ((self.pub_odom, "odom"), (self.pub_modal, "modal"),
                         (self.pub_fins, "fins"), (self.pub_imu, "imu"), (self.pub_imu_truth, "imu_truth"),
                         (self.pub_clock, "clock")) if p is not None]

    def _start_stepper(self) -> None:
        cfg = self.cfg
        lay = S.Layout(n=len(self.state_names), m=len(self.input_names), d=self.envelope.dim, ring_size=8192)
        self.proc = stepper_for(cfg.step_on_command, self.proc)     # lockstep: in this process
        self.shared = S.SharedSim(lay, wake=self.proc.wake, ack=self.proc.ack, serve=self.proc.serve)
        self.shared.write_command(self.gate.cmd)
        self.proc.configure(self.run.stepper_config(cfg, self.shared.name, lay, dynamics_spec(cfg)))
        try:
            wait_ready(self.shared, self.proc, timeout_s=120.0, cancel=stop_requested)
        except (RuntimeError, TimeoutError) as exc:
            self.exit_code = 4
            raise StartupError(f"stepping process: {exc}") from None
        self.cols = lay.cols

    def _finish_setup(self, spec: dict[str, Any]) -> None:
        cfg = self.cfg
        self._last_row: np.ndarray | None = None
        self._last_row_sent = True
        self._last_t = 0.0
        self._last_reset = ""
        self._status_seen = S.Status.RUNNING
        self._last_bag = ""
        self._user_paused = cfg.start_paused or cfg.step_on_command
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        self.pub_timer = self.create_timer(self._publish_period(cfg), self._on_publish_timer, clock=steady)
        self.diag_timer = self.create_timer(1.0 / cfg.diagnostics_rate_hz, self._publish_diagnostics,
                                            clock=steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publish_new(force_all=True)
        log = self.get_logger()
        log.info(self.run.envelope_text(cfg, self.dyn.envelope_kind))
        if not self.run.air.still:
            log.info(self.run.air_text)
        outside = self.run.initial_outside_text(cfg, self.dyn.envelope_kind)
        if outside:
            log.error(outside)
        what = spec.get("model_path") or (spec.get("plant") if cfg.plant != "rom" else None) or "default model"
        log.info(f"{cfg.plant} {what} | {len(self.state_names)} states, inputs {self.input_names} "
                 f"({cfg.fin_cmd_mode}) | step {cfg.step_rate_hz:g} Hz, publish {cfg.publish_rate_hz:g} Hz, "
                 f"rtf {cfg.real_time_factor:g} | "
                 + ("lockstep: each command steps" if cfg.step_on_command
                    else "paused" if cfg.start_paused else "running")
                 + (f" | recording to {self.recorder.directory}" if self.recorder else ""))

    def _make_inputs(self) -> None:
        """Command subscriptions and services: created last, once the stepper runs and the bag
        is open, so a command publisher that waits for a subscriber (maneuver_node) starts when
        the sim does, and no command waits in the queue while the node is still setting up."""
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=COMMAND_QUEUE_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.sub_cmd = self.create_subscription(Float64MultiArray, "fin_cmd", self._on_fin_cmd, qos)
        self.sub_joint = self.create_subscription(JointState, "fin_cmd_joint", self._on_fin_joint, qos)
        self.sub_step_n = self.create_subscription(UInt32, "~/step_n", self._on_step_n, qos)
        self.srv_reset = self.create_service(Trigger, "~/reset", self._on_reset)
        self.srv_pause = self.create_service(SetBool, "~/pause", self._on_pause)
        self.srv_step = self.create_service(Trigger, "~/step", self._on_step)

    @staticmethod
    def _publish_period(cfg: SimConfig) -> float:
        if cfg.real_time_factor <= 0:
            return 0.01
        period = 1.0 / max(cfg.publish_rate_hz * cfg.real_time_factor, 1.0)
        return min(max(period, 0.002), 0.05)

    def _open_recorder(self, cfg: SimConfig) -> Recorder:
        """A recorder on a new bag folder (bag_directory/bag_name, or sim_<date>_<time> with a
        suffix if that exists); ParameterError if the folder cannot be made."""
        from ..bag.recorder import Recorder, new_bag_directory
        directory = new_bag_directory(cfg.bag_directory, cfg.bag_name, "sim")
        topics = [(self.pub_odom.topic_name, Odometry), (self.pub_modal.topic_name, JointState),
                  (self.pub_fins.topic_name, JointState), (self.pub_imu.topic_name, Imu),
                  (self.pub_diag.topic_name, DiagnosticArray),
                  (self.resolve_topic_name("fin_cmd"), Float64MultiArray),
                  (self.resolve_topic_name("fin_cmd_joint"), JointState)]
        if self.pub_clock is not None:
            topics.append((self.pub_clock.topic_name, Clock))
        if self.pub_imu_truth is not None:
            topics.append((self.pub_imu_truth.topic_name, Imu))
        try:
            return Recorder(directory, topics, self.qos, self.get_logger().error,
                            generator="hsv_rom_sim sim_node")
        except (OSError, ValueError) as exc:
            raise ParameterError(f"parameter bag_directory: cannot record to {directory}: {exc}") from None

    # ------------------------------------------------------------------ parameters at run time
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a set_parameters request as a whole and apply it, or refuse it with the
        reason (nothing changes then). Read-only parameters are refused by rclpy already."""
        def refuse(reason: str) -> SetParametersResult:
            self.get_logger().warning(f"set_parameters refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        changes = {p.name: p.value for p in params if p.name in DEFAULTS}
        if not changes:
            return SetParametersResult(successful=True)
        raw = {**self._raw, **changes}
        try:
            new = validate_config({**raw, "initial_state": self.cfg.initial_state})
        except ParameterError as exc:
            return refuse(str(exc))
        why = refuse_change(self.cfg, new)
        if why:
            return refuse(why)
        try:
            self._apply_config(new)
        except ParameterError as exc:
            return refuse(str(exc))
        old, self._raw, self.cfg = self.cfg, raw, new
        changed = ", ".join(f"{k} {getattr(old, k)!r} -> {getattr(new, k)!r}" for k in changes
                            if getattr(old, k) != getattr(new, k))
        if changed:
            self.get_logger().info(f"parameters changed: {changed}")
        return SetParametersResult(successful=True)

    def _apply_config(self, new: SimConfig) -> None:
        """Apply a validated configuration to the running node; raise ParameterError (and leave
        everything as it was) when a part cannot be applied."""
        old, sh = self.cfg, self.shared
        assert sh is not None
        kw, undo, act, env = runtime_changes(old, new, self.run, self.dyn)
        if kw:
            try:
                r = sh.configure(**kw)
            except TimeoutError as exc:
                raise ParameterError(f"the stepping process did not take the change: {exc}") from None
            if r != 0:
                raise ParameterError(f"the stepping process refused the change (code {r})")
        if new.record and not old.record:
            try:
                self.recorder = self._open_recorder(new)
            except ParameterError:
                if undo:
                    sh.configure(**undo)
                raise
            self.get_logger().info(f"recording to {self.recorder.directory}")
        elif old.record and not new.record and self.recorder is not None:
            with self._send_lock:
                rec, self.recorder = self.recorder, None
            rec.close()
            self._last_bag = f"{rec.directory} ({rec.written} messages)"
            self.get_logger().info(f"recording stopped: bag closed: {self._last_bag}")
        self.actuator, self.envelope = act, env
        self.run.actuator, self.run.envelope = act, env
        if new.publish_rate_hz != old.publish_rate_hz or new.real_time_factor != old.real_time_factor:
            self.destroy_timer(self.pub_timer)
            self.pub_timer = self.create_timer(self._publish_period(new), self._on_publish_timer,
                                               clock=self._steady)
        if new.diagnostics_rate_hz != old.diagnostics_rate_hz:
            self.destroy_timer(self.diag_timer)
            self.diag_timer = self.create_timer(1.0 / new.diagnostics_rate_hz, self._publish_diagnostics,
                                                clock=self._steady)

    # ------------------------------------------------------------------ commands in
    def _record_in(self, topic: str, msg: Any, info: Any) -> None:
        if self.recorder is not None:
            now = rec = src = time.time_ns()
            if isinstance(info, dict):
                stamps: dict[str, int] = info         # rclpy's message info: ns time stamps
                rec = stamps.get("received_timestamp", now)
                src = stamps.get("source_timestamp", rec)
            data = cdr_bytes(msg)
            with self._send_lock:
                if self.recorder is not None:
                    self.recorder.put(topic, data, int(rec) or now, int(src) or now)

    def _on_fin_cmd(self, msg: Float64MultiArray, info: Any = None) -> None:
        self._record_in(self.sub_cmd.topic_name, msg, info)
        self._apply(self.gate.array(msg.data))

    def _on_fin_joint(self, msg: JointState, info: Any = None) -> None:
        self._record_in(self.sub_joint.topic_name, msg, info)
        self._apply(self.gate.by_name(msg.name, msg.position))

    def _apply(self, v: Verdict) -> None:
        assert self.shared is not None
        if v.cmd is None:
            self.get_logger().warning(f"fin command rejected ({v.reason}): {v.detail}; the last valid "
                                      "command holds", throttle_duration_sec=1.0)
            return
        self.shared.write_command(v.cmd)
        if v.warning:
            self.get_logger().warning(v.warning)
        if self.cfg.step_on_command:
            self._step_on_command()

    # ------------------------------------------------------------------ states out
    def _publish_record(self, row: np.ndarray) -> None:
        c = self.cols
        x, fins, fin_rate = row[c["x"]], row[c["fins"]], row[c["fin_rate"]]
        xdot = row[c["xdot"]]          # the stepper's rates at (x, fins), in the step's air
        now = time.time_ns()
        a = state_arrays(x, xdot, fins, fin_rate, self.rigid_idx, self.cfg.frame_convention, self.g)
        if a is None:                  # the last line of defence: no NaN or Inf leaves the node
            self._nonfinite += 1
            self.get_logger().error(
                f"state at t = {row[S.C_T]:.6f} s (or the IMU computed from it) is not finite; "
                f"not published ({self._nonfinite} so far)", throttle_duration_sec=1.0)
            return
        m = self.msgs
        live = [(p, k) for p, k in self._outputs if self._wanted(p)]        # filled and sent
        m.fill(int(round(row[S.C_T] * 1e9)), a, x, fins, fin_rate, {k for _, k in live})
        for p, k in live:
            self._send(p, getattr(m, k), now)
        self._published += 1
        self._last_t = float(row[S.C_T])

    def _wanted(self, pub: Any) -> bool:
        # no subscriber nor recorder: nothing filled or serialized (volatile: no late joiner is owed one)
        return self.recorder is not None or pub.get_subscription_count() > 0

    def _send(self, pub: Any, msg: Any, now_ns: int) -> None:
        if self.recorder is None:        # nothing to record: rclpy serialises the message itself
            return pub.publish(msg)
        data = cdr_bytes(msg)
        with self._send_lock:            # the lock close() takes to finish the bag: published is recorded
            pub.publish(data)
            if self.recorder is not None:
                self.recorder.put(pub.topic_name, data, now_ns, now_ns)

    def _publish_new(self, force_all: bool = False) -> None:
        assert self.shared is not None
        rows = self.shared.drain()
        if rows.shape[0] == 0:
            return
        self._window.add(rows[:, [S.C_T, S.C_EPOCH, S.C_STEP_US, S.C_LATE_US]])
        if force_all:
            sel = rows
        else:
            sel = rows[(rows[:, S.C_K].astype(np.int64) % self.cfg.decimation) == 0]
            if self.cfg.real_time_factor == 0 and sel.shape[0] > 1:
                # as fast as possible: publish the newest grid state per tick, not a backlog
                self._skipped += sel.shape[0] - 1
                sel = sel[-1:]
        for row in sel:
            self._publish_record(row)
        self._last_row = rows[-1]
        self._last_row_sent = bool(sel.shape[0]) and sel[-1, S.C_IDX] == rows[-1, S.C_IDX]

    def _publish_last(self, drain: bool = True) -> None:
        """The newest record, on the grid or not (a halted run, the end of a step request)."""
        if drain:
            self._publish_new()
        if self._last_row is not None and not self._last_row_sent:
            self._publish_record(self._last_row)
            self._last_row_sent = True

    def _on_publish_timer(self) -> None:
        assert self.shared is not None and self.proc is not None
        self._publish_new()
        st = self.shared.status
        if st != self._status_seen:
            self._status_changed(st)
        if self.proc.poll() is not None and not self._closed:
            self.get_logger().error(f"the stepper exited (code {self.proc.returncode})")
            self._finish(4)

    def _status_changed(self, st: int) -> None:
        self._status_seen = st
        log = self.get_logger()
        kind = self.dyn.envelope_kind
        if st in (S.Status.HELD, S.Status.DIVERGED):
            self._publish_last()
        if st == S.Status.HELD:
            log.warning(f"envelope: the next step would leave the {kind} ({self._outside_text()}); "
                        f"holding the last state inside (policy hold); ~/reset to recover")
        elif st == S.Status.STOPPED:
            log.error(f"envelope: the state left the {kind} ({self._outside_text()}); stopping (policy stop)")
            self._publish_new(force_all=True)
            self._publish_diagnostics()
            self._finish(3)
        elif st == S.Status.DIVERGED:
            log.error("the model diverged (non-finite state); holding the last finite state; "
                      "~/reset to recover")
        elif st == S.Status.FINISHED:
            log.info(f"duration_s = {self.cfg.duration_s:g} s of sim time reached; shutting down")
            self._publish_last()        # the rest of the publish grid, then the final state
            self._publish_diagnostics()
            self._finish(0)

    def _outside_text(self) -> str:
        assert self.shared is not None
        st, _ = self.shared.envelope_status()
        names = [f"{n} {'high' if s > 0 else 'low'}" for n, s in zip(self.envelope.names, st) if s]
        return ", ".join(names) or "no variable"

    def _finish(self, code: int) -> None:
        self.exit_code = code
        if not self.done.done():
            self.done.set_result(code)

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        assert self.shared is not None
        cfg = self.cfg
        st = self.shared.status
        rtf, stepped = self._window.take(st == S.Status.RUNNING)   # the window restarts either way
        if not self._wanted(self.pub_diag):
            return
        env_st, env_steps = self.shared.envelope_status()
        halted = {S.Status.HELD: "held", S.Status.STOPPED: "stopped", S.Status.DIVERGED: "diverged"}
        rec = self.recorder
        d = DiagnosticsInput(
            fqn=self.fqn, state=S.Status.NAMES.get(st, str(st)), sim_time_s=self._last_t, rtf=rtf,
            rtf_target=cfg.real_time_factor, step_rate_hz=cfg.step_rate_hz, step_us=stepped[:, 2],
            lateness_us=stepped[:, 3], counters=self.shared.counters(), published=self._published,
            ring_dropped=self.shared.dropped, skipped_afap=self._skipped,
            envelope_kind=self.dyn.envelope_kind, policy=cfg.envelope_policy,
            envelope_names=self.envelope.names, envelope_status=env_st, envelope_steps=env_steps,
            envelope_text=describe_status(self.envelope, env_st), unchecked=self.envelope.unchecked,
            halted_reason=halted.get(st, ""), nonfinite=self._nonfinite,
            accepted=self.gate.accepted, rejected=self.gate.rejected, reasons=self.gate.reasons,
            last_rejection=self.gate.last_rejection, command=self.gate.cmd, fin_cmd_mode=cfg.fin_cmd_mode,
            outside_box_commands=self.gate.outside, last_reset=self._last_reset,
            recording=None if rec is None else {"directory": str(rec.directory), "written": str(rec.written),
                                                "dropped": str(rec.dropped), "error": rec.error or ""},
            last_bag=self._last_bag)
        self.m_diag.header.stamp = self.get_clock().now().to_msg()
        self.m_diag.status = diagnostic_statuses(d)
        self._send(self.pub_diag, self.m_diag, time.time_ns())

    # ------------------------------------------------------------------ shutdown
    def close(self) -> int:
        """Stop the stepper, finish the bag, free the shared memory; returns the exit code."""
        if self._closed:
            return self.exit_code
        self._closed = True
        proc = self.proc
        if proc is not None:
            proc.shutdown(self.shared)
        with self._send_lock:
            recorder, self.recorder = self.recorder, None
        if recorder is not None:
            recorder.close()
            self._late_log(f"bag closed: {recorder.directory} ({recorder.written} messages)")
        if self.shared is not None:
            self.shared.close()
        if proc is not None:
            proc.close_pipes()
        return self.exit_code

    def _late_log(self, text: str) -> None:
        """Log at shutdown: through rclpy while its context lives, else to stderr."""
        if rclpy.ok(context=self.context):
            self.get_logger().info(text)
        else:
            print(f"[INFO] [{self.get_name()}]: {text}", file=sys.stderr, flush=True)


def main(args: Sequence[str] | None = None, stepper: StepperProcess | None = None,
         boot: Node | None = None) -> int:
    """Console script / ``ros2 run`` entry point; 0 also when stopped by a signal at any moment.
    ``stepper``: a stepping process spawned earlier (hsv_rom_sim.ros.entry), else one is now;
    ``boot``: entry.early_participant's hidden node (rclpy initialised), destroyed once ours exists.
    """
    if boot is None:
        quiet_signals()                  # a stop is noted, acted on at the safe points below
    node = None
    code = 0
    try:
        if stop_requested():             # a signal during the imports that an import swallowed
            raise KeyboardInterrupt
        if stepper is None:              # first: its imports (numpy, the compiled step) overlap ours
            stepper = spawn_stepper()
        if boot is None:
            init_rclpy(list(args) if args is not None else sys.argv)
        if stop_requested():
            raise KeyboardInterrupt
        try:
            node = SimNode(stepper=stepper)
            if boot is not None:
                boot.destroy_node()
                boot = None
            if stop_requested():
                raise KeyboardInterrupt
        except (ParameterError, StartupError) as exc:
            if isinstance(exc, StartupError) and stop_requested():
                raise KeyboardInterrupt from None   # a group SIGTERM reached the stepper too: a stop
            rclpy.logging.get_logger("sim_node").error(str(exc))
            return 2 if isinstance(exc, ParameterError) else 4
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        # spin_once, not spin_until_future_complete: rclpy 7.1 adds a done-callback on each wake-up (a leak)
        while not node.done.done() and not stop_requested():
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:   # noqa: BLE001 - with the context shut down (by a caller of main): a stop
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            code = node.close()
            node.destroy_node()
        elif stepper is not None:
            stepper.dismiss()
        if boot is not None:
            boot.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main(stepper=_EARLY_STEPPER, boot=_BOOT))
