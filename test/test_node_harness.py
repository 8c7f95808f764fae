"""Helpers for the sim_node / maneuver_node tests (no tests here).

Each test module calls :func:`use_own_domain` at import so that its nodes live in their own
ROS domain (from the pid and a per-module offset) and other engineers' tests cannot talk to
them; :func:`start_node` launches an executable with ``--ros-args``, :class:`Listener` is the
test's own rclpy node that records what it receives.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

REPO = Path(__file__).resolve().parent.parent


def use_own_domain(offset: int) -> int:
    dom = 1 + (os.getpid() * 7 + offset) % 200
    os.environ["ROS_DOMAIN_ID"] = str(dom)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return dom


def shipped_model_exists() -> bool:
    from hsv_rom_sim.rom.model_file import default_model_path
    return default_model_path().exists()


def model_params() -> list[str]:
    """Parameters that give sim_node its model: the defaults (the shipped IC3X ROM)."""
    assert shipped_model_exists(), ("the shipped model hsv_rom_sim/models/ic3x_default.npz is missing; "
                                    "the sim_node tests run on it")
    return []


REFERENCE = ["plant:=reference", "step_rate_hz:=100.0", "publish_rate_hz:=50.0"]


def start_node(params: Sequence[str], exe: Sequence[str] | None = None, env: dict | None = None,
               cwd: str | Path | None = None) -> subprocess.Popen:
    cmd = list(exe or [sys.executable, "-m", "hsv_rom_sim.ros.sim_node"]) + ["--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env or os.environ.copy(), cwd=cwd or REPO, start_new_session=True)


def stop_node(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 20.0) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def diag(lis: "Listener", name: str) -> tuple[Any, dict[str, str]]:
    """The newest DiagnosticStatus called ``name`` received on /diagnostics and its key-values."""
    for arr in reversed(lis.messages("/diagnostics")):
        for s in arr.status:
            if s.name == name:
                return s, {kv.key: kv.value for kv in s.values}
    return None, {}


def stamp(m: Any) -> float:
    """A message's header stamp in seconds."""
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


class Listener:
    """A test node spinning in a background thread; ``got[topic]`` lists received messages."""

    def __init__(self, name: str = "test_listener") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                              reliability=ReliabilityPolicy.RELIABLE)
        self.got: dict[str, list] = {}
        self._clients: dict[str, Any] = {}
        self.lock = threading.Lock()
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:   # noqa: BLE001 - shutting down
                break

    def listen(self, topic: str, cls: Any) -> None:
        self.got.setdefault(topic, [])

        def cb(msg: Any, topic: str = topic) -> None:
            with self.lock:
                self.got[topic].append(msg)
        self.node.create_subscription(cls, topic, cb, self.qos)

    def messages(self, topic: str) -> list:
        with self.lock:
            return list(self.got.get(topic, []))

    def wait_for(self, cond: Callable[[], bool], timeout: float, what: str = "condition") -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.01)

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        cli = self._clients.get(name)
        if cli is None:
            cli = self._clients[name] = self.node.create_client(srv_type, name)
            if not cli.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"service {name} not available")
        fut = cli.call_async(request)
        end = time.monotonic() + timeout
        while not fut.done():
            if time.monotonic() > end:
                raise TimeoutError(f"service {name} did not answer")
            time.sleep(0.001)
        return fut.result()

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=5)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)
