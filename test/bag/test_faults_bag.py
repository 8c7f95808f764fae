"""Fault tolerance (issue #8, item 4): the bag's disk fills up or fails under a recording sim_node.

- A real full disk: the bag directory is a 256 KiB tmpfs (mounted by the test; we run as root,
  otherwise the test is skipped and the next one covers the writer). The node keeps simulating,
  /diagnostics reports ERROR (ENOSPC) on the recording status, and the bag keeps every chunk that
  was complete before the disk filled: it reads without recovery tools' help and `analyze
  recover` turns it into a finished bag.
- An unwritable disk (EIO on every write and fsync from some point on, injected at the writer's
  I/O seam inside a running node): same behaviour; the file is never finished (the footer cannot
  be written) and `analyze recover` restores what was durable.
SIGKILL / SIGINT / SIGTERM during a recording: test_node_bag.py.
"""
import errno
import math
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from node_harness import Listener, model_params, ros_args, start_node, stop_node, diag as _diag, stamp as _stamp

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

from hsv_rom_sim.analysis.cli import main as analyze  # noqa: E402
from hsv_rom_sim.bag.reader import BagReader  # noqa: E402



def _recording_error(lis):
    s, _ = _diag(lis, "sim_node: recording")
    return s is not None and s.level == DiagnosticStatus.ERROR


def _check_kept(bag: Path, tmp_path: Path, received: list, period: float, odom: str) -> int:
    """The bag's odometry is a gap-free run from the start, equal to what the listener got;
    `analyze recover` gives a finished bag with the same messages. Returns the odometry count."""
    with BagReader(bag) as r:
        topic = odom
        odom = [m.msg for m in r.messages([topic])]
        info = (r.truncated, r.issues, r.message_count, sorted((f.name, f.stat().st_size) for f in bag.iterdir()))
    assert len(odom) > 30, info
    st = np.array([_stamp(m) for m in odom])
    assert np.all(np.diff(st) > 0) and np.diff(st).max() <= period + 1e-9, np.diff(st).max()  # no hole
    by_stamp = {_stamp(m): m for m in received}
    common = [m for m in odom if _stamp(m) in by_stamp]
    assert common, "no overlap between the bag and the listener"
    for m in common:
        assert m.pose.pose.position.y == by_stamp[_stamp(m)].pose.pose.position.y
    fixed = tmp_path / "fixed"
    assert analyze(["recover", str(bag), "-o", str(fixed)]) == 0
    from rosbags.rosbag2 import Reader
    with Reader(fixed) as r:                                            # finished: footer, summary
        n = sum(c.msgcount for c in r.connections if c.topic == topic)
    assert n == len(odom)
    return len(odom)


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()}); the injected-error test covers it")
    try:
        yield mnt
    finally:
        if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_full_disk_keeps_the_node_simulating_reports_error_and_keeps_what_was_written(small_disk, tmp_path):
    lis = Listener("bag_full")
    lis.listen("/odom", Odometry)
    lis.listen("/diagnostics", DiagnosticArray)
    # 50 Hz states: a chunk per second (~0.1 MB) fits in the 256 KiB even when a flush is late
    # started paused and unpaused once the listener sees its publisher: the 256 KiB fill in ~2.5 s,
    # and a late DDS discovery (up to ~3.3 s here) must not leave the listener nothing in common
    p = start_node(model_params() + ["record:=true", f"bag_directory:={small_disk}", "bag_name:=full",
                                     "publish_rate_hz:=50.0", "start_paused:=true",
                                     "diagnostics_rate_hz:=10.0", "envelope_ignore:=['x', 'y']"], ns=lis.ns)
    try:
        from std_srvs.srv import SetBool
        lis.wait_for(lambda: lis.count_publishers("/odom") > 0 or p.poll() is not None, 90, "sim_node")
        assert p.poll() is None, stop_node(p)[1][-3000:]
        assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
        lis.wait_for(lambda: len(lis.messages("/odom")) > 0 or p.poll() is not None, 90, "odometry")
        assert p.poll() is None, stop_node(p)[1][-3000:]
        lis.wait_for(lambda: _recording_error(lis), 30, "the recording ERROR on /diagnostics")
        s, v = _diag(lis, "sim_node: recording")
        assert "No space left on device" in s.message, s.message
        t_err, w_err = _stamp(lis.messages("/odom")[-1]), time.monotonic()
        time.sleep(2.0)
        assert _stamp(lis.messages("/odom")[-1]) - t_err > 0.7 * (time.monotonic() - w_err)  # still stepping
        _, tv = _diag(lis, "sim_node: timing")
        assert tv["state"] == "running"
        s, v = _diag(lis, "sim_node: recording")
        assert int(v["messages_dropped"]) > 100 and int(v["messages_written"]) > 100
    finally:
        rc, out = stop_node(p)
        received = lis.messages("/odom")
        lis.close()
    assert rc == 0, out[-3000:]
    assert "recording stopped: BagWriteError" in out and "the simulation goes on" in out
    n = _check_kept(small_disk / "full", tmp_path, received, 0.02, lis.resolve("/odom"))
    print(f"full disk: {n} odometry messages (~{n / 50:.2f} s) kept in 256 KiB")


def test_an_unwritable_disk_keeps_the_node_simulating_reports_error_and_keeps_what_was_written(tmp_path):
    from rclpy.executors import SingleThreadedExecutor
    from hsv_rom_sim.ros.sim_node import SimNode
    lis = Listener("bag_eio")
    lis.listen("/odom", Odometry)
    lis.listen("/diagnostics", DiagnosticArray)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=["--ros-args", *ros_args(lis.ns), "-p", "record:=true",
                                  "-p", f"bag_directory:={tmp_path}",
                                  "-p", "bag_name:=eio", "-p", "diagnostics_rate_hz:=10.0",
                                  "-p", "envelope_ignore:=['x', 'y']"])
    node = SimNode(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                          daemon=True)
    th.start()
    try:
        lis.wait_for(lambda: len(lis.messages("/odom")) > 150, 60, "1.5 s of odometry")
        w = node.recorder.writer

        def eio(*_a):
            raise OSError(errno.EIO, "Input/output error")
        w._write = w._fsync_fn = eio                                   # the disk fails for good
        lis.wait_for(lambda: _recording_error(lis), 20, "the recording ERROR on /diagnostics")
        s, _ = _diag(lis, "sim_node: recording")
        assert "Input/output error" in s.message, s.message
        steps0 = node.shared.counters()["steps"]
        t0 = _stamp(lis.messages("/odom")[-1])
        time.sleep(1.5)
        assert node.shared.counters()["steps"] - steps0 > 400           # 500 Hz: still stepping
        assert _stamp(lis.messages("/odom")[-1]) - t0 > 1.0
        assert math.isfinite(t0) and node.recorder.error and node.recorder.dropped > 100
    finally:
        stop.set()
        th.join(10)
        node.close()                          # the footer cannot be written: a footer-less file
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        received = lis.messages("/odom")
        lis.close()
    bag = tmp_path / "eio"
    with BagReader(bag) as r:
        assert r.truncated
    n = _check_kept(bag, tmp_path, received, 0.01, lis.resolve("/odom"))
    print(f"EIO: {n} odometry messages ({n / 100:.2f} s) kept")
    assert os.path.exists(bag / "metadata.yaml")
