"""Fault tolerance (issue #8, item 3): invalid parameters at start-up and through set_parameters.

At start-up a bad value (negative rate, unknown policy, missing or tampered model file, a model
for another plant) stops the node with exit code 2 and the parameter's name and reason. While
running, set_parameters is validated as a whole: a bad value or a change to a parameter fixed at
start-up is refused with the reason and the node keeps its previous configuration; the run-time
parameters (sim_node.RUNTIME_PARAMETERS) take effect between two steps.
"""
import math
import time
from pathlib import Path

import numpy as np
import pytest

from node_harness import Listener, model_params, start_node, stop_node, diag as _diag, stamp as _stamp

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically  # noqa: E402
from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402

from hsv_rom_sim.rom.model_file import paper_model_path, load_model  # noqa: E402
from hsv_rom_sim.sim.config import RUNTIME_PARAMETERS  # noqa: E402

DEG = math.pi / 180.0



def _exit_of(params, timeout=120):
    p = start_node(params)
    out = p.communicate(timeout=timeout)[0]
    return p.returncode, out


# --- start-up ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def foreign_models(tmp_path_factory):
    """A tampered copy of the shipped model and a model trained for another plant (the chain)."""
    d = tmp_path_factory.mktemp("models")
    with np.load(paper_model_path(), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["coef"] = arrays["coef"] * (1 + 1e-9)          # a changed coefficient, checksum kept
    np.savez(d / "tampered.npz", **arrays)
    from hsv_rom_sim.rom.model_file import save_model
    from hsv_rom_sim.rom.training import load_train_config, train
    cfg = load_train_config({"plant": "chain", "plant_args": {"n_masses": 2}, "forms": ["1step"],
                             "orders": [1], "n_train": 60, "n_test": 30, "sample_budget": 60,
                             "tolerance": 1.0, "seed": 1})
    save_model(train(cfg).model, d / "chain.npz")
    return d


@pytest.mark.parametrize("params, words", [
    (["step_rate_hz:=-500.0"], ["step_rate_hz", "must be in"]),
    (["publish_rate_hz:=-1.0"], ["publish_rate_hz", "must be in"]),
    (["envelope_policy:=clamp"], ["envelope_policy", "must be one of"]),
    (["model_path:=/nonexistent/ic3x.npz"], ["model_path", "no such model file"]),
    (["model_path:=MODELS/tampered.npz"], ["model_path", "checksum mismatch"]),
    (["model_path:=MODELS/chain.npz"], ["model_path", "lack the rigid-body states"]),
])
def test_invalid_startup_parameter_exits_2_with_the_reason(params, words, foreign_models):
    params = [p.replace("MODELS", str(foreign_models)) for p in params]
    rc, out = _exit_of(params)
    assert rc == 2, out[-3000:]
    for w in words:
        assert w in out, out[-3000:]


# --- at run time ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def node(tmp_path_factory):
    bags = tmp_path_factory.mktemp("bags")
    lis = Listener("params_listener")
    for t, c in (("/odom", Odometry), ("/fin_state", JointState), ("/diagnostics", DiagnosticArray)):
        lis.listen(t, c)
    proc = start_node(model_params() + ["diagnostics_rate_hz:=10.0", f"bag_directory:={bags}",
                                        "envelope_ignore:=['x', 'y']"], ns=lis.ns)
    try:
        lis.wait_for(lambda: len(lis.messages("/odom")) > 0 or proc.poll() is not None, 90, "odometry")
        assert proc.poll() is None, stop_node(proc)[1][-3000:]
        pub = lis.publisher(Float64MultiArray, "/fin_cmd", lis.qos)
        lis.wait_for(lambda: pub.get_subscription_count() > 0, 30, "fin_cmd matching")
        yield {"lis": lis, "proc": proc, "bags": Path(bags), "pub": pub}
    finally:
        rc, out = stop_node(proc)
        lis.close()
        print(out[-4000:])


def _set(n, **values):
    """set_parameters with all ``values`` at once (atomically: all or none)."""
    req = SetParametersAtomically.Request()
    req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    res = n["lis"].call(SetParametersAtomically, "/sim_node/set_parameters_atomically", req, timeout=20)
    return [res.result]


def _get(n, *names):
    req = GetParameters.Request(names=list(names))
    res = n["lis"].call(GetParameters, "/sim_node/get_parameters", req, timeout=20)
    return [parameter_value_to_python(v) for v in res.values]


def _cmd(n, fins):
    n["pub"].publish(Float64MultiArray(data=[float(f) for f in fins]))


@pytest.mark.parametrize("values, param, words", [
    # ranges and types: rclpy checks them against the typed descriptors (issue #15)
    ({"real_time_factor": -1.0}, "real_time_factor", ["real_time_factor", "out of range", "Max: 1000.0"]),
    ({"publish_rate_hz": -100.0}, "publish_rate_hz", ["publish_rate_hz", "out of range"]),
    ({"fin_position_limit_deg": -5.0}, "fin_position_limit_deg", ["fin_position_limit_deg", "out of range"]),
    ({"envelope_tolerance": math.nan}, "envelope_tolerance", ["envelope_tolerance"]),
    ({"record": "yes"}, "record", ["Wrong parameter type", "BOOL"]),
    ({"step_rate_hz": -500.0}, "step_rate_hz", ["step_rate_hz", "read-only"]),
    ({"model_path": "/nonexistent/ic3x.npz"}, "model_path", ["model_path", "read-only"]),
    ({"plant": "reference"}, "plant", ["plant", "read-only"]),
    ({"envelope_policy": "hold", "step_rate_hz": 1000.0}, "step_rate_hz", ["step_rate_hz", "read-only"]),
    ({"envelope_policy": "hold", "real_time_factor": -2.0}, "real_time_factor", ["real_time_factor", "out of range"]),
    # the rules between parameters and the choices: the node's own validation, with the reason
    ({"publish_rate_hz": 300.0}, "publish_rate_hz", ["publish_rate_hz", "whole number"]),
    ({"diagnostics_rate_hz": 0.0}, "diagnostics_rate_hz", ["diagnostics_rate_hz", "must be in"]),
    ({"envelope_policy": "clamp"}, "envelope_policy", ["envelope_policy", "must be one of"]),
    ({"bag_name": "a/b"}, "bag_name", ["bag_name", "plain folder name"]),
])
def test_invalid_runtime_change_is_refused_and_the_previous_configuration_kept(node, values, param, words):
    before = _get(node, *RUNTIME_PARAMETERS, "step_rate_hz", "model_path", "plant")
    res = _set(node, **values)
    assert not res[0].successful
    for w in words:
        assert w in res[0].reason, res[0].reason
    assert _get(node, *RUNTIME_PARAMETERS, "step_rate_hz", "model_path", "plant") == before
    assert node["proc"].poll() is None
    # the bad parameter alone through the set_parameters service: refused the same way
    req = SetParameters.Request(parameters=[Parameter(param, value=values[param]).to_parameter_msg()])
    res = node["lis"].call(SetParameters, "/sim_node/set_parameters", req, timeout=20).results
    assert len(res) == 1 and not res[0].successful and words[0] in res[0].reason
    assert _get(node, *RUNTIME_PARAMETERS, "step_rate_hz", "model_path", "plant") == before
    # still stepping in real time with the old settings
    lis = node["lis"]
    n0, t0, w0 = len(lis.messages("/odom")), _stamp(lis.messages("/odom")[-1]), time.monotonic()
    # 80 states (0.8 s at 100 Hz): over 20 a host pause or the listener's catch-up moved the ratio 0.4-2.0
    lis.wait_for(lambda: len(lis.messages("/odom")) > n0 + 80, 15, "odometry after the refusal")
    rate = (_stamp(lis.messages("/odom")[-1]) - t0) / (time.monotonic() - w0)
    assert 0.5 < rate < 1.5, rate
    _, v = _diag(lis, "sim_node: envelope")
    assert v["policy"] == "warn"


def test_runtime_real_time_factor_and_diagnostics_rate(node):
    lis = node["lis"]
    res = _set(node, real_time_factor=3.0, diagnostics_rate_hz=20.0)
    assert res[0].successful, res[0].reason
    try:
        time.sleep(0.5)
        s0 = time.time()
        time.sleep(3.0)
        s1 = time.time()
        # judged by when the node sent each message (its source timestamp), fitted over every state
        # of the window, once this listener has everything sent in it: at 3x the node sends ~600
        # messages/s, which a Python listener on a slow host receives late (CI, 2026-12-24: a
        # slope of 1.37 against arrival times)
        for topic in ("/odom", "/diagnostics"):
            lis.wait_for(lambda topic=topic: any(t > s1 for t, _ in lis.sent_at(topic)), 30,
                         f"{topic} sent after the window")
        got = [(t, _stamp(m)) for t, m in lis.sent_at("/odom") if s0 <= t <= s1]
        assert len(got) > 50, len(got)
        rate = float(np.polyfit(*np.array(got).T, 1)[0])
        assert 2.4 < rate < 3.6, rate
        n_diag = sum(1 for t, _ in lis.sent_at("/diagnostics") if s0 <= t <= s1)
        assert n_diag / (s1 - s0) > 14, n_diag / (s1 - s0)
        s, v = _diag(lis, "sim_node: timing")
        assert v["real_time_factor_target"] == "3"
    finally:
        assert _set(node, real_time_factor=1.0, diagnostics_rate_hz=10.0)[0].successful
    assert _get(node, "real_time_factor") == [1.0]


def test_runtime_actuator_limit_clips_the_fins(node):
    lis = node["lis"]
    res = _set(node, fin_position_limit_deg=8.0, fin_rate_limit_deg_s=100.0)
    assert res[0].successful, res[0].reason
    try:
        _cmd(node, [0.5, -0.5, 0.5, 0.5])                  # far beyond the 8 deg limit
        lis.wait_for(lambda: np.allclose(lis.messages("/fin_state")[-1].position,
                                         [8 * DEG, -8 * DEG, 8 * DEG, 8 * DEG], atol=1e-12), 10,
                     "fins at the new 8 deg limit")
        rates = np.array([m.velocity for m in lis.messages("/fin_state")[-200:]])
        assert np.abs(rates).max() <= 100 * DEG * (1 + 1e-9)
    finally:
        _cmd(node, load_model(paper_model_path()).trim[1])
        assert _set(node, fin_position_limit_deg=20.0, fin_rate_limit_deg_s=300.0)[0].successful
        assert lis.call(Trigger, "/sim_node/reset", Trigger.Request()).success


def test_runtime_envelope_policy_hold_then_back_to_warn(node):
    lis = node["lis"]
    assert lis.call(Trigger, "/sim_node/reset", Trigger.Request()).success
    res = _set(node, envelope_policy="hold")
    assert res[0].successful, res[0].reason
    try:
        lis.wait_for(lambda: _diag(lis, "sim_node: envelope")[1].get("policy") == "hold", 10, "policy hold")
        m = load_model(paper_model_path())
        _cmd(node, [float(m.box.hi[m.box.index("fin1")]) + 0.05] * 4)     # ~3 deg above the fin box
        lis.wait_for(lambda: _diag(lis, "sim_node: timing")[1].get("state") == "held", 10, "held")
        s, v = _diag(lis, "sim_node: envelope")
        assert s.level == DiagnosticStatus.ERROR and "above max" in v["fin1"]
        fins = np.array(lis.messages("/fin_state")[-1].position)
        assert np.all(fins <= float(m.box.hi[m.box.index("fin1")]))     # held inside the box
    finally:
        assert _set(node, envelope_policy="warn")[0].successful
    _cmd(node, load_model(paper_model_path()).trim[1])
    assert lis.call(SetBool, "/sim_node/pause", SetBool.Request(data=False)).success
    n0 = len(lis.messages("/odom"))
    lis.wait_for(lambda: len(lis.messages("/odom")) > n0 + 20, 10, "stepping again")
    assert _diag(lis, "sim_node: timing")[1]["state"] == "running"


def test_runtime_record_on_off_gives_finished_bags(node):
    lis = node["lis"]
    res = _set(node, bag_name="first", record=True)
    assert res[0].successful, res[0].reason
    time.sleep(1.0)
    res = _set(node, bag_name="moved")                     # not while recording
    assert not res[0].successful and "record to false first" in res[0].reason
    lis.wait_for(lambda: _diag(lis, "sim_node: recording")[0] is not None
                 and int(_diag(lis, "sim_node: recording")[1]["messages_written"]) > 100, 10,
                 "messages recorded")
    assert _set(node, record=False)[0].successful
    assert _set(node, bag_name="first", record=True)[0].successful is False   # exists: refused
    assert _get(node, "record") == [False]
    assert _set(node, bag_name="second", record=True)[0].successful
    time.sleep(0.5)
    assert _set(node, record=False)[0].successful
    lis.wait_for(lambda: "not recording" in (_diag(lis, "sim_node: recording")[0].message
                                             if _diag(lis, "sim_node: recording")[0] else ""), 10,
                 "recording status off")
    from rosbags.rosbag2 import Reader
    for name in ("first", "second"):
        with Reader(node["bags"] / name) as r:            # finished: footer and summary
            counts = {c.topic: c.msgcount for c in r.connections}
        assert counts[lis.resolve("/odom")] > 20, (name, counts)
