"""Rotations: quaternions (w, x, y, z), rotation matrices, gimbal yaw/pitch/roll, slerp, extrapolation.

Conventions, used everywhere in teleview:

* A quaternion ``q = (w, x, y, z)`` (Hamilton product, as MAVLink sends it) is the rotation of a *child*
  frame in its *parent* frame: ``v_parent = R(q) @ v_child``. The gimbal's attitude ``q_wg`` is the
  gimbal body in the world.
* World {w} is local-level NED (x north, y east, z down); vehicle and gimbal bodies are FRD (x forward,
  y right, z down), as in MAVLink.
* Yaw/pitch/roll are the aerospace Z-Y-X angles, ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``: yaw positive to
  the right (clockwise seen from above), pitch positive nose up, roll positive right side down.
* Camera optical frames are x right, y down, z forward; ``R_BODY_OPTICAL`` maps optical axes into the
  FRD body that carries the camera, so a camera's rotation in the world is ``R(q_wg) @ R_BODY_OPTICAL``.
* Angular rates are vectors in the parent (world) frame, rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Quat = NDArray[np.float64]
Mat3 = NDArray[np.float64]

#: Optical axes (x right, y down, z forward) expressed in an FRD body: columns are the optical axes.
R_BODY_OPTICAL: Mat3 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

IDENTITY_QUAT: Quat = np.array([1.0, 0.0, 0.0, 0.0])

#: How far a quaternion's norm may stray from 1 before it is refused rather than renormalised.
UNIT_TOLERANCE = 1e-3


class InvalidQuaternion(ValueError):
    """A quaternion that cannot be an attitude; ``reason``: ``nan``, ``zero``, ``non_unit`` or ``shape``."""

    def __init__(self, reason: str, value: object) -> None:
        super().__init__(f"invalid quaternion ({reason}): {value!r}")
        self.reason = reason


def as_quat(q: ArrayLike, *, tolerance: float = UNIT_TOLERANCE) -> Quat:
    """Validate ``q`` as an attitude quaternion (w, x, y, z) and return it renormalised."""
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (4,):
        raise InvalidQuaternion("shape", q)
    if not np.all(np.isfinite(arr)):
        raise InvalidQuaternion("nan", q)
    if np.max(np.abs(arr)) > 2.0:  # no unit quaternion has such a component (and its norm would overflow)
        raise InvalidQuaternion("non_unit", q)
    norm = float(np.linalg.norm(arr))
    if norm < 1e-12:
        raise InvalidQuaternion("zero", q)
    if abs(norm - 1.0) > tolerance:
        raise InvalidQuaternion("non_unit", q)
    return arr / norm


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: Quat) -> Quat:
    """The inverse rotation of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_to_matrix(q: Quat) -> Mat3:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(m: ArrayLike) -> Quat:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable for every angle)."""
    r = np.asarray(m, dtype=np.float64)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_from_euler(yaw: float, pitch: float, roll: float = 0.0) -> Quat:
    """Quaternion of Z-Y-X yaw/pitch/roll in radians (see the module's conventions)."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q: Quat) -> tuple[float, float, float]:
    """Z-Y-X (yaw, pitch, roll) in radians of a unit quaternion; pitch in [-pi/2, pi/2]."""
    w, x, y, z = q
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    return yaw, pitch, roll


def quat_from_rotvec(v: ArrayLike) -> Quat:
    """Quaternion of a rotation vector (axis times angle, radians)."""
    vec = np.asarray(v, dtype=np.float64)
    angle = float(np.linalg.norm(vec))
    if angle < 1e-12:
        return np.array([1.0, vec[0] / 2, vec[1] / 2, vec[2] / 2]) / math.sqrt(1 + angle * angle / 4)
    axis = vec / angle
    return np.concatenate(([math.cos(angle / 2)], axis * math.sin(angle / 2)))


def rotvec_from_quat(q: Quat) -> NDArray[np.float64]:
    """Rotation vector (axis times angle in [0, pi]) of a unit quaternion."""
    qq = q if q[0] >= 0 else -q
    s = float(np.linalg.norm(qq[1:]))
    if s < 1e-12:
        return 2.0 * qq[1:]
    angle = 2.0 * math.atan2(s, qq[0])
    return np.asarray(qq[1:] / s * angle)


def slerp(q0: Quat, q1: Quat, s: float) -> Quat:
    """Spherical linear interpolation from ``q0`` (s=0) to ``q1`` (s=1) along the shorter arc."""
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        out = q0 + s * (q1 - q0)
        return np.asarray(out / np.linalg.norm(out))
    theta = math.acos(dot)
    sin_theta = math.sin(theta)
    return np.asarray((math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / sin_theta)


def extrapolate(q: Quat, rate_world: ArrayLike, dt: float) -> Quat:
    """Attitude ``dt`` seconds after ``q`` when turning at ``rate_world`` (rad/s, parent frame)."""
    return quat_multiply(quat_from_rotvec(np.asarray(rate_world, dtype=np.float64) * dt), q)


def rotation_angle(qa: Quat, qb: Quat) -> float:
    """Angle in radians of the rotation that takes attitude ``qa`` to ``qb``."""
    d = quat_multiply(quat_conjugate(qa), qb)
    return 2.0 * math.atan2(float(np.linalg.norm(d[1:])), abs(float(d[0])))  # exact for small angles too


def rate_between(qa: Quat, qb: Quat, dt: float) -> NDArray[np.float64]:
    """Constant world-frame angular rate (rad/s) that turns ``qa`` into ``qb`` in ``dt`` seconds."""
    return rotvec_from_quat(quat_multiply(qb, quat_conjugate(qa))) / dt


def optical_rotation(q_parent_body: Quat) -> Mat3:
    """Rotation of a camera's optical frame in the parent frame, for a camera looking along body x."""
    return quat_to_matrix(q_parent_body) @ R_BODY_OPTICAL
