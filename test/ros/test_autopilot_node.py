"""autopilot_node closed loop through ROS: lockstep with sim_node equals the offline flight bit for
bit, on the odometry and (``rate_source: imu``) on sim_node's measured gyro with its errors."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pytest

pytest.importorskip("rclpy")
from node_harness import Listener, start_node, stop_node  # noqa: E402

pytestmark = pytest.mark.ros

AUTOPILOT = [sys.executable, "-m", "hsv_rom_sim.ros.autopilot_node"]
STEPS = ["theta,0.05,none,0.2", "phi,0.1,none,0.3"]
T_S = 0.4


def _fly_lockstep(bag_dir: Path, name: str, sim_params: Sequence[str] = (),
                  ap_params: Sequence[str] = ()) -> tuple[np.ndarray, list, list]:
    """sim_node (step_on_command, every state published, recorded, the ideal actuator as
    fly_closed_loop's default) and autopilot_node (lockstep, 200 Hz on 1-kHz steps) in a namespace
    of their own fly STEPS for T_S; returns the fin commands (K, 4), the odometry and the IMU
    messages read from sim_node's bag (what the node received and published), not from a listener
    that may discover the autopilot's publisher late."""
    from nav_msgs.msg import Odometry

    from hsv_rom_sim.bag.reader import BagReader
    lis = Listener(name)
    lis.listen("/odom", Odometry)
    sim = start_node(["step_rate_hz:=1000.0", "publish_rate_hz:=1000.0", "step_on_command:=true",
                      "publish_clock:=false", "record:=true", f"bag_directory:={bag_dir}",
                      "fin_rate_limit_deg_s:=0.0", "fin_position_limit_deg:=0.0",
                      f"bag_name:={name}", *sim_params], ns=lis.ns)
    ap = None
    n = int(round(T_S * 1000))
    try:
        lis.wait_for(lambda: lis.count_publishers("/odom") > 0, 90, "sim_node")
        ap = start_node(["lockstep:=true", "rate_hz:=200.0", "sim_step_rate_hz:=1000.0",
                         f"duration_s:={T_S}", f"attitude_steps:={STEPS!r}".replace("'", '"'), *ap_params],
                        exe=AUTOPILOT, ns=lis.ns)
        lis.wait_for(lambda: ap.poll() is not None, 120, f"the autopilot to finish its {T_S} s")
        lis.wait_for(lambda: len(lis.messages("/odom")) >= n, 20, f"{n} states")
    finally:
        rc_s, out_s = stop_node(sim)
        rc_a, out_a = stop_node(ap) if ap is not None else (0, "")
        lis.close()
    assert rc_a == 0, out_a[-3000:]
    assert rc_s == 0, out_s[-3000:]
    with BagReader(bag_dir / name) as r:
        cmds = np.array([list(m.msg.data) for m in r.messages(lis.resolve("/fin_cmd"))])
        odom = [m.msg for m in r.messages(lis.resolve("/odom"))]
        imu = [m.msg for m in r.messages(lis.resolve("/imu"))]
    assert cmds.shape == (n, 4), (cmds.shape, out_a[-2000:])
    assert len(odom) >= n
    return cmds, odom, imu


def _offline(**kw):
    from hsv_rom_sim.control.autopilot import design_gains, linearize
    from hsv_rom_sim.control.closed_loop import fly_closed_loop, parse_steps
    from hsv_rom_sim.sim.dynamics import load_dynamics
    dyn = load_dynamics({"kind": "rom"})
    x0, u0 = (np.asarray(a) for a in dyn.trim)
    g = design_gains(*linearize(dyn.rates, x0, u0), x0, u0, dyn.state_names)
    return fly_closed_loop(dyn, g, parse_steps(STEPS), T_S, 1e-3, control_every=5, **kw), u0


def test_lockstep_closed_loop_equals_the_offline_flight_bit_for_bit(tmp_path):
    """0.2-deg pitch and 0.3-deg roll steps for 0.4 s: every fin command equals the offline
    fly_closed_loop's, and so does the last state."""
    from hsv_rom_sim.control.closed_loop import measured_rigid_state
    from hsv_rom_sim.frames import odom_to_rigid_state
    cmds, odom, _ = _fly_lockstep(tmp_path, "ap")
    flight, u0 = _offline()
    np.testing.assert_array_equal(cmds, flight.commands)
    assert np.any(cmds != u0)                       # the autopilot did move the fins
    last = max(odom, key=lambda m: (m.header.stamp.sec, m.header.stamp.nanosec))
    p, q, tw = last.pose.pose.position, last.pose.pose.orientation, last.twist.twist
    rig = odom_to_rigid_state(np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]),
                              np.array([tw.linear.x, tw.linear.y, tw.linear.z]),
                              np.array([tw.angular.x, tw.angular.y, tw.angular.z]))
    np.testing.assert_array_equal(rig, measured_rigid_state(flight.x[-1, :12]))


GYRO = {"gyro_noise_density": 1e-4, "gyro_bias": 5e-4, "gyro_scale_factor": 0.01}


def test_lockstep_on_the_noisy_gyro_differs_from_the_noiseless_flight_and_repeats_by_seed(tmp_path):
    """``rate_source: imu`` with sim_node's gyro noise, bias and scale factor (sensor_seed 3): the
    commands differ from the noiseless flight's, and equal bit for bit the offline
    fly_closed_loop with the same errors and seed, which a different seed changes - so the same
    seed gives the same flight and the rates the autopilot used are the IMU message's of the
    same step."""
    from hsv_rom_sim.frames import flu_to_frd
    from hsv_rom_sim.sim.sensors import ImuErrorSpec
    cmds, _, imu = _fly_lockstep(tmp_path, "apimu", [f"imu_{k}:={v}" for k, v in GYRO.items()]
                                 + ["sensor_seed:=3"], ["rate_source:=imu"])
    spec = ImuErrorSpec.from_mapping(GYRO)
    noisy, u0 = _offline(rate_source="imu", imu=spec, imu_seed=3)
    clean, _ = _offline()
    assert np.abs(cmds - clean.commands).max() > 1e-4              # the gyro errors are flown
    np.testing.assert_array_equal(cmds, noisy.commands)
    other, _ = _offline(rate_source="imu", imu=spec, imu_seed=4)
    assert np.abs(other.commands - noisy.commands).max() > 1e-6
    by_k = {round((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec) * 1000): m.angular_velocity for m in imu}
    ks = [k for k in range(0, int(T_S * 1000) + 1, 5) if k in by_k]
    assert len(ks) >= int(T_S * 200)
    got = np.array([flu_to_frd(np.array([by_k[k].x, by_k[k].y, by_k[k].z])) for k in ks])
    np.testing.assert_array_equal(got, noisy.gyro[ks])
