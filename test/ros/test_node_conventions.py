"""sim_node behaves like a ROS 2 node users expect (issue #15).

Typed parameter descriptors with ranges (an integer set on a double stays a double), a params
file keyed ``/**`` that two differently named nodes both take, diagnostics told apart by the
node's name, a quiet nominal run (only what the model takes is checked), consistent services
(pause reports the step it stopped at; reset restarts every counter), fin commands about trim,
and a clean exit on SIGINT at any moment of start-up.
"""
import math
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from node_harness import REPO, Listener, diag, ros_args, start_node, stamp, stop_node, unique_ns

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters  # noqa: E402
from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from hsv_rom_sim.sim.dynamics import load_dynamics  # noqa: E402


@pytest.fixture(scope="module")
def node():
    lis = Listener("conv")
    for t, c in (("/odom", Odometry), ("/fin_state", JointState), ("/diagnostics", DiagnosticArray)):
        lis.listen(t, c)
    proc = start_node(["diagnostics_rate_hz:=20.0", "start_paused:=true"], ns=lis.ns)
    try:
        lis.client(Trigger, "/sim_node/step", timeout=90)
        lis.wait_for(lambda: diag(lis, "sim_node: timing")[0] is not None, 30, "diagnostics")
        yield {"lis": lis, "proc": proc}
    finally:
        rc, out = stop_node(proc)
        lis.close()
        assert rc == 0, out[-3000:]


def test_describe_parameters_gives_types_and_ranges(node):
    lis = node["lis"]
    names = ["real_time_factor", "step_rate_hz", "fin_position_limit_deg", "fin_rate_limit_deg_s",
             "fin_time_constant_s", "stepper_priority", "envelope_policy"]
    res = lis.call(DescribeParameters, "/sim_node/describe_parameters",
                   DescribeParameters.Request(names=names))
    d = {x.name: x for x in res.descriptors}
    rtf = d["real_time_factor"]
    assert rtf.type == ParameterType.PARAMETER_DOUBLE and not rtf.read_only and rtf.description
    assert (rtf.floating_point_range[0].from_value, rtf.floating_point_range[0].to_value) == (0.0, 1000.0)
    step = d["step_rate_hz"]
    assert step.type == ParameterType.PARAMETER_DOUBLE and step.read_only
    assert step.floating_point_range[0].to_value == 20000.0 and "restart" in step.additional_constraints
    assert d["fin_position_limit_deg"].floating_point_range[0].to_value == 90.0
    assert d["fin_rate_limit_deg_s"].floating_point_range and d["fin_time_constant_s"].floating_point_range
    prio = d["stepper_priority"]
    assert prio.type == ParameterType.PARAMETER_INTEGER and prio.integer_range[0].to_value == 99
    assert "warn" in d["envelope_policy"].additional_constraints


def test_an_integer_for_a_double_stays_a_double(node):
    lis = node["lis"]
    req = SetParameters.Request(parameters=[Parameter("real_time_factor", value=3).to_parameter_msg()])
    r = lis.call(SetParameters, "/sim_node/set_parameters", req).results[0]
    assert r.successful, r.reason
    got = lis.call(GetParameters, "/sim_node/get_parameters",
                   GetParameters.Request(names=["real_time_factor"])).values[0]
    assert got.type == ParameterType.PARAMETER_DOUBLE and parameter_value_to_python(got) == 3.0
    req = SetParameters.Request(parameters=[Parameter("real_time_factor", value=1).to_parameter_msg()])
    assert lis.call(SetParameters, "/sim_node/set_parameters", req).results[0].successful
    req = SetParameters.Request(parameters=[Parameter("real_time_factor", value=5000.0).to_parameter_msg()])
    r = lis.call(SetParameters, "/sim_node/set_parameters", req).results[0]
    assert not r.successful and "real_time_factor" in r.reason


def test_pause_then_step_advances_exactly_one_period_from_the_pause_time(node):
    lis = node["lis"]
    dt = 1 / 500.0
    assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
    time.sleep(0.3)
    r = lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=True))
    assert r.success and "paused at t = " in r.message
    t_pause = float(r.message.split("t = ")[1].split()[0])
    assert t_pause > 0.1
    res = lis.call(Trigger, "/sim_node/step", Trigger.Request())
    assert res.success, res.message
    lis.wait_for(lambda: any(stamp(m) > t_pause + dt / 2 for m in lis.messages("/odom")), 10,
                 "the stepped state")
    after = [stamp(m) for m in lis.messages("/odom") if stamp(m) > t_pause - dt / 2]
    assert after[0] == pytest.approx(t_pause, abs=1e-9) or after[0] == pytest.approx(t_pause + dt, abs=1e-9)
    assert abs(after[-1] - (t_pause + dt)) < 1e-9, after
    assert abs(float(res.message.split("t = ")[1].split()[0]) - (t_pause + dt)) < 1e-9


def test_reset_zeroes_every_reported_counter(node):
    lis = node["lis"]
    pub = lis.publisher(Float64MultiArray, "/fin_cmd")
    lis.wait_for(lambda: pub.get_subscription_count() > 0, 30, "fin_cmd")
    pub.publish(Float64MultiArray(data=[0.1, 0.2]))                      # rejected
    pub.publish(Float64MultiArray(data=[0.0] * 4))                       # accepted, below the fin range
    time.sleep(0.2)
    for _ in range(20):                     # the actuator's rate limit takes the fins out of the box
        assert lis.call(Trigger, "/sim_node/step", Trigger.Request()).success
    lis.wait_for(lambda: diag(lis, "sim_node: commands")[1].get("rejected") == "1"
                 and int(diag(lis, "sim_node: envelope")[1].get("steps_outside", 0)) > 0, 10,
                 "counters above zero")
    r = lis.call(Trigger, "/sim_node/reset", Trigger.Request())
    assert r.success and "counters restarted" in r.message
    n = len(lis.messages("/diagnostics"))
    lis.wait_for(lambda: len(lis.messages("/diagnostics")) > n + 2, 10, "fresh diagnostics")
    _, c = diag(lis, "sim_node: commands")
    _, e = diag(lis, "sim_node: envelope")
    _, t = diag(lis, "sim_node: timing")
    assert c["accepted"] == c["rejected"] == c["outside_box"] == "0"
    assert not [k for k in c if k.startswith("rejected_")]
    assert e["steps_outside"] == "0" and e["nonfinite_suppressed"] == "0"
    assert all("steps outside" not in v for k, v in e.items() if k not in ("envelope", "policy"))
    for k in ("overruns", "missed_steps", "steps", "ring_dropped", "skipped_states_afap"):
        assert t[k] == "0", (k, t[k])
    assert t["published_states"] in ("0", "1")
    assert c["last_reset"] != "never" and c["last_reset"] == t["last_reset"] == e["last_reset"]


def test_two_nodes_take_one_params_file_and_are_told_apart(tmp_path):
    from hsv_rom_sim.sim.config import params_yaml
    text = params_yaml().replace("step_rate_hz: 500.0", "step_rate_hz: 250.0") \
        .replace("publish_rate_hz: 100.0", "publish_rate_hz: 50.0") \
        .replace("diagnostics_rate_hz: 1.0", "diagnostics_rate_hz: 10.0")
    pfile = tmp_path / "sim.yaml"
    pfile.write_text(text)
    ns = unique_ns("two")
    lis = Listener("two", ns=ns)
    lis.listen("/diagnostics", DiagnosticArray)
    procs = []
    try:
        for name in ("sim_rom", "sim_ref"):
            cmd = ["--params-file", str(pfile)]
            procs.append(_start_named(ns, name, cmd + (["-p", "plant:=reference", "-p", "step_rate_hz:=100.0",
                                                        "-p", "publish_rate_hz:=50.0"] if name == "sim_ref" else [])))
        for name, rate in (("sim_rom", 250.0), ("sim_ref", 100.0)):
            got = lis.call(GetParameters, f"{ns}/{name}/get_parameters",
                           GetParameters.Request(names=["step_rate_hz", "diagnostics_rate_hz"]), timeout=90)
            assert [parameter_value_to_python(v) for v in got.values] == [rate, 10.0], name
        lis.wait_for(lambda: {s.name.split(":")[0] for a in lis.messages("/diagnostics") for s in a.status}
                     >= {f"{ns}/sim_rom", f"{ns}/sim_ref"}, 60, "diagnostics of both nodes")
        names = {s.name for a in lis.messages("/diagnostics") for s in a.status}
        assert {f"{ns}/sim_rom: timing", f"{ns}/sim_ref: timing"} <= names
        ref_env = [s for a in lis.messages("/diagnostics") for s in a.status if s.name == f"{ns}/sim_ref: envelope"]
        kv = {k.key: k.value for k in ref_env[-1].values}
        assert kv["envelope"] == "plant validity" and "extrapolates" not in ref_env[-1].message
    finally:
        for p in procs:
            rc, out = stop_node(p)
            assert rc == 0, out[-3000:]
        lis.close()


def _start_named(ns, name, extra):
    import sys
    cmd = [sys.executable, "-m", "hsv_rom_sim.ros.sim_node", "--ros-args", "-r", f"__ns:={ns}",
           "-r", f"__node:={name}", "-r", "/clock:=clock", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=REPO, start_new_session=True)


def test_a_nominal_run_is_quiet_and_lists_what_is_not_checked():
    """10 s of sim time (5 s of wall time) with no command: the envelope stays OK (x, y - and for the
    default envelope model the free angles phi, psi - are no inputs of the model, so they are not
    checked; they are named once at start-up)."""
    lis = Listener("quiet")
    lis.listen("/diagnostics", DiagnosticArray)
    p = start_node(["real_time_factor:=2.0", "duration_s:=10.0", "diagnostics_rate_hz:=20.0"], ns=lis.ns)
    try:
        out = p.communicate(timeout=120)[0]
    finally:
        lis.close()
    assert p.returncode == 0, out[-3000:]
    from hsv_rom_sim.sim.envelope import make_envelope
    free = make_envelope(load_dynamics({"kind": "rom"})).unchecked   # the default (envelope) model's
    assert set(free) >= {"x", "y"} and "theta" not in free
    assert f"not checked: {', '.join(free)}" in out, out[-3000:]
    env = [s for a in lis.messages("/diagnostics") for s in a.status if s.name.endswith(": envelope")]
    assert env, "no envelope status received"
    assert all(s.level == DiagnosticStatus.OK for s in env), [s.message for s in env if s.level]
    kv = {k.key: k.value for k in env[-1].values}
    assert kv["unchecked"] == " ".join(free) and kv["steps_outside"] == "0"


def test_trim_offset_zero_holds_trim_on_the_plant():
    """fin_cmd_mode trim_offset: a command of 0 is the trim fins exactly; the reference plant
    (exact at its trim) then stays at the trim for 5 s (x advances at the ground speed). The
    lockstep node (step_on_command, stepped in its own process) refuses to run in real time."""
    lis = Listener("trim")
    lis.listen("/odom", Odometry)
    lis.listen("/fin_state", JointState)
    p = start_node(["plant:=reference", "step_rate_hz:=100.0", "publish_rate_hz:=10.0",
                    "fin_cmd_mode:=trim_offset", "step_on_command:=true"], ns=lis.ns)
    try:
        pub = lis.publisher(Float64MultiArray, "/fin_cmd")
        lis.wait_for(lambda: pub.get_subscription_count() > 0, 90, "sim_node")
        from hsv_rom_sim.frames import odom_to_rigid_state
        dyn = load_dynamics({"kind": "reference", "compiled": False})
        x0, u0 = dyn.trim
        for k in range(500):                                  # 5 s at 100 Hz, one step per command
            n = len(lis.messages("/odom"))
            pub.publish(Float64MultiArray(data=[0.0] * 4))
            lis.wait_for(lambda: len(lis.messages("/odom")) > n, 20, f"the state of step {k + 1}")
        assert abs(stamp(lis.messages("/odom")[-1]) - 5.0) < 1e-9
        r = lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False))
        assert not r.success and "step_on_command" in r.message, r.message
        assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=True)).success
    finally:
        rc, out = stop_node(p)
        lis.close()
    assert rc == 0, out[-3000:]
    np.testing.assert_array_equal(lis.messages("/fin_state")[-1].position, u0)   # exactly the trim
    m = lis.messages("/odom")[-1]
    p_, q_, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
    rig = odom_to_rigid_state(np.array([p_.x, p_.y, p_.z]), np.array([q_.x, q_.y, q_.z, q_.w]),
                              np.array([tw.linear.x, tw.linear.y, tw.linear.z]),
                              np.array([tw.angular.x, tw.angular.y, tw.angular.z]))
    want = x0[:12].copy()
    want[6] += 5.0 * (x0[0] * math.cos(x0[10]) + x0[2] * math.sin(x0[10]))   # ground speed x 5 s
    scale = np.maximum(np.abs(want), 1.0)
    assert np.max(np.abs(rig - want) / scale) < 1e-9, (rig - want)


def test_an_absolute_command_outside_the_range_is_warned_once_and_counted(node):
    lis = node["lis"]
    assert lis.call(Trigger, "/sim_node/reset", Trigger.Request()).success
    pub = lis.publisher(Float64MultiArray, "/fin_cmd")
    lis.wait_for(lambda: pub.get_subscription_count() > 0, 30, "fin_cmd")
    for _ in range(3):
        pub.publish(Float64MultiArray(data=[0.0174, 0.0, 0.0174, 0.0]))   # "1 degree": far below trim
    lis.wait_for(lambda: diag(lis, "sim_node: commands")[1].get("outside_box") == "3", 10,
                 "three commands outside the range")
    s, v = diag(lis, "sim_node: commands")
    assert s.level == DiagnosticStatus.WARN and "outside the model's fin range" in s.message
    node["outside_checked"] = True


def test_the_warning_was_logged_once(node):
    if not node.get("outside_checked"):
        pytest.skip("needs the previous test")
    rc, out = stop_node(node["proc"])
    assert rc == 0
    assert out.count("is outside the model's fin range") == 1, out[-3000:]
    assert "trim" in out and "use trim_offset" in out


@pytest.mark.parametrize("after_s", [0.5, 1.0, 2.0, 4.0])
@pytest.mark.parametrize("how", ["sigint", "ctrl-c", "sigterm", "group-sigterm"])
def test_a_signal_at_any_moment_of_start_up_exits_0_without_a_traceback(after_s, how):
    """SIGINT to the node, SIGINT to its process group (a terminal's Ctrl-C), SIGTERM to the
    node and to its group (a service manager stopping it: the stepping process gets it too), at
    0.5-4 s after launch, through ``python -m`` and through the console script (ros2 run), the
    two launched together. A running node (4 s after launch) is gone within 3 s of the signal
    (0.53-0.68 s here), one still starting within 5 s (0.24-1.7 s here: it waits for the imports
    under way, then ends a stepper still loading with SIGTERM). Before: a group SIGTERM took 5.2 s (the node waited
    out its EXIT request to a stepper the signal had ended) and a signal during start-up up to
    3.6 s (the node waited for the stepper to finish loading, to dismiss or stop it)."""
    import sys
    import threading
    script = os.path.join(os.path.dirname(sys.executable), "sim_node")
    exes = [exe for exe in ([sys.executable, "-m", "hsv_rom_sim.ros.sim_node"], [script]) if os.path.exists(exe[0])]
    # both launched at once (the suite's time) and signalled together after_s later; each one's
    # exit timed by a thread of its own
    procs = [start_node([], exe=exe, ns=unique_ns("sig")) for exe in exes]
    launched = time.monotonic()
    ended: dict[int, tuple[float, str]] = {}

    def wait(i: int, p: subprocess.Popen) -> None:
        try:
            out = p.communicate(timeout=30)[0]
        except subprocess.TimeoutExpired:
            p.kill()
            out = p.communicate()[0] + "\n(killed: no exit within 30 s of the signal)"
        ended[i] = (time.monotonic(), out)

    time.sleep(max(0.0, after_s - (time.monotonic() - launched)))
    t_signal = time.monotonic()
    for p in procs:
        if how in ("ctrl-c", "group-sigterm"):
            os.killpg(p.pid, signal.SIGINT if how == "ctrl-c" else signal.SIGTERM)
        else:
            p.send_signal(signal.SIGINT if how == "sigint" else signal.SIGTERM)
    waiters = [threading.Thread(target=wait, args=(i, p)) for i, p in enumerate(procs)]
    for w in waiters:
        w.start()
    for w in waiters:
        w.join()
    limit_s = 3.0 if after_s >= 4.0 else 5.0
    for i, (exe, p) in enumerate(zip(exes, procs)):
        t_end, out = ended[i]
        assert p.returncode == 0, (exe, out[-3000:])
        assert "Traceback" not in out, (exe, out[-3000:])
        took_s = t_end - t_signal
        assert took_s < limit_s, (exe, f"exited {took_s:.2f} s after the signal", out[-3000:])


def test_the_startup_benchmark_times_the_node_and_its_rclpy_floor():
    """benchmarks/node.py's start-up figures (issue #15): launch to the first odometry received,
    to the node's own "| running" line, and the same launch of a bare rclpy publisher."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("bench_node", REPO / "benchmarks" / "node.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.ready_time("[INFO] [1798135171.636485235] [ns.sim_node]: rom m | step 500 Hz | running") \
        == pytest.approx(1798135171.636485235)
    assert bench.ready_time("[INFO] [1798135171.6] [ns.sim_node]: rom m | step 500 Hz | paused") is None
    node = bench.measure_startup(1, cold=False)
    (received,), (ready,) = node["received"], node["ready"]
    assert 0.0 < ready < 60.0 and 0.0 < received < 60.0
    assert received > ready - 2.0          # the line follows the first published state
    floor = bench.measure_startup(1, cold=False, floor=True)
    assert floor["ready"] == [] and 0.0 < floor["received"][0] < 60.0




def test_the_state_publishers_carry_no_event_handlers_and_the_command_inputs_keep_theirs():
    """rclpy's default event handlers are two waitables per publisher that every executor
    wake-up walks (lockstep latency): the node's outputs have none, its command subscriptions
    keep the incompatible-QoS/type warnings (a user's mismatched command publisher is told)."""
    from hsv_rom_sim.ros.sim_node import SimNode
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=["--ros-args", *ros_args(unique_ns("events")), "-p", "start_paused:=true",
                                  "-p", "publish_clock:=true", "-p", "imu_gyro_noise_density:=1e-4"])
    node = SimNode(context=ctx)
    try:
        outputs = [p for p, _ in node._outputs] + [node.pub_diag]
        assert {p.topic_name.rsplit("/", 1)[-1] for p in outputs} == {
            "odom", "modal_states", "fin_state", "imu", "imu_truth", "clock", "diagnostics"}
        assert all(p.event_handlers == [] for p in outputs)
        assert all(len(s.event_handlers) == 2 for s in (node.sub_cmd, node.sub_joint, node.sub_step_n))
    finally:
        node.close()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
