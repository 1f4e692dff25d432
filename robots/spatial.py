"""Rotations and rigid transforms: the one place of the project's rotation maths.

4x4 homogeneous matrices, roll-pitch-yaw angles, quaternions in both orders (``[x y z w]``,
Pinocchio's and PyBullet's; ``[w x y z]``, MuJoCo's), yaw and heading helpers, the base tilt
of a free-flyer configuration, a cross product. Numpy, except the ``*_pin`` conversions, which
are Pinocchio's (Eigen's) own, imported on first call.

Conventions: ``T_a_b`` is the pose of frame ``b`` expressed in frame ``a``; a point
``p_b`` in frame ``b`` maps to ``T_a_b @ [p_b, 1]`` in frame ``a``. Roll-pitch-yaw angles
follow URDF/SDF: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
"""

from __future__ import annotations

import math

import numpy as np


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) from roll, pitch, yaw (3,)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_to_rpy(rot: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (3,) of a rotation matrix (3, 3) (inverse of :func:`rpy_to_matrix`)."""
    pitch = np.arctan2(-rot[2, 0], np.hypot(rot[0, 0], rot[1, 0]))
    if abs(np.cos(pitch)) < 1e-10:  # gimbal lock: put everything in yaw
        return np.array([0.0, pitch, np.arctan2(-rot[0, 1], rot[1, 1])])
    return np.array([np.arctan2(rot[2, 1], rot[2, 2]), pitch, np.arctan2(rot[1, 0], rot[0, 0])])


def base_yaw(q: np.ndarray) -> np.ndarray | float:
    """Yaw (rad) of a free-flyer configuration ``q (..., nq)`` (Pinocchio order: position,
    then the quaternion x, y, z, w at ``q[..., 3:7]``); float for one q, (n,) for (n, nq)."""
    x, y, z, w = (q[..., i] for i in range(3, 7))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y**2 + z**2))
    return float(yaw) if np.ndim(yaw) == 0 else yaw


def matrix_to_quat_wxyz(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) in (w, x, y, z) order of a rotation matrix (3, 3)."""
    m = rot
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q / np.linalg.norm(q) * (1.0 if q[0] >= 0 else -1.0)


def make_transform(rot: np.ndarray | None = None, pos: np.ndarray | None = None) -> np.ndarray:
    """Homogeneous transform (4, 4) from a rotation (3, 3) and a translation (3,)."""
    t = np.eye(4)
    if rot is not None:
        t[:3, :3] = rot
    if pos is not None:
        t[:3, 3] = pos
    return t


def pose_to_transform(pose6: np.ndarray) -> np.ndarray:
    """Transform (4, 4) of an SDF/URDF pose ``[x, y, z, roll, pitch, yaw]`` (6,)."""
    pose6 = np.asarray(pose6, dtype=float)
    return make_transform(rpy_to_matrix(pose6[3:]), pose6[:3])


def inverse(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4, 4)."""
    inv = np.eye(4)
    inv[:3, :3] = t[:3, :3].T
    inv[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return inv


def transform_point(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply transform (4, 4) to point (3,)."""
    return t[:3, :3] @ np.asarray(p, dtype=float) + t[:3, 3]


def base_roll_pitch(q: np.ndarray) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Roll and pitch (rad) of a free-flyer configuration ``q (..., nq)`` (quaternion x, y, z, w
    at ``q[..., 3:7]``) in the URDF convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``: the tilt of the
    base about its heading frame's x and y axes. Floats for one q, (n,) arrays for (n, nq)."""
    x, y, z, w = (q[..., i] for i in range(3, 7))
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x**2 + y**2))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    if np.ndim(roll) == 0:
        return float(roll), float(pitch)
    return roll, pitch


def rotations_roll_pitch(rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad, (n,) each) of rotations ``rot (n, 3, 3)`` in the convention of
    :func:`matrix_to_rpy` (``R = Rz(yaw) Ry(pitch) Rx(roll)``): the tilt about the heading frame's
    x and y axes, as :func:`base_roll_pitch` gives it for a base quaternion."""
    rot = np.asarray(rot, float).reshape(-1, 3, 3)
    roll = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
    pitch = np.arctan2(-rot[:, 2, 0], np.hypot(rot[:, 0, 0], rot[:, 1, 0]))
    return roll, pitch


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion ``[x y z w]`` (4,) (Pinocchio's order)."""
    # a float64 array as Python floats: the same IEEE products and sums as on numpy scalars, cheaper
    x, y, z, w = q.tolist() if type(q) is np.ndarray and q.dtype == np.float64 else q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def yaw_of(rot: np.ndarray) -> float:
    """Yaw (rad) of a rotation matrix (3, 3): the heading of its x axis in the ground plane."""
    return math.atan2(float(rot[1, 0]), float(rot[0, 0]))  # (libm's, as np.arctan2's on one pair)


def wrap_angle(a: float) -> float:
    """a (rad) wrapped to [-pi, pi)."""
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def rot_z(yaw: float) -> np.ndarray:
    """(3, 3) rotation about the vertical axis by ``yaw`` (rad)."""
    yaw = float(yaw)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~10x more for one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def tilt_matrix(roll: float, pitch: float) -> np.ndarray:
    """(3, 3) ``Ry(pitch) @ Rx(roll)``: a tilt with no yaw."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])


def base_tilt_deg(q: np.ndarray) -> float:
    """Angle between the base z axis and the world vertical, degrees (q: a free-flyer
    configuration (nq,), quaternion x, y, z, w at ``q[3:7]``)."""
    x, y = float(q[3]), float(q[4])  # R[2, 2] = 1 - 2 (x^2 + y^2) for the unit quaternion (x, y, z, w)
    # (math's functions: libm's, as numpy's on one float, the same figures for a fraction of the cost)
    return math.degrees(math.acos(min(max(1 - 2 * (x * x + y * y), -1.0), 1.0)))


def quat_mul_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions ``[x y z w]`` (4,)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def matrix_to_quat(r: np.ndarray, hemisphere: np.ndarray | None = None) -> np.ndarray:
    """Unit quaternion ``[x y z w]`` (4,) of a rotation (3, 3); on the side of ``hemisphere`` (4,) if given."""
    w, x, y, z = matrix_to_quat_wxyz(r)
    out = np.array([x, y, z, w])
    out /= np.linalg.norm(out)
    if hemisphere is not None and out @ hemisphere < 0:
        out = -out
    return out


def quat_wxyz_to_matrix_pin(q_wxyz: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a quaternion ``[w x y z]`` (4,), normalized first (Pinocchio's conversion)."""
    import pinocchio as pin

    w, x, y, z = q_wxyz
    return pin.Quaternion(w, x, y, z).normalized().matrix()


def matrix_to_quat_xyzw_pin(rot: np.ndarray) -> np.ndarray:
    """Quaternion ``[x y z w]`` (4,) of a rotation (3, 3) (Pinocchio's conversion)."""
    import pinocchio as pin

    return np.asarray(pin.Quaternion(rot).coeffs(), dtype=float)


def matrix_to_quat_wxyz_pin(rot: np.ndarray) -> np.ndarray:
    """Quaternion ``[w x y z]`` (4,) of a rotation (3, 3) (Pinocchio's conversion)."""
    import pinocchio as pin

    c = pin.Quaternion(rot).coeffs()  # x y z w
    return np.array([c[3], c[0], c[1], c[2]])

# ------------------------------------------------------------------ SO(3) exponential coordinates
def skew(w: np.ndarray) -> np.ndarray:
    """(3, 3) cross-product matrix ``[w]x`` of w (3,): ``skew(w) @ u == cross(w, u)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) ``exp([phi]x)`` of a rotation vector phi (3,) (Rodrigues' formula,
    ``I + a [phi]x + b [phi]x^2`` with ``a = sin(t)/t``, ``b = (1 - cos t)/t^2``, ``t = |phi|``;
    Taylor terms below 1e-6 rad). Written out in floats: this runs every control tick."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        t = math.sqrt(t2)
        a, b = math.sin(t) / t, (1.0 - math.cos(t)) / t2
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (y * y + z * z), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 - b * (x * x + z * z), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 - b * (x * x + y * y)]])


def so3_log(rot: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of a rotation (3, 3), the inverse of :func:`so3_exp` (angle in [0, pi])."""
    c = np.clip(0.5 * (np.trace(rot) - 1.0), -1.0, 1.0)
    t = np.arccos(c)
    axis = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if t < 1e-6:
        return 0.5 * axis * (1.0 + t * t / 6.0)
    if np.pi - t < 1e-4:  # near pi the antisymmetric part vanishes: read the axis off R + I
        m = 0.5 * (rot + np.eye(3))
        i = int(np.argmax(np.diag(m)))
        a = m[:, i] / np.sqrt(max(m[i, i], 1e-300))
        sign = 1.0 if a @ axis >= 0 else -1.0
        return sign * t * a / np.linalg.norm(a)
    return (0.5 * t / np.sin(t)) * axis


def so3_left_jacobian(phi: np.ndarray) -> np.ndarray:
    """(3, 3) left Jacobian ``J_l(phi) = I + (1 - cos t)/t^2 [phi]x + (t - sin t)/t^3 [phi]x^2`` of SO(3),
    so that ``exp(phi + d) ~= exp(J_l(phi) d) exp(phi)`` and the translation part of exp on SE(3)
    is ``J_l(phi) rho`` (floats written out, as :func:`so3_exp`)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    t2 = x * x + y * y + z * z
    if t2 < 1e-12:
        a, b = 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    else:
        t = math.sqrt(t2)
        a, b = (1.0 - math.cos(t)) / t2, (t - math.sin(t)) / (t2 * t)
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (y * y + z * z), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 - b * (x * x + z * z), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 - b * (x * x + y * y)]])


def so3_left_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """(3, 3) inverse of :func:`so3_left_jacobian`:
    ``I - [phi]x / 2 + (1/t^2 - (1 + cos t) / (2 t sin t)) [phi]x^2``."""
    t2 = float(phi @ phi)
    k = skew(phi)
    if t2 < 1e-12:
        return np.eye(3) - 0.5 * k + (k @ k) / 12.0
    t = np.sqrt(t2)
    return np.eye(3) - 0.5 * k + (1.0 / t2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))) * (k @ k)
