"""analyze compare of a ROM bag against a reference-plant bag of the paper's manoeuvre (issue #7).

Two real sim_node processes (plant=rom and plant=reference) fly the paper's 1-deg, 1-s top-hat in
lockstep (paused + ~/step) and record bags; `analyze compare` of the two bags must give the same
eq. 16 errors as the offline comparison of the paper studies (benchmarks/paper/maneuver.py,
the same integrator and step) within 1e-6.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from node_harness import Listener, diag, shipped_model_exists, start_node, stop_node


RATE_HZ = 200.0
DT = 1.0 / RATE_HZ
pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not shipped_model_exists(), reason="needs the shipped model")]


def _fly_lockstep(tmp_path, plant: str, name: str) -> list:
    from hsv_rom_sim.rom.model_file import default_model_path, load_model
    from hsv_rom_sim.sim.maneuvers import paper_pitch_tophat

    model = load_model(default_model_path())
    x0, u0 = model.trim
    sched = paper_pitch_tophat(u0)
    K = int(round(sched.duration_s / DT))
    params = [f"plant:={plant}", "start_paused:=true", "record:=true", f"bag_directory:={tmp_path}",
              f"bag_name:={name}", f"step_rate_hz:={RATE_HZ}", f"publish_rate_hz:={RATE_HZ}",
              "fin_position_limit_deg:=0.0", "fin_rate_limit_deg_s:=0.0", "fin_time_constant_s:=0.0",
              "envelope_policy:=warn", "publish_clock:=false", "diagnostics_rate_hz:=100.0"]
    lis = Listener(f"compare_{name}")
    lis.listen("/odom", Odometry)
    lis.listen("/diagnostics", DiagnosticArray)
    pub = lis.publisher(Float64MultiArray, "/fin_cmd", lis.qos)
    proc = start_node(params, ns=lis.ns)
    try:
        lis.client(Trigger, "/sim_node/step", timeout=90)
        lis.wait_for(lambda: pub.get_subscription_count() > 0, 30, "fin_cmd subscription")
        last = u0.copy()
        sent = 0
        for k in range(K):
            cmd = sched(k * DT)
            if not np.array_equal(cmd, last):
                m = Float64MultiArray()
                m.data = [float(c) for c in cmd]
                pub.publish(m)
                last = cmd
                sent += 1
                # a topic and a service are two DDS readers with no order between them, so the
                # step waits until the node has taken the command (its /diagnostics count, 100 Hz)
                lis.wait_for(lambda: diag(lis, "sim_node: commands")[1].get("accepted") == str(sent), 30,
                             f"command {sent} taken")
            n0 = len(lis.messages("/odom"))
            res = lis.call(Trigger, "/sim_node/step", Trigger.Request(), 30)
            assert res.success, res.message
            want = "commands accepted {}".format(int(k * DT >= 0.5) + int(k * DT >= 1.5))
            assert want in res.message, (k, res.message)
            lis.wait_for(lambda: len(lis.messages("/odom")) > n0, 30, "the stepped state")
        return lis.messages("/odom")
    finally:
        code, out = stop_node(proc)
        lis.close()
        assert code == 0, out[-2000:]


def test_compare_of_rom_and_reference_bags_equals_the_offline_comparison(tmp_path):
    from hsv_rom_sim.analysis.compare import compare_traces, trace_of_run
    from hsv_rom_sim.analysis.extract import load_run
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # benchmarks/paper/
    from benchmarks.paper.maneuver import ManeuverConfig, error_summary, fly, setup_flight
    from hsv_rom_sim.rom.model_file import default_model_path, load_model

    _fly_lockstep(tmp_path, "reference", "reference")
    _fly_lockstep(tmp_path, "rom", "rom")

    model = load_model(default_model_path())
    cfg = ManeuverConfig(dt_s=DT, rk45=False, repeats=1)
    flight = setup_flight(model, cfg)
    ref = fly(flight.reference, flight, cfg, "rk4")
    rom = fly(flight.rom, flight, cfg, "rk4")
    longitudinal = ["u", "w", "q", "x", "z", "theta", "eta2", "eta2dot"]   # the excited states

    run_ref, run_rom = load_run(tmp_path / "reference"), load_run(tmp_path / "rom")
    t_bag = run_ref.t_ns * 1e-9
    k = np.rint(t_bag / DT).astype(int)
    assert np.allclose(k * DT, t_bag, atol=1e-9) and k.max() == cfg.n_steps
    # the bags hold the offline trajectories (odometry round trip ~1e-12)
    names = list(model.state_names)
    for run, tr in ((run_ref, ref), (run_rom, rom)):
        idx = [list(run.state_names).index(n) for n in longitudinal]
        np.testing.assert_allclose(run.state[:, idx], tr.x[k][:, [names.index(n) for n in longitudinal]],
                                   rtol=1e-10, atol=1e-9)

    cmp_ = compare_traces(trace_of_run(run_ref), trace_of_run(run_rom), states=longitudinal, align="absolute")
    offline = error_summary(names, ref.x[k], rom.x[k], longitudinal)
    for s in cmp_.states:
        assert s.max == pytest.approx(offline["per_state"][s.name]["max"], abs=1e-6), s.name
        assert s.mean == pytest.approx(offline["per_state"][s.name]["mean"], abs=1e-6), s.name
    bag_max = max(s.max for s in cmp_.states)
    assert bag_max == pytest.approx(offline["max"], abs=1e-6)
    assert 0 < bag_max < 0.05, "the ROM must follow the reference (issue #5 target: max <= 5%)"

    # and the command line gives the same numbers
    out = tmp_path / "cmp.json"
    cli = subprocess.run([sys.executable, "-m", "hsv_rom_sim.analysis.cli", "compare", str(tmp_path / "reference"),
                          str(tmp_path / "rom"), "--json", str(out), "--align", "absolute"],
                         capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0, cli.stderr
    summary = json.loads(out.read_text())
    for name in longitudinal:
        assert summary["states"][name]["max"] == pytest.approx(offline["per_state"][name]["max"], abs=1e-6)
