"""Fault tolerance (issue #8, item 1): command fuzzing against ONE running sim_node.

Property-based (hypothesis): fin commands of every wrong length, NaN, +-Inf, finite but absurd
values (1e308), empty arrays, unknown, empty or repeated joint names. For each message the node
(paused, stepped in lockstep) must count it on /diagnostics exactly as the validation rules say,
hold the last valid command (the next fin positions equal the actuator applied to that command
bit for bit) and never publish a non-finite value. A finite but absurd command is valid: the
actuator's position limit clips it (fin_position_limit_deg, default 20 deg) and the rate limit
bounds the motion. Then a 10 kHz burst of mixed valid and invalid commands for 10 s: the node
stays up, keeps stepping in real time, and every command it received (all are in its bag) is
counted as accepted or rejected.
"""
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from node_harness import Listener, diag, model_params, start_node, stop_node

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from hsv_rom_sim.rom.model_file import load_model, paper_model_path  # noqa: E402
from hsv_rom_sim.sim.actuator import FinActuator  # noqa: E402

FINS = ("fin1", "fin2", "fin3", "fin4")
DT = 1.0 / 500.0                         # the default step rate
ACTUATOR = FinActuator.from_degrees(20.0, 300.0, 0.0)      # the node's default limits
STATE_TOPICS = {"/odom": Odometry, "/imu": Imu, "/fin_state": JointState, "/modal_states": JointState,
                "/clock": Clock}
N_EXAMPLES = 200
BURST_HZ, BURST_S = 10_000, 10.0



def finite_floats(msg):
    """Every float a state message carries (to check that none is NaN or Inf)."""
    if isinstance(msg, Odometry):
        p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
        return [p.x, p.y, p.z, q.x, q.y, q.z, q.w, tw.linear.x, tw.linear.y, tw.linear.z,
                tw.angular.x, tw.angular.y, tw.angular.z, *msg.pose.covariance, *msg.twist.covariance]
    if isinstance(msg, Imu):
        o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        return [o.x, o.y, o.z, o.w, w.x, w.y, w.z, a.x, a.y, a.z]
    if isinstance(msg, JointState):
        return [*msg.position, *msg.velocity, *msg.effort]
    return [msg.clock.sec + 1e-9 * msg.clock.nanosec]


def assert_all_published_finite(lis, expect_messages=True):
    """Every state message received is finite (and, unless the run never left its paused start,
    whose one state a late-discovering listener may miss, there were some)."""
    n = 0
    for t in STATE_TOPICS:
        for m in lis.messages(t):
            vals = np.array(finite_floats(m), dtype=float)
            assert np.all(np.isfinite(vals)), f"{t} published a non-finite value: {m}"
            n += 1
    assert n > 0 or not expect_messages


def _diag_counts(lis):
    """The key-values of the newest commands status on /diagnostics ({}: none yet)."""
    return diag(lis, "sim_node: commands")[1]


def _settled_diag_counts(lis, quiet_s: float = 0.5, timeout_s: float = 15.0):
    """The commands counters once the node has taken every command sent: no command is sent any
    more, so counters that hold while at least 10 newer /diagnostics arrive (40 Hz: ~0.25 s) over
    ``quiet_s`` are final, however far behind a busy host left the node's executor."""
    end = time.monotonic() + timeout_s
    key, since, n_since = None, time.monotonic(), 0
    while time.monotonic() < end:
        d = _diag_counts(lis)
        n = len(lis.messages("/diagnostics"))
        k = (d.get("accepted"), d.get("rejected"))
        if k != key:
            key, since, n_since = k, time.monotonic(), n
        elif time.monotonic() - since >= quiet_s and n - n_since >= 10:
            return d
        time.sleep(0.02)
    raise AssertionError(f"the command counters did not settle within {timeout_s} s (last {key})")


class Oracle:
    """The node's validation rules, independently: expected counters and the held command."""

    def __init__(self, u0):
        self.cmd = np.array(u0, dtype=float)
        self.accepted = 0
        self.reasons: dict[str, int] = {}

    @property
    def rejected(self):
        return sum(self.reasons.values())

    def _reject(self, why):
        self.reasons[why] = self.reasons.get(why, 0) + 1

    def array(self, data):
        a = np.array(data, dtype=float)
        if a.shape != (4,):
            return self._reject("wrong_length")
        if not np.all(np.isfinite(a)):
            return self._reject("non_finite")
        self.cmd = a
        self.accepted += 1

    def joint(self, names, pos):
        p = np.array(pos, dtype=float)
        if not names:
            return self._reject("empty")
        if len(p) != len(names):
            return self._reject("wrong_length")
        if len(set(names)) != len(names):
            return self._reject("duplicate_name")
        if any(n not in FINS for n in names):
            return self._reject("unknown_name")
        if not np.all(np.isfinite(p)):
            return self._reject("non_finite")
        c = self.cmd.copy()
        for n, v in zip(names, p):
            c[FINS.index(n)] = v
        self.cmd = c
        self.accepted += 1

    def matches(self, d):
        if not d or int(d["accepted"]) != self.accepted or int(d["rejected"]) != self.rejected:
            return False
        return all(int(d.get(f"rejected_{k}", 0)) == v for k, v in self.reasons.items())


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    bags = tmp_path_factory.mktemp("bags")
    lis = Listener("fuzz_listener")
    for t, c in {**STATE_TOPICS, "/diagnostics": DiagnosticArray}.items():
        lis.listen(t, c)
    proc = start_node(model_params() + ["start_paused:=true", "record:=true", f"bag_directory:={bags}",
                                        "bag_name:=fuzz", "diagnostics_rate_hz:=40.0"], ns=lis.ns)
    try:
        for srv, typ in (("/sim_node/step", Trigger), ("/sim_node/reset", Trigger), ("/sim_node/pause", SetBool)):
            try:
                lis.client(typ, srv, timeout=90)
            except TimeoutError:
                raise AssertionError(f"{srv} did not appear\n" + (
                    stop_node(proc)[1][-3000:] if proc.poll() is not None else "")) from None
        pub = lis.publisher(Float64MultiArray, "/fin_cmd", lis.qos)
        pubj = lis.publisher(JointState, "/fin_cmd_joint", lis.qos)
        lis.wait_for(lambda: pub.get_subscription_count() > 0 and pubj.get_subscription_count() > 0
                     and lis.count_publishers("/fin_state") > 0, 30, "topic matching")
        lis.wait_for(lambda: bool(_diag_counts(lis)), 20, "diagnostics")
        if not lis.messages("/fin_state"):
            # the paused node's one start-up state may precede our discovery: one step at the
            # trim command (the oracle's start) publishes the state the tests start from
            assert lis.call(Trigger, "/sim_node/step", Trigger.Request(), 20).success
            lis.wait_for(lambda: bool(lis.messages("/fin_state")), 10, "a state")
        u0 = load_model(paper_model_path()).trim[1]
        yield {"lis": lis, "proc": proc, "pub": pub, "pubj": pubj, "oracle": Oracle(u0), "u0": u0,
               "bag": Path(bags) / "fuzz"}
    finally:
        if proc.poll() is None:
            stop_node(proc)
        lis.close()


def _step_and_check(node):
    """One lockstep step: the new fins equal the actuator applied to the oracle's command."""
    lis = node["lis"]
    n0 = len(lis.messages("/fin_state"))
    before = np.array(lis.messages("/fin_state")[-1].position)
    res = lis.call(Trigger, "/sim_node/step", Trigger.Request(), 20)
    if not res.success:          # held / diverged (a far-off command): start over from the trim
        assert node["proc"].poll() is None
        r = lis.call(Trigger, "/sim_node/reset", Trigger.Request(), 20)
        assert r.success, r.message
        node["oracle"].cmd = np.array(node["u0"], dtype=float)
        lis.wait_for(lambda: len(lis.messages("/fin_state")) > n0, 10, "the reset state")
        return
    lis.wait_for(lambda: len(lis.messages("/fin_state")) > n0, 10, "the stepped fins")
    got = np.array(lis.messages("/fin_state")[-1].position)
    want = ACTUATOR.step(before, node["oracle"].cmd, DT)
    assert np.array_equal(got, want), (got, want, node["oracle"].cmd)
    assert np.all(np.abs(got) <= ACTUATOR.position_limit_rad)


# --- strategies ---------------------------------------------------------------------------------
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
absurd = st.sampled_from([1e308, -1e308, 1.7976931348623157e308, -5e307, 1e30, 5e-324, -0.0, 0.0])
sane = st.floats(min_value=-0.35, max_value=0.35)
bad = st.sampled_from([math.nan, math.inf, -math.inf])

wrong_length = st.integers(0, 12).filter(lambda n: n != 4).flatmap(
    lambda n: st.lists(any_float, min_size=n, max_size=n))
non_finite = st.tuples(st.lists(st.one_of(sane, any_float), min_size=4, max_size=4),
                       st.integers(0, 3), bad).map(lambda t: t[0][:t[1]] + [t[2]] + t[0][t[1] + 1:])
finite_four = st.lists(st.one_of(sane, absurd), min_size=4, max_size=4)
array_cmd = st.one_of(wrong_length, non_finite, finite_four, st.lists(sane, min_size=4, max_size=4))

name = st.sampled_from(FINS + ("fin9", "", "FIN1", "fin1 ", "fin\u00fc", "fin0"))
names = st.lists(name, min_size=0, max_size=6)
joint_cmd = st.one_of(
    names.flatmap(lambda ns: st.tuples(st.just(ns), st.lists(st.one_of(sane, absurd, any_float),
                                                             min_size=len(ns), max_size=len(ns)))),
    st.tuples(names, st.lists(st.one_of(sane, any_float), min_size=0, max_size=6)),
    st.lists(st.sampled_from(FINS), min_size=1, max_size=4, unique=True).flatmap(
        lambda ns: st.tuples(st.just(ns), st.lists(sane, min_size=len(ns), max_size=len(ns)))))
message = st.one_of(array_cmd.map(lambda d: ("array", d)), joint_cmd.map(lambda t: ("joint", t)))


@settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(msg=message)
def test_fuzzed_commands_are_counted_and_the_last_valid_one_holds(node, msg):
    lis, orc = node["lis"], node["oracle"]
    kind, payload = msg
    if kind == "array":
        node["pub"].publish(Float64MultiArray(data=[float(v) for v in payload]))
        orc.array(payload)
    else:
        ns, pos = payload
        m = JointState()
        m.name, m.position = list(ns), [float(v) for v in pos]
        node["pubj"].publish(m)
        orc.joint(ns, pos)
    lis.wait_for(lambda: orc.matches(_diag_counts(lis)), 10,
                 f"the node to count {msg}: want accepted {orc.accepted}, {orc.reasons}")
    _step_and_check(node)
    assert node["proc"].poll() is None


def test_nothing_non_finite_was_published_and_rejections_are_on_diagnostics(node):
    lis, orc = node["lis"], node["oracle"]
    assert_all_published_finite(lis)
    d = _diag_counts(lis)
    assert orc.matches(d) and orc.rejected > N_EXAMPLES // 3, (d, orc.reasons)
    for arr in reversed(lis.messages("/diagnostics")):
        s = next(s for s in arr.status if s.name == lis.status_name("sim_node: commands"))
        assert s.level == DiagnosticStatus.WARN and "rejected" in s.message
        break


def test_a_finite_absurd_command_is_clipped_by_the_position_limit(node):
    lis, orc = node["lis"], node["oracle"]
    cmd = [1e308, -1e308, 1e308, 1.7976931348623157e308]
    node["pub"].publish(Float64MultiArray(data=cmd))
    orc.array(cmd)
    lis.wait_for(lambda: orc.matches(_diag_counts(lis)), 10, "the absurd command to be accepted")
    L = ACTUATOR.position_limit_rad
    for _ in range(70):                # at most 40 deg to go at 0.6 deg per step (67 steps)
        _step_and_check(node)
    fins = np.array(lis.messages("/fin_state")[-1].position)
    assert np.array_equal(fins, [L, -L, L, L]), fins
    assert_all_published_finite(lis)
    time.sleep(0.2)
    env = next(s for s in lis.messages("/diagnostics")[-1].status if s.name == lis.status_name("sim_node: envelope"))
    assert env.level == DiagnosticStatus.ERROR and "fin1 high" in env.message and "fin2 low" in env.message


BURST = r'''
import sys, time, math
import rclpy
from std_msgs.msg import Float64MultiArray
from sensor_msgs.msg import JointState
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
rate, seconds, u0 = float(sys.argv[1]), float(sys.argv[2]), [float(a) for a in sys.argv[3:7]]
ns = sys.argv[7]
rclpy.init()
node = rclpy.create_node("burst", namespace=ns)
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
pa = node.create_publisher(Float64MultiArray, "fin_cmd", qos)
pj = node.create_publisher(JointState, "fin_cmd_joint", qos)
end = time.monotonic() + 30
while (pa.get_subscription_count() == 0 or pj.get_subscription_count() == 0) and time.monotonic() < end:
    time.sleep(0.01)
msgs = [Float64MultiArray(data=[u0[0] + 0.001, u0[1] - 0.001, u0[2], u0[3]]),       # valid
        Float64MultiArray(data=[math.nan, 0.0, 0.0, 0.0]),                           # non-finite
        Float64MultiArray(data=[0.1, 0.2]),                                          # wrong length
        JointState(name=["fin2", "fin3"], position=[u0[1] + 0.002, u0[2] - 0.002]),  # valid
        JointState(name=["fin9"], position=[0.1]),                                   # unknown name
        JointState(name=["fin1", "fin1"], position=[0.1, 0.1]),                      # duplicate
        Float64MultiArray(data=[u0[0], u0[1], u0[2], u0[3]])]                        # valid
pubs = [pj if isinstance(m, JointState) else pa for m in msgs]
n = int(rate * seconds)
period = 1.0 / rate
t0 = time.perf_counter()
sent = [0] * len(msgs)
for i in range(n):
    k = i % len(msgs)
    pubs[k].publish(msgs[k])
    sent[k] += 1
    target = t0 + (i + 1) * period
    while time.perf_counter() < target:
        pass
wall = time.perf_counter() - t0
print("SENT", n, wall, *sent, flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def test_a_10_khz_burst_for_10_s_keeps_the_node_stepping_and_counts_every_command(node):
    lis = node["lis"]
    assert lis.call(Trigger, "/sim_node/reset", Trigger.Request(), 20).success
    t_reset_ns = time.time_ns()                   # the counters restart at the reset
    acc0 = rej0 = 0
    assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False), 20).success
    u0 = node["u0"]
    burst = subprocess.Popen([sys.executable, "-c", BURST, str(BURST_HZ), str(BURST_S), *(repr(float(a)) for a in u0),
                              lis.ns],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
    try:
        out = burst.communicate(timeout=120)[0]
    finally:
        if burst.poll() is None:
            burst.kill()
    assert burst.returncode == 0, out
    line = next(ln for ln in out.splitlines() if ln.startswith("SENT"))
    sent, wall = int(line.split()[1]), float(line.split()[2])
    print(line)
    assert node["proc"].poll() is None, "sim_node died under the burst"
    # it kept stepping in real time through the burst: sim time of the odometry received
    odom = lis.messages("/odom")
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in odom])
    assert t[-1] > BURST_S * 0.8, t[-1]
    timing = next(s for s in lis.messages("/diagnostics")[-1].status if s.name == lis.status_name("sim_node: timing"))
    tv = {kv.key: kv.value for kv in timing.values}
    print("timing after the burst:", {k: tv[k] for k in ("state", "overruns", "missed_steps", "step_us_p99",
                                                          "lateness_us_p99", "sim_time_s")})
    assert tv["state"] == "running"
    # the last valid command holds: the trim fins (the burst's last valid message) and then
    # invalid ones only
    time.sleep(0.5)
    t_after_burst_ns = time.time_ns()             # what the bag logs before this came from the burst
    node["pub"].publish(Float64MultiArray(data=[float(a) for a in u0]))
    time.sleep(0.3)
    for _ in range(50):
        node["pub"].publish(Float64MultiArray(data=[math.nan] * 4))
        node["pub"].publish(Float64MultiArray(data=[]))
    d = _settled_diag_counts(lis)                    # every command above taken (a busy host lags)
    fins = np.array(lis.messages("/fin_state")[-1].position)
    np.testing.assert_array_equal(fins, u0)
    assert d["command"] == " ".join(f"{a:.6g}" for a in u0)
    assert_all_published_finite(lis)
    rc, log = stop_node(node["proc"])
    assert rc == 0, log[-3000:]
    # every command the node received is in its bag: the counters agree with it exactly
    from hsv_rom_sim.bag.reader import BagReader
    acc = rej = 0
    burst_kinds: dict[tuple[str, str], int] = {}  # (topic, "accepted" or the reason) -> count, burst only
    with BagReader(node["bag"]) as r:
        for topic, _typ, log_ns, _pt, msg in r.messages([lis.resolve("/fin_cmd"), lis.resolve("/fin_cmd_joint")],
                                                        start_ns=t_reset_ns):
            o = Oracle(u0)
            if topic == lis.resolve("/fin_cmd"):
                o.array(list(msg.data))
            else:
                o.joint(list(msg.name), list(msg.position))
            acc += o.accepted
            rej += o.rejected
            if log_ns < t_after_burst_ns:
                for kind in (["accepted"] if o.accepted else list(o.reasons)):
                    burst_kinds[(topic, kind)] = burst_kinds.get((topic, kind), 0) + 1
    acc_run, rej_run = int(d["accepted"]), int(d["rejected"])
    assert (acc, rej) == (acc_run, rej_run), ((acc, rej), (acc_run, rej_run))
    received = acc_run - acc0 + rej_run - rej0
    print(f"burst: {sent} sent in {wall:.2f} s, {received} received and counted "
          f"({acc_run - acc0} accepted, {rej_run - rej0} rejected); from the burst by kind: {burst_kinds}")
    # how many the node takes depends on the host and its load (5,726 alone on a 2-core VM, 2,344 in
    # a loaded full run, 457 on a CI host), so no count is asked for: that every one is counted is the
    # equality with the bag above, and every path of the burst's cycle of seven messages was taken
    # (any four array or three joint messages in a row hold each of its kinds)
    fin_cmd, fin_joint = lis.resolve("/fin_cmd"), lis.resolve("/fin_cmd_joint")
    for want in [(fin_cmd, "accepted"), (fin_cmd, "non_finite"), (fin_cmd, "wrong_length"),
                 (fin_joint, "accepted"), (fin_joint, "unknown_name"), (fin_joint, "duplicate_name")]:
        assert burst_kinds.get(want, 0) >= 1, (want, burst_kinds)
    assert received <= sent + 101
