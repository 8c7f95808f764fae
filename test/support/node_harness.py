"""Helpers for the sim_node / maneuver_node / replay_node tests (no tests here).

Isolation (users run this suite next to their own live ROS graphs): the suite keeps the user's
ROS_DOMAIN_ID (conftest.py picks one only when none is set), and every node a test starts lives in
a namespace of its own, unique to this test run (:func:`unique_ns`), with /clock remapped into it.
The test's own rclpy node (:class:`Listener`) addresses only that namespace: ``lis.listen("/odom")``
subscribes to ``<ns>/odom``, ``lis.call(..., "/sim_node/step")`` calls ``<ns>/sim_node/step``;
/diagnostics stays global and :func:`diag` picks the statuses of the test's node by its fully
qualified name. A foreign ``/sim_node`` in the same domain (conftest.py starts one for the whole
session) therefore changes no result.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Sequence

REPO = Path(__file__).resolve().parents[2]

#: This test run's tag: every namespace a test gives its nodes contains it.
RUN_TAG = uuid.uuid4().hex[:8]
_SEQ = itertools.count()
#: Topics that keep their global name (everything else a test names is resolved into its namespace).
GLOBAL_TOPICS = ("/diagnostics", "/rosout", "/parameter_events")


def unique_ns(tag: str = "t") -> str:
    """A namespace no other node on the host uses: /hsvt_<run>_<tag>_<n>."""
    return f"/hsvt_{RUN_TAG}_{tag}_{next(_SEQ)}"


def use_own_domain(offset: int = 0) -> str:
    """Kept for modules that call it: the domain is the user's (or conftest's), never overridden."""
    return os.environ["ROS_DOMAIN_ID"]


def shipped_model_exists() -> bool:
    from hsv_rom_sim.rom.model_file import default_model_path
    return default_model_path().exists()


def model_params() -> list[str]:
    """Parameters that give sim_node the shipped paper-form model: the fault tests were written
    about its narrow Table 3 box (fins about trim, q...); the default envelope model has its own
    node tests."""
    from hsv_rom_sim.rom.model_file import paper_model_path
    assert paper_model_path().exists(), f"the shipped model {paper_model_path()} is missing"
    return ["model_path:=paper"]


REFERENCE = ["plant:=reference", "step_rate_hz:=100.0", "publish_rate_hz:=50.0"]


def ros_args(ns: str | None, name: str | None = None, remap_clock: bool = True) -> list[str]:
    """``--ros-args`` remapping rules that put a node into ``ns`` (and /clock with it)."""
    out: list[str] = []
    if ns:
        out += ["-r", f"__ns:={ns}"]
        if remap_clock:
            out += ["-r", "/clock:=clock"]
    if name:
        out += ["-r", f"__node:={name}"]
    return out


def start_node(params: Sequence[str], exe: Sequence[str] | None = None, env: dict | None = None,
               cwd: str | Path | None = None, ns: str | None = None, name: str | None = None,
               args: Sequence[str] = ()) -> subprocess.Popen:
    """Launch a node (default sim_node) with ``-p`` params in namespace ``ns`` (a fresh unique one
    when None); ``proc.ns`` is the namespace. ``args`` go before ``--ros-args``."""
    ns = ns or unique_ns("node")
    cmd = list(exe or [sys.executable, "-m", "hsv_rom_sim.ros.sim_node"]) + list(args) + ["--ros-args"]
    cmd += ros_args(ns, name)
    for p in params:
        cmd += ["-p", p]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env or os.environ.copy(), cwd=cwd or REPO, start_new_session=True)
    proc.ns = ns  # type: ignore[attr-defined]
    return proc


def stop_node(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 20.0) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def fly_paused_run(params: Sequence[str], tag: str, ready_topic: str = "/odom",
                   timeout: float = 120.0) -> tuple[int, str, Listener]:
    """Start sim_node paused (``start_paused:=true`` among ``params``, a ``duration_s`` set) in a
    fresh namespace, unpause it once ``ready_topic`` is published and wait for the run to end;
    returns (exit code, output, the closed listener: its ``resolve`` names the run's topics)."""
    from std_srvs.srv import SetBool
    lis = Listener(tag)
    p = start_node(list(params), ns=lis.ns)
    try:
        lis.wait_for(lambda: lis.count_publishers(ready_topic) > 0, 90, "sim_node")
        assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
        lis.wait_for(lambda: p.poll() is not None, timeout, "the run to end")
    finally:
        rc, out = stop_node(p)
        lis.close()
    return rc, out, lis


def diag(lis: Listener, name: str) -> tuple[Any, dict[str, str]]:
    """The newest DiagnosticStatus called ``name`` of the listener's node ("sim_node: timing"
    means "<its fully qualified name>: timing") received on /diagnostics, and its key-values."""
    want = lis.status_name(name)
    for arr in reversed(lis.messages("/diagnostics")):
        for s in arr.status:
            if s.name == want:
                return s, {kv.key: kv.value for kv in s.values}
    return None, {}


def stamp(m: Any) -> float:
    """A message's header stamp in seconds."""
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


class Listener:
    """A test node spinning in a background thread; ``got[topic]`` lists received messages.

    ``ns``: the namespace of the nodes under test (absolute names a test gives are resolved into
    it, see the module docstring); ``node_name``: the name of the node whose diagnostics and
    services the test reads (default sim_node).
    """

    def __init__(self, name: str = "test_listener", ns: str | None = None,
                 node_name: str = "sim_node") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        self.rclpy = rclpy
        self.ns = (ns or unique_ns("lis")).rstrip("/")
        self.node_name = node_name
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(f"{name}_{RUN_TAG}", namespace=(self.ns or "") + "_test",
                                      context=self.ctx)
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                              reliability=ReliabilityPolicy.RELIABLE)
        self.got: dict[str, list] = {}
        self.sent: dict[str, list[float]] = {}
        self._clients: dict[str, Any] = {}
        self.lock = threading.Lock()
        self._arrived = threading.Condition()     # notified at every message kept (wait_for)
        self._n_arrived = 0
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    # --- names ---------------------------------------------------------------------------
    def resolve(self, name: str) -> str:
        """``/odom`` -> ``<ns>/odom``; global topics and relative names unchanged."""
        if name.startswith("/") and name not in GLOBAL_TOPICS and not name.startswith(self.ns + "/"):
            return self.ns + name
        return name

    @property
    def fqn(self) -> str:
        """Fully qualified name of the node under test."""
        return f"{self.ns}/{self.node_name}"

    def status_name(self, name: str) -> str:
        """"sim_node: timing" -> "<fqn>: timing" (diagnostic status names carry the node's name)."""
        head, sep, rest = name.partition(": ")
        return f"{self.fqn}: {rest}" if sep and head == "sim_node" else name

    # --- graph -----------------------------------------------------------------------------
    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:   # noqa: BLE001 - shutting down
                break

    def listen(self, topic: str, cls: Any) -> None:
        """Keep what arrives on ``topic`` (resolved); on /diagnostics only the arrays of the nodes
        under test (a status named ``<ns>/...``), not those of other nodes in the domain."""
        self.got.setdefault(topic, [])
        self.sent.setdefault(topic, [])
        mine = self.ns + "/"

        def cb(msg: Any, info: Any, topic: str = topic) -> None:
            if topic == "/diagnostics" and not any(s.name.startswith(mine) for s in msg.status):
                return
            with self.lock:
                self.got[topic].append(msg)
                self.sent[topic].append(info["source_timestamp"] * 1e-9)
            with self._arrived:
                self._n_arrived += 1
                self._arrived.notify_all()
        self.node.create_subscription(cls, self.resolve(topic), cb, self.qos)

    def publisher(self, cls: Any, topic: str, qos: Any = None) -> Any:
        return self.node.create_publisher(cls, self.resolve(topic), qos or self.qos)

    def count_publishers(self, topic: str) -> int:
        """Publishers of ``topic`` in the namespace under test (global topics: only its nodes)."""
        name = self.resolve(topic)
        if name in GLOBAL_TOPICS:
            return sum(1 for i in self.node.get_publishers_info_by_topic(name)
                       if i.node_namespace == self.ns)
        return self.node.count_publishers(name)

    def messages(self, topic: str) -> list:
        with self.lock:
            return list(self.got.get(topic, []))

    def sent_at(self, topic: str) -> list[tuple[float, Any]]:
        """(the publisher's source timestamp [s, system clock: time.time()], message) of everything
        received on ``topic``: when the node sent it, whatever this listener's own delays."""
        with self.lock:
            return list(zip(self.sent.get(topic, []), self.got.get(topic, [])))

    def wait_for(self, cond: Callable[[], bool], timeout: float, what: str = "condition") -> None:
        """Until ``cond()``: checked again at every message this listener keeps (a lockstep loop
        waits for its state, not for a poll period) and every 10 ms (the graph, futures)."""
        end = time.monotonic() + timeout
        while True:
            seen = self._n_arrived
            if cond():
                return
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
            with self._arrived:
                if self._n_arrived == seen:              # nothing arrived since cond() looked
                    self._arrived.wait(min(0.01, left))

    def client(self, srv_type: Any, name: str, timeout: float = 10.0) -> Any:
        """A service client of ``name`` (resolved), ready (or TimeoutError)."""
        name = self.resolve(name)
        cli = self._clients.get(name)
        if cli is None:
            cli = self._clients[name] = self.node.create_client(srv_type, name)
            if not cli.wait_for_service(timeout_sec=timeout):
                del self._clients[name]
                raise TimeoutError(f"service {name} not available")
        return cli

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        cli = self.client(srv_type, name, timeout)
        fut = cli.call_async(request)
        done = threading.Event()
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout) and not fut.done():
            raise TimeoutError(f"service {self.resolve(name)} did not answer")
        return fut.result()

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=5)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)
