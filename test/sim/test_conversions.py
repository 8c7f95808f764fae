"""NED/FRD <-> ENU/FLU and Euler 3-2-1 <-> quaternion conversions (hsv_rom_sim.frames)."""
import numpy as np
import pytest

from hsv_rom_sim import frames as cv


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 12))
    x[:, 9] = rng.uniform(-np.pi + 1e-3, np.pi - 1e-3, n)        # phi
    x[:, 10] = rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, n)  # theta
    x[:, 11] = rng.uniform(-np.pi + 1e-3, np.pi - 1e-3, n)       # psi
    return x


def test_module_imports_no_ros():
    import subprocess
    import sys
    code = ("import sys, hsv_rom_sim.frames; "
            "bad=[m for m in sys.modules if m.split('.')[0] in ('rclpy','nav_msgs','std_msgs')]; "
            "sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_state_odom_round_trip_1e12():
    x = _random_states(2000)
    od = cv.rigid_state_to_odom(x)
    assert od.position_enu.shape == (2000, 3) and od.orientation_xyzw.shape == (2000, 4)
    np.testing.assert_allclose(np.linalg.norm(od.orientation_xyzw, axis=1), 1.0, atol=1e-14)
    back = cv.odom_to_rigid_state(od.position_enu, od.orientation_xyzw, od.linear_flu, od.angular_flu)
    np.testing.assert_allclose(back, x, rtol=0, atol=1e-12)


def test_euler_quat_round_trip_and_dcm():
    e = _random_states(1000, seed=1)[:, 9:12]
    q = cv.euler321_to_quat(e)
    np.testing.assert_allclose(cv.quat_to_euler321(q), e, atol=1e-12)
    np.testing.assert_allclose(cv.quat_to_matrix(q), cv.euler321_to_dcm(e), atol=1e-14)
    # the sign of a quaternion does not change the rotation
    np.testing.assert_allclose(cv.quat_to_euler321(-q), e, atol=1e-12)


def test_single_sample_shapes():
    x = _random_states(1)[0]
    od = cv.rigid_state_to_odom(x)
    assert od.position_enu.shape == (3,) and od.orientation_xyzw.shape == (4,)
    back = cv.odom_to_rigid_state(od.position_enu, od.orientation_xyzw, od.linear_flu, od.angular_flu)
    np.testing.assert_allclose(back, x, atol=1e-12)


def test_known_attitudes():
    # level, heading north: FLU x points north = ENU +y -> yaw +90 deg about ENU z
    q = cv.ned_frd_quat_to_enu_flu(cv.euler321_to_quat(np.zeros(3)))
    np.testing.assert_allclose(q, [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-15)
    # heading east (psi = 90 deg): FLU x along ENU +x -> identity
    q = cv.ned_frd_quat_to_enu_flu(cv.euler321_to_quat(np.array([0, 0, np.pi / 2])))
    np.testing.assert_allclose(q, [0, 0, 0, 1], atol=1e-15)
    # nose up 10 deg heading north: the body x axis in ENU is (0, cos, sin)
    th = np.radians(10.0)
    R = cv.quat_to_matrix(cv.ned_frd_quat_to_enu_flu(cv.euler321_to_quat(np.array([0, th, 0]))))
    np.testing.assert_allclose(R[:, 0], [0, np.cos(th), np.sin(th)], atol=1e-15)
    # right wing down (phi > 0): FLU y (left wing) points up in ENU
    R = cv.quat_to_matrix(cv.ned_frd_quat_to_enu_flu(cv.euler321_to_quat(np.array([0.3, 0, np.pi / 2]))))
    assert R[2, 1] > 0


def test_kinematics_consistent_between_frames():
    """Earth-frame velocity is the same vector whether computed in NED/FRD or ENU/FLU."""
    x = _random_states(500, seed=2)
    v_ned = np.einsum("nij,nj->ni", cv.euler321_to_dcm(x[:, 9:12]), x[:, 0:3])
    od = cv.rigid_state_to_odom(x)
    v_enu = np.einsum("nij,nj->ni", cv.quat_to_matrix(od.orientation_xyzw), od.linear_flu)
    np.testing.assert_allclose(v_enu, cv.ned_to_enu(v_ned), atol=1e-12)
    # angular velocity, same check
    w_ned = np.einsum("nij,nj->ni", cv.euler321_to_dcm(x[:, 9:12]), x[:, 3:6])
    w_enu = np.einsum("nij,nj->ni", cv.quat_to_matrix(od.orientation_xyzw), od.angular_flu)
    np.testing.assert_allclose(w_enu, cv.ned_to_enu(w_ned), atol=1e-12)


def test_near_gimbal_lock_theta_accurate():
    e = np.array([[0.1, np.pi / 2 - 1e-7, 0.2]])
    back = cv.quat_to_euler321(cv.euler321_to_quat(e))
    assert abs(back[0, 1] - e[0, 1]) < 1e-12


def test_bad_shapes_and_zero_quaternion_rejected():
    with pytest.raises(ValueError, match="shape"):
        cv.ned_to_enu(np.zeros(4))
    with pytest.raises(ValueError, match="12"):
        cv.rigid_state_to_odom(np.zeros(5))
    with pytest.raises(ValueError, match="norm"):
        cv.quat_to_euler321(np.zeros(4))


def test_state_names():
    assert len(cv.STATE_NAMES) == 16 and set(cv.STATE_UNITS) == set(cv.STATE_NAMES)


def test_frame_change_quaternions_are_the_nested_products_bit_for_bit():
    """ned_frd_quat_to_enu_flu and its inverse (a two-term map read off quat_multiply) give the
    bits of q_enu_ned * q * q_frd_flu (and of the conjugates' product), batched and one by one."""
    rng = np.random.default_rng(7)
    Q = rng.standard_normal((5000, 4))
    Q = np.concatenate([Q / np.linalg.norm(Q, axis=1, keepdims=True), np.eye(4), -np.eye(4)])
    fwd = cv.quat_normalize(cv.quat_multiply(cv.quat_multiply(cv._Q_ENU_NED, Q), cv._Q_FRD_FLU))
    inv = cv.quat_normalize(cv.quat_multiply(cv.quat_multiply(cv.quat_conjugate(cv._Q_ENU_NED), Q),
                                             cv.quat_conjugate(cv._Q_FRD_FLU)))
    np.testing.assert_array_equal(cv.ned_frd_quat_to_enu_flu(Q), fwd)
    np.testing.assert_array_equal(cv.enu_flu_quat_to_ned_frd(Q), inv)
    for i in range(0, Q.shape[0], 97):
        np.testing.assert_array_equal(cv.ned_frd_quat_to_enu_flu(Q[i]), fwd[i])
        np.testing.assert_array_equal(cv.enu_flu_quat_to_ned_frd(Q[i]), inv[i])


def test_odom_point_is_the_batch_forms_bit_for_bit():
    """frames.odom_point (one state, Python floats) gives rigid_state_to_odom and
    specific_force_frd of that state exactly, in both conventions: attitudes all round (w < 0
    flipped), gimbal lock, signed zeros, states spread over 1e-3..1e3, and a state vector whose
    rigid states are not first (idx)."""
    rng = np.random.default_rng(7)
    n = 3000
    x = np.concatenate([_random_states(n, seed=3) * 1.0, rng.normal(size=(n, 4))], axis=1)
    x[:, :9] *= 10.0 ** rng.uniform(-3, 3, (n, 1))
    x[:, 9:12] = rng.uniform(-4.0, 4.0, (n, 3))                 # beyond +-pi: the sign flips of w
    x[:10, 10] = np.pi / 2                                       # gimbal lock
    x[10:20, :12] = 0.0
    x[15:20, :12] = -0.0
    xdot = rng.normal(size=(n, 16)) * 10.0
    perm = rng.permutation(16)                                   # rigid states at other positions
    idx = [int(np.flatnonzero(perm == i)[0]) for i in range(12)]
    xp, xdp = np.empty_like(x), np.empty_like(xdot)
    xp[:, idx], xdp[:, idx] = x[:, :12], xdot[:, :12]
    xp[:, [i for i in range(16) if i not in idx]] = x[:, 12:]
    rig_i = np.array(idx)
    for k in range(n):
        rig = xp[k, rig_i]
        od = cv.rigid_state_to_odom(rig)
        f = cv.specific_force_frd(xp[k], xdp[k], rig_i)
        a = cv.odom_point(xp[k].tolist(), xdp[k].tolist(), idx, "enu")
        b = cv.odom_point(xp[k].tolist(), xdp[k].tolist(), idx, "ned")
        for got, want in ((a.position, od.position_enu), (a.quat_xyzw, od.orientation_xyzw),
                          (a.linear, od.linear_flu), (a.angular, od.angular_flu),
                          (a.specific_force, cv.frd_to_flu(f)),
                          (b.position, rig[6:9]), (b.quat_xyzw, cv.euler321_to_quat(rig[9:12])),
                          (b.linear, rig[0:3]), (b.angular, rig[3:6]), (b.specific_force, f)):
            assert np.array_equal(np.array(got), want) and np.array_equal(np.signbit(got), np.signbit(want)), k
        assert all(type(v) is float for v in a.position + a.quat_xyzw + a.specific_force)
