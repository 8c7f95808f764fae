"""sim_node in real time: parameters (file, flags, rejections), NED frames, envelope policies,
duration, as-fast-as-possible, and a complete bag after SIGTERM."""
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from node_harness import REFERENCE, REPO, Listener, model_params, start_node, stop_node, \
    diag as _diag, stamp as _stamp

from hsv_rom_sim.ros.sim_node import DEFAULTS, ParameterError, validate_config




# --- parameters (no ROS) --------------------------------------------------------------------
def test_sim_yaml_holds_the_defaults():
    from hsv_rom_sim.sim.config import params_yaml
    text = (REPO / "config/sim.yaml").read_text()
    assert text == params_yaml(), "config/sim.yaml is generated: write params_yaml() to it"
    d = yaml.safe_load(text)["/**"]["ros__parameters"]       # any node name (-r __node:=...)
    assert d == DEFAULTS
    cfg = validate_config({})
    assert cfg.step_rate_hz == 500 and cfg.publish_rate_hz == 100 and cfg.decimation == 5
    assert cfg.odom_frame_id == "odom" and cfg.base_frame_id == "base_link"
    assert validate_config({"frame_convention": "ned"}).odom_frame_id == "odom_ned"
    assert validate_config({"stepper_slice_us": 0}).stepper_slice_us == 0.0


@pytest.mark.parametrize("raw, field", [
    ({"step_rate_hz": -5.0}, "step_rate_hz"), ({"step_rate_hz": math.nan}, "step_rate_hz"),
    ({"publish_rate_hz": 300.0}, "publish_rate_hz"), ({"publish_rate_hz": 1000.0}, "publish_rate_hz"),
    ({"real_time_factor": -1.0}, "real_time_factor"), ({"plant": "full"}, "plant"),
    ({"frame_convention": "nwu"}, "frame_convention"), ({"envelope_policy": "clamp"}, "envelope_policy"),
    ({"fin_position_limit_deg": 120.0}, "fin_position_limit_deg"),
    ({"fin_time_constant_s": -0.1}, "fin_time_constant_s"), ({"record": "yes"}, "record"),
    ({"bag_name": "a/b"}, "bag_name"), ({"diagnostics_rate_hz": 0.0}, "diagnostics_rate_hz"),
    ({"timing_log": "x.json"}, "timing_log"), ({"step_rate": 100.0}, "unknown parameter"),
    ({"initial_state": {"q": math.inf}}, "initial_state.q"), ({"envelope_ignore": "x"}, "envelope_ignore"),
    ({"stepper_slice_us": 50.0}, "stepper_slice_us"), ({"stepper_slice_us": -1.0}, "stepper_slice_us"),
    ({"stepper_slice_us": True}, "stepper_slice_us"), ({"stepper_slice_us": math.nan}, "stepper_slice_us"),
])
def test_each_parameter_is_validated_with_a_reason(raw, field):
    with pytest.raises(ParameterError, match=field.replace(".", r"\.")):
        validate_config(raw)


@pytest.mark.ros
def test_node_refuses_bad_parameters_and_exits_2():
    rc, out = _exit_of(start_node(["step_rate_hz:=-5.0"]))
    assert rc == 2 and "step_rate_hz" in out and "must be in" in out
    rc, out = _exit_of(start_node(["step_rate:=100.0"]))
    assert rc == 2 and "unknown parameter" in out and "step_rate" in out
    rc, out = _exit_of(start_node(model_params() + ["initial_state.qq:=0.1"]))
    assert rc == 2 and "initial_state.qq" in out


def _box_hi(name):
    """Upper bound of ``name`` in the envelope of the dynamics the node tests run."""
    from hsv_rom_sim.ros.sim_node import dynamics_spec
    from hsv_rom_sim.sim.dynamics import load_dynamics
    box = load_dynamics(dynamics_spec(validate_config({"model_path": "paper"}))).envelope_box  # model_params()
    return float(box.hi[box.index(name)])


def _exit_of(p, timeout=120):
    """Wait for a node that ends by itself; (exit code, output)."""
    out = p.communicate(timeout=timeout)[0]
    return p.returncode, out


@pytest.mark.ros
def test_real_time_ned_run_and_a_complete_bag_after_sigterm(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu
    lis = Listener("rt_listener")
    try:
        for t, c in (("/odom", Odometry), ("/imu", Imu), ("/diagnostics", DiagnosticArray)):
            lis.listen(t, c)
        p = start_node(model_params() + ["frame_convention:=ned", "record:=true", f"bag_directory:={tmp_path}",
                                         "bag_name:=rt", "diagnostics_rate_hz:=4.0"], ns=lis.ns)
        try:
            lis.wait_for(lambda: len(lis.messages("/odom")) > 0 or p.poll() is not None, 90, "odometry")
            assert p.poll() is None, stop_node(p)[1][-3000:]
            time.sleep(1.0)           # past the start-up: the listener has taken what arrived at once
            sent = lis.sent_at("/odom")
            n0, (w0, m0) = len(sent), sent[-1]
            time.sleep(3.0)
            sent = lis.sent_at("/odom")
            msgs = [m for _, m in sent]
            w1, t0, t1 = sent[-1][0], _stamp(m0), _stamp(msgs[-1])
            # sim time follows the wall clock: the node's send times of the two states (their DDS
            # source stamps), not when this listener's thread got to them (host pauses aside)
            assert w1 - w0 > 2.0, (w0, w1)
            assert abs((t1 - t0) - (w1 - w0)) < 0.3, (t1 - t0, w1 - w0)
            st = np.array([_stamp(m) for m in msgs[n0:]])
            assert np.all(np.diff(st) > 0)
            m = msgs[-1]
            assert m.header.frame_id == "odom_ned" and m.child_frame_id == "base_link_frd"
            assert m.twist.twist.linear.x > 1000            # u forward in FRD
            assert lis.messages("/imu")[-1].linear_acceleration.z < -5   # FRD: about -g
            s, v = _diag(lis, "sim_node: timing")
            assert s is not None and v["state"] == "running"
            assert abs(float(v["real_time_factor"]) - 1.0) < 0.2, v
            assert int(v["missed_steps"]) == 0
        finally:
            rc, out = stop_node(p, sig=signal.SIGTERM)
        assert rc == 0, out[-6000:]
        from rosbags.rosbag2 import Reader
        with Reader(Path(tmp_path) / "rt") as r:          # needs the footer and the summary
            counts = {c.topic: c.msgcount for c in r.connections}
        assert counts[lis.resolve("/odom")] >= len(lis.messages("/odom")) and counts["/diagnostics"] >= 1
        meta = yaml.safe_load((Path(tmp_path) / "rt" / "metadata.yaml").read_text())
        assert meta["rosbag2_bagfile_information"]["message_count"] == sum(counts.values())
    finally:
        lis.close()


@pytest.mark.ros
def test_envelope_stop_ends_the_node_with_code_3():
    # the pitch rate starts above the model's range: the run stops at the first step
    p = start_node(model_params() + ["envelope_policy:=stop", f"initial_state.q:={_box_hi('q') + 0.01}"])
    rc, out = _exit_of(p)
    assert rc == 3, out[-3000:]
    assert "left the training box" in out and "q high" in out


@pytest.mark.ros
def test_envelope_hold_freezes_at_the_last_state_inside():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    lis = Listener("hold_listener")
    try:
        lis.listen("/fin_state", JointState)
        lis.listen("/diagnostics", DiagnosticArray)
        fin_hi = _box_hi("fin1")
        p = start_node(model_params() + ["envelope_policy:=hold", "diagnostics_rate_hz:=10.0"], ns=lis.ns)
        try:
            pub = lis.publisher(Float64MultiArray, "/fin_cmd")
            lis.wait_for(lambda: pub.get_subscription_count() > 0, 90, "sim_node")
            pub.publish(Float64MultiArray(data=[fin_hi + 0.05] * 4))      # ~3 deg beyond the fin range
            lis.wait_for(lambda: _diag(lis, "sim_node: envelope")[0] is not None
                         and _diag(lis, "sim_node: envelope")[0].level == DiagnosticStatus.ERROR, 30,
                         "envelope ERROR")
            s, v = _diag(lis, "sim_node: envelope")
            assert "above max" in v["fin1"]
            _, tv = _diag(lis, "sim_node: timing")
            assert tv["state"] == "held"
            # 300 deg/s rate limit at 500 Hz: the last fin inside is within 0.6 deg of the maximum.
            # The held state is published once the node sees the halt, which may reach this
            # listener after the ERROR status: wait for it (5 s), then judge what arrived
            near = fin_hi - math.radians(0.61)

            def fins_now() -> list[float]:
                return [m.position[0] for m in lis.messages("/fin_state")]
            try:
                lis.wait_for(lambda: any(f > near for f in fins_now()), 5, "the held state")
            except TimeoutError:
                pass                                   # judged below, with what arrived
            fins = fins_now()
            assert fins and max(fins) <= fin_hi and max(fins) > near, fins[-5:]
            n = len(fins)
            time.sleep(0.5)
            assert len(lis.messages("/fin_state")) == n
        finally:
            rc, out = stop_node(p)
        assert rc == 0, out[-3000:]
        assert "holding the last state inside" in out
    finally:
        lis.close()


@pytest.mark.ros
def test_duration_as_fast_as_possible_exits_by_itself(tmp_path):
    log = tmp_path / "timing.npz"
    t0 = time.monotonic()
    p = start_node(model_params() + ["real_time_factor:=0.0", "duration_s:=2.0", f"timing_log:={log}"])
    out = p.communicate(timeout=120)[0]
    assert p.returncode == 0, out[-3000:]
    d = np.load(log)
    steps = 1000                                   # 2 s at the default 500 Hz
    assert int(d["final_k"]) == steps and d["k"].size == steps
    assert "duration_s = 2 s of sim time reached" in out
    assert time.monotonic() - t0 < 100


@pytest.mark.ros
def test_reference_plant_in_the_loop_lockstep():
    """plant=reference: the full IC3X plant (with the model's box and trim) stepped by ~/step."""
    from nav_msgs.msg import Odometry
    from std_srvs.srv import Trigger
    from hsv_rom_sim import frames as cv
    from hsv_rom_sim.ros.sim_node import RIGID, dynamics_spec
    from hsv_rom_sim.sim.actuator import FinActuator
    from hsv_rom_sim.sim.dynamics import PlantDynamics, load_dynamics
    from hsv_rom_sim.sim.integrators import simulate_rk4
    lis = Listener("ref_listener")
    try:
        lis.listen("/odom", Odometry)
        p = start_node(REFERENCE + ["start_paused:=true"], ns=lis.ns)
        try:
            lis.wait_for(lambda: lis.count_publishers("/odom") > 0, 90, "sim_node")
            time.sleep(0.3)
            for _ in range(5):
                assert lis.call(Trigger, "/sim_node/step", Trigger.Request(), 60).success
            lis.wait_for(lambda: len([m for m in lis.messages("/odom") if _stamp(m) > 0]) == 5, 20, "5 states")
        finally:
            rc, out = stop_node(p)
        assert rc == 0, out[-3000:]
        cfg = validate_config({"plant": "reference", "step_rate_hz": 100.0, "publish_rate_hz": 50.0})
        dyn = load_dynamics(dynamics_spec(cfg))
        assert isinstance(dyn, PlantDynamics)
        x0, u0 = dyn.trim
        tr = simulate_rk4(dyn, x0, None, 0.01, n_steps=5, fins0=u0, actuator=FinActuator.from_degrees(20, 300, 0))
        ridx = [dyn.state_names.index(n) for n in RIGID]
        od = cv.rigid_state_to_odom(tr.x[1:, ridx])
        got = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
                        for m in lis.messages("/odom") if _stamp(m) > 0])
        np.testing.assert_allclose(got, od.position_enu, rtol=1e-12, atol=1e-12)
    finally:
        lis.close()


@pytest.mark.ros
def test_a_killed_node_loses_at_most_about_a_second_of_the_bag(tmp_path):
    """SIGKILL (no chance to finish): finished chunks are on disk, flushed at least every 1 s."""
    from nav_msgs.msg import Odometry
    from hsv_rom_sim.bag.reader import BagReader
    lis = Listener("kill_listener")
    try:
        lis.listen("/odom", Odometry)
        p = start_node(model_params() + ["record:=true", f"bag_directory:={tmp_path}", "bag_name:=killed"],
                       ns=lis.ns)
        try:
            lis.wait_for(lambda: len(lis.messages("/odom")) > 0 or p.poll() is not None, 90, "odometry")
            time.sleep(3.0)
            t_kill = _stamp(lis.messages("/odom")[-1])
            p.kill()
            p.wait(10)
        finally:
            if p.poll() is None:
                p.kill()
        with BagReader(Path(tmp_path) / "killed") as r:
            assert r.truncated
            stamps = [_stamp(m.msg) for m in r.messages(lis.resolve("/odom"))]
        assert stamps, "nothing of the killed run is on disk"
        assert stamps[-1] >= t_kill - 1.3, (stamps[-1], t_kill)
        assert np.all(np.diff(stamps) > 0)
    finally:
        lis.close()


@pytest.mark.ros
def test_a_lockstep_stepper_that_fails_ends_the_run_as_a_failed_process_does():
    """step_on_command steps in the node's process (realtime/inline.py): a plant that raises
    mid-run ends the node as a failed stepping process does, with its traceback and exit code 4,
    the states before the failure published."""
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray
    lis = Listener("failing_lockstep")
    lis.listen("/odom", Odometry)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(REPO / "test" / "support"), os.environ.get("PYTHONPATH", "")) if p))
    p = start_node(REFERENCE + ["reference_plant:=plants_for_tests:FinLimitedIC3X",
                                "plant_modules:=['plants_for_tests']", "fin_cmd_mode:=trim_offset",
                                "step_on_command:=true"], ns=lis.ns, env=env)
    try:
        pub = lis.publisher(Float64MultiArray, "/fin_cmd")
        lis.wait_for(lambda: pub.get_subscription_count() > 0, 90, "sim_node")
        for k in range(3):                                   # trim: three steps
            n = len(lis.messages("/odom"))
            pub.publish(Float64MultiArray(data=[0.0] * 4))
            lis.wait_for(lambda: len(lis.messages("/odom")) > n, 20, f"the state of step {k + 1}")
        for _ in range(5):                                   # fins towards trim + 0.1 rad: it raises
            pub.publish(Float64MultiArray(data=[0.1] * 4))
        p.wait(30)
    finally:
        rc, out = stop_node(p)
        lis.close()
    assert rc == 4, out[-3000:]
    assert "RuntimeError: injected plant failure" in out, out[-3000:]
    assert "the stepper exited (code 1)" in out, out[-3000:]
    assert len([m for m in lis.messages("/odom") if _stamp(m) > 0]) >= 3
