"""Shared test set-up: the ROS domain, discovery on this host only, and a foreign sim_node.

- ROS_DOMAIN_ID: the user's when set (the suite runs beside the user's live ROS graph and must
  pass there); otherwise one from the pid, so that two parallel runs of the suite do not meet
  (and one per pytest-xdist worker, from the worker's own pid).
- The ``serial`` marker: the rooms whose tests start nodes, processes on a schedule or time
  wall-clock behaviour (ROS, bag, real-time, analysis of recorded runs; any ``ros`` test; a module
  that sets ``pytestmark = pytest.mark.serial``). ``make test`` runs the other tests on two
  pytest-xdist workers first, then these alone, so no timing is judged beside another test.
- ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST unless the user set it.
- A *foreign* sim_node, with the default name /sim_node in the root namespace and its /clock,
  runs for the whole session whenever a ROS test is collected (HSV_TEST_FOREIGN_NODE=0 turns it
  off): the node tests address only the nodes they start (test_node_harness.py), and at the end
  the session checks that no test talked to the foreign node (no command, no parameter change).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

if "ROS_DOMAIN_ID" not in os.environ or os.environ.get("HSV_TEST_DOMAIN_FROM_PID") == "1":
    os.environ["HSV_TEST_DOMAIN_FROM_PID"] = "1"      # inherited by xdist workers: each its own
    os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 200)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

#: the rooms (test/<room>/) whose every test is ``serial`` (see above)
SERIAL_ROOMS = ("ros", "bag", "realtime", "analysis")

FOREIGN_PARAMS = ["step_rate_hz:=100.0", "publish_rate_hz:=10.0", "diagnostics_rate_hz:=2.0",
                  "publish_clock:=true"]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    root = config.rootpath / "test"
    for item in items:
        try:
            room = item.path.relative_to(root).parts[0]
        except ValueError:
            continue
        if room in SERIAL_ROOMS or item.get_closest_marker("ros"):
            item.add_marker(pytest.mark.serial)


def _wants_foreign(session: pytest.Session) -> bool:
    if os.environ.get("HSV_TEST_FOREIGN_NODE", "1") == "0":
        return False
    return any(item.get_closest_marker("ros") for item in session.items)


@pytest.fixture(scope="session", autouse=True)
def foreign_sim_node(request: pytest.FixtureRequest):
    """A sim_node named /sim_node, not started by any test, in the suite's domain (see above)."""
    if not _wants_foreign(request.session):
        yield None
        return
    try:
        import rclpy  # noqa: F401
    except ImportError:
        yield None
        return
    cmd = [sys.executable, "-m", "hsv_rom_sim.ros.sim_node", "--ros-args"]
    for p in FOREIGN_PARAMS:
        cmd += ["-p", p]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    yield proc
    problems = _foreign_node_untouched(proc)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out = proc.communicate(timeout=20)[0]
    except subprocess.TimeoutExpired:
        proc.kill()
        out = proc.communicate()[0]
    if problems:
        pytest.fail("the foreign /sim_node was touched by the tests: " + "; ".join(problems)
                    + "\n" + out[-2000:], pytrace=False)


def _foreign_node_untouched(proc: subprocess.Popen) -> list[str]:
    """What the tests changed on the foreign node: commands it counted, parameters set."""
    if proc.poll() is not None:
        return [f"it exited early with code {proc.returncode}"]
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"foreign_check_{os.getpid()}", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    problems: list[str] = []
    try:
        cmds: dict[str, str] = {}

        def on_diag(arr: DiagnosticArray) -> None:
            for s in arr.status:
                if s.name.endswith("commands") and s.name.split(":")[0].strip("/") == "sim_node":
                    cmds.update({kv.key: kv.value for kv in s.values})
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        cli = node.create_client(GetParameters, "/sim_node/get_parameters")
        if not cli.wait_for_service(timeout_sec=30):
            return ["its parameter service did not answer"]
        want = {"real_time_factor": 1.0, "envelope_policy": "warn", "record": False,
                "publish_rate_hz": 10.0}
        fut = cli.call_async(GetParameters.Request(names=list(want)))
        end = time.monotonic() + 30
        while time.monotonic() < end and not (fut.done() and cmds):
            ex.spin_once(timeout_sec=0.1)
        if not fut.done():
            return ["its parameters could not be read"]
        vals = dict(zip(want, (parameter_value_to_python(v) for v in fut.result().values)))
        problems += [f"parameter {k} = {vals.get(k)!r}, was {v!r}" for k, v in want.items()
                     if vals.get(k) != v]
        if not cmds:
            problems.append("no commands status on /diagnostics")
        elif cmds.get("accepted") != "0" or cmds.get("rejected") != "0":
            problems.append(f"commands accepted {cmds.get('accepted')}, rejected {cmds.get('rejected')}")
    finally:
        ex.remove_node(node)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return problems
