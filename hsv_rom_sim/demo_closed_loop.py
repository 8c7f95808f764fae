"""Closed-loop demo (issue 18 item 5): autopilot_node flies sim_node through attitude steps in
each axis, recorded to a bag; with ``--plant reference`` the same flight against the reference
plant, and the eq. 16 comparison of the two.

    python -m hsv_rom_sim.demo_closed_loop                       # 30 s on the ROM
    python -m hsv_rom_sim.demo_closed_loop --plant reference     # ... and on the plant, compared
    ros2 run hsv_rom_sim demo_closed_loop --plant reference --duration 5

With ``--plant reference`` the ROM flies first, then the plant, in ``<namespace>``; ``--together``
flies them at once, each in a namespace of its own (``<namespace>/rom``,
``<namespace>/reference``; lockstep makes each flight's states independent of the other's
timing). On a 2-core host (2026-12-25) that pays for short flights, whose start-ups overlap
(1 s each: 31.7 s against 42.8 s of wall time), and not for longer ones, where the two lockstep
loops share the cores (5 s each: 99.5 s against 91.3 s); with more cores it should pay for both.

Each flight: ``sim_node`` (``step_on_command: true``: every fin command advances one 1-ms step and
its state is published at once; ``record: true``) and ``autopilot_node`` (``lockstep: true``, 200
Hz: a new command every 5 states, gains from the model linearised at its trim, so both flights
fly the same controller; the ideal actuator unless ``--fin-rate-limit-deg-s``) in a namespace of
their own (``--namespace``, default unique to this process; the user's ROS_DOMAIN_ID, discovery
limited to this host unless set), so no foreign node is heard or commanded. autopilot_node
starts once sim_node's subscription and odometry are in the graph; a lockstep that stalls (no
state for 20 s) is flown again, once. The autopilot exits after ``--duration`` s of sim time;
sim_node is then stopped (SIGINT finishes the bag), and the states are read back from the bag
(every step's odometry and modal states), not from a live subscriber. This is what
``control.closed_loop.fly_closed_loop`` computes offline (test/ros/test_autopilot_node.py).

Disturbances and sensor errors: ``-p/--sim-param NAME:=VALUE`` (repeatable; as the manoeuvre demo,
one parser for both, :func:`hsv_rom_sim.sim.overrides.parse_sim_params`) passes sim_node
parameters (``turbulence``, ``turbulence_seed``, ``gusts``, ``wind_ned_mps``, ``imu_*``,
``sensor_seed``, ...) to every flight alike, so the ROM and the reference plant fly the same air
(same seeds) and the comparison stays like for like; the lockstep's own settings are refused
(:data:`RESERVED_SIM_PARAMS`). ``--rate-source imu`` makes autopilot_node feed back the IMU's
measured rates (with the ``imu_gyro_*`` errors) instead of the odometry's true ones.

    python -m hsv_rom_sim.demo_closed_loop --plant reference -p turbulence:=severe -p turbulence_seed:=7
    python -m hsv_rom_sim.demo_closed_loop --rate-source imu -p imu_gyro_noise_density:=1e-3 \
        -p imu_gyro_bias:=0.002

Comparison: eq. 16 (metrics.normalized_error) over the states that move more than 1e-3 of their
envelope width (sim/suite_metrics.py), mean and max over time and those states.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .sim.overrides import SimParam, parse_sim_params

DEFAULT_STEPS = ("theta,1.0,none,1.0", "phi,5.0,18.0,15.0", "psi,10.0,none,1.5")
STATE_NAMES = ("u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi",
               "eta1", "eta2", "eta1dot", "eta2dot")
_LOCKSTEP = "the lockstep: every 1-ms step is commanded and published"
_BAG = "the demo records each flight and reads its states back"
#: sim_node parameters the demo sets itself (``-p`` refuses them, with the reason).
RESERVED_SIM_PARAMS = {
    "plant": "use --plant", "model_path": "use --model", "fin_rate_limit_deg_s": "use --fin-rate-limit-deg-s",
    "bag_directory": "use --out", "bag_name": _BAG, "record": _BAG, "step_rate_hz": _LOCKSTEP,
    "publish_rate_hz": _LOCKSTEP, "step_on_command": _LOCKSTEP, "publish_clock": _LOCKSTEP,
    "start_paused": _LOCKSTEP, "duration_s": "use --duration (autopilot_node ends the flight)",
    "frame_convention": "autopilot_node and the bag reader use enu"}


def sim_settings(plant: str, out: Path, name: str, model: str | None,
                 fin_rate_limit_deg_s: float) -> dict[str, Any]:
    """The sim_node parameters of one lockstep flight (the ``-p`` overrides come on top)."""
    d: dict[str, Any] = {"plant": plant, "step_rate_hz": 1000.0, "publish_rate_hz": 1000.0,
                         "step_on_command": True, "publish_clock": False, "record": True,
                         "fin_rate_limit_deg_s": float(fin_rate_limit_deg_s),
                         "bag_directory": str(out), "bag_name": name}
    if model:
        d["model_path"] = model
    return d


def _ros_param(name: str, value: Any) -> list[str]:
    text = str(value).lower() if isinstance(value, bool) else str(value)
    return ["-p", f"{name}:={text}"]


def _start(module: str, ros: list[str], log: Path) -> subprocess.Popen:
    fh = open(log, "w")
    return subprocess.Popen([sys.executable, "-m", module, "--ros-args", *ros], stdout=fh,
                            stderr=subprocess.STDOUT, start_new_session=True)


def _stop(proc: subprocess.Popen, timeout: float = 30.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def _tail(path: Path, n: int = 25) -> str:
    try:
        return "".join(path.read_text().splitlines(keepends=True)[-n:])
    except OSError:
        return ""


def read_states(bag: Path, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Step indices (K,) and the 16 states (K, 16) of every step recorded in a sim_node bag
    (odometry and modal states joined on their stamps)."""
    from .demo import read_run
    run = read_run(bag)
    k_o = np.rint(run["t"] / dt_s).astype(np.int64)
    M = run["modal"]
    k_m = np.rint(M[:, 0] / dt_s).astype(np.int64) if M.size else np.zeros(0, np.int64)
    common, io, im = np.intersect1d(k_o, k_m, return_indices=True)
    return common, np.concatenate([run["rigid"][io], M[im, 1:5]], axis=1)


class _Watch:
    """An rclpy node of the demo's own (own context) that sees the namespace's graph and counts
    the odometry messages - only to know when sim_node is up and whether the lockstep advances
    (the results are read from the bag)."""

    def __init__(self, ns: str) -> None:
        import threading

        import rclpy
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        self.rclpy, self.ns, self.count = rclpy, ns, 0
        self.ctx = rclpy.context.Context()
        rclpy.init(args=[], context=self.ctx)     # not sys.argv: its -p NAME:=VALUE is no remap rule
        self.node = rclpy.create_node(f"demo_closed_loop_watch_{os.getpid()}", namespace=ns + "_demo",
                                      context=self.ctx)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Odometry, ns + "/odom", self._cb, qos)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _cb(self, _msg: Any) -> None:
        self.count += 1

    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:   # noqa: BLE001 - shutting down
                break

    def publishers(self, topic: str) -> int:
        return int(self.node.count_publishers(self.ns + topic))

    def subscribers(self, topic: str) -> int:
        return int(self.node.count_subscribers(self.ns + topic))

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def _fly_once(plant: str, ns: str, out: Path, name: str, steps: list[str], duration_s: float,
              model: str | None, timeout_s: float, fin_rate_limit_deg_s: float,
              stall_s: float, sim_params: Sequence[SimParam] = (),
              rate_source: str = "odometry") -> tuple[str, dict[str, Any]]:
    bag = out / name
    common = ["-r", f"__ns:={ns}", "-r", "/clock:=clock"]
    mp = ["-p", f"model_path:={model}"] if model else []
    sim_log, ap_log = out / f"{name}.sim_node.log", out / f"{name}.autopilot_node.log"
    t0 = time.monotonic()
    watch = _Watch(ns)
    own = sim_settings(plant, out, name, model, fin_rate_limit_deg_s)
    sim = _start("hsv_rom_sim.ros.sim_node", common + [a for k, v in own.items() for a in _ros_param(k, v)]
                 + [a for sp in sim_params for a in sp.ros_args], sim_log)
    ap: subprocess.Popen | None = None
    why = ""
    try:
        # sim_node is up (its fin_cmd subscription exists only once the dynamics are loaded)
        while watch.subscribers("/fin_cmd") == 0 or watch.publishers("/odom") == 0:
            if sim.poll() is not None or time.monotonic() - t0 > timeout_s:
                why = f"sim_node did not come up (exit {sim.poll()})"
                break
            time.sleep(0.1)
        if not why:
            steps_param = "[" + ",".join(f'"{s}"' for s in steps) + "]"
            ap = _start("hsv_rom_sim.ros.autopilot_node", common + mp + [
                "-p", "lockstep:=true", "-p", "rate_hz:=200.0", "-p", "sim_step_rate_hz:=1000.0",
                "-p", f"duration_s:={float(duration_s)}", "-p", f"attitude_steps:={steps_param}",
                "-p", f"rate_source:={rate_source}"], ap_log)
            last, t_last = watch.count, time.monotonic()
            while ap.poll() is None:
                now = time.monotonic()
                if watch.count != last:
                    last, t_last = watch.count, now
                elif now - t_last > stall_s:
                    why = f"stalled: no new state for {stall_s:g} s after {last} states"
                    break
                if now - t0 > timeout_s:
                    why = f"it did not finish within {timeout_s:g} s"
                    break
                time.sleep(0.1)
        wall = time.monotonic() - t0
    finally:
        rc_ap = _stop(ap) if ap is not None else None
        rc_sim = _stop(sim)
        watch.close()
    if not why and (rc_ap != 0 or rc_sim != 0):
        why = f"autopilot_node exited {rc_ap}, sim_node {rc_sim}"
    if not why and not (bag / "metadata.yaml").exists():
        why = "no bag"
    k, X = read_states(bag, 1e-3) if not why else (np.zeros(0, np.int64), np.zeros((0, 16)))
    n_want = int(round(duration_s * 1e3))
    if not why and (k.size < n_want or k[-1] < n_want - 1):
        why = f"the bag holds {k.size} states, up to step {k[-1] if k.size else -1}; expected {n_want}"
    if why:
        why += f"\n--- sim_node\n{_tail(sim_log)}\n--- autopilot_node\n{_tail(ap_log)}"
    return why, {"plant": plant, "bag": str(bag), "k": k, "x": X, "wall_s": wall}


def fly(plant: str, ns: str, out: Path, name: str, steps: list[str], duration_s: float,
        model: str | None, timeout_s: float, fin_rate_limit_deg_s: float = 0.0,
        stall_s: float = 20.0, attempts: int = 2, sim_params: Sequence[SimParam] = (),
        rate_source: str = "odometry") -> dict[str, Any]:
    """One lockstep flight (module docstring); returns the bag, its states and the wall time. A
    flight whose lockstep stalls (a command or a state lost while the two nodes discover each
    other) is flown again from the start, once by default. ``sim_params``: checked ``-p``
    overrides for sim_node (:func:`hsv_rom_sim.sim.overrides.parse_sim_params`); ``rate_source``
    autopilot_node's (odometry or imu)."""
    why = ""
    for i in range(attempts):
        nm = name if i == 0 else f"{name}_try{i + 1}"
        why, res = _fly_once(plant, ns, out, nm, steps, duration_s, model, timeout_s,
                             fin_rate_limit_deg_s, stall_s, sim_params, rate_source)
        if not why:
            res["attempts"] = i + 1
            return res
        print(f"demo_closed_loop: {plant} flight {i + 1} failed: {why.splitlines()[0]}", file=sys.stderr)
    raise RuntimeError(f"{plant} flight failed ({why})")


def compare(ref: dict[str, Any], rom: dict[str, Any], dyn: Any, model: str | None) -> dict[str, Any]:
    """Eq. 16 of the ROM flight against the reference flight over their common steps; "moving"
    as in the suite (sim/suite_metrics.py), in the envelope the model file stores if it does."""
    from .metrics import normalized_error
    from .sim.suite_metrics import model_envelope
    from .sim.suite_metrics import moving as moving_of
    k, ir, im = np.intersect1d(ref["k"], rom["k"], return_indices=True)
    Xr, Xm = ref["x"][ir], rom["x"][im]
    widths = model_envelope(model, dyn, "model file").widths()
    moving = moving_of(Xr, widths)
    e16 = normalized_error(Xr, Xm)
    per = e16.max(axis=0)
    mv = [s for s, f in zip(STATE_NAMES, moving) if f]
    return {"n_steps_compared": int(k.size), "t_compared_s": float(k[-1] * 1e-3) if k.size else 0.0,
            "eq16_mean": float(e16[:, moving].mean()), "eq16_max": float(per[moving].max()),
            "eq16_max_state": mv[int(np.argmax(per[moving]))], "moving": mv,
            "eq16_max_per_state": {s: float(v) for s, v in zip(STATE_NAMES, per)},
            "range_norm_max": float((np.abs(Xr - Xm).max(axis=0) / widths).max())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="demo_closed_loop", description=__doc__.splitlines()[0])
    ap.add_argument("--plant", choices=("rom", "reference"), default="rom",
                    help="reference: fly the ROM and then the reference plant, and compare")
    ap.add_argument("--duration", type=float, default=30.0, help="sim seconds per flight")
    ap.add_argument("--steps", nargs="+", default=list(DEFAULT_STEPS),
                    help="attitude steps 'axis,t_on_s,t_off_s,amplitude_deg' (autopilot_node's)")
    ap.add_argument("--model", default=None, help="model file (default: the envelope model "
                    "hsv_rom_sim/models/ic3x_envelope.npz where it exists, else sim_node's default)")
    ap.add_argument("--out", default="bags", help="parent folder of the bags and logs")
    ap.add_argument("--namespace", default=None, help="ROS namespace (default unique to this run)")
    ap.add_argument("--together", action="store_true", help="with --plant reference: fly the ROM and the plant "
                    "at once, in <namespace>/rom and <namespace>/reference (faster for short flights or with 4 "
                    "or more cores; on 2 cores a 5-s flight took longer: module docstring)")
    ap.add_argument("--json", default=None, help="write the comparison here")
    ap.add_argument("--fin-rate-limit-deg-s", type=float, default=0.0, help="sim_node's fin rate limit "
                    "(default 0: the ideal actuator, as the manoeuvre suite and fly_closed_loop's default)")
    ap.add_argument("-p", "--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a sim_node parameter for every flight (repeatable), e.g. -p turbulence:=moderate "
                         "-p turbulence_seed:=3 -p 'gusts:=[\"w,3.0,150,1.0\"]' -p imu_gyro_noise_density:=1e-3")
    ap.add_argument("--rate-source", choices=("odometry", "imu"), default="odometry",
                    help="autopilot_node's rate feedback: odometry (the truth, default) or imu (the "
                         "measured gyro, with sim_node's imu_gyro_* errors)")
    ap.add_argument("--timeout-s", type=float, default=None, help="wall limit per flight "
                    "(default 120 s + 15 ms per step on the ROM, 40 ms per step on the plant: lockstep through ROS "
                    "with every state published and recorded took ~6 ms a step here)")
    a = ap.parse_args(argv)
    from .control.closed_loop import parse_steps
    try:
        parse_steps(a.steps, "--steps")
    except ValueError as exc:
        print(f"demo_closed_loop: {exc}", file=sys.stderr)
        return 2
    if not a.duration > 0:
        print("demo_closed_loop: --duration must be > 0 s", file=sys.stderr)
        return 2
    plants = ["rom"] + (["reference"] if a.plant == "reference" else [])
    out = Path(a.out)
    try:
        for p in plants:          # the same overrides, checked with each flight's own settings
            sim_params = parse_sim_params(a.sim_param, sim_settings(p, out, "check", None,
                                                                    a.fin_rate_limit_deg_s),
                                          RESERVED_SIM_PARAMS)
    except ValueError as exc:
        print(f"demo_closed_loop: {exc}", file=sys.stderr)
        return 2
    if a.model is None:
        from .rom.model_file import envelope_model_path
        if envelope_model_path().exists():
            a.model = str(envelope_model_path())
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ns = "/" + (a.namespace or f"hsv_demo_cl_{os.getpid()}").strip("/")
    out.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now().strftime("%Y%m%d_%H%M%S")
    together = len(plants) > 1 and a.together
    spaces = {p: f"{ns}/{p}" if together else ns for p in plants}
    flights: dict[str, dict[str, Any]] = {}
    errors: dict[str, str] = {}

    def fly_one(p: str) -> None:
        tmo = a.timeout_s or (120 + (15.0 if p == "rom" else 40.0) * a.duration)
        try:
            flights[p] = fly(p, spaces[p], out, f"closed_loop_{stamp}_{p}", a.steps, a.duration, a.model, tmo,
                             a.fin_rate_limit_deg_s, sim_params=sim_params, rate_source=a.rate_source)
        except RuntimeError as exc:
            errors[p] = str(exc)

    def started(p: str) -> None:
        print(f"demo_closed_loop: {p}: sim_node + autopilot_node in {spaces[p]}, {a.duration:g} s, "
              f"steps {a.steps}, rates from {a.rate_source}"
              + (f", sim_node {' '.join(sp.text for sp in sim_params)}" if sim_params else ""), flush=True)

    def landed(p: str) -> None:
        f = flights[p]
        print(f"demo_closed_loop: {p}: {f['k'].size} states recorded to {f['bag']}/ in {f['wall_s']:.1f} s wall",
              flush=True)

    if together:              # both at once, each in a namespace of its own (lockstep: the same states)
        import threading
        workers = [threading.Thread(target=fly_one, args=(p,)) for p in plants]
        for p, w in zip(plants, workers):
            started(p)
            w.start()
        for w in workers:
            w.join()
        for p in plants:
            if p in flights:
                landed(p)
    else:
        for p in plants:
            started(p)
            fly_one(p)
            if p in errors:
                break
            landed(p)
    for p, why in errors.items():
        print(f"demo_closed_loop: {why}", file=sys.stderr)
    if errors:
        return 1
    res: dict[str, Any] = {"steps": a.steps, "duration_s": a.duration, "namespace": ns, "model": a.model,
                           "sim_params": [sp.text for sp in sim_params], "rate_source": a.rate_source,
                           "flights": {p: {"bag": f["bag"], "n_states": int(f["k"].size), "wall_s": f["wall_s"],
                                           "attempts": f["attempts"], "namespace": spaces[p],
                                           "last_t_s": float(f["k"][-1] * 1e-3)} for p, f in flights.items()}}
    rom = flights["rom"]
    i = {s: STATE_NAMES.index(s) for s in ("phi", "theta", "psi")}
    res["final_attitude_deg"] = {p: {s: float(np.degrees(f["x"][-1, j])) for s, j in i.items()}
                                 for p, f in flights.items()}
    if "reference" in flights:
        from .sim.dynamics import load_dynamics
        dyn = load_dynamics({"kind": "rom", "model_path": a.model, "compiled": False})   # its trim and names
        c = compare(flights["reference"], rom, dyn, a.model)
        res["comparison"] = c
        print(f"demo_closed_loop: ROM vs reference plant over {c['n_steps_compared']} steps: eq. 16 mean "
              f"{100 * c['eq16_mean']:.3f}%, max {100 * c['eq16_max']:.2f}% ({c['eq16_max_state']}); "
              f"range-normalised max {100 * c['range_norm_max']:.4f}%")
        for s in c["moving"]:
            print(f"    {s:8s} eq. 16 max {100 * c['eq16_max_per_state'][s]:8.3f}%")
    for p, att in res["final_attitude_deg"].items():
        print(f"demo_closed_loop: {p}: final phi {att['phi']:.3f}, theta {att['theta']:.3f}, psi {att['psi']:.3f} deg")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
