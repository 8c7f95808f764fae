"""sim_node end to end over DDS: lockstep equals offline RK4, services, rejected commands, the bag.

One node per module (started paused, recording); a test node publishes fin commands and
receives odom, modal_states, fin_state and imu. In lockstep (paused + ~/step) the received
trajectory must equal the offline RK4 run of the same model and command sequence to 1e-12.
"""
import math
import time
from pathlib import Path

import numpy as np
import pytest

from node_harness import Listener, diag, model_params, start_node, stop_node, stamp as _stamp


pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from hsv_rom_sim import frames as cv  # noqa: E402
from hsv_rom_sim.frames import specific_force_frd  # noqa: E402
from hsv_rom_sim.ros.sim_node import (RIGID, dynamics_spec,  # noqa: E402
                                      validate_config)
from hsv_rom_sim.sim.actuator import FinActuator  # noqa: E402
from hsv_rom_sim.sim.dynamics import load_dynamics  # noqa: E402
from hsv_rom_sim.sim.integrators import simulate_rk4  # noqa: E402

N_LOCKSTEP = 30
ACT = dict(fin_position_limit_deg=18.0,             # above the trim fins (15.1 deg)
            fin_rate_limit_deg_s=100.0, fin_time_constant_s=0.01)
TOPICS = {"/odom": Odometry, "/modal_states": JointState, "/fin_state": JointState, "/imu": Imu,
          "/diagnostics": DiagnosticArray, "/clock": Clock}


def _params_dict(extra):
    out = {}
    for p in extra:
        k, v = p.split(":=")
        try:
            out[k] = float(v)
        except ValueError:
            out[k] = v
    return out


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    bags = tmp_path_factory.mktemp("bags")
    params = model_params() + [
        "start_paused:=true", "record:=true", f"bag_directory:={bags}", "bag_name:=run",
        "diagnostics_rate_hz:=20.0"] + [f"{k}:={float(v)}" for k, v in ACT.items()]
    lis = Listener("node_test")
    for t, cls in TOPICS.items():
        lis.listen(t, cls)
    qos = lis.qos
    pub = lis.publisher(Float64MultiArray, "/fin_cmd", qos)
    pubj = lis.publisher(JointState, "/fin_cmd_joint", qos)
    proc = start_node(params, ns=lis.ns)
    try:
        for srv, typ in (("/sim_node/step", Trigger), ("/sim_node/reset", Trigger), ("/sim_node/pause", SetBool)):
            lis.client(typ, srv, timeout=90)
        lis.wait_for(lambda: pub.get_subscription_count() > 0 and pubj.get_subscription_count() > 0
                     and all(lis.count_publishers(t) > 0 for t in TOPICS), 30, "topic matching")
        cfg = validate_config({k: v for k, v in _params_dict(model_params()).items()} | ACT)
        dyn = load_dynamics(dynamics_spec(cfg))
        yield {"lis": lis, "pub": pub, "pubj": pubj, "proc": proc, "bags": bags, "cfg": cfg, "dyn": dyn}
    finally:
        if proc.poll() is None:
            stop_node(proc)
        lis.close()


def _step(r, timeout=20.0):
    """One ~/step; once it succeeds, wait for the stepped state on each topic (each counted apart:
    a subscription that matched later than another holds fewer of the earlier messages)."""
    lis = r["lis"]
    n0 = {t: len(lis.messages(t)) for t in ("/odom", "/imu", "/fin_state")}
    res = lis.call(Trigger, "/sim_node/step", Trigger.Request(), timeout)
    if res.success:
        lis.wait_for(lambda: all(len(lis.messages(t)) > n for t, n in n0.items()), timeout, "the stepped state")
    return res


def _counts(lis):
    """(accepted, rejected) from the newest commands status on /diagnostics ((-1, -1): none yet)."""
    v = diag(lis, "sim_node: commands")[1]
    return (int(v["accepted"]), int(v["rejected"])) if v else (-1, -1)


def _send(r, cmd=None, joint=None, valid=True):
    """Publish one command and wait until the node has handled it (its counters on /diagnostics)."""
    lis = r["lis"]
    r.setdefault("sent", [0, 0])
    if cmd is not None:
        m = Float64MultiArray()
        m.data = [float(c) for c in cmd]
        r["pub"].publish(m)
    if joint is not None:
        m = JointState()
        m.name, m.position = list(joint[0]), [float(p) for p in joint[1]]
        r["pubj"].publish(m)
    r["sent"][0 if valid else 1] += 1
    r["sent_all"] = r.get("sent_all", 0) + 1          # reset restarts "sent", not the bag
    want = tuple(r["sent"])
    lis.wait_for(lambda: _counts(lis) == want, 10, f"the node to count commands {want}")


def _latest_status(lis, name, after=0.0):
    for arr in reversed(lis.messages("/diagnostics")):
        for s in arr.status:
            if s.name == lis.status_name(name):
                return s, {kv.key: kv.value for kv in arr.status[arr.status.index(s)].values}
    return None, {}


def test_lockstep_equals_offline_rk4(run):
    lis, dyn, cfg = run["lis"], run["dyn"], run["cfg"]
    x0, u0 = dyn.trim
    rng = np.random.default_rng(7)
    cmds = []
    cmd = u0.copy()
    start = len(lis.messages("/odom"))
    for k in range(N_LOCKSTEP):
        if k % 3 == 2:          # partial update of two fins by name
            idx = rng.choice(4, size=2, replace=False)
            vals = u0[idx] + np.deg2rad(rng.uniform(-0.5, 1.5, 2))
            cmd = cmd.copy()
            cmd[idx] = vals
            _send(run, joint=([f"fin{i + 1}" for i in idx], vals))
        elif k % 3 == 0:
            cmd = u0 + np.deg2rad(rng.uniform(-0.5, 1.5, 4))
            _send(run, cmd=cmd)
        cmds.append(cmd.copy())
        res = _step(run)
        assert res.success, res.message
        assert f"commands accepted {run['sent'][0]}," in res.message, res.message
    odom, imu, fins, modal = ([m for m in lis.messages(t)[start:] if _stamp(m) > 0]
                              for t in ("/odom", "/imu", "/fin_state", "/modal_states"))
    assert len(odom) == N_LOCKSTEP and len(imu) == N_LOCKSTEP and len(fins) == N_LOCKSTEP
    act = FinActuator.from_degrees(ACT["fin_position_limit_deg"], ACT["fin_rate_limit_deg_s"],
                                   ACT["fin_time_constant_s"])
    tr = simulate_rk4(dyn, x0, np.array(cmds), cfg.dt, n_steps=N_LOCKSTEP, fins0=u0, actuator=act)
    X = tr.x[1:]
    ridx = [dyn.state_names.index(n) for n in RIGID]
    od = cv.rigid_state_to_odom(X[:, ridx])
    got_pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in odom])
    got_q = np.array([[m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z,
                       m.pose.pose.orientation.w] for m in odom])
    got_lin = np.array([[m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z] for m in odom])
    got_ang = np.array([[m.twist.twist.angular.x, m.twist.twist.angular.y, m.twist.twist.angular.z] for m in odom])
    tol = dict(rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got_pos, od.position_enu, **tol)
    np.testing.assert_allclose(got_q, od.orientation_xyzw, **tol)
    np.testing.assert_allclose(got_lin, od.linear_flu, **tol)
    np.testing.assert_allclose(got_ang, od.angular_flu, **tol)
    # the state round-trips: the 12 rigid states recovered from the messages equal the offline ones
    back = cv.odom_to_rigid_state(got_pos, got_q, got_lin, got_ang)
    np.testing.assert_allclose(back, X[:, ridx], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose([_stamp(m) for m in odom], np.arange(1, N_LOCKSTEP + 1) * cfg.dt, atol=1e-9)
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
    np.testing.assert_allclose([m.position for m in fins], tr.fins[1:], **tol)
    np.testing.assert_allclose([m.velocity for m in fins], tr.fin_rate[1:], **tol)
    assert list(fins[0].name) == ["fin1", "fin2", "fin3", "fin4"]
    assert list(modal[0].name) == ["eta1", "eta2"]
    mi = [dyn.state_names.index(n) for n in ("eta1", "eta2")]
    vi = [dyn.state_names.index(n) for n in ("eta1dot", "eta2dot")]
    np.testing.assert_allclose([m.position for m in modal], X[:, mi], **tol)
    np.testing.assert_allclose([m.velocity for m in modal], X[:, vi], **tol)
    # IMU: body rates and the specific force from the model's rates at the published state
    ridx_a = np.array(ridx)
    f_ref = np.array([cv.frd_to_flu(specific_force_frd(x, dyn.rate(x, f), ridx_a))
                      for x, f in zip(X, tr.fins[1:])])
    got_f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in imu])
    np.testing.assert_allclose(got_f, f_ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imu],
                               od.angular_flu, **tol)
    # near trim the accelerometer reads about +g up (REP 145)
    assert abs(got_f[0, 2] - 9.80665) < 0.5
    clock = lis.messages("/clock")
    assert clock and abs(clock[-1].clock.sec + 1e-9 * clock[-1].clock.nanosec - N_LOCKSTEP * cfg.dt) < 1e-9
    run["lockstep_cmd"] = cmds[-1]


def test_step_refused_while_running_and_pause_resume(run):
    lis = run["lis"]
    r = lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False))
    assert r.success and "running" in r.message
    n0 = len(lis.messages("/odom"))
    res = lis.call(Trigger, "/sim_node/step", Trigger.Request())
    assert not res.success and "not paused" in res.message
    lis.wait_for(lambda: len(lis.messages("/odom")) > n0 + 5, 20, "states while running")
    r = lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=True))
    assert r.success and "paused" in r.message
    time.sleep(0.3)
    n1 = len(lis.messages("/odom"))
    time.sleep(0.5)
    assert len(lis.messages("/odom")) == n1, "states published while paused"
    st = [_stamp(m) for m in lis.messages("/odom")[n0:]]
    assert all(b > a for a, b in zip(st, st[1:]))
    dec = run["cfg"].decimation
    steps = np.round(np.array(st) / run["cfg"].dt).astype(int)
    assert np.all(steps % dec == 0), "running states are published on the publish-rate grid"


def test_reset_returns_to_the_initial_state_and_stays_paused(run):
    lis, dyn = run["lis"], run["dyn"]
    n0 = len(lis.messages("/odom"))
    r = lis.call(Trigger, "/sim_node/reset", Trigger.Request())
    assert r.success, r.message
    run["sent"] = [0, 0]                      # every counter the node reports restarts at reset
    lis.wait_for(lambda: len(lis.messages("/odom")) > n0, 10, "the reset state")
    m = lis.messages("/odom")[n0]
    assert _stamp(m) == 0.0
    x0, u0 = dyn.trim
    ridx = [dyn.state_names.index(n) for n in RIGID]
    od = cv.rigid_state_to_odom(x0[ridx])
    np.testing.assert_allclose([m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z],
                               od.position_enu, atol=1e-12)
    np.testing.assert_allclose(m.twist.twist.linear.x, od.linear_flu[0], rtol=1e-14)
    fs = lis.messages("/fin_state")[-1]
    np.testing.assert_allclose(fs.position, u0, atol=1e-15)
    time.sleep(0.3)
    assert len(lis.messages("/odom")) == n0 + 1, "reset while paused must stay paused"
    res = _step(run)
    assert res.success
    assert abs(_stamp(lis.messages("/odom")[-1]) - run["cfg"].dt) < 1e-12
    # the command went back to the initial fins: with the actuator at rest nothing moves
    np.testing.assert_allclose(lis.messages("/fin_state")[-1].position, u0, atol=1e-15)


def test_rejected_commands_are_counted_and_the_last_valid_holds(run):
    lis, dyn = run["lis"], run["dyn"]
    u0 = dyn.trim[1]
    good = u0 + np.deg2rad([0.2, 0.4, 0.6, 0.8])
    _send(run, cmd=good)
    _send(run, cmd=[0.1, 0.2, 0.3], valid=False)                                 # wrong length
    _send(run, cmd=[0.1, math.nan, 0.0, 0.0], valid=False)                       # NaN
    _send(run, cmd=[0.1, math.inf, 0.0, 0.0], valid=False)                       # Inf
    _send(run, joint=(["fin1", "fin9"], [0.1, 0.1]), valid=False)                # unknown name
    _send(run, joint=(["fin1", "fin2"], [0.1]), valid=False)                     # lengths differ
    _send(run, joint=(["fin3", "fin3"], [0.1, 0.2]), valid=False)                # duplicate
    fins_before = np.array(lis.messages("/fin_state")[-1].position)
    res = _step(run)
    assert res.success
    act = FinActuator.from_degrees(ACT["fin_position_limit_deg"], ACT["fin_rate_limit_deg_s"],
                                   ACT["fin_time_constant_s"])
    np.testing.assert_allclose(lis.messages("/fin_state")[-1].position,
                               act.step(fins_before, good, run["cfg"].dt), atol=1e-15)

    assert _counts(lis)[1] == 6
    s, v = _latest_status(lis, "sim_node: commands")
    assert s.level == s.WARN
    assert v["rejected_wrong_length"] == "2" and v["rejected_non_finite"] == "2"
    assert v["rejected_unknown_name"] == "1" and v["rejected_duplicate_name"] == "1"
    assert "duplicate" in v["last_rejection"]
    s, v = _latest_status(lis, "sim_node: timing")
    for key in ("real_time_factor", "step_us_p50", "step_us_p99", "overruns", "missed_steps"):
        assert key in v
    s, v = _latest_status(lis, "sim_node: envelope")
    assert "policy" in v and all(n in v for n in ("u", "q", "theta"))


def test_bag_opens_with_rosbags_and_mcap_ros2_and_holds_what_was_received(run):
    lis = run["lis"]
    rc, out = stop_node(run["proc"])
    assert rc == 0, out[-3000:]
    bag = Path(run["bags"]) / "run"
    assert (bag / "metadata.yaml").exists() and (bag / "run_0.mcap").exists()
    received = lis.messages("/odom")
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    per_topic = {}
    with Reader(bag) as reader:
        for conn, _t, raw in reader.messages():
            per_topic.setdefault(conn.topic, []).append(ts.deserialize_cdr(raw, conn.msgtype))
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    per_topic = {t.replace(lis.ns, "", 1) if t.startswith(lis.ns + "/") else t: v
                 for t, v in per_topic.items()}          # the node's namespace is the test's
    qos = {t.replace(lis.ns, "", 1) if t.startswith(lis.ns + "/") else t: v for t, v in qos.items()}
    for t in ("/odom", "/modal_states", "/fin_state", "/imu", "/diagnostics", "/clock", "/fin_cmd",
              "/fin_cmd_joint"):
        assert per_topic.get(t), f"no {t} in the bag"
    assert qos["/odom"][0].depth == 10
    bag_odom = per_topic["/odom"]

    def key(m):
        p, q, tw = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist
        return (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id, m.child_frame_id,
                p.x, p.y, p.z, q.x, q.y, q.z, q.w, tw.linear.x, tw.linear.y, tw.linear.z,
                tw.angular.x, tw.angular.y, tw.angular.z)
    got = [key(m) for m in received]
    want = [key(m) for m in bag_odom]
    # the bag also holds the state published before the test node matched
    assert len(want) >= len(got) > N_LOCKSTEP
    assert want[-len(got):] == got
    # every fin command sent (valid or not) is in the bag
    n_cmd = len(per_topic["/fin_cmd"]) + len(per_topic["/fin_cmd_joint"])
    assert n_cmd == run["sent_all"]
    # an independent decoder: mcap + mcap_ros2
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(bag / "run_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        dec = [m for _s, ch, _m, m in reader.iter_decoded_messages(topics=[lis.resolve("/odom")])]
    assert [key(m) for m in dec] == want
