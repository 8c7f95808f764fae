"""``make demo``: fly the paper's 3-s pitch manoeuvre through sim_node and summarise the bag.

1. starts ``sim_node`` on the shipped IC3X model (config/sim.yaml defaults, recording to
   ``bags/demo_<date>_<time>/``, per-step timings to ``bags/demo_<...>.timing.npz``);
2. starts ``maneuver_node`` with config/maneuver_paper.yaml (all fins +1 deg above trim for 1 s,
   from t = 0.5 s of a 3-s run), which waits for sim_node and exits when done;
3. stops sim_node with SIGINT (the bag is finished), reads the bag back and prints the final
   state, the peak pitch rate, the real-time factor and the step time p99;
4. writes ``bags/demo_<...>_longitudinal.png`` (u, w, q, theta, altitude change, eta2, eta2dot,
   fins over the manoeuvre).

``-p/--sim-param NAME:=VALUE`` (repeatable) passes a sim_node parameter on (turbulence, gusts,
wind, IMU errors: README "Disturbances and sensor errors"), checked first by
:func:`hsv_rom_sim.sim.overrides.parse_sim_params` (an unknown name or a bad value stops the demo
with an error naming the item); the bag, its name and the timing log are the demo's.

The manoeuvre's time 0 in the summary and the plot is 0.5 s before the fins move (the paper's
frame); sim time before that is trim. Ends by itself in well under 2 minutes.
"""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from .util.units import RAD2DEG
STATES = ("u", "w", "q", "theta", "z", "eta2", "eta2dot")
#: sim_node parameters the demo sets itself (``-p`` refuses them, with the reason).
RESERVED_SIM_PARAMS = {n: "the demo records its bag and timings under bags/"
                       for n in ("record", "bag_directory", "bag_name", "timing_log")}


def _repo_file(rel: str) -> Path:
    """A config file: the source tree's, else the installed share/hsv_rom_sim copy."""
    here = Path(__file__).resolve().parent.parent / rel
    if here.exists():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("hsv_rom_sim")) / rel
    except Exception:   # noqa: BLE001
        return here


def _start(args: list[str], log: Path) -> subprocess.Popen:
    fh = open(log, "w")
    return subprocess.Popen([sys.executable, "-m"] + args, stdout=fh, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _tail(path: Path, n: int = 30) -> str:
    try:
        return "".join(path.read_text().splitlines(keepends=True)[-n:])
    except OSError:
        return ""


def read_run(bag: Path, node: str = "/sim_node") -> dict[str, Any]:
    """Arrays from a sim_node bag: sim time, native rigid states, modes, fins, commands;
    ``node`` the fully qualified name whose /diagnostics statuses are read."""
    from .bag.reader import BagReader
    from . import frames as cv
    odom, modal, fins, cmd, diag = [], [], [], [], []
    with BagReader(bag) as r:
        for m in r.messages():
            msg = m.msg
            if m.topic.endswith("/odom"):
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                tl, ta = msg.twist.twist.linear, msg.twist.twist.angular
                odom.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, m.log_time_ns,
                             p.x, p.y, p.z, q.x, q.y, q.z, q.w, tl.x, tl.y, tl.z, ta.x, ta.y, ta.z))
            elif m.topic.endswith("/modal_states"):
                modal.append([msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec]
                             + list(msg.position) + list(msg.velocity))
            elif m.topic.endswith("/fin_state"):
                fins.append([msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec] + list(msg.position))
            elif m.topic.endswith("/fin_cmd"):
                cmd.append([m.log_time_ns] + list(msg.data))
            elif m.topic.endswith("/diagnostics"):
                for s in msg.status:
                    if s.name == f"{node}: timing":
                        diag.append({kv.key: kv.value for kv in s.values})
    od = np.array(odom)
    rigid = cv.odom_to_rigid_state(od[:, 2:5], od[:, 5:9], od[:, 9:12], od[:, 12:15])
    names = cv.RIGID_STATE_NAMES
    return {"t": od[:, 0], "log_ns": od[:, 1].astype(np.int64), "rigid": rigid, "names": names,
            "modal": np.array(modal), "fins": np.array(fins), "cmd": np.array(cmd), "diag": diag}


def summarise(run: dict[str, Any], timing: dict[str, Any] | None, lead_s: float = 0.5,
              length_s: float = 3.0) -> dict[str, Any]:
    t, X, names = run["t"], run["rigid"], run["names"]
    F = run["fins"]
    base = F[0, 1:]
    moved = np.flatnonzero(np.any(np.abs(F[:, 1:] - base) > math.radians(0.25), axis=1))
    t_on = float(F[moved[0], 0]) if moved.size else float(t[0]) + lead_s
    t0 = t_on - lead_s
    win = (t >= t0 - 1e-9) & (t <= t0 + length_s + 1e-9)
    iq = names.index("q")
    q = X[win, iq]
    k_end = np.flatnonzero(win)[-1]
    wall = (run["log_ns"][-1] - run["log_ns"][0]) * 1e-9
    rtf_bag = (t[-1] - t[0]) / wall if wall > 0 else math.nan
    final_state = {n: float(X[k_end, i]) for i, n in enumerate(names)}
    out: dict[str, Any] = {
        "t_maneuver_start_s": t0, "t_fins_on_s": t_on, "t_final_s": float(t[k_end]), "final_state": final_state,
        "peak_pitch_rate_deg_s": float(q[np.argmax(np.abs(q))] * RAD2DEG) if q.size else math.nan,
        "real_time_factor": rtf_bag, "window_complete": bool(t[-1] >= t0 + length_s - 0.02)}
    if run["modal"].size:
        M = run["modal"]
        k = np.searchsorted(M[:, 0], t[k_end])
        k = min(k, M.shape[0] - 1)
        final_state.update({"eta1": float(M[k, 1]), "eta2": float(M[k, 2]),
                            "eta1dot": float(M[k, 3]), "eta2dot": float(M[k, 4])})
    if timing is not None:
        su = timing["step_us"]
        late = timing["lateness_us"]
        run_s = (int(timing["last_step_ns"]) - int(timing["run_start_ns"])) * 1e-9
        out.update({"step_us_p50": float(np.percentile(su, 50)), "step_us_p99": float(np.percentile(su, 99)),
                    "lateness_us_p99": float(np.percentile(late, 99)),
                    "missed_steps": int(timing["missed_steps"]), "overruns": int(timing["overruns"]),
                    "real_time_factor_stepper": float(timing["final_k"] * timing["dt"] / run_s)
                    if run_s > 0 else math.nan})
    return out


def plot(run: dict[str, Any], summary: dict[str, Any], path: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t0 = summary["t_maneuver_start_s"]
    t, X, names = run["t"], run["rigid"], run["names"]
    win = (t >= t0 - 1e-9) & (t <= t0 + 3.0 + 1e-9)
    tt = t[win] - t0
    M, F = run["modal"], run["fins"]
    mw = (M[:, 0] >= t0 - 1e-9) & (M[:, 0] <= t0 + 3.0 + 1e-9)
    fw = (F[:, 0] >= t0 - 1e-9) & (F[:, 0] <= t0 + 3.0 + 1e-9)
    panels = [("u [m/s]", tt, X[win, names.index("u")]), ("w [m/s]", tt, X[win, names.index("w")]),
              ("q [deg/s]", tt, X[win, names.index("q")] * RAD2DEG),
              ("theta [deg]", tt, X[win, names.index("theta")] * RAD2DEG),
              ("altitude change -z [m]", tt, -X[win, names.index("z")]),
              ("eta2 [-]", M[mw, 0] - t0, M[mw, 2]), ("eta2dot [1/s]", M[mw, 0] - t0, M[mw, 4]),
              ("fins [deg]", F[fw, 0] - t0, F[fw, 1:] * RAD2DEG)]
    fig, axes = plt.subplots(4, 2, figsize=(11, 10), sharex=True)
    for ax, (label, x, y) in zip(axes.ravel(), panels):
        ax.plot(x, y, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("manoeuvre time [s]")
    fig.suptitle("sim_node, shipped IC3X ROM: 1-deg top-hat pitch manoeuvre (fins +1 deg for 1 s), "
                 "longitudinal states")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="demo", description=__doc__.splitlines()[0])
    ap.add_argument("--namespace", default="", help="ROS namespace of the demo's nodes (default: "
                    "none), so that it can run beside another simulator in the same domain")
    ap.add_argument("-p", "--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a sim_node parameter for the run (repeatable), e.g. -p turbulence:=moderate "
                         "-p imu_gyro_noise_density:=1e-4 -p 'gusts:=[\"w,3.0,150,1.0\"]'")
    args = ap.parse_args(argv)
    from .sim.overrides import parse_sim_params
    try:
        sim_params = parse_sim_params(args.sim_param, base={"record": True, "bag_directory": "bags",
                                      "diagnostics_rate_hz": 2.0}, reserved=RESERVED_SIM_PARAMS)
    except ValueError as exc:
        ap.error(str(exc))
    ns = "/" + args.namespace.strip("/") if args.namespace.strip("/") else ""
    remap = ["-r", f"__ns:={ns}", "-r", "/clock:=clock"] if ns else []
    t_start = time.monotonic()
    from .rom.model_file import default_model_path
    model = default_model_path()
    if not model.exists():
        print(f"demo: the shipped model {model} is missing", file=sys.stderr)
        return 1
    bags = Path("bags")
    bags.mkdir(exist_ok=True)
    name = datetime.now().strftime("demo_%Y%m%d_%H%M%S")
    bag = bags / name
    timing = bags / f"{name}.timing.npz"
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    sim_log, man_log = bags / f"{name}.sim_node.log", bags / f"{name}.maneuver_node.log"
    print(f"demo: sim_node on {model.name} (500 Hz, real time), recording to {bag}/")
    sim = _start(["hsv_rom_sim.ros.sim_node", "--ros-args", *remap,
                  "--params-file", str(_repo_file("config/sim.yaml")),
                  "-p", "record:=true", "-p", f"bag_directory:={bags}", "-p", f"bag_name:={name}",
                  "-p", f"timing_log:={timing}", "-p", "diagnostics_rate_hz:=2.0",
                  *[a for p in sim_params for a in p.ros_args]], sim_log)
    rc_man = None
    try:
        print("demo: maneuver_node with config/maneuver_paper.yaml (the paper's 3-s, 1-deg top-hat)")
        man = _start(["hsv_rom_sim.ros.maneuver_node", "--config", str(_repo_file("config/maneuver_paper.yaml")),
                      "--wait-s", "60"] + (["--ros-args", *remap] if remap else []), man_log)
        try:
            rc_man = man.wait(timeout=90)
        except subprocess.TimeoutExpired:
            man.kill()
            rc_man = -9
        if sim.poll() is not None:
            print(f"demo: sim_node exited early (code {sim.returncode}):\n{_tail(sim_log)}", file=sys.stderr)
            return 1
        time.sleep(0.5)
    finally:
        if sim.poll() is None:
            sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=30)
        except subprocess.TimeoutExpired:
            sim.kill()
    if rc_man != 0:
        print(f"demo: maneuver_node failed (code {rc_man}):\n{_tail(man_log)}", file=sys.stderr)
        return 1
    if sim.returncode != 0:
        print(f"demo: sim_node exited with code {sim.returncode}:\n{_tail(sim_log)}", file=sys.stderr)
        return 1
    run = read_run(bag, f"{ns}/sim_node")
    tim = dict(np.load(timing)) if timing.exists() else None
    s = summarise(run, tim)
    png = plot(run, s, bags / f"{name}_longitudinal.png")
    fs = s["final_state"]
    print("")
    print(f"bag:                {bag}/ ({len(run['t'])} odometry messages)")
    print(f"manoeuvre:          fins on at sim t = {s['t_fins_on_s']:.3f} s; 3-s window from "
          f"{s['t_maneuver_start_s']:.3f} s{'' if s['window_complete'] else ' (incomplete)'}")
    print(f"final state (t = {s['t_final_s'] - s['t_maneuver_start_s']:.2f} s into the manoeuvre):")
    print(f"  u {fs['u']:.3f} m/s   w {fs['w']:.3f} m/s   q {fs['q'] * RAD2DEG:.4f} deg/s   "
          f"theta {fs['theta'] * RAD2DEG:.4f} deg")
    print(f"  x {fs['x']:.1f} m   altitude change {-fs['z']:.3f} m   eta2 {fs.get('eta2', math.nan):.3e}   "
          f"eta2dot {fs.get('eta2dot', math.nan):.3e} 1/s")
    print(f"peak pitch rate:    {s['peak_pitch_rate_deg_s']:.4f} deg/s")
    if "real_time_factor_stepper" in s:
        print(f"real-time factor:   {s['real_time_factor_stepper']:.5f} (stepper: sim time / wall time of the "
              f"whole run); {s['real_time_factor']:.3f} from the bag's receive times")
    else:
        print(f"real-time factor:   {s['real_time_factor']:.4f} (bag: sim time / wall time)")
    if "step_us_p99" in s:
        print(f"step time:          p50 {s['step_us_p50']:.1f} us, p99 {s['step_us_p99']:.1f} us "
              f"(period 2000 us); lateness p99 {s['lateness_us_p99']:.0f} us; "
              f"{s['missed_steps']} missed steps, {s['overruns']} overruns")
    print(f"plot:               {png}")
    print(f"demo: done in {time.monotonic() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
