"""maneuver_node: configs and flags, and what it publishes over DDS (wall and sim time)."""
import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from node_harness import REPO, Listener, ros_args

from hsv_rom_sim.ros.maneuver_node import build_schedule, load_config
from hsv_rom_sim.sim.maneuvers import Doublet, SineSweep, Step, TopHat, paper_pitch_tophat


DEG = math.pi / 180


def test_paper_config_is_the_paper_tophat():
    cfg = load_config(REPO / "config/maneuver_paper.yaml")
    base = np.array([0.1, 0.2, 0.3, 0.4])
    s = build_schedule(cfg, base)
    ref = paper_pitch_tophat(base)
    assert isinstance(s, TopHat)
    t = np.linspace(0, 3, 3001)
    np.testing.assert_array_equal(s(t), ref(t))
    assert cfg.rate_hz == 100 and cfg.topic == "fin_cmd" and cfg.base == "trim"


@pytest.mark.parametrize("name, cls", [("step", Step), ("doublet", Doublet), ("sweep", SineSweep)])
def test_shipped_configs_load(name, cls):
    cfg = load_config(REPO / f"config/maneuver_{name}.yaml")
    s = build_schedule(cfg, np.zeros(4))
    assert isinstance(s, cls)


def test_flags_override_the_file_and_bad_values_are_named(tmp_path):
    cfg = load_config(REPO / "config/maneuver_paper.yaml",
                      {"maneuver": {"type": "doublet", "amplitude_deg": [1, -1, 1, -1]}, "rate_hz": 50.0,
                       "base": ["0", "0", "0", "0"]})
    s = build_schedule(cfg)
    assert isinstance(s, Doublet) and cfg.rate_hz == 50
    np.testing.assert_allclose(s(0.6), [DEG, -DEG, DEG, -DEG])
    with pytest.raises(ValueError, match="rate_hz"):
        load_config(None, {"rate_hz": -1.0})
    with pytest.raises(ValueError, match="topic"):
        load_config(None, {"topic": "cmd"})
    with pytest.raises(ValueError, match="base"):
        load_config(None, {"base": [1, 2]})
    bad = tmp_path / "m.yaml"
    bad.write_text("maneuver: {type: tophat}\nrates: 3\n")
    with pytest.raises(ValueError, match="unknown keys"):
        load_config(bad)
    r = subprocess.run([sys.executable, "-m", "hsv_rom_sim.ros.maneuver_node", "--type", "sweep",
                        "--f0-hz", "0", "--base", "zero", "--print"], capture_output=True, text=True)
    assert r.returncode == 2 and "f0_hz" in r.stderr


def test_print_lists_the_samples():
    r = subprocess.run([sys.executable, "-m", "hsv_rom_sim.ros.maneuver_node", "--config",
                        str(REPO / "config/maneuver_paper.yaml"), "--base", "zero", "--print"],
                       capture_output=True, text=True, timeout=60)
    rows = np.loadtxt(r.stdout.splitlines()[1:])
    assert rows.shape == (301, 5)
    on = (rows[:, 0] >= 0.5 - 1e-9) & (rows[:, 0] < 1.5 - 1e-9)
    np.testing.assert_allclose(rows[on, 1:], 1.0)
    np.testing.assert_allclose(rows[~on, 1:], 0.0)


@pytest.mark.ros
def test_publishes_the_profile_at_the_rate_then_exits():
    from std_msgs.msg import Float64MultiArray
    lis = Listener("maneuver_listener")
    try:
        lis.listen("/fin_cmd", Float64MultiArray)
        t0 = time.monotonic()
        p = subprocess.Popen([sys.executable, "-m", "hsv_rom_sim.ros.maneuver_node", "--config",
                              str(REPO / "config/maneuver_paper.yaml"), "--duration-s", "1.0",
                              "--start-s", "0.2", "--width-s", "0.5", "--base", "0.5", "0.5", "0.5", "0.5",
                              "--rate-hz", "50", "--ros-args", *ros_args(lis.ns)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 0, out
        lis.wait_for(lambda: len(lis.messages("/fin_cmd")) >= 51, 10, "51 commands")
        got = np.array([m.data for m in lis.messages("/fin_cmd")])
        cfg = load_config(REPO / "config/maneuver_paper.yaml",
                          {"maneuver": {"duration_s": 1.0, "start_s": 0.2, "width_s": 0.5}, "base": [0.5] * 4})
        _, U = build_schedule(cfg).sample(50.0)
        np.testing.assert_allclose(got, U, rtol=0, atol=1e-15)
        assert time.monotonic() - t0 < 30
    finally:
        lis.close()


@pytest.mark.ros
def test_sim_time_source_follows_clock():
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    lis = Listener("maneuver_clock")
    stop = threading.Event()
    try:
        lis.listen("/fin_cmd_joint", JointState)
        pub = lis.publisher(Clock, "/clock", 10)

        def clock():
            t = 100.0                          # an arbitrary start: the profile is relative to it
            while not stop.is_set():
                c = Clock()
                c.clock.sec, c.clock.nanosec = int(t), int(round((t - int(t)) * 1e9))
                pub.publish(c)
                t += 0.01                      # 10x faster than the wall clock
                time.sleep(0.001)
        th = threading.Thread(target=clock, daemon=True)
        p = subprocess.Popen([sys.executable, "-m", "hsv_rom_sim.ros.maneuver_node", "--type", "step",
                              "--amplitude-deg", "2", "--start-s", "0.5", "--duration-s", "2",
                              "--base", "zero", "--rate-hz", "10", "--topic", "fin_cmd_joint",
                              "--time-source", "sim", "--ros-args", *ros_args(lis.ns)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        th.start()
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 0, out
        lis.wait_for(lambda: len(lis.messages("/fin_cmd_joint")) >= 21, 10, "21 commands")
        msgs = lis.messages("/fin_cmd_joint")
        assert list(msgs[0].name) == ["fin1", "fin2", "fin3", "fin4"]
        pos = np.array([m.position for m in msgs])
        np.testing.assert_allclose(pos[:5], 0.0)
        np.testing.assert_allclose(pos[5:], 2 * DEG)
    finally:
        stop.set()
        lis.close()


def test_the_trim_base_is_the_model_s_trim_and_loads_no_numba():
    """``base: trim`` reads the shipped model's trim without building its compiled record (the
    node starts ~1.5 s sooner): the same fins as the compiled model's trim, numba never loaded."""
    code = ("import sys, json; from hsv_rom_sim.ros.maneuver_node import base_fins, load_config; "
            "b = base_fins(load_config(None)); print(json.dumps([list(b), 'numba' in sys.modules]))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert p.returncode == 0, p.stderr[-2000:]
    import json
    base, numba_loaded = json.loads(p.stdout.strip().splitlines()[-1])
    from hsv_rom_sim.sim.dynamics import load_dynamics
    assert base == list(np.asarray(load_dynamics({"kind": "rom", "model_path": None}).trim[1], dtype=float))
    assert numba_loaded is False
