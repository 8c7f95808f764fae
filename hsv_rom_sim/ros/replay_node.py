"""replay_node: republish a bag's topics with their recorded timing (like ``ros2 bag play``).

    replay_node BAG [--rate R] [--start-offset S] [--playback-duration D] [--loop]
                [--topics T ...] [--exclude T ...] [--remap OLD:=NEW ...] [--clock [HZ]]
                [--delay S] [--wait-for-subscribers N] [--json PATH] [--ros-args ...]

Messages go out as their recorded CDR bytes on publishers with the recorded QoS
(offered_qos_profiles: reliability/durability/depth). Pacing is on absolute deadlines of a
steady clock: message k is sent at ``t0 + (log_time_k - log_time_first) / rate`` on
``time.perf_counter_ns`` (sleep until shortly before, then spin), never ``sleep(dt)``; after a
pause of the host the overdue messages go out at once and the schedule holds. ``--clock HZ``
publishes rosgraph_msgs/Clock (the current bag time) on /clock at HZ wall-clock ticks, as
``ros2 bag play --clock`` does (recorded /clock topics are then not replayed). Progress goes to
stderr when it is a terminal; ``--json`` writes the run's statistics (per-topic counts, lateness
percentiles against the deadlines).
"""
from __future__ import annotations

import argparse
import heapq
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

from ..bag.qos import to_qos_profile
from ..bag.reader import BagReader
from ..bag.schemas import get_message_class
from .args import split_ros_args

__all__ = ["ReplayOptions", "ReplayStats", "Replayer", "ReplayNode", "main"]

_CLOCK_TYPE = "rosgraph_msgs/msg/Clock"


@dataclass
class ReplayOptions:
    """What to replay and how fast. Times in seconds; ``rate`` > 0 is the speed factor."""

    bag: str
    rate: float = 1.0
    start_offset_s: float = 0.0
    duration_s: float | None = None
    loop: bool = False
    max_loops: int = 0                      # 0: forever when loop is set
    topics: list[str] | None = None
    exclude: list[str] = field(default_factory=list)
    remap: dict[str, str] = field(default_factory=dict)
    clock_hz: float | None = None
    delay_s: float = 0.0
    wait_for_subscribers: int = 0
    wait_timeout_s: float = 10.0
    spin_us: float = 1000.0
    realtime_priority: int = 0              # > 0: run the pacing thread SCHED_FIFO at this priority
    progress: bool | None = None            # None: when stderr is a terminal

    def __post_init__(self) -> None:
        if not (self.rate > 0 and np.isfinite(self.rate)):
            raise ValueError(f"--rate: must be a finite number > 0, got {self.rate}")
        if not self.start_offset_s >= 0:
            raise ValueError(f"--start-offset: must be >= 0 s, got {self.start_offset_s}")
        if self.duration_s is not None and not (self.duration_s > 0):
            raise ValueError(f"--playback-duration: must be > 0 s, got {self.duration_s}")
        if self.clock_hz is not None and not (self.clock_hz > 0):
            raise ValueError(f"--clock: must be a frequency > 0 Hz, got {self.clock_hz}")
        for flag, v in (("--delay", self.delay_s), ("--spin-us", self.spin_us),
                        ("--wait-timeout", self.wait_timeout_s)):
            if not v >= 0:
                raise ValueError(f"{flag}: must be >= 0, got {v}")
        if not 0 <= self.realtime_priority <= 99:
            raise ValueError(f"--realtime: priority must be in [0, 99], got {self.realtime_priority}")


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    clock_ticks: int = 0
    loops: int = 0
    lateness_us: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    bag_span_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        lat = np.asarray(self.lateness_us) if self.lateness_us else np.zeros(1)
        return {"published": self.published, "messages": int(sum(self.published.values())),
                "clock_ticks": self.clock_ticks, "loops": self.loops, "wall_s": self.wall_s,
                "bag_span_s": self.bag_span_s,
                "lateness_us": {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                                "max": float(lat.max())}}


def parse_remaps(items: Sequence[str] | None) -> dict[str, str]:
    out = {}
    for it in items or []:
        if ":=" not in it:
            raise ValueError(f"--remap {it!r}: expected OLD:=NEW")
        old, new = it.split(":=", 1)
        if not old or not new:
            raise ValueError(f"--remap {it!r}: empty topic name")
        out[old] = new
    return out


class Replayer:
    """Plays ``options.bag`` through publishers of ``node`` (an rclpy Node)."""

    def __init__(self, node: Node, options: ReplayOptions) -> None:
        self.node = node
        self.opt = options
        self.reader = BagReader(options.bag)
        topics = self.reader.topics()
        if options.topics:
            missing = [t for t in options.topics if t not in topics]
            if missing:
                raise ValueError(f"--topics {missing} not in the bag; it has {sorted(topics)}")
        bad_remap = [t for t in options.remap if t not in topics]
        if bad_remap:
            raise ValueError(f"--remap of {bad_remap}: not in the bag; it has {sorted(topics)}")
        sel = [t for t in (options.topics or topics) if t not in options.exclude and topics[t].count > 0]
        if options.clock_hz is not None:
            clocks = [t for t in sel if topics[t].msg_type == _CLOCK_TYPE]
            if clocks:
                node.get_logger().info(f"--clock: not replaying recorded clock topics {clocks}")
            sel = [t for t in sel if topics[t].msg_type != _CLOCK_TYPE]
        if not sel:
            raise ValueError("no topics with messages to replay")
        self.topics = sel
        self.publishers: dict[str, Any] = {}
        for t in sel:
            info = topics[t]
            cls = get_message_class(info.msg_type)
            qos = to_qos_profile(info.qos)
            self.publishers[t] = node.create_publisher(cls, options.remap.get(t, t), qos)
        self.clock_pub = None
        if options.clock_hz is not None:
            self.clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=10))
        rng = self.reader.time_range_ns()
        if rng is None:
            raise ValueError(f"{options.bag}: the bag holds no messages")
        self.bag_start = rng[0]
        self.bag_end = rng[1]
        self.t_start = self.bag_start + int(round(options.start_offset_s * 1e9))
        self.t_end = (self.bag_end + 1 if options.duration_s is None
                      else min(self.bag_end + 1, self.t_start + int(round(options.duration_s * 1e9))))
        if self.t_start > self.bag_end:
            raise ValueError(f"--start-offset {options.start_offset_s} s is past the end of the bag "
                             f"({(self.bag_end - self.bag_start) * 1e-9:.3f} s long)")
        self.stats = ReplayStats(published={self.opt.remap.get(t, t): 0 for t in sel})
        self._stop = False
        self.realtime = False

    def stop(self) -> None:
        self._stop = True

    def _events(self) -> Iterator[tuple[int, int, str | None, bytes | None]]:
        """(bag time ns, order, topic or None for a clock tick, data) in playback order."""
        msgs = ((m.log_time_ns, 1, m.topic, m.msg) for m in
                self.reader.raw_messages(self.topics, start_ns=self.t_start, end_ns=self.t_end))
        if self.clock_pub is None or self.opt.clock_hz is None:
            return msgs
        step = int(round(self.opt.rate / self.opt.clock_hz * 1e9))   # bag ns per wall tick
        ticks = ((self.t_start + j * step, 0, None, None) for j in range(0, (self.t_end - self.t_start) // step + 1))
        return heapq.merge(ticks, msgs, key=lambda e: (e[0], e[1]))

    def _wait_for_subscribers(self) -> None:
        n = self.opt.wait_for_subscribers
        if n <= 0:
            return
        deadline = time.monotonic() + self.opt.wait_timeout_s
        while time.monotonic() < deadline and not self._stop:
            if all(p.get_subscription_count() >= n for p in self.publishers.values()):
                return
            time.sleep(0.01)
        counts = {t: p.get_subscription_count() for t, p in self.publishers.items()}
        self.node.get_logger().warning(f"started without {n} subscriber(s) on every topic: {counts}")

    def _enter_realtime(self) -> None:
        prio = self.opt.realtime_priority
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))   # this thread only
            self.realtime = True
        except (AttributeError, OSError) as exc:
            self.node.get_logger().warning(f"--realtime {prio}: SCHED_FIFO not permitted ({exc}); "
                                           "pacing with the normal scheduler")

    def _leave_realtime(self) -> None:
        if self.realtime:
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
            self.realtime = False

    def run(self) -> ReplayStats:
        try:
            self._enter_realtime()
            return self._run()
        finally:
            self._leave_realtime()

    def _run(self) -> ReplayStats:
        self._wait_for_subscribers()
        if self.opt.delay_s:
            time.sleep(self.opt.delay_s)
        show = sys.stderr.isatty() if self.opt.progress is None else self.opt.progress
        span = (self.t_end - 1 - self.t_start) * 1e-9
        self.stats.bag_span_s = span
        spin_ns = int(self.opt.spin_us * 1000)
        inv_rate = 1.0 / self.opt.rate
        perf = time.perf_counter_ns
        wall0 = perf()
        late: list[int] = []
        loops = 0
        clock_msg = Clock() if self.clock_pub is not None else None
        names = {t: self.opt.remap.get(t, t) for t in self.topics}
        while not self._stop:
            t0 = perf() + 2_000_000        # first event 2 ms from now
            prev = t0
            next_progress = 0
            for bag_ns, _order, topic, data in self._events():
                if self._stop or not rclpy.ok(context=self.node.context):
                    self._stop = True
                    break
                deadline = t0 + int((bag_ns - self.t_start) * inv_rate)
                # sleep until shortly before the deadline, then spin; the spin window is at
                # most a quarter of the gap to the previous event (bounded CPU at high rates)
                spin = min(spin_ns, (deadline - prev) >> 2)
                prev = deadline
                now = perf()
                if deadline - now > spin:
                    time.sleep((deadline - now - spin) * 1e-9)
                while perf() < deadline:
                    pass
                if topic is None:
                    assert clock_msg is not None and self.clock_pub is not None   # ticks only with --clock
                    clock_msg.clock.sec, clock_msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
                    self.clock_pub.publish(clock_msg)
                    self.stats.clock_ticks += 1
                else:
                    self.publishers[topic].publish(data)
                    late.append(perf() - deadline)
                    self.stats.published[names[topic]] += 1
                if show and now >= next_progress:
                    next_progress = now + 200_000_000
                    pos = (bag_ns - self.t_start) * 1e-9
                    sys.stderr.write(f"\r[replay] {pos:9.3f} / {span:.3f} s  x{self.opt.rate:g}  "
                                     f"loop {loops + 1}  {sum(self.stats.published.values())} msgs   ")
                    sys.stderr.flush()
            loops += 1
            if not self.opt.loop or (self.opt.max_loops and loops >= self.opt.max_loops):
                break
        self.stats.loops = loops
        self.stats.wall_s = (perf() - wall0) * 1e-9
        self.stats.lateness_us = [v * 1e-3 for v in late]
        if show:
            sys.stderr.write("\n")
        return self.stats

    def close(self) -> None:
        self.reader.close()


class ReplayNode(Node):
    """The ``replay_node`` node: a :class:`Replayer` of ``options`` on its publishers."""

    def __init__(self, options: ReplayOptions) -> None:
        super().__init__("replay_node")
        self.replayer = Replayer(self, options)

    def run(self) -> ReplayStats:
        return self.replayer.run()

    def destroy_node(self) -> None:
        self.replayer.close()
        super().destroy_node()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="replay_node", description="Republish a bag's topics with their "
                                "recorded timing (rosbag2-style MCAP bag directory or .mcap file).")
    p.add_argument("bag")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="speed factor (default 1.0)")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="start S seconds after the bag's first message")
    p.add_argument("--playback-duration", "--duration", type=float, default=None, metavar="D",
                   help="play D seconds of bag time")
    p.add_argument("-l", "--loop", action="store_true", help="play again from the start offset when done")
    p.add_argument("--max-loops", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these recorded topics")
    p.add_argument("--exclude", nargs="+", default=[], metavar="TOPIC", help="do not replay these topics")
    p.add_argument("-m", "--remap", nargs="+", default=[], metavar="OLD:=NEW", help="publish OLD on NEW")
    p.add_argument("--clock", type=float, nargs="?", const=40.0, default=None, metavar="HZ",
                   help="publish /clock at HZ (default 40 when given without a value)")
    p.add_argument("-d", "--delay", type=float, default=0.0, metavar="S", help="sleep S seconds before playing")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="wait (up to --wait-timeout) until every publisher has N subscribers (a subscriber "
                        "matches a moment later: add --delay 0.5 for the first messages to arrive on time)")
    p.add_argument("--wait-timeout", type=float, default=10.0, metavar="S")
    p.add_argument("--spin-us", type=float, default=1000.0,
                   help="busy-wait up to this long before each deadline (default 1000, at most a quarter "
                        "of the interval)")
    p.add_argument("--realtime", type=int, nargs="?", const=10, default=0, metavar="PRIO",
                   help="pace in a SCHED_FIFO thread (priority PRIO, default 10) where permitted")
    p.add_argument("--progress", dest="progress", action="store_true", default=None, help="always show progress")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--json", metavar="PATH", help="write playback statistics as JSON")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    ours, ros = split_ros_args(raw)
    args = build_parser().parse_args(ours)
    try:
        opt = ReplayOptions(bag=args.bag, rate=args.rate, start_offset_s=args.start_offset,
                            duration_s=args.playback_duration, loop=args.loop, max_loops=args.max_loops,
                            topics=args.topics, exclude=args.exclude, remap=parse_remaps(args.remap),
                            clock_hz=args.clock, delay_s=args.delay,
                            wait_for_subscribers=args.wait_for_subscribers, wait_timeout_s=args.wait_timeout,
                            spin_us=args.spin_us, realtime_priority=args.realtime, progress=args.progress)
    except ValueError as exc:
        print(f"replay_node: error: {exc}", file=sys.stderr)
        return 1
    if not Path(opt.bag).exists():
        print(f"replay_node: error: no bag at {opt.bag}", file=sys.stderr)
        return 1
    rclpy.init(args=[sys.argv[0], *ros])
    node: ReplayNode | None = None
    code = 0
    try:
        node = ReplayNode(opt)
        s = node.run().summary()
        node.get_logger().info(
            f"published {s['messages']} messages ({s['loops']} loop(s)) in {s['wall_s']:.3f} s; lateness "
            f"p50 {s['lateness_us']['p50']:.0f} us, p99 {s['lateness_us']['p99']:.0f} us, "
            f"max {s['lateness_us']['max']:.0f} us")
        if args.json:
            Path(args.json).write_text(json.dumps(s, indent=2), encoding="utf-8")
    except ValueError as exc:
        print(f"replay_node: error: {exc}", file=sys.stderr)
        code = 1
    except KeyboardInterrupt:
        code = 130
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
