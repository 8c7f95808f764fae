"""Fault tolerance (issue #8, item 2): the ROM driven outside its training box.

Large fin commands (above the shipped model's fin box) or an initial condition
outside the box, under each envelope policy:
- warn: the run goes on, /diagnostics goes to ERROR naming the variables (a model input outside
  the box means the ROM extrapolates); a run that extrapolates until the state is no longer
  finite is held at the last finite state (diverged) and says so;
- hold: the state is held at the last state inside the box and the node stays up; a command back
  inside and ~/pause false continue the run;
- stop: the node stops stepping, says why (the variable and the side) and exits with code 3;
- none of them publishes NaN or Inf.
(x and y, which no rate depends on, are left out of the check here so that only the fins and the
state variables the model takes decide.)
"""
import contextlib
import math
import time

import numpy as np
import pytest

from node_harness import Listener, model_params, ros_args, unique_ns, start_node, stop_node, \
    diag as _diag, stamp as _stamp
from test_faults_commands import STATE_TOPICS, assert_all_published_finite

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from hsv_rom_sim.rom.model_file import load_model, paper_model_path  # noqa: E402

MODEL = load_model(paper_model_path())
FIN_MAX = float(MODEL.box.hi[MODEL.box.index("fin1")])
FIN_ABOVE = FIN_MAX + 0.05                  # [rad], ~3 deg above the box of every fin
Q_MAX = float(MODEL.box.hi[MODEL.box.index("q")])
IGNORE = "envelope_ignore:=['x', 'y']"



@contextlib.contextmanager
def _sim(params, name, ignore=IGNORE):
    """A sim_node with a listener on its states and diagnostics and a fin_cmd publisher."""
    lis = Listener(name)
    for t, c in {**STATE_TOPICS, "/diagnostics": DiagnosticArray}.items():
        lis.listen(t, c)
    proc = start_node(model_params() + [ignore, "diagnostics_rate_hz:=20.0"] + params, ns=lis.ns)
    run = {"lis": lis, "proc": proc, "out": ""}
    try:
        lis.wait_for(lambda: bool(lis.messages("/diagnostics")) or proc.poll() is not None, 90, "sim_node")
        assert proc.poll() is None, stop_node(proc)[1][-3000:]
        pub = lis.publisher(Float64MultiArray, "/fin_cmd", lis.qos)
        lis.wait_for(lambda: pub.get_subscription_count() > 0, 30, "fin_cmd matching")
        time.sleep(0.2)
        run["cmd"] = lambda fins: pub.publish(Float64MultiArray(data=[float(f) for f in fins]))
        yield run
    finally:
        if proc.poll() is None:
            rc, run["out"] = stop_node(proc)
        else:
            run["out"] = proc.communicate()[0]
        assert_all_published_finite(lis, expect_messages=run.get("stepped", True))
        lis.close()


def _assert_states_stop(lis, why):
    """No odometry comes any more once the node has halted (held, diverged). /diagnostics and
    /odom are two topics: the last states stepped before the halt (the final one, published when
    the node acts on the new status) can arrive after its report (seen once in CI parity), so
    first wait until none has come for 0.3 s (10 s at most), then none may come in 0.5 s."""
    n, quiet_since, end = len(lis.messages("/odom")), time.monotonic(), time.monotonic() + 10.0
    while time.monotonic() - quiet_since < 0.3:
        assert time.monotonic() < end, why
        time.sleep(0.05)
        if len(lis.messages("/odom")) != n:
            n, quiet_since = len(lis.messages("/odom")), time.monotonic()
    time.sleep(0.5)
    assert len(lis.messages("/odom")) == n, why


def _wait_state(lis, state, timeout=20):
    lis.wait_for(lambda: _diag(lis, "sim_node: timing")[1].get("state") == state, timeout, f"state {state}")


def test_warn_large_fin_commands_go_to_error_naming_the_fins_and_the_run_goes_on():
    with _sim([], "env_warn") as r:
        lis = r["lis"]
        r["cmd"]([FIN_ABOVE] * 4)                                     # 3 deg above the fin box
        lis.wait_for(lambda: (_diag(lis, "sim_node: envelope")[0] or DiagnosticStatus()).level
                     == DiagnosticStatus.ERROR, 20, "envelope ERROR")
        s, v = _diag(lis, "sim_node: envelope")
        assert v["policy"] == "warn"
        for f in ("fin1", "fin2", "fin3", "fin4"):
            assert f"{f} high" in s.message and "above max" in v[f] and f in v["outside"].split()
        assert "the model extrapolates in" in s.message and "fin1" in s.message.split("extrapolates in")[1]
        t0, w0 = _stamp(lis.messages("/odom")[-1]), time.monotonic()
        time.sleep(1.0)
        assert _stamp(lis.messages("/odom")[-1]) - t0 > 0.5 * (time.monotonic() - w0)   # still stepping
        assert _diag(lis, "sim_node: timing")[1]["state"] == "running"
        assert int(_diag(lis, "sim_node: envelope")[1]["steps_outside"]) > 100


def test_warn_initial_condition_outside_the_box_is_an_error_from_the_start():
    with _sim([f"initial_state.q:={Q_MAX + 0.2}", "start_paused:=true"], "env_ic") as r:
        lis = r["lis"]
        lis.wait_for(lambda: _diag(lis, "sim_node: envelope")[0] is not None, 20, "diagnostics")
        s, v = _diag(lis, "sim_node: envelope")
        assert s.level == DiagnosticStatus.ERROR and "q high" in s.message and "above max" in v["q"]
        assert lis.call(Trigger, "/sim_node/step", Trigger.Request()).success       # warn: it steps
    assert "the initial condition is outside the training box (q high)" in r["out"]


def test_a_variable_the_model_does_not_take_is_not_checked():
    """x enters no rate of the flat-Earth model: far outside its training range the envelope is
    OK, and x is listed as not checked (issue #15: no warning that is always on)."""
    x_max = float(MODEL.box.hi[MODEL.box.index("x")])
    assert "x" not in MODEL.poly_inputs
    with _sim([f"initial_state.x:={x_max + 100.0}", "start_paused:=true"], "env_x",
              ignore="envelope_ignore:=['']") as r:
        r["stepped"] = False                # never unpaused: its one state may precede discovery
        lis = r["lis"]
        lis.wait_for(lambda: _diag(lis, "sim_node: envelope")[0] is not None, 20, "diagnostics")
        s, v = _diag(lis, "sim_node: envelope")
        assert s.level == DiagnosticStatus.OK, s.message
        assert v["outside"] == "" and "x" in v["unchecked"].split() and "x" not in v
    assert "not checked: x, y" in r["out"]


def test_warn_extrapolation_to_divergence_holds_the_last_finite_state_and_publishes_no_nan():
    # no position limit, 57 deg fins: the ROM extrapolates and its state overflows after ~6.5 s of
    # sim time (as fast as possible: well under a second of wall time)
    with _sim(["fin_position_limit_deg:=0.0", "real_time_factor:=0.0", "start_paused:=true"], "env_div") as r:
        lis = r["lis"]
        r["cmd"]([1.0] * 4)
        time.sleep(0.3)
        assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
        _wait_state(lis, "diverged", 60)
        s, v = _diag(lis, "sim_node: envelope")
        assert s.level == DiagnosticStatus.ERROR and "diverged" in s.message
        _assert_states_stop(lis, "a diverged node must stop publishing new states")
        assert r["proc"].poll() is None
        # ~/reset recovers (the command goes back to the trim fins)
        assert lis.call(Trigger, "/sim_node/reset", Trigger.Request()).success
        _wait_state(lis, "running")
    print(r["out"][-3000:])
    assert "the model diverged" in r["out"]


def test_hold_keeps_the_state_at_the_box_and_the_run_goes_on():
    with _sim(["envelope_policy:=hold"], "env_hold") as r:
        lis = r["lis"]
        r["cmd"]([FIN_ABOVE] * 4)
        _wait_state(lis, "held")
        s, v = _diag(lis, "sim_node: envelope")
        assert s.level == DiagnosticStatus.ERROR and "held at the last state inside" in s.message
        assert "fin1 high" in s.message
        fins = np.array([m.position for m in lis.messages("/fin_state")])
        assert fins.max() <= FIN_MAX and fins[-1].max() > FIN_MAX - math.radians(0.6)  # at the box edge
        _assert_states_stop(lis, "a held node must stop publishing new states")
        assert r["proc"].poll() is None
        # a command back inside the box and ~/pause false: the run goes on from the held state
        t_held = _stamp(lis.messages("/odom")[-1])
        r["cmd"](MODEL.trim[1])
        time.sleep(0.2)
        assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
        _wait_state(lis, "running")
        lis.wait_for(lambda: _stamp(lis.messages("/odom")[-1]) > t_held + 0.5, 20, "the run to go on")
        lis.wait_for(lambda: _diag(lis, "sim_node: envelope")[0].level == DiagnosticStatus.OK, 20,
                     "back inside the box")
    assert "holding the last state inside" in r["out"]


def test_hold_with_the_initial_condition_outside_stays_at_it_and_the_node_stays_up():
    with _sim([f"initial_state.q:={Q_MAX + 0.2}", "envelope_policy:=hold"], "env_hold_ic") as r:
        lis = r["lis"]
        _wait_state(lis, "held")
        s, _ = _diag(lis, "sim_node: envelope")
        assert s.level == DiagnosticStatus.ERROR and "q high" in s.message
        assert all(_stamp(m) == 0.0 for m in lis.messages("/odom"))    # no step was taken
        res = lis.call(Trigger, "/sim_node/step", Trigger.Request())
        assert not res.success and "leave the training box" in res.message
        assert lis.call(Trigger, "/sim_node/reset", Trigger.Request()).success and r["proc"].poll() is None


def test_stop_with_large_fin_commands_stops_and_says_why():
    with _sim(["envelope_policy:=stop"], "env_stop") as r:
        r["cmd"]([FIN_ABOVE] * 4)
        r["proc"].wait(timeout=30)
        assert r["proc"].returncode == 3
    assert "left the training box" in r["out"] and "fin1 high" in r["out"] and "stopping (policy stop)" in r["out"]


def _wait_until(cond, timeout_s: float = 20.0) -> None:
    """Poll ``cond`` (graph changes seen by a publisher: no spinning needed) up to ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        time.sleep(0.02)


def test_the_output_guard_never_publishes_a_non_finite_state():
    """The last line of defence in sim_node: a record that is not finite, or a finite runaway
    state whose IMU specific force overflows, is counted and not published. A state goes only
    to the topics someone subscribes to (no recorder here)."""
    from hsv_rom_sim.realtime import shm as S
    from hsv_rom_sim.ros.sim_node import SimNode
    ns = unique_ns("guard")
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, args=["--ros-args", *ros_args(ns), "-p", "start_paused:=true",
                                  "-p", "publish_clock:=false"])
    node = SimNode(context=ctx)
    listener = rclpy.create_node("guard_listener", namespace=ns, context=ctx)
    try:
        sent = []
        node._send = lambda pub, msg, now: sent.append(pub.topic_name)
        node._publish_new(force_all=True)
        good = node._last_row.copy()
        node._publish_record(good)
        assert sent == []                                   # nobody listens: nothing filled or sent
        topics = [f"{ns}/odom", f"{ns}/modal_states", f"{ns}/fin_state", f"{ns}/imu"]
        subs = [listener.create_subscription(p.msg_type, t, lambda m: None, node.qos)
                for p, t in zip((node.pub_odom, node.pub_modal, node.pub_fins, node.pub_imu), topics)]
        _wait_until(lambda: all(p.get_subscription_count()
                                for p in (node.pub_odom, node.pub_modal, node.pub_fins, node.pub_imu)))
        node._publish_record(good)
        assert sent == topics
        sent.clear()
        listener.destroy_subscription(subs[1])                  # modal_states: no listener left
        _wait_until(lambda: not node.pub_modal.get_subscription_count())
        node._publish_record(good)
        assert sent == [topics[0], *topics[2:]]
        x = node.cols["x"]
        for bad_value, where in ((math.nan, 0), (math.inf, 3), (1e307, 4)):   # q = 1e307: q w in the IMU overflows
            row = good.copy()
            row[x.start + where] = bad_value
            sent.clear()
            node._publish_record(row)
            assert sent == [], (bad_value, sent)
        row = good.copy()
        row[node.cols["fin_rate"].start] = -math.inf
        node._publish_record(row)
        assert sent == [] and node._nonfinite == 4
        node._send = lambda pub, msg, now: sent.append(msg)
        listener.create_subscription(DiagnosticArray, "/diagnostics", lambda m: None, node.qos)
        _wait_until(lambda: node.pub_diag.get_subscription_count() > 0)
        node._publish_diagnostics()
        env = next(s for s in sent[-1].status if s.name == f"{ns}/sim_node: envelope")
        assert env.level == DiagnosticStatus.ERROR and "4 non-finite states not published" in env.message
        assert node.shared.status == S.Status.PAUSED
    finally:
        node.close()
        listener.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
