"""maneuver_node: publish a fin-command profile at a fixed rate, then exit.

    maneuver_node --config config/maneuver_paper.yaml           # the paper's 3-s, 1-deg top-hat
    maneuver_node --type doublet --amplitude-deg 1 -1 1 -1 --width-s 0.3 --rate-hz 200
    maneuver_node --config config/maneuver_sweep.yaml --time-source sim   # follow /clock

Profiles (:mod:`hsv_rom_sim.sim.maneuvers`): tophat (the paper's, default: +1 deg on every fin
for 1 s from t = 0.5 s in a 3-s run), step, doublet, sweep, constant; all relative to ``base``:
``trim`` (the model's trim fins; the reference plant's when no model file is at hand), ``zero``
or four numbers in degrees. Flags override the YAML file, which overrides the defaults.

It waits (``--wait-s``) for a subscriber on the topic, then publishes sample k = u(k / rate) at
t0 + k / rate for k = 0 .. duration * rate: on the wall clock (steady, absolute schedule) or,
with ``--time-source sim``, when /clock passes that time after the first clock it sees. Topic
``fin_cmd`` takes std_msgs/Float64MultiArray (fin1..fin4 order), ``fin_cmd_joint``
sensor_msgs/JointState by name. QoS reliable, keep-last 10 (what sim_node subscribes with). At the
end it waits for the subscribers to acknowledge and exits 0; 1 on no subscriber, 2 on bad input.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..realtime.sched import sleep_until
from ..util.validate import Field, check_fields
from ..util.yamlio import load_yaml
from .args import split_ros_args

__all__ = ["ManeuverConfig", "ManeuverNode", "load_config", "build_schedule", "main"]

from ..util.units import DEG
TOPICS = ("fin_cmd", "fin_cmd_joint")

#: The checked fields of a manoeuvre file (util/validate.py).
FIELDS: tuple[Field, ...] = (
    Field("maneuver", "mapping", {"type": "tophat"}, "the profile (sim/maneuvers.py; degrees)"),
    Field("rate_hz", "float", 100.0, "commands per second", lo=0.0, lo_open=True, hi=10000.0, unit="Hz"),
    Field("topic", "str", "fin_cmd", "the command topic", choices=TOPICS),
    Field("time_source", "str", "wall", "profile time: the wall clock or /clock", choices=("wall", "sim")),
    Field("wait_s", "float", 30.0, "wait this long for a subscriber", lo=0.0, unit="s"),
    Field("model_path", "str", "", "model whose trim is the base ('' = the shipped one)"),
    Field("plant", "str", "ic3x", "the plant, when no model is at hand"),
    Field("input_names", "str_list", ["fin1", "fin2", "fin3", "fin4"], "the fins, in command order"),
)
@dataclass
class ManeuverConfig:
    """What to publish (the profile in ``maneuver``, degrees at this boundary) and how."""

    maneuver: dict[str, Any] = field(default_factory=lambda: {"type": "tophat"})
    rate_hz: float = 100.0
    base: Any = "trim"
    topic: str = "fin_cmd"
    time_source: str = "wall"
    wait_s: float = 30.0
    model_path: str = ""
    plant: str = "ic3x"
    input_names: list[str] = field(default_factory=lambda: ["fin1", "fin2", "fin3", "fin4"])

    def validate(self) -> ManeuverConfig:
        """Check every field (the table FIELDS; errors name the field and the range)."""
        v = check_fields(FIELDS, {k: getattr(self, k) for k in (f.name for f in FIELDS)})
        for k, x in v.items():
            setattr(self, k, x)
        if not (isinstance(self.base, str) and self.base in ("trim", "zero")):
            try:
                b = [float(v) for v in self.base]
            except (TypeError, ValueError):
                raise ValueError(f"base: must be 'trim', 'zero' or {len(self.input_names)} numbers in "
                                 f"degrees, got {self.base!r}") from None
            if len(b) != len(self.input_names) or not all(math.isfinite(v) for v in b):
                raise ValueError(f"base: need {len(self.input_names)} finite numbers in degrees, got {self.base!r}")
        return self


_KEYS = set(ManeuverConfig.__dataclass_fields__)


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> ManeuverConfig:
    """Defaults <- YAML file <- overrides; ``maneuver`` entries merge key by key."""
    data: dict[str, Any] = {}
    if path:
        with open(path) as fh:
            data = load_yaml(fh.read()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping at the top level")
        unknown = set(data) - _KEYS
        if unknown:
            raise ValueError(f"{path}: unknown keys {sorted(unknown)} (allowed: {sorted(_KEYS)})")
    man = dict(data.get("maneuver") or {"type": "tophat"})
    ov = dict(overrides or {})
    man.update(ov.pop("maneuver", {}) or {})
    merged = {**data, **{k: v for k, v in ov.items() if v is not None}, "maneuver": man}
    return ManeuverConfig(**merged).validate()


def base_fins(cfg: ManeuverConfig) -> np.ndarray:
    """The base command [rad]: the trim fins, zeros, or the configured degrees."""
    if isinstance(cfg.base, str):
        if cfg.base == "zero":
            return np.zeros(len(cfg.input_names))
        from ..sim.dynamics import load_dynamics
        from ..rom.model_file import default_model_path
        path = cfg.model_path or None
        if path is None and not default_model_path().exists():
            dyn = load_dynamics({"kind": "plant", "plant": cfg.plant})
        else:
            # only its trim: no compiled record to build, no numba to load (~1.5 s of start-up)
            dyn = load_dynamics({"kind": "rom", "model_path": path, "compiled": False})
        if list(dyn.input_names) != list(cfg.input_names):
            raise ValueError(f"base: the model's inputs {dyn.input_names} differ from {cfg.input_names}")
        return np.asarray(dyn.trim[1], dtype=float)
    return np.asarray([float(v) for v in cfg.base]) * DEG


def build_schedule(cfg: ManeuverConfig, base: np.ndarray | None = None):
    from ..sim.maneuvers import schedule_from_config
    return schedule_from_config(cfg.maneuver, base if base is not None else base_fins(cfg))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="maneuver_node", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", help="YAML file (see config/maneuver_*.yaml)")
    ap.add_argument("--type", choices=("tophat", "step", "doublet", "sweep", "constant"))
    ap.add_argument("--amplitude-deg", type=float, nargs="+", help="one value or one per fin")
    ap.add_argument("--start-s", type=float)
    ap.add_argument("--width-s", type=float, help="tophat on time / doublet half time")
    ap.add_argument("--duration-s", type=float)
    ap.add_argument("--f0-hz", type=float)
    ap.add_argument("--f1-hz", type=float)
    ap.add_argument("--sweep-s", type=float)
    ap.add_argument("--sweep", choices=("linear", "log"))
    ap.add_argument("--rate-hz", type=float)
    ap.add_argument("--base", nargs="+", help="trim | zero | four fin angles in degrees")
    ap.add_argument("--topic", choices=TOPICS)
    ap.add_argument("--time-source", choices=("wall", "sim"))
    ap.add_argument("--wait-s", type=float, help="wait this long for a subscriber")
    ap.add_argument("--model-path", help="model whose trim is the base (default: the shipped model)")
    ap.add_argument("--print", action="store_true", help="print the samples and exit (no ROS)")
    return ap


def _overrides(a: argparse.Namespace) -> dict[str, Any]:
    man: dict[str, Any] = {}
    for k in ("type", "start_s", "width_s", "duration_s", "f0_hz", "f1_hz", "sweep_s", "sweep"):
        v = getattr(a, k)
        if v is not None:
            man[k] = v
    if a.amplitude_deg is not None:
        man["amplitude_deg"] = a.amplitude_deg[0] if len(a.amplitude_deg) == 1 else a.amplitude_deg
    base = None
    if a.base is not None:
        base = a.base[0] if len(a.base) == 1 and a.base[0] in ("trim", "zero") else a.base
    return {"maneuver": man, "rate_hz": a.rate_hz, "base": base, "topic": a.topic,
            "time_source": a.time_source, "wait_s": a.wait_s, "model_path": a.model_path}


class ManeuverNode(Node):
    """Publishes the samples U (K, m) at the times t (K,) of a :class:`ManeuverConfig`."""

    def __init__(self, cfg: ManeuverConfig, t: np.ndarray, U: np.ndarray) -> None:
        super().__init__("maneuver_node")
        self.cfg, self.t, self.U = cfg, t, U
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.joint = cfg.topic == "fin_cmd_joint"
        self.pub = self.create_publisher(JointState if self.joint else Float64MultiArray, cfg.topic, qos)
        self.msg = JointState() if self.joint else Float64MultiArray()
        if self.joint:
            self.msg.name = list(cfg.input_names)
        self.k = 0
        self.t0_sim: float | None = None

    def send(self, u: np.ndarray) -> None:
        if self.joint:
            self.msg.header.stamp = self.get_clock().now().to_msg()
            self.msg.position = u.tolist()
        else:
            self.msg.data = u.tolist()
        self.pub.publish(self.msg)

    def _on_clock(self, c: Clock) -> None:
        ts = c.clock.sec + 1e-9 * c.clock.nanosec
        if self.t0_sim is None:
            self.t0_sim = ts
        rel = ts - self.t0_sim
        while self.k < self.t.size and self.t[self.k] <= rel + 1e-12:
            self.send(self.U[self.k])
            self.k += 1

    def run(self, ex: SingleThreadedExecutor) -> int:
        """Wait for a subscriber, publish every sample on schedule; the exit code."""
        cfg, log, t = self.cfg, self.get_logger(), self.t
        end = time.monotonic() + cfg.wait_s
        while self.pub.get_subscription_count() == 0:
            if time.monotonic() > end:
                log.error(f"no subscriber on {self.pub.topic_name} after {cfg.wait_s:g} s; nothing published")
                return 1
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.2)      # let the subscriber's side of the match settle
        log.info(f"publishing {cfg.maneuver.get('type', 'tophat')} on {self.pub.topic_name}: {t.size} "
                 f"samples at {cfg.rate_hz:g} Hz over {t[-1]:g} s ({cfg.time_source} time)")
        if cfg.time_source == "wall":
            t0 = time.perf_counter_ns()
            for k in range(t.size):
                sleep_until(t0 + int(round(t[k] * 1e9)), 200_000)
                self.send(self.U[k])
        else:
            clock_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                   reliability=ReliabilityPolicy.BEST_EFFORT)
            self.create_subscription(Clock, "/clock", self._on_clock, clock_qos)
            end = time.monotonic() + cfg.wait_s
            while self.k < t.size:
                ex.spin_once(timeout_sec=0.1)
                if self.t0_sim is None and time.monotonic() > end:
                    log.error(f"no /clock after {cfg.wait_s:g} s (is sim_node running with publish_clock?)")
                    return 1
        self.pub.wait_for_all_acked(Duration(seconds=5))
        log.info(f"done: {t.size} commands published")
        return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    user, ros_args = split_ros_args(argv[1:])
    a = _parser().parse_args(user)
    try:
        cfg = load_config(a.config, _overrides(a))
        sched = build_schedule(cfg)
    except (ValueError, OSError) as exc:
        print(f"maneuver_node: {exc}", file=sys.stderr)
        return 2
    t, U = sched.sample(cfg.rate_hz)
    if a.print:
        print("t_s " + " ".join(f"{n}_deg" for n in cfg.input_names))
        for tk, uk in zip(t, U):
            print(f"{tk:.6f} " + " ".join(f"{v / DEG:.6f}" for v in uk))
        return 0
    rclpy.init(args=[argv[0], *ros_args])
    node = ManeuverNode(cfg, t, U)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        return node.run(ex)
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
