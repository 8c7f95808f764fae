"""Frame conversions between the model's state (body FRD, earth NED) and ROS messages (REP 103/105).

Pure numpy, no rclpy (part of the numerical core): the sim node uses these to fill messages and
``analyze export`` uses the inverses to recover the model's native state vector from a recorded
``nav_msgs/Odometry``; :func:`specific_force_frd` is what an IMU at the CG reads.

Conventions
- Model (flight mechanics, plant-notes.md): position ``x y z`` in an earth frame NED (north, east,
  down), body velocity ``u v w`` and rates ``p q r`` in the body frame FRD (forward, right, down),
  attitude as Euler angles 3-2-1 ``phi theta psi`` (roll, pitch, yaw; rad) of body FRD in NED.
- ROS (REP 103/105): ``odom`` frame ENU (east, north, up), ``base_link`` FLU (forward, left, up);
  Odometry pose in ``odom``, twist in ``base_link``. Quaternions are ordered ``(x, y, z, w)`` as in
  geometry_msgs/Quaternion; every quaternion returned here has ``w >= 0``.

Every function is batch-first: arrays of shape ``(..., k)`` in, ``(..., k')`` out, no loop over
samples, except :func:`odom_point`: one state's :func:`rigid_state_to_odom` and
:func:`specific_force_frd` as Python floats, bit for bit, for a node that publishes one state at a
time. Angles are radians.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

__all__ = [
    "RIGID_STATE_NAMES", "MODAL_STATE_NAMES", "STATE_NAMES", "STATE_UNITS",
    "ned_to_enu", "enu_to_ned", "frd_to_flu", "flu_to_frd",
    "quat_multiply", "quat_conjugate", "quat_normalize", "quat_to_matrix",
    "euler321_to_quat", "quat_to_euler321", "euler321_to_dcm",
    "ned_frd_quat_to_enu_flu", "enu_flu_quat_to_ned_frd",
    "OdomArrays", "rigid_state_to_odom", "odom_to_rigid_state", "specific_force_frd", "G0",
    "OdomPoint", "odom_point",
]

#: Standard gravity [m/s^2] (the plants' flat-Earth g).
G0 = 9.80665

#: The model's rigid-body states, in the order of the state vector.
RIGID_STATE_NAMES: tuple[str, ...] = ("u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi")
#: The two elastic modes (amplitude, then rate) that follow the rigid states.
MODAL_STATE_NAMES: tuple[str, ...] = ("eta1", "eta2", "eta1dot", "eta2dot")
#: The full 16-state vector of the IC3X ROM (Table 3 of the paper).
STATE_NAMES: tuple[str, ...] = RIGID_STATE_NAMES + MODAL_STATE_NAMES
STATE_UNITS: dict[str, str] = {
    "u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad",
    "eta1": "1", "eta2": "1", "eta1dot": "1/s", "eta2dot": "1/s",
}

_S = np.sqrt(0.5)
# q_enu_ned: rotation taking NED coordinates to ENU (180 deg about (1, 1, 0)/sqrt 2), xyzw.
_Q_ENU_NED = np.array([_S, _S, 0.0, 0.0])
# q_frd_flu: rotation taking FLU coordinates to FRD (180 deg about x), xyzw.
_Q_FRD_FLU = np.array([1.0, 0.0, 0.0, 0.0])
# (x, y, z) -> (y, x, -z) and (x, -y, -z) as one gather and one product (exact: a sign change):
# a few array operations per call whatever the batch, where a stack of components costs a dozen.
_SWAP_XY = np.array([1, 0, 2])
_FLIP_Z = np.array([1.0, 1.0, -1.0])
_FLIP_YZ = np.array([1.0, -1.0, -1.0])
# euler321_to_quat's four components as A*B*C + sign*D*E*F of the half-angle cosines and sines
# cs = (cr, cp, cy, sr, sp, sy): rows x, y, z, w of the textbook formula, factors in its order.
_EQ_ABC = np.array([[3, 0, 0, 0], [1, 4, 1, 1], [2, 2, 5, 2]])
_EQ_DEF = np.array([[0, 3, 3, 3], [4, 1, 4, 4], [5, 5, 2, 5]])
_EQ_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])


def _last3(v: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"{name}: expected shape (..., 3), got {a.shape}")
    return a


def _last4(q: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(q, dtype=float)
    if a.shape[-1:] != (4,):
        raise ValueError(f"{name}: expected a quaternion array of shape (..., 4) (x, y, z, w), got {a.shape}")
    return a


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """NED vector(s) (..., 3) -> ENU: (e, n, u) = (y, x, -z)."""
    return _last3(v, "ned_to_enu")[..., _SWAP_XY] * _FLIP_Z


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """ENU vector(s) (..., 3) -> NED: (n, e, d) = (y, x, -z)."""
    return _last3(v, "enu_to_ned")[..., _SWAP_XY] * _FLIP_Z


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """Body FRD vector(s) (..., 3) -> FLU: (x, -y, -z). Also maps rates (p, q, r) -> (p, -q, -r)."""
    return _last3(v, "frd_to_flu") * _FLIP_YZ


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """Body FLU vector(s) (..., 3) -> FRD: (x, -y, -z)."""
    return _last3(v, "flu_to_frd") * _FLIP_YZ


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (..., 4) in (x, y, z, w) order."""
    a = _last4(a, "quat_multiply a")
    b = _last4(b, "quat_multiply b")
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (inverse of a unit quaternion), (..., 4) xyzw."""
    return _last4(q, "quat_conjugate") * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) with w >= 0 (the same rotation), (..., 4) xyzw. Zero norm is an error."""
    q = _last4(q, "quat_normalize")
    n = np.sqrt(np.add.reduce(q * q, axis=-1, keepdims=True))   # what np.linalg.norm computes
    if not (np.isfinite(n).all() and n.all()):
        raise ValueError("quat_normalize: quaternion with zero or non-finite norm")
    q = q / n
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of unit quaternion(s) (..., 4) xyzw (v_parent = R v_child)."""
    q = quat_normalize(q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def euler321_to_quat(euler: np.ndarray) -> np.ndarray:
    """Euler 3-2-1 angles (..., 3) = (phi, theta, psi) [rad] -> quaternion (..., 4) xyzw of body FRD in NED."""
    h = 0.5 * _last3(euler, "euler321_to_quat")
    cs = np.concatenate([np.cos(h), np.sin(h)], axis=-1)      # cr cp cy sr sp sy
    a, d = cs[..., _EQ_ABC], cs[..., _EQ_DEF]                 # (..., 3, 4): the factors
    # x = sr cp cy - cr sp sy,  y = cr sp cy + sr cp sy,  z = cr cp sy - sr sp cy,
    # w = cr cp cy + sr sp sy
    q = a[..., 0, :] * a[..., 1, :] * a[..., 2, :] + _EQ_SIGN * (d[..., 0, :] * d[..., 1, :] * d[..., 2, :])
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_to_euler321(q: np.ndarray) -> np.ndarray:
    """Quaternion (..., 4) xyzw of body FRD in NED -> Euler 3-2-1 (phi, theta, psi) [rad].

    phi, psi in (-pi, pi], theta in [-pi/2, pi/2]; theta uses atan2(sin, cos) with
    cos = hypot(R33, R32), which stays accurate near the poles (unlike arcsin).
    """
    x, y, z, w = np.moveaxis(quat_normalize(q), -1, 0)
    r32 = 2.0 * (w * x + y * z)
    r33 = 1.0 - 2.0 * (x * x + y * y)
    s_theta = 2.0 * (w * y - z * x)
    phi = np.arctan2(r32, r33)
    theta = np.arctan2(s_theta, np.hypot(r32, r33))
    psi = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=-1)


def euler321_to_dcm(euler: np.ndarray) -> np.ndarray:
    """C_nb (..., 3, 3): body FRD -> NED direction cosine matrix of Euler 3-2-1 (phi, theta, psi)."""
    e = _last3(euler, "euler321_to_dcm")
    cr, cp, cy = np.cos(e[..., 0]), np.cos(e[..., 1]), np.cos(e[..., 2])
    sr, sp, sy = np.sin(e[..., 0]), np.sin(e[..., 1]), np.sin(e[..., 2])
    return np.stack([
        np.stack([cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy], axis=-1),
        np.stack([cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy], axis=-1),
        np.stack([-sp, sr * cp, cr * cp], axis=-1),
    ], axis=-2)


def _two_term_map(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The product ``left * q * right`` of constant quaternions as a map of q (..., 4): each
    component j is ``C[j, 0] q[A[j, 0]] + C[j, 1] q[A[j, 1]]``; returns A (4, 2), C (4, 2). Read
    off :func:`quat_multiply` itself at the unit quaternions; for the frame changes here (entries
    0 and +-sqrt(1/2)) it gives the nested products' bits (a test) in three array operations
    instead of two products' thirty."""
    M = np.stack([quat_multiply(quat_multiply(left, e), right) for e in np.eye(4)], axis=-1)
    A = np.zeros((4, 2), dtype=np.intp)
    C = np.zeros((4, 2))
    for j in range(4):
        nz = np.flatnonzero(M[j])
        if nz.size != 2:
            raise ValueError("_two_term_map: a component with other than two terms")
        A[j], C[j] = nz, M[j, nz]
    return A, C


_ENU_FLU_OF_NED_FRD = _two_term_map(_Q_ENU_NED, _Q_FRD_FLU)
_NED_FRD_OF_ENU_FLU = _two_term_map(quat_conjugate(_Q_ENU_NED), quat_conjugate(_Q_FRD_FLU))


def _apply_two_term(m: tuple[np.ndarray, np.ndarray], q: np.ndarray) -> np.ndarray:
    A, C = m
    return C[:, 0] * q[..., A[:, 0]] + C[:, 1] * q[..., A[:, 1]]


def ned_frd_quat_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude of body FRD in NED -> attitude of base_link FLU in odom ENU, (..., 4) xyzw:
    q_enu_ned * q * q_frd_flu, normalised."""
    return quat_normalize(_apply_two_term(_ENU_FLU_OF_NED_FRD, _last4(q_ned_frd, "q_ned_frd")))


def enu_flu_quat_to_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Attitude of base_link FLU in odom ENU -> attitude of body FRD in NED, (..., 4) xyzw:
    conj(q_enu_ned) * q * conj(q_frd_flu), normalised."""
    return quat_normalize(_apply_two_term(_NED_FRD_OF_ENU_FLU, _last4(q_enu_flu, "q_enu_flu")))


@dataclass(frozen=True)
class OdomArrays:
    """nav_msgs/Odometry content as arrays: pose in odom ENU, twist in base_link FLU (SI)."""

    position_enu: np.ndarray      # (..., 3) m
    orientation_xyzw: np.ndarray  # (..., 4) unit quaternion of base_link in odom
    linear_flu: np.ndarray        # (..., 3) m/s
    angular_flu: np.ndarray       # (..., 3) rad/s


def rigid_state_to_odom(x: np.ndarray) -> OdomArrays:
    """Rigid state (..., >=12) ordered as RIGID_STATE_NAMES (FRD/NED) -> OdomArrays (ENU/FLU).

    Extra trailing columns (e.g. the modal states) are ignored.
    """
    x = np.asarray(x, dtype=float)
    if x.shape[-1] < 12:
        raise ValueError(f"rigid_state_to_odom: need >= 12 states {RIGID_STATE_NAMES}, got shape {x.shape}")
    return OdomArrays(
        position_enu=ned_to_enu(x[..., 6:9]),
        orientation_xyzw=ned_frd_quat_to_enu_flu(euler321_to_quat(x[..., 9:12])),
        linear_flu=frd_to_flu(x[..., 0:3]),
        angular_flu=frd_to_flu(x[..., 3:6]),
    )


def odom_to_rigid_state(position_enu: np.ndarray, orientation_xyzw: np.ndarray,
                        linear_flu: np.ndarray, angular_flu: np.ndarray) -> np.ndarray:
    """Inverse of rigid_state_to_odom: Odometry arrays (ENU/FLU) -> rigid state (..., 12) FRD/NED."""
    uvw = flu_to_frd(linear_flu)
    pqr = flu_to_frd(angular_flu)
    xyz = enu_to_ned(position_enu)
    euler = quat_to_euler321(enu_flu_quat_to_ned_frd(orientation_xyzw))
    return np.concatenate(np.broadcast_arrays(uvw, pqr, xyz, euler), axis=-1)


def specific_force_frd(x: np.ndarray, xdot: np.ndarray, idx: np.ndarray, g: float = G0) -> np.ndarray:
    """Specific force (3,) at the CG in body FRD [m/s^2]: dV/dt + omega x V - g_body.

    ``idx`` (12,) are the positions of u v w p q r x y z phi theta psi (:data:`RIGID_STATE_NAMES`
    order) in the state vector ``x`` and its rate ``xdot``; flat Earth, NED gravity (0, 0, g). At
    rest level it is (0, 0, -g): the accelerometer reads up (REP 145).
    """
    u, v, w, p, q, r = (x[i] for i in idx[:6])
    phi, th = x[idx[9]], x[idx[10]]
    du, dv, dw = (xdot[i] for i in idx[:3])
    cth = np.cos(th)
    return np.array([du + q * w - r * v + g * np.sin(th),
                     dv + r * u - p * w - g * cth * np.sin(phi),
                     dw + p * v - q * u - g * cth * np.cos(phi)])


class OdomPoint(NamedTuple):
    """One state's message content (:func:`odom_point`), Python floats: pose and twist in the
    run's frames, the specific force at the CG [m/s^2]."""

    position: tuple[float, float, float]              # ENU (or NED) [m]
    quat_xyzw: tuple[float, float, float, float]      # body in world, w >= 0
    linear: tuple[float, float, float]                # FLU (or FRD) [m/s]
    angular: tuple[float, float, float]               # FLU (or FRD) [rad/s]
    specific_force: tuple[float, float, float]        # FLU (or FRD) [m/s^2]


_ENU_A, _ENU_C = (m.tolist() for m in _ENU_FLU_OF_NED_FRD)


def odom_point(x: Sequence[float], xdot: Sequence[float], idx: Sequence[int], convention: str = "enu",
               g: float = G0) -> OdomPoint:
    """One state ``x`` (n,) with rate ``xdot`` (n,), as lists of floats, ``idx`` (12,) the
    positions of :data:`RIGID_STATE_NAMES` in them: ``enu`` gives :func:`rigid_state_to_odom`
    (ENU/FLU) with :func:`specific_force_frd` in FLU, ``ned`` the state's own NED/FRD with
    :func:`euler321_to_quat`'s quaternion and the specific force in FRD.

    The batch forms' operations in their order (sines and cosines, and the quaternion's sum of
    squares, by the same numpy calls on the same shapes), so the results are theirs bit for bit
    (test/sim/test_conversions.py); on Python floats, because numpy costs ~1 us a call on a
    3-vector: one state takes ~11 us here against ~51 us through the batch forms (timeit). Inputs
    are assumed finite (a runaway state may still overflow to Inf in the specific force)."""
    u, v, w, p, q, r, xn, ye, zd, phi, th, psi = (x[i] for i in idx)
    du, dv, dw = xdot[idx[0]], xdot[idx[1]], xdot[idx[2]]
    half = np.array([0.5 * phi, 0.5 * th, 0.5 * psi])  # as euler321_to_quat: one call on the 3 half-angles
    cr, cp, cy = np.cos(half).tolist()
    sr, sp, sy = np.sin(half).tolist()
    # as specific_force_frd: one call per angle (the same calls on the same shapes: a SIMD sine
    # that rounded a lane of a longer array otherwise could not make the forms differ)
    cth, sth, sph, cph = float(np.cos(th)), float(np.sin(th)), float(np.sin(phi)), float(np.cos(phi))
    # euler321_to_quat: A*B*C + sign*(D*E*F) per component (its _EQ_ABC, _EQ_DEF, _EQ_SIGN)
    qn = [sr * cp * cy + -1.0 * (cr * sp * sy), cr * sp * cy + 1.0 * (sr * cp * sy),
          cr * cp * sy + -1.0 * (sr * sp * cy), cr * cp * cy + 1.0 * (sr * sp * sy)]
    if qn[3] < 0:
        qn = [-c for c in qn]
    gc = g * cth                                      # specific_force_frd's g * cth * ...
    f = (du + q * w - r * v + g * sth, dv + r * u - p * w - gc * sph, dw + p * v - q * u - gc * cph)
    if convention == "ned":
        return OdomPoint((xn, ye, zd), (qn[0], qn[1], qn[2], qn[3]), (u, v, w), (p, q, r), f)
    A, C = _ENU_A, _ENU_C                             # ned_frd_quat_to_enu_flu, then quat_normalize
    qe = np.array([C[j][0] * qn[A[j][0]] + C[j][1] * qn[A[j][1]] for j in range(4)])
    n = math.sqrt(float(np.add.reduce(qe * qe)))
    qx, qy, qz, qw = (c / n for c in qe.tolist())
    if qw < 0:
        qx, qy, qz, qw = -qx, -qy, -qz, -qw
    return OdomPoint((ye, xn, -zd), (qx, qy, qz, qw), (u, -v, -w), (p, -q, -r), (f[0], -f[1], -f[2]))
