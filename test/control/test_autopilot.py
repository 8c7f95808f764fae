"""The autopilot (control/): gains from a linearisation, the law, closed-loop flights offline."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hsv_rom_sim.control.autopilot import Autopilot, AutopilotDesign, design_gains, linearize
from hsv_rom_sim.control.closed_loop import fly_closed_loop, parse_steps, references
from hsv_rom_sim.control.config import validate_autopilot_config
from hsv_rom_sim.frames import RIGID_STATE_NAMES

N_RIGID = 12
IX = {s: j for j, s in enumerate(RIGID_STATE_NAMES)}
U0 = 1500.0


def _toy_linear(M_alpha=-90.0, M_q=-0.2, N_beta=70.0, N_r=-0.15, L_p=-0.02):
    """A 12-state rigid body, linear about level flight at U0: only the derivatives the design
    reads, unit-effective fins on p', q', r' through a 3 x 4 mixing."""
    A = np.zeros((N_RIGID, N_RIGID))
    A[IX["q"], IX["w"]] = M_alpha / U0
    A[IX["q"], IX["q"]] = M_q
    A[IX["r"], IX["v"]] = N_beta / U0
    A[IX["r"], IX["r"]] = N_r
    A[IX["p"], IX["p"]] = L_p
    A[IX["theta"], IX["q"]] = 1.0          # kinematics at level flight
    A[IX["phi"], IX["p"]] = 1.0
    A[IX["psi"], IX["r"]] = 1.0
    A[IX["w"], IX["q"]] = U0               # w' = U0 q  (alpha follows theta: gamma held)
    A[IX["v"], IX["r"]] = -U0
    B = np.zeros((N_RIGID, 4))
    B[[IX["p"], IX["q"], IX["r"]]] = np.array([[1.0, 1.0, -1.0, -1.0], [1.0, 1.0, 1.0, 1.0],
                                            [-1.0, 1.0, -1.0, 1.0]]) * 7.0
    x0 = np.zeros(N_RIGID)
    x0[IX["u"]] = U0
    return A, B, x0, np.zeros(4)


class _Linear:
    """Dynamics x' = A (x - x0) + B (u - u0) with the package's dynamics attributes."""

    def __init__(self, A, B, x0, u0):
        self.A, self.B, self.trim = A, B, (x0, u0)
        self.state_names = RIGID_STATE_NAMES
        self.input_names = ("fin1", "fin2", "fin3", "fin4")

    def rates(self, X, U):
        return (X - self.trim[0]) @ self.A.T + (U - self.trim[1]) @ self.B.T

    def rate(self, x, u):
        return self.rates(x[None], u[None])[0]


def test_pitch_gains_place_the_designed_poles() -> None:
    """With Z_w = 0 the pitch loop (int e, theta, q; q' = M_alpha theta + M_q q + a_q) has the
    poles (s + c)(s^2 + 2 zeta w s + w^2) exactly; roll likewise (s^2 + 2 zeta_r w_r s + w_r^2)."""
    A, B, x0, u0 = _toy_linear()
    A[IX["w"], IX["q"]] = 0.0
    d = AutopilotDesign()
    g = design_gains(A, B, x0, u0, RIGID_STATE_NAMES, d)
    M_a, M_q = -90.0, -0.2
    cl = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
                   [-g.k_itheta, M_a - g.k_theta, M_q - g.k_q]])     # states int e, theta, q
    want = np.roots(np.polymul([1.0, d.integral_pole_rad_s],
                               [1.0, 2 * d.pitch_yaw_zeta * d.pitch_yaw_omega_rad_s, d.pitch_yaw_omega_rad_s ** 2]))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(cl)), np.sort_complex(want), atol=1e-9)
    roll = np.array([[0.0, 1.0], [-g.k_phi, -0.02 - g.k_p]])
    want_r = np.roots([1.0, 2 * d.roll_zeta * d.roll_omega_rad_s, d.roll_omega_rad_s ** 2])
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(roll)), np.sort_complex(want_r), atol=1e-9)


def test_allocation_is_a_right_inverse_of_the_fin_effectiveness() -> None:
    A, B, x0, u0 = _toy_linear()
    g = design_gains(A, B, x0, u0, RIGID_STATE_NAMES)
    B_rot = B[[IX["p"], IX["q"], IX["r"]]]
    np.testing.assert_allclose(B_rot @ g.allocation, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="cannot command all three"):
        B2 = B.copy()
        B2[IX["p"]] = 0.0
        design_gains(A, B2, x0, u0, RIGID_STATE_NAMES)


def test_linearize_recovers_a_linear_model() -> None:
    A, B, x0, u0 = _toy_linear()
    dyn = _Linear(A, B, x0, u0)
    A2, B2 = linearize(dyn.rates, x0, u0)
    np.testing.assert_allclose(A2, A, atol=1e-6)
    np.testing.assert_allclose(B2, B, atol=1e-9)


def test_closed_loop_holds_attitude_steps_on_the_linear_model() -> None:
    """A step of 1 deg theta, 5 deg phi or 1 deg psi, one axis per flight: within 2% of the
    reference after 4.5 s, the other axes untouched (decoupled allocation), the fins inside
    trim +- 5 deg, commands changing only on control steps (200 Hz on 1-kHz steps)."""
    A, B, x0, u0 = _toy_linear()
    dyn = _Linear(A, B, x0, u0)
    g = design_gains(*linearize(dyn.rates, x0, u0), x0, u0, RIGID_STATE_NAMES)
    for axis, want in (("theta", 1.0), ("phi", 5.0), ("psi", 1.0)):
        f = fly_closed_loop(dyn, g, parse_steps([f"{axis},0.5,none,{want}"]), 5.0, 1e-3, control_every=5)
        assert f.x.shape == (5001, 12)
        assert math.degrees(f.x[-1, IX[axis]]) == pytest.approx(want, rel=0.02), axis
        for other in {"theta", "phi", "psi"} - {axis}:
            assert abs(math.degrees(f.x[-1, IX[other]])) < 1e-6, (axis, other)
        assert np.all(np.abs(f.fins - u0) <= math.radians(5.0) + 1e-15)
        changes = np.flatnonzero(np.any(np.diff(f.commands, axis=0) != 0, axis=1)) + 1
        assert np.all(changes % 5 == 0)


def test_clipped_fins_freeze_the_integrators() -> None:
    A, B, x0, u0 = _toy_linear()
    g = design_gains(A, B, x0, u0, RIGID_STATE_NAMES)
    ap = Autopilot(g, 2)
    rigid = np.tile(x0, (2, 1))
    rigid[0, IX["q"]] = 1.0                             # a large pitch rate: saturates
    rigid[0, IX["theta"]] = rigid[1, IX["theta"]] = math.radians(0.001)
    fins = ap.command(rigid, np.zeros((2, 3)), 0.005)
    assert np.all(np.abs(fins[0] - u0) == pytest.approx(math.radians(5.0)))
    assert ap.i_theta[0] == 0.0 and ap.i_theta[1] != 0.0


def test_references_add_and_switch_off() -> None:
    s = parse_steps(["theta,1.0,2.0,1.0", "theta,1.5,none,0.5", "psi,0,none,-2"])
    r = references(s, np.array([0.5, 1.2, 1.7, 2.5]))
    np.testing.assert_allclose(np.degrees(r[:, 1]), [0.0, 1.0, 1.5, 0.5])
    np.testing.assert_allclose(np.degrees(r[:, 2]), [-2.0] * 4)


@settings(max_examples=40, deadline=None)
@given(item=st.one_of(
    st.just("roll,1,2,3"), st.just("theta,-1,2,3"), st.just("theta,2,1,3"), st.just("theta,1,2,95"),
    st.just("theta,1,2"), st.just("phi,a,2,3"),
    st.text(alphabet="abc,1", min_size=1, max_size=8).filter(lambda s: s.count(",") != 3)))
def test_bad_attitude_steps_name_the_item(item: str) -> None:
    with pytest.raises(ValueError, match=r"attitude_steps\[0\]"):
        parse_steps([item])


@settings(max_examples=30, deadline=None)
@given(name=st.sampled_from(["rate_hz", "fin_limit_deg", "pitch_yaw_zeta", "sim_step_rate_hz"]),
       value=st.one_of(st.floats(max_value=0.0, allow_nan=False), st.just(float("nan")), st.just(1e9)))
def test_bad_autopilot_parameters_name_the_field(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        validate_autopilot_config({name: value})


def test_lockstep_rate_must_divide_the_step_rate() -> None:
    with pytest.raises(ValueError, match="rate_hz: must divide"):
        validate_autopilot_config({"lockstep": True, "rate_hz": 300.0, "sim_step_rate_hz": 1000.0})
    assert validate_autopilot_config({"lockstep": True, "rate_hz": 250.0}).control_every == 4


def test_rate_source_follows_source_unless_given() -> None:
    assert validate_autopilot_config({}).rate_source == "odometry"
    assert validate_autopilot_config({"source": "imu"}).rate_source == "imu"
    assert validate_autopilot_config({"rate_source": "imu"}).rate_source == "imu"
    with pytest.raises(ValueError, match="rate_source"):
        validate_autopilot_config({"rate_source": "gps"})


def test_gyro_rate_feedback_offline_perfect_equals_odometry_noisy_repeats_by_seed() -> None:
    """fly_closed_loop(rate_source="imu"): a perfect IMU is the odometry's flight bit for bit;
    gyro errors change the flight, the same seed repeats it bit for bit, another seed does not;
    the measured rates are the truth plus the errors, in the message's axes."""
    from hsv_rom_sim.sim.sensors import ImuErrorSpec
    A, B, x0, u0 = _toy_linear()
    dyn = _Linear(A, B, x0, u0)
    g = design_gains(A, B, x0, u0, RIGID_STATE_NAMES)
    steps = parse_steps(["theta,0.05,none,0.5"])
    ref = fly_closed_loop(dyn, g, steps, 0.3, 1e-3)
    perfect = fly_closed_loop(dyn, g, steps, 0.3, 1e-3, rate_source="imu")
    np.testing.assert_array_equal(perfect.commands, ref.commands)
    np.testing.assert_array_equal(perfect.gyro, ref.x[:, 3:6])
    spec = ImuErrorSpec.from_mapping({"gyro_noise_density": 1e-4, "gyro_bias": 1e-3})
    a, b, c = (fly_closed_loop(dyn, g, steps, 0.3, 1e-3, rate_source="imu", imu=spec, imu_seed=s)
               for s in (7, 7, 8))
    np.testing.assert_array_equal(a.commands, b.commands)
    assert np.abs(a.commands - ref.commands).max() > 1e-6
    assert np.abs(a.commands - c.commands).max() > 1e-9
    assert a.gyro is not None and a.gyro.shape == (301, 3)
    # a bias alone, +1e-3 rad/s on the message's (FLU) axes: (1, -1, -1) e-3 in FRD on every state
    bias = fly_closed_loop(dyn, g, steps, 0.3, 1e-3, rate_source="imu",
                           imu=ImuErrorSpec.from_mapping({"gyro_bias": 1e-3}))
    assert bias.gyro is not None
    np.testing.assert_allclose(bias.gyro - bias.x[:, 3:6], np.tile([1e-3, -1e-3, -1e-3], (301, 1)),
                               rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="rate_source"):
        fly_closed_loop(dyn, g, steps, 0.1, 1e-3, rate_source="gps")
