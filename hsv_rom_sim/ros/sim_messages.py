"""sim_node's messages, filled by pure functions (tested without a running node).

- :class:`StateMessages`: the reused odom / modal_states / fin_state / imu / clock messages and
  :meth:`StateMessages.fill`, which writes one step record into them; :func:`state_arrays`
  computes what they carry (hsv_rom_sim.frames.odom_point) and returns None for a non-finite
  state (no NaN or Inf ever leaves the node).
- :func:`diagnostic_statuses`: the /diagnostics statuses (timing, envelope, commands, recording)
  from a :class:`DiagnosticsInput`; every status name starts with the node's fully qualified name.
- :func:`output_publisher`: how the node makes the publishers of these messages.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Collection, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.event_handler import PublisherEventCallbacks
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState

from ..sim.sensors import ImuModel
from .. import frames as fr

__all__ = ["PARTS", "state_arrays", "StateMessages", "DiagnosticsInput", "diagnostic_statuses",
           "set_stamp", "RateWindow", "output_publisher"]


#: The state messages of :class:`StateMessages`, by attribute name (``imu_truth`` goes with ``imu``).
PARTS: frozenset[str] = frozenset({"odom", "modal", "fins", "imu", "clock"})


def set_stamp(stamp: Time, ns: int) -> None:
    """builtin_interfaces/Time from integer nanoseconds."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def state_arrays(x: np.ndarray, xdot: np.ndarray, fins: np.ndarray, fin_rate: np.ndarray,
                 rigid_idx: Sequence[int], frame_convention: str, g: float = fr.G0) -> fr.OdomPoint | None:
    """Pose, twist and specific force of state ``x`` (n,) with rate ``xdot`` (n,) in ``enu``
    (REP 103/105: ENU/FLU) or ``ned`` (NED/FRD), by :func:`hsv_rom_sim.frames.odom_point`; None
    if any of them (or the fins) is not finite."""
    xs = x.tolist()
    if not all(map(math.isfinite, xs + fins.tolist() + fin_rate.tolist())):
        return None
    a = fr.odom_point(xs, xdot.tolist(), rigid_idx, frame_convention, g)
    if not all(map(math.isfinite, a.specific_force + a.quat_xyzw)):   # a runaway state's overflow
        return None
    return a


@dataclass
class StateMessages:
    """The state messages a node publishes, created once and refilled for every state."""

    odom: Odometry
    modal: JointState
    fins: JointState
    imu: Imu
    clock: Clock
    modal_pos_idx: np.ndarray
    modal_vel_idx: np.ndarray | None
    imu_truth: Imu | None = None          # the error-free IMU, when ``imu_model`` adds errors
    imu_model: ImuModel | None = None

    def add_imu_errors(self, model: ImuModel) -> None:
        """Publish ``imu`` through the error model (its covariances filled, REP 145) and the
        truth in :attr:`imu_truth`."""
        self.imu_model = model
        self.imu_truth = Imu()
        self.imu_truth.header.frame_id = self.imu.header.frame_id
        g, a = model.spec.covariance(model.dt_s)
        self.imu.angular_velocity_covariance = [float(g[0]), 0.0, 0.0, 0.0, float(g[1]), 0.0, 0.0, 0.0,
                                                float(g[2])]
        self.imu.linear_acceleration_covariance = [float(a[0]), 0.0, 0.0, 0.0, float(a[1]), 0.0, 0.0, 0.0,
                                                   float(a[2])]

    @classmethod
    def create(cls, odom_frame: str, base_frame: str, state_names: Sequence[str],
               modal_state_names: Sequence[str], fin_names: Sequence[str]) -> StateMessages:
        """Messages for a model: modal amplitudes are the modal states without a ``...dot`` twin
        (their rates, where the model has them, go in ``velocity``)."""
        modal = [n for n in modal_state_names if n in state_names]
        amps = [n for n in modal if not (n.endswith("dot") and n[:-3] in modal)]
        pos = np.array([list(state_names).index(n) for n in amps], dtype=np.intp)
        vel = [list(state_names).index(n + "dot") if n + "dot" in state_names else -1 for n in amps]
        vel_idx = np.array(vel, dtype=np.intp) if vel and min(vel) >= 0 else None
        o = Odometry()
        o.header.frame_id, o.child_frame_id = odom_frame, base_frame
        m = JointState()
        m.name = list(amps)
        f = JointState()
        f.name = list(fin_names)
        i = Imu()
        i.header.frame_id = base_frame
        return cls(o, m, f, i, Clock(), pos, vel_idx)

    def fill(self, t_ns: int, a: fr.OdomPoint, x: np.ndarray, fins: np.ndarray,
             fin_rate: np.ndarray, parts: Collection[str] = PARTS) -> None:
        """Write one state (stamped ``t_ns`` of sim time) into the messages named in ``parts``
        (attribute names, :data:`PARTS`; a node fills only those someone receives). With an
        IMU error model, ``imu`` and ``imu_truth`` are filled always: the error sequence of a
        seeded run does not depend on who listens."""
        if "odom" in parts:
            self._fill_odom(t_ns, a)
        if "modal" in parts:
            md = self.modal
            set_stamp(md.header.stamp, t_ns)
            md.position = x[self.modal_pos_idx].tolist()
            if self.modal_vel_idx is not None:   # else empty (no NaN placeholders): no modal rates
                md.velocity = x[self.modal_vel_idx].tolist()
        if "fins" in parts:
            fs = self.fins
            set_stamp(fs.header.stamp, t_ns)
            fs.position = fins.tolist()
            fs.velocity = fin_rate.tolist()
        q, gyro, accel = a.quat_xyzw, a.angular, a.specific_force
        if self.imu_model is not None and self.imu_truth is not None:
            _fill_imu(self.imu_truth, t_ns, q, gyro, accel)
            mg, ma = self.imu_model.measure(np.array(gyro)[None, None], np.array(accel)[None, None])
            _fill_imu(self.imu, t_ns, q, mg[0, 0], ma[0, 0])
        elif "imu" in parts:
            _fill_imu(self.imu, t_ns, q, gyro, accel)
        if "clock" in parts:
            set_stamp(self.clock.clock, t_ns)

    def _fill_odom(self, t_ns: int, a: fr.OdomPoint) -> None:
        o = self.odom
        set_stamp(o.header.stamp, t_ns)
        pp = o.pose.pose
        pp.position.x, pp.position.y, pp.position.z = a.position          # Python floats
        pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w = a.quat_xyzw
        tw = o.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = a.linear
        tw.angular.x, tw.angular.y, tw.angular.z = a.angular


def _fill_imu(im: Imu, t_ns: int, q: Sequence[float], gyro: Sequence[float], accel: Sequence[float]) -> None:
    set_stamp(im.header.stamp, t_ns)
    im.orientation.x, im.orientation.y, im.orientation.z, im.orientation.w = (float(v) for v in q)
    im.angular_velocity.x, im.angular_velocity.y, im.angular_velocity.z = (float(v) for v in gyro)
    im.linear_acceleration.x, im.linear_acceleration.y, im.linear_acceleration.z = (float(v) for v in accel)


@dataclass
class DiagnosticsInput:
    """Everything /diagnostics reports, gathered by the node (counters since the last reset)."""

    fqn: str
    state: str                       # the stepper's status name
    sim_time_s: float
    rtf: float                       # measured over the last window (nan when not running)
    rtf_target: float
    step_rate_hz: float
    step_us: np.ndarray              # per-step compute times of the window [us]
    lateness_us: np.ndarray
    counters: dict[str, int]         # overruns, missed_steps, steps, steps_outside
    published: int
    ring_dropped: int
    skipped_afap: int
    envelope_kind: str               # "training box" | "plant validity"
    policy: str
    envelope_names: Sequence[str]
    envelope_status: np.ndarray      # (d,) -1/0/+1
    envelope_steps: np.ndarray       # (d,) steps outside per variable
    envelope_text: dict[str, str]    # per variable: ok | above max ...
    unchecked: Sequence[str]
    halted_reason: str               # "", "held", "stopped", "diverged"
    nonfinite: int
    accepted: int
    rejected: int
    reasons: dict[str, int]
    last_rejection: str
    command: np.ndarray
    fin_cmd_mode: str
    outside_box_commands: int
    last_reset: str                  # "" = never
    recording: dict[str, str] | None = None     # directory, written, dropped, error
    last_bag: str = ""
    extra: dict[str, str] = field(default_factory=dict)


class RateWindow:
    """The stepper records (t [s], epoch, step_us, lateness_us) seen since the last diagnostics:
    the real-time factor over the window (sim time / wall time, nan across a reset or while not
    running) and the per-step times of the steps taken."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.last: tuple[float, float | None, int | None] = (time.monotonic(), None, None)

    def add(self, rows: np.ndarray) -> None:
        self.rows.append(rows)

    def take(self, running: bool) -> tuple[float, np.ndarray]:
        """(rtf, records (k, 4) of the steps taken) since the last call; the window restarts."""
        now = time.monotonic()
        win = np.concatenate(self.rows) if self.rows else np.zeros((0, 4))
        self.rows.clear()
        w0, t0, e0 = self.last
        rtf = math.nan
        if win.shape[0]:
            t_new, e_new = float(win[-1, 0]), int(win[-1, 1])
            if t0 is not None and e0 == e_new and now > w0 and running:
                rtf = (t_new - t0) / (now - w0)
            self.last = (now, t_new, e_new)
        else:
            self.last = (now, t0, e0)
        return rtf, (win[win[:, 2] > 0] if win.shape[0] else win)


def _pct(a: np.ndarray, q: float) -> str:
    return f"{np.percentile(a, q):.1f}" if a.size else "nan"


def diagnostic_statuses(d: DiagnosticsInput) -> list[DiagnosticStatus]:
    """The node's statuses: ``<fqn>: timing``, ``: envelope``, ``: commands`` and (when it
    records or has recorded) ``: recording``."""
    K = KeyValue
    c = d.counters
    timing = DiagnosticStatus(name=f"{d.fqn}: timing", hardware_id="hsv_rom_sim")
    missed = c.get("missed_steps", 0)
    timing.level = DiagnosticStatus.WARN if missed > 0 else DiagnosticStatus.OK
    timing.message = f"{d.state}, t = {d.sim_time_s:.3f} s" + (f", {missed} missed steps" if missed else "")
    timing.values = [
        K(key="state", value=d.state), K(key="sim_time_s", value=f"{d.sim_time_s:.6f}"),
        K(key="real_time_factor", value=f"{d.rtf:.4f}" if math.isfinite(d.rtf) else "nan"),
        K(key="real_time_factor_target", value=f"{d.rtf_target:g}"),
        K(key="step_rate_hz", value=f"{d.step_rate_hz:g}"),
        K(key="step_us_p50", value=_pct(d.step_us, 50)), K(key="step_us_p99", value=_pct(d.step_us, 99)),
        K(key="lateness_us_p50", value=_pct(d.lateness_us, 50)),
        K(key="lateness_us_p99", value=_pct(d.lateness_us, 99)),
        K(key="overruns", value=str(c.get("overruns", 0))), K(key="missed_steps", value=str(missed)),
        K(key="steps", value=str(c.get("steps", 0))), K(key="published_states", value=str(d.published)),
        K(key="ring_dropped", value=str(d.ring_dropped)),
        K(key="skipped_states_afap", value=str(d.skipped_afap)),
        K(key="last_reset", value=d.last_reset or "never"),
    ]
    env = DiagnosticStatus(name=f"{d.fqn}: envelope", hardware_id="hsv_rom_sim")
    st = np.asarray(d.envelope_status)
    out_names = [n for n, v in zip(d.envelope_names, st) if v]
    box = d.envelope_kind
    env.level = DiagnosticStatus.ERROR if (d.halted_reason or d.nonfinite or out_names) \
        else DiagnosticStatus.OK
    if out_names:
        env.message = (f"{len(out_names)} of {len(d.envelope_names)} variables outside the {box} "
                       f"(policy {d.policy}): " + ", ".join(
                           f"{n} {'high' if v > 0 else 'low'}" for n, v in zip(d.envelope_names, st) if v))
        env.message += (f"; the model extrapolates in {', '.join(out_names)}" if box == "training box"
                        else f"; the plant's physics is not valid in {', '.join(out_names)}")
    else:
        env.message = f"inside the {box} (policy {d.policy})"
    if d.halted_reason == "held":
        env.message = f"held at the last state inside the {box}: " + env.message
    elif d.halted_reason == "stopped":
        env.message = "stopped: " + env.message
    elif d.halted_reason == "diverged":
        env.message = "diverged: non-finite state; holding the last finite state"
    if d.nonfinite:
        env.message += f"; {d.nonfinite} non-finite states not published"
    env.values = [K(key="envelope", value=box), K(key="policy", value=d.policy),
                  K(key="steps_outside", value=str(c.get("steps_outside", 0))),
                  K(key="outside", value=" ".join(out_names)),
                  K(key="unchecked", value=" ".join(d.unchecked)),
                  K(key="nonfinite_suppressed", value=str(d.nonfinite)),
                  K(key="last_reset", value=d.last_reset or "never")] + \
        [K(key=n, value=d.envelope_text[n] + (f"; {int(s)} steps outside" if s else ""))
         for n, s in zip(d.envelope_names, d.envelope_steps)]
    cmd = DiagnosticStatus(name=f"{d.fqn}: commands", hardware_id="hsv_rom_sim")
    warn = d.rejected or d.outside_box_commands
    cmd.level = DiagnosticStatus.WARN if warn else DiagnosticStatus.OK
    if d.rejected:
        cmd.message = f"{d.rejected} rejected, last: {d.last_rejection}"
    else:
        cmd.message = f"{d.accepted} accepted"
    if d.outside_box_commands:
        cmd.message += f"; {d.outside_box_commands} outside the model's fin range"
    cmd.values = [K(key="accepted", value=str(d.accepted)), K(key="rejected", value=str(d.rejected))] + \
        [K(key=f"rejected_{r}", value=str(n)) for r, n in sorted(d.reasons.items())] + \
        [K(key="last_rejection", value=d.last_rejection),
         K(key="fin_cmd_mode", value=d.fin_cmd_mode),
         K(key="outside_box", value=str(d.outside_box_commands)),
         K(key="command", value=" ".join(f"{a:.6g}" for a in d.command)),
         K(key="last_reset", value=d.last_reset or "never")]
    statuses = [timing, env, cmd]
    if d.recording is not None:
        rec = DiagnosticStatus(name=f"{d.fqn}: recording", hardware_id="hsv_rom_sim")
        err = d.recording.get("error", "")
        rec.level = DiagnosticStatus.ERROR if err else DiagnosticStatus.OK
        rec.message = err or f"recording to {d.recording['directory']}"
        rec.values = [K(key="directory", value=d.recording["directory"]),
                      K(key="messages_written", value=d.recording["written"]),
                      K(key="messages_dropped", value=d.recording["dropped"])]
        statuses.append(rec)
    elif d.last_bag:
        rec = DiagnosticStatus(name=f"{d.fqn}: recording", hardware_id="hsv_rom_sim")
        rec.level = DiagnosticStatus.OK
        rec.message = f"not recording (record false); last bag {d.last_bag}"
        statuses.append(rec)
    return statuses


def output_publisher(node: Any, msg_type: Any, topic: str, qos: Any) -> Any:
    """A publisher of sim_node's outputs without rclpy's default event handlers (incompatible QoS
    and type: two waitables per publisher that every executor wake-up walks: 13-23 us each on a 2-core host); a
    subscriber's own default handlers still warn of a mismatch. The command subscriptions keep
    theirs: there the warning is the node's to give."""
    return node.create_publisher(msg_type, topic, qos,
                                 event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
