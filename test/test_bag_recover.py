"""Recovery of bags whose writer was killed (SIGKILL) or whose file was cut short."""
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

pytest.importorskip("rclpy")
from std_msgs.msg import Float64MultiArray  # noqa: E402

from hsv_rom_sim.bag import BagReader, BagWriter  # noqa: E402
from hsv_rom_sim.bag.recover import recover_bag  # noqa: E402

T0 = 1_000_000_000

CHILD = r"""
import sys, time
from hsv_rom_sim.bag import BagWriter
from std_msgs.msg import Float64MultiArray
from sensor_msgs.msg import JointState
w = BagWriter(sys.argv[1], chunk_size=10**9, flush_period_s=0.1, compression=sys.argv[2] or None)
w.add_topic('/fin_cmd', Float64MultiArray, {'depth': 3})
w.add_topic('/unused', JointState)
k = 0
t0 = time.perf_counter()
while True:
    w.write('/fin_cmd', Float64MultiArray(data=[float(k), 1.0, 2.0, 3.0]), 1_000_000_000 + k * 5_000_000)
    k += 1
    print(k, w.stats.messages_durable, flush=True)
    if k == int(sys.argv[3]):
        print('IDLE', flush=True)
        time.sleep(60)
    time.sleep(max(0.0, t0 + k * 0.005 - time.perf_counter()))
"""


def _run_and_kill(bag, compression, stop_after, min_durable):
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(bag), compression, str(stop_after)],
                         stdout=subprocess.PIPE, text=True)
    last = (0, 0)
    idle = False
    try:
        deadline = time.monotonic() + 30
        for line in p.stdout:
            if line.startswith("IDLE"):
                idle = True
                time.sleep(0.5)     # > flush period: the flush thread must close the chunk
                break
            k, d = map(int, line.split())
            last = (k, d)
            if d >= min_durable and stop_after <= 0:
                break
            assert time.monotonic() < deadline, "child too slow"
        os.kill(p.pid, signal.SIGKILL)
    finally:
        p.wait(timeout=10)
        p.stdout.close()
    assert p.returncode == -signal.SIGKILL
    return last, idle


@pytest.mark.parametrize("compression", ["", "zstd"])
def test_sigkill_mid_run_recovers_all_flushed(tmp_path, compression):
    bag = tmp_path / "killed"
    (written, durable), _ = _run_and_kill(bag, compression, stop_after=0, min_durable=60)
    assert not (bag / "metadata.yaml").exists()
    with BagReader(bag) as r:               # readable as-is by scanning
        assert r.truncated
        n_scan = r.message_count
    report = recover_bag(bag, tmp_path / "fixed")
    got = [m.msg.data[0] for m in BagReader(tmp_path / "fixed").messages("/fin_cmd")]
    # every message of every chunk flushed before the kill is there, in order, unchanged
    assert len(got) >= durable and len(got) == n_scan
    assert got == [float(k) for k in range(len(got))]
    assert len(got) <= written + 400        # nothing invented
    assert report.messages["/fin_cmd"] == len(got)
    text = report.summary()
    assert "unfinished" in text and "never on disk" in text
    info = BagReader(tmp_path / "fixed").topics()
    assert info["/fin_cmd"].qos[0]["depth"] == 3 and "/unused" in info
    # the recovered bag is a finished one that an independent reader opens
    rosbags2 = pytest.importorskip("rosbags.rosbag2")
    with rosbags2.Reader(tmp_path / "fixed") as rr:
        assert sum(1 for _ in rr.messages()) == len(got)


def test_sigkill_while_idle_loses_nothing(tmp_path):
    bag = tmp_path / "idle"
    (written, _), idle = _run_and_kill(bag, "", stop_after=40, min_durable=0)
    assert idle and written == 40
    recover_bag(bag, tmp_path / "fixed")
    got = [m.msg.data[0] for m in BagReader(tmp_path / "fixed").messages()]
    assert got == [float(k) for k in range(40)]


def _finished_bag(path, n=300, compression=None):
    with BagWriter(path, chunk_size=3000, flush_thread=False, compression=compression) as w:
        w.add_topic("/fin_cmd", Float64MultiArray)
        for k in range(n):
            w.write("/fin_cmd", Float64MultiArray(data=[float(k)] * 4), T0 + k)
    return path


@pytest.mark.parametrize("compression", [None, "lz4"])
def test_cut_inside_a_chunk_salvages_its_complete_messages(tmp_path, compression):
    bag = _finished_bag(tmp_path / "cut", compression=compression)
    f = bag / "cut_0.mcap"
    data = f.read_bytes()
    from hsv_rom_sim.bag import _mcap as M
    chunks = M.read_summary(data, M.read_header(data)[2]).chunks
    mid = chunks[len(chunks) // 2]
    cut = mid.data_offset + mid.compressed_size * 2 // 3
    f.write_bytes(data[:cut])
    report = recover_bag(bag, tmp_path / "fixed")
    got = [m.msg.data[0] for m in BagReader(tmp_path / "fixed").messages()]
    assert got == [float(k) for k in range(len(got))]
    fr = report.files[0]
    assert fr.complete_chunks == len(chunks) // 2 and fr.partial_chunk is not None
    if compression is None:
        assert fr.messages_from_partial_chunk > 0
    # metadata.yaml still lists the original counts: the report says how many are lost
    assert report.expected == {"/fin_cmd": 300}
    assert report.lost["/fin_cmd"] == 300 - len(got) > 0
    assert "lost" in report.summary()


def test_corrupt_chunk_is_skipped_and_reported(tmp_path):
    bag = _finished_bag(tmp_path / "bad")
    f = bag / "bad_0.mcap"
    data = bytearray(f.read_bytes())
    from hsv_rom_sim.bag import _mcap as M
    chunks = M.read_summary(bytes(data), M.read_header(bytes(data))[2]).chunks
    c = chunks[1]
    data[c.data_offset + 30] ^= 0xFF       # flip a byte inside the second chunk's records
    data = data[:len(data) - 10]           # and lose the footer
    f.write_bytes(bytes(data))
    report = recover_bag(bag, tmp_path / "fixed")
    assert len(report.files[0].bad_chunks) == 1 and "CRC" in report.files[0].bad_chunks[0]
    got = [m.msg.data[0] for m in BagReader(tmp_path / "fixed").messages()]
    assert len(got) < 300 and got == sorted(got)


def test_recover_of_a_finished_bag_is_a_lossless_copy(tmp_path):
    bag = _finished_bag(tmp_path / "fine", n=50)
    report = recover_bag(bag, tmp_path / "copy")
    assert report.files[0].finished and report.lost == {"/fin_cmd": 0}
    assert [m.msg for m in BagReader(tmp_path / "copy").messages()] == \
        [m.msg for m in BagReader(bag).messages()]
    meta = yaml.safe_load((tmp_path / "copy" / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["message_count"] == 50
