"""The analyze command: export exactness (over DDS), compare (eq. 16), info/export of a bag written
by rosbags, plots, report, recover, CLI errors."""
import json
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("rclpy")

from simbag import sim_messages, synthetic_states, write_sim_bag  # noqa: E402
from node_harness import unique_ns  # noqa: E402

from hsv_rom_sim.analysis.cli import main as analyze  # noqa: E402
from hsv_rom_sim.analysis.compare import Trace, compare_traces, trace_of_run  # noqa: E402
from hsv_rom_sim.analysis.extract import find_topics, load_run  # noqa: E402
from hsv_rom_sim.bag import BagReader, BagWriter  # noqa: E402
from hsv_rom_sim.frames import STATE_NAMES  # noqa: E402


@pytest.fixture(scope="module")
def simbag(tmp_path_factory):
    p = tmp_path_factory.mktemp("bags") / "run"
    t, x, fins = write_sim_bag(p, n=300)
    return p, t, x, fins


def test_export_is_exactly_what_a_subscriber_received(tmp_path):
    """Publish sim-node messages over DDS; a recorder node writes what it receives into a bag;
    analyze export must return exactly the received values."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    NS = unique_ns("analyze")                     # nothing else in the domain publishes here
    n = 150
    t, x, fins = synthetic_states(n, seed=3)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    types = {NS + "/odom": Odometry, NS + "/modal_states": JointState, NS + "/fin_state": JointState,
             NS + "/fin_cmd": Float64MultiArray}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        pub_node = rclpy.create_node("fake_sim", namespace=NS, context=ctx)
        rec_node = rclpy.create_node("recorder", namespace=NS, context=ctx)
        pubs = {tp: pub_node.create_publisher(c, tp, qos) for tp, c in types.items()}
        writer = BagWriter(tmp_path / "rec", flush_period_s=0.2)
        received = {tp: [] for tp in types}

        def cb(msg, info, topic):
            received[topic].append(msg)
            writer.write(topic, msg, info["received_timestamp"], info["source_timestamp"])

        for tp, c in types.items():
            writer.add_topic(tp, c, qos)
            rec_node.create_subscription(c, tp, lambda m, i, tp=tp: cb(m, i, tp), qos)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(pub_node)
        ex.add_node(rec_node)
        deadline = time.monotonic() + 10
        while any(p.get_subscription_count() == 0 for p in pubs.values()) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        for k in range(n):
            msgs, _ = sim_messages(t, x, fins, k, NS, 2_000_000_000)
            for tp in types:
                pubs[tp].publish(msgs[tp])
            ex.spin_once(timeout_sec=0)
        while sum(map(len, received.values())) < 4 * n and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        writer.close()
        ex.shutdown()
        pub_node.destroy_node()
        rec_node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert all(len(v) == n for v in received.values()), {k: len(v) for k, v in received.items()}

    out = tmp_path / "exp"
    assert analyze(["export", str(tmp_path / "rec"), "-o", str(out)]) == 0
    z = np.load(out / "aligned.npz")
    odom = received[NS + "/odom"]
    assert z["t_ns"].tolist() == [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in odom]
    exp = {
        "odom.position.x": [m.pose.pose.position.x for m in odom],
        "odom.position.z": [m.pose.pose.position.z for m in odom],
        "odom.orientation.w": [m.pose.pose.orientation.w for m in odom],
        "odom.linear.x": [m.twist.twist.linear.x for m in odom],
        "odom.angular.y": [m.twist.twist.angular.y for m in odom],
        "modal_states.eta2.position": [m.position[1] for m in received[NS + "/modal_states"]],
        "modal_states.eta1.velocity": [m.velocity[0] for m in received[NS + "/modal_states"]],
        "fin_state.fin3.position": [m.position[2] for m in received[NS + "/fin_state"]],
        "fin_state.fin4.velocity": [m.velocity[3] for m in received[NS + "/fin_state"]],
    }
    for col, vals in exp.items():
        assert z[col].tolist() == vals, col          # bit-exact
    # fin_cmd has no header: aligned on log (receive) times, so each row holds the latest
    # command received at or before that row's odometry was received
    cmds = np.array([list(m.data) for m in received[NS + "/fin_cmd"]])
    got = np.stack([z[f"fin_cmd.fin{i}"] for i in range(1, 5)], axis=1)
    ok = np.isfinite(got[:, 0])
    assert ok.sum() >= n - 2
    assert all(any(np.array_equal(g, c) for c in cmds) for g in got[ok])
    # the CSV holds the same doubles
    import csv
    with open(out / "aligned.csv") as f:
        rows = list(csv.DictReader(f))
    for col, vals in exp.items():
        assert [float(r[col]) for r in rows] == vals, col
    # the model's native state comes back through the ENU/FLU inversion
    assert np.all(np.abs(z["state"] - x) <= 1e-12 * np.abs(x).max(axis=0) + 1e-15)
    assert list(z["state_names"]) == list(STATE_NAMES)


def test_compare_bag_with_itself_is_zero(simbag, tmp_path):
    bag = simbag[0]
    js = tmp_path / "cmp.json"
    assert analyze(["compare", str(bag), str(bag), "--json", str(js), "--fail-above", "0"]) == 0
    s = json.loads(js.read_text())
    assert set(s["states"]) == set(STATE_NAMES) and s["samples"] == 300
    assert all(v["max"] == 0.0 and v["mean"] == 0.0 for v in s["states"].values())


def test_compare_eq16_against_a_reference_trace(simbag, tmp_path):
    bag, t, x, fins = simbag
    ref = x.copy()
    k = 123
    peak = np.abs(ref[:, 10]).max()
    ref[k, 10] += 0.02 * peak                      # theta off by 2 % of its peak at one sample
    np.savez(tmp_path / "ref.npz", t=t, x=ref)
    run = load_run(bag)
    cmp = compare_traces(Trace("ref", t, ref, STATE_NAMES), trace_of_run(run))
    th = next(s for s in cmp.states if s.name == "theta")
    assert th.t_max_s == pytest.approx(t[k]) and th.samples == 300
    # eq. 16 with the perturbed reference's own peak in the denominator
    assert th.max == pytest.approx(0.02 * peak / np.abs(ref[:, 10]).max(), rel=1e-6)
    assert th.mean == pytest.approx(th.max / 300, rel=1e-3)
    u = next(s for s in cmp.states if s.name == "u")
    assert u.max < 1e-12
    # via the CLI: the reference file as A, exit 3 above the threshold
    js = tmp_path / "c.json"
    assert analyze(["compare", str(tmp_path / "ref.npz"), str(bag), "--json", str(js), "--fail-above", "0.01"]) == 3
    assert json.loads(js.read_text())["worst_state"] == "theta"
    # a reference sampled at other times is interpolated and says so
    t2 = t[::3] + 0.004
    ref2 = np.stack([np.interp(t2, t, x[:, j]) for j in range(16)], axis=1)
    # stamps start at 1 s
    c2 = compare_traces(Trace("coarse", t2 + 1.0, ref2, STATE_NAMES), trace_of_run(run), align="absolute")
    assert any("interpolated" in n for n in c2.notes)
    assert next(s for s in c2.states if s.name == "u").max < 1e-5
    with pytest.raises(ValueError, match="overlap"):
        compare_traces(Trace("late", t + 100.0, x, STATE_NAMES), Trace("b", t, x, STATE_NAMES), align="absolute")


def _still_v(seed=5):
    """A synthetic run whose v stays at rounding level (as in a pitch-only flight) and a test run
    whose v is its negative: eq. 16 of v is 200 %, every other state equal."""
    t, x, _ = synthetic_states(300, seed=seed)
    x[:, 1] = 1e-15 * np.sin(7 * t)
    test = x.copy()
    test[:, 1] = -x[:, 1]
    return t, x, test


def test_compare_judges_the_states_that_move():
    """With envelope widths a state whose reference moves by <= k x its width is static: its eq. 16
    (rounding noise over its own tiny peak) is reported, not judged; range = max|dx| / width."""
    t, x, test = _still_v()
    test[:, 10] += 0.01 * np.abs(x[:, 10]).max() * np.sin(t)       # theta off by up to ~1 % of its peak
    widths = {n: 1.0 for n in STATE_NAMES}
    widths["v"], widths["theta"] = 200.0, 2.0
    ref_tr, test_tr = Trace("ref", t, x, STATE_NAMES), Trace("test", t, test, STATE_NAMES)
    cmp = compare_traces(ref_tr, test_tr, widths=widths, widths_from="in the test")
    by = {s.name: s for s in cmp.states}
    assert by["v"].moving is False and by["v"].max == pytest.approx(2.0, rel=1e-12)
    assert by["theta"].moving is True and 0.005 < by["theta"].max < 0.011
    assert by["theta"].range_norm == pytest.approx(by["theta"].max_abs / 2.0, rel=1e-15)
    assert by["v"].range_norm == pytest.approx(by["v"].max_abs / 200.0, rel=1e-15)
    s = cmp.summary()
    assert "v" in s["static"] and "theta" not in s["static"]
    assert s["worst_state_all"] == "v" and s["worst_state"] == "theta"
    assert s["worst_max"] == cmp.worst_max() == by["theta"].max
    assert s["widths_from"] == "in the test" and s["moving_k"] == 1e-3
    assert "static" in cmp.table() and "worst:  theta" in cmp.table()
    # a reference moving by exactly k x its width is static; a hair more, moving
    dev = np.abs(x[:, 10] - x[0, 10]).max()
    assert not compare_traces(ref_tr, test_tr, widths={"theta": dev / 1e-3}).states[10].moving
    assert compare_traces(ref_tr, test_tr, widths={"theta": dev / 1e-3 * (1 - 1e-9)}).states[10].moving
    # without widths every state is judged (the paper's eq. 16 as it is)
    plain = compare_traces(ref_tr, test_tr)
    assert plain.summary()["worst_state"] == "v" and all(st.moving is None for st in plain.states)
    assert plain.summary()["static"] == [] and plain.widths_from is None


def test_compare_cli_judges_moving_states_in_the_shipped_envelope(tmp_path, capsys):
    t, x, test = _still_v()
    np.savez(tmp_path / "ref.npz", t=t, x=x)
    np.savez(tmp_path / "test.npz", t=t, x=test)
    a, b, js = str(tmp_path / "ref.npz"), str(tmp_path / "test.npz"), tmp_path / "c.json"
    assert analyze(["compare", a, b, "--json", str(js), "--fail-above", "0.05"]) == 0
    s = json.loads(js.read_text())
    assert "v" in s["static"] and s["worst_max_all"] == pytest.approx(2.0, rel=1e-12) and s["worst_max"] == 0.0
    assert "ic3x_envelope.npz" in s["widths_from"]
    assert s["states"]["v"]["range_norm"] == pytest.approx(2e-15 / 195.77, rel=2e-3)   # v width 2 V_hi sin(3 deg)
    assert "static" in capsys.readouterr().out
    # every state judged: v's 200 % fails
    assert analyze(["compare", a, b, "--all-states", "--fail-above", "0.05"]) == 3
    # a model given by path: the paper model stores no flight envelope, its trim gets the widths
    from hsv_rom_sim.rom.model_file import default_model_path
    paper = str(default_model_path()).replace("ic3x_envelope.npz", "ic3x_paper.npz")
    assert analyze(["compare", a, b, "--json", str(js), "--model", paper]) == 0
    assert "ic3x_paper.npz" in json.loads(js.read_text())["widths_from"]


@settings(max_examples=25, deadline=None)
@given(k=st.one_of(st.floats(max_value=0.0), st.floats(min_value=1.0), st.just(float("nan"))))
def test_compare_moving_k_outside_0_1_is_refused(k):
    t, x, _ = synthetic_states(20)
    tr = Trace("a", t, x, STATE_NAMES)
    with pytest.raises(ValueError, match=r"moving_k: must be in \(0, 1\)"):
        compare_traces(tr, tr, widths={"u": 1.0}, moving_k=k)


def test_compare_bad_widths_and_moving_k_name_the_field(tmp_path, capsys):
    t, x, _ = synthetic_states(20)
    tr = Trace("a", t, x, STATE_NAMES)
    for w in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="widths: each must be finite and > 0"):
            compare_traces(tr, tr, widths={"u": w})
    np.savez(tmp_path / "r.npz", t=t, x=x)
    for k in ("0", "1", "nan", "abc", "-0.5"):
        with pytest.raises(SystemExit) as e:
            analyze(["compare", str(tmp_path / "r.npz"), str(tmp_path / "r.npz"), "--moving-k", k])
        assert e.value.code == 2
        assert "--moving-k: must be a number in (0, 1)" in capsys.readouterr().err
    (tmp_path / "not_a_model.npz").write_text("x")
    for m in (tmp_path / "missing.npz", tmp_path / "not_a_model.npz"):
        assert analyze(["compare", str(tmp_path / "r.npz"), str(tmp_path / "r.npz"), "--model", str(m)]) == 1
        assert "analyze compare: error: --model: " in capsys.readouterr().err


def _rosbags_copy(src, dst):
    """Re-write a bag with the rosbags library (its own MCAP writer and CDR serializer)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    with BagReader(src) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {name: w.add_connection(name, info.msg_type, typestore=ts) for name, info in r.topics().items()}
        for m in r.raw_messages():
            obj = ts.deserialize_cdr(m.msg, m.msg_type)
            w.write(conns[m.topic], m.log_time_ns, ts.serialize_cdr(obj, m.msg_type))


def test_info_and_export_of_a_rosbags_bag(simbag, tmp_path, capsys):
    pytest.importorskip("rosbags")
    bag = simbag[0]
    other = tmp_path / "by_rosbags"
    _rosbags_copy(bag, other)
    assert "rosbags" in (other / "metadata.yaml").read_text()
    js = tmp_path / "info.json"
    assert analyze(["info", str(other), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "/hsv/odom" in text and "nav_msgs/msg/Odometry" in text
    info = json.loads(js.read_text())
    counts = {t["name"]: t["count"] for t in info["topics"]}
    assert counts["/hsv/odom"] == 300 and counts["/diagnostics"] == 30
    odom = next(t for t in info["topics"] if t["name"] == "/hsv/odom")
    assert odom["rate_hz"] == pytest.approx(100.0, rel=1e-6) and odom["gaps"] == []
    assert info["duration_s"] == pytest.approx(2.99, abs=1e-3)
    assert analyze(["export", str(other), "-o", str(tmp_path / "e1")]) == 0
    assert analyze(["export", str(bag), "-o", str(tmp_path / "e2")]) == 0
    a, b = np.load(tmp_path / "e1" / "aligned.npz"), np.load(tmp_path / "e2" / "aligned.npz")
    assert set(a.files) == set(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert analyze(["compare", str(bag), str(other), "--json", str(tmp_path / "c.json"), "--fail-above", "0"]) == 0
    # recover: the finished rosbags bag gives a lossless copy, one cut at 2/3 the messages before the cut
    assert analyze(["recover", str(other), "-o", str(tmp_path / "r1")]) == 0
    with BagReader(other) as r0, BagReader(tmp_path / "r1") as r1:
        assert not r0.truncated and list(r1.raw_messages()) == list(r0.raw_messages())
    (mcap,) = other.glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[:mcap.stat().st_size * 2 // 3])
    with BagReader(other) as r:
        assert r.truncated      # rosbags wrote one chunk: the reader reads none of it, recover salvages
    capsys.readouterr()
    assert analyze(["recover", str(other), "-o", str(tmp_path / "r2")]) == 0
    assert "unfinished" in capsys.readouterr().out
    with BagReader(tmp_path / "r1") as full, BagReader(tmp_path / "r2") as cut:
        kept, msgs = list(cut.raw_messages()), list(full.raw_messages())
        assert 0.5 * len(msgs) < len(kept) < len(msgs) and kept == msgs[:len(kept)]


def test_info_reports_gaps(tmp_path):
    from std_msgs.msg import Float64MultiArray
    with BagWriter(tmp_path / "g") as w:
        w.add_topic("/fin_cmd", Float64MultiArray)
        times = [k * 10_000_000 for k in range(100)] + [2_000_000_000 + k * 10_000_000 for k in range(50)]
        for tt in times:
            w.write("/fin_cmd", Float64MultiArray(data=[0.0]), 10**9 + tt)
    from hsv_rom_sim.analysis.info import bag_info
    info = bag_info(tmp_path / "g")
    (gap,) = info.topics[0].gaps
    assert gap["length_s"] == pytest.approx(1.01) and gap["at_s"] == pytest.approx(0.99)


def test_topic_roles_by_type_and_suffix(simbag):
    with BagReader(simbag[0]) as r:
        roles = find_topics(r.topics())
    assert roles["odom"] == "/hsv/odom" and roles["fin_cmd_joint"] == "/hsv/fin_cmd_joint"
    assert roles["fin_state"] == "/hsv/fin_state" and roles["diagnostics"] == "/diagnostics"
    with BagReader(simbag[0]) as r:
        with pytest.raises(ValueError, match="not in the bag"):
            find_topics(r.topics(), {"odom": "/other/odom"})


def test_plot_and_report(simbag, tmp_path):
    bag = simbag[0]
    other = tmp_path / "b"
    write_sim_bag(other, n=250, seed=5)
    out = tmp_path / "rep"
    assert analyze(["report", str(bag), str(other), "-o", str(out)]) == 0
    for f in ("rigid_states.png", "modal_states.png", "fins.png", "errors.png", "step_timing.png"):
        assert (out / f).stat().st_size > 20_000, f
        assert f"]({f})" in (out / "report.md").read_text()
    md = (out / "report.md").read_text()
    assert "| theta | rad |" in md and "/hsv/odom" in md
    summ = json.loads((out / "summary.json").read_text())
    assert summ["comparison"]["samples"] == 250
    assert analyze(["plot", str(bag), "-o", str(tmp_path / "p")]) == 0
    assert not (tmp_path / "p" / "errors.png").exists() and (tmp_path / "p" / "fins.png").exists()


def test_figures_have_labelled_axes_and_legends(simbag, monkeypatch):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from hsv_rom_sim.analysis import plots
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    run = load_run(simbag[0])
    cmp = compare_traces(trace_of_run(run), trace_of_run(run))
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        plots.plot_all([run, run], d, cmp)
    assert len(kept) == 5
    for fig in kept:
        axes = [ax for ax in fig.axes if ax.get_visible()]
        assert fig._suptitle is not None and fig._suptitle.get_text()
        assert all("[" in ax.get_ylabel() for ax in axes)
        assert all(ax.get_xlabel() == "t [s]" for ax in axes if ax.get_subplotspec().is_last_row())
        assert any(ax.get_legend() is not None for ax in axes)
    for fig in kept:
        matplotlib.pyplot.figure(fig.number)
    matplotlib.pyplot.close("all")


def test_recover_command(tmp_path, capsys):
    bag = tmp_path / "r"
    write_sim_bag(bag, n=50)
    f = bag / "r_0.mcap"
    data = f.read_bytes()
    f.write_bytes(data[: len(data) * 2 // 3])
    js = tmp_path / "rec.json"
    assert analyze(["recover", str(bag), "-o", str(tmp_path / "fixed"), "--json", str(js)]) == 0
    out = capsys.readouterr().out
    assert "recovered" in out and "lost" in out
    rep = json.loads(js.read_text())
    assert 0 < rep["total_recovered"] < 50 * 7 + 5
    assert analyze(["info", str(tmp_path / "fixed")]) == 0


def test_cli_errors(tmp_path, capsys):
    assert analyze(["info", str(tmp_path / "missing")]) == 1
    assert "no bag" in capsys.readouterr().err
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    assert analyze(["info", str(tmp_path / "junk.mcap")]) == 1
    assert "bad magic" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        analyze(["nosuch"])
    assert e.value.code == 2


def test_csv_blocks_give_the_same_file(simbag, tmp_path):
    from hsv_rom_sim.analysis.export import _csv, _table
    run = load_run(simbag[0])
    names, arrays = _table(run)
    _csv(tmp_path / "a.csv", names, arrays)
    _csv(tmp_path / "b.csv", names, arrays, block=7)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    rows = (tmp_path / "a.csv").read_text().splitlines()
    assert len(rows) == 301 and rows[0].startswith("t_ns,log_time_ns,t_s,u,v,w")
