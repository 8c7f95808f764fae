"""The closed-loop demo (hsv_rom_sim/demo_closed_loop.py): sim_node + autopilot_node in lockstep,
on the ROM and on the reference plant, recorded to bags and compared (issue 18, "Must show")."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")
from node_harness import REPO, unique_ns  # noqa: E402

pytestmark = pytest.mark.ros

STEPS = ["theta,0.1,none,0.5", "phi,0.2,none,3.0", "psi,0.3,none,0.5"]
T_S = 1.0


def test_closed_loop_demo_holds_attitude_steps_rom_and_reference_within_eq16_5_percent(tmp_path):
    """1 s of attitude steps in all three axes (the demo's 30 s shortened: the plant costs ~4 ms
    a step): both flights complete, their states come from the bags, eq. 16 max <= 5 % over the
    moving states, the attitude follows the references, and the reference flight through ROS is
    the offline fly_closed_loop on the plant to rounding."""
    out = tmp_path / "bags"
    js = tmp_path / "demo.json"
    cmd = [sys.executable, "-m", "hsv_rom_sim.demo_closed_loop", "--plant", "reference", "--duration", str(T_S),
           "--out", str(out), "--json", str(js), "--namespace", unique_ns("democl"),
           "--timeout-s", "60", "--together", "--steps", *STEPS]
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=170, env=os.environ.copy())
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    d = json.loads(js.read_text())
    for f in d["flights"].values():
        assert f["n_states"] >= 1000 * T_S and f["last_t_s"] >= T_S - 1e-9, f
    # --together (the suite's time): the two flights flew at once, each in a namespace of its own
    assert {f["namespace"] for f in d["flights"].values()} == {d["namespace"] + "/rom", d["namespace"] + "/reference"}
    c = d["comparison"]
    assert c["n_steps_compared"] >= 1000 * T_S
    assert {"phi", "theta", "psi", "p", "q", "r"} <= set(c["moving"])
    assert c["eq16_max"] <= 0.05, c
    for att in d["final_attitude_deg"].values():
        assert att["phi"] > 0.5 and att["psi"] > 0.05               # they follow the steps
    assert "eq. 16 mean" in p.stdout

    from hsv_rom_sim.control.autopilot import design_gains, linearize
    from hsv_rom_sim.control.closed_loop import fly_closed_loop, parse_steps
    from hsv_rom_sim.demo_closed_loop import read_states
    from hsv_rom_sim.sim.dynamics import load_dynamics
    model = d["model"]                                              # the demo's default model
    rom = load_dynamics({"kind": "rom", "model_path": model})
    x0, u0 = (np.asarray(a) for a in rom.trim)
    g = design_gains(*linearize(rom.rates, x0, u0), x0, u0, rom.state_names)
    plant = load_dynamics({"kind": "reference", "model_path": model})
    fl = fly_closed_loop(plant, g, parse_steps(STEPS), T_S, 1e-3)
    k, X = read_states(d["flights"]["reference"]["bag"], 1e-3)
    k = k[k <= round(1000 * T_S)]
    scale = np.abs(fl.x).max(axis=0) + 1e-12
    assert np.max(np.abs(X[: k.size] - fl.x[k]) / scale) < 1e-6


def test_the_flights_fly_one_after_the_other_in_one_namespace_unless_together(tmp_path, monkeypatch):
    """The demo's orchestration with its flights stood in for (no node started): by default the
    ROM flies, then the plant, both in ``--namespace``; ``--together`` flies them at once, each
    in a namespace of its own; both give the comparison of the two flights' states."""
    import time

    from hsv_rom_sim import demo_closed_loop as dcl
    from hsv_rom_sim.sim.dynamics import load_dynamics
    x0 = np.asarray(load_dynamics({"kind": "rom", "model_path": None, "compiled": False}).trim[0], dtype=float)
    log = []

    def flight(plant, ns, out, name, steps, duration_s, *args, **kwargs):
        log.append(("start", plant, ns))
        time.sleep(0.5)
        log.append(("end", plant, ns))
        n = int(round(duration_s * 1e3)) + 1
        x = np.tile(x0, (n, 1))
        x[:, 10] += np.linspace(0.0, 0.01, n)                        # theta moves
        return {"plant": plant, "bag": str(out / name), "k": np.arange(n), "x": x, "wall_s": 0.5, "attempts": 1}
    monkeypatch.setattr(dcl, "fly", flight)
    for together in (False, True):
        log.clear()
        js = tmp_path / f"together_{together}.json"
        argv = ["--plant", "reference", "--duration", "0.05", "--out", str(tmp_path), "--namespace", "t",
                "--json", str(js)] + (["--together"] if together else [])
        assert dcl.main(argv) == 0
        d = json.loads(js.read_text())
        spaces = {p: f["namespace"] for p, f in d["flights"].items()}
        assert d["comparison"]["eq16_max"] == 0.0 and d["comparison"]["moving"] == ["theta"]
        if together:
            assert spaces == {"rom": "/t/rom", "reference": "/t/reference"}
            assert [e[0] for e in log[:2]] == ["start", "start"]     # the two flights overlapped
        else:
            assert spaces == {"rom": "/t", "reference": "/t"}
            assert log == [("start", "rom", "/t"), ("end", "rom", "/t"),
                           ("start", "reference", "/t"), ("end", "reference", "/t")]
