"""Rotations, the seed's Euler angles and every axis convention, in one place (numpy only).

Nowhere else in mocap2anim flips an axis or converts degrees to radians by hand.

Quaternions are (w, x, y, z), unit, as (..., 4) arrays, Hamilton product, acting on column vectors:
``v' = q v q*``, matching the rotation matrix ``R`` with ``v' = R v``.

The seed's Euler angles (Schoo 2006, eq. 3.8-3.11): ``R = Rx(alpha) @ Rz(gamma) @ Ry(beta)``.
Multiplying out gives

    R[0, 1] = -sin(gamma)
    R[0, 0] =  cos(gamma) cos(beta),   R[0, 2] = cos(gamma) sin(beta)
    R[1, 1] =  cos(alpha) cos(gamma),  R[2, 1] = sin(alpha) cos(gamma)

so ``gamma = atan2(-R01, hypot(R00, R02))``, ``beta = atan2(R02, R00)`` and
``alpha = atan2(R21, R11)``. The seed's eq. 3.14 writes ``a00, a02`` for the entries under the
square root where the same matrix's ``r00, r02`` are meant, and eqs. 3.12-3.13 use a one-argument
arctangent that loses the quadrant; :func:`euler_seed_from_matrix` uses ``atan2`` and is proven by a
round-trip test on random rotations.

Frames:

- OpenCV camera: x right, y down, z forward (into the scene), metres.
- Blender world: x right, y forward (away from a viewer looking along +y), z up, metres.
- USD (``upAxis = "Y"``): x right, y up, z towards the viewer, metres.

A camera looking at the performer sees the head from the front. Head rotations for animation are
measured relative to a neutral pose, then expressed in the target's axes by
:func:`rotation_camera_to_blender` / :func:`rotation_camera_to_usd` (a change of basis,
``R' = C R C^T``).
"""

from __future__ import annotations

import numpy as np

from .rates import fps_to_blender  # noqa: F401  (re-exported for the writers)

__all__ = [
    "quat_normalize",
    "quat_multiply",
    "quat_conjugate",
    "quat_from_matrix",
    "matrix_from_quat",
    "quat_from_axis_angle",
    "rotvec_from_quat",
    "quat_from_rotvec",
    "quat_angle_between",
    "quat_make_continuous",
    "quat_slerp",
    "matrix_from_euler_seed",
    "euler_seed_from_matrix",
    "euler_seed_from_quat",
    "quat_from_euler_seed",
    "CAMERA_TO_BLENDER",
    "CAMERA_TO_USD",
    "rotation_camera_to_blender",
    "rotation_camera_to_usd",
    "points_camera_to_blender",
    "points_camera_to_usd",
    "rotation_in_basis",
    "fps_to_blender",
]


# --------------------------------------------------------------------------------------------------
# Quaternion algebra.

def quat_normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) -> unit quaternions (NaN stays NaN)."""
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of (..., 4) arrays (``b`` applied first)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternions, (..., 4)."""
    q = np.array(q, dtype=np.float64)
    q[..., 1:] *= -1
    return q


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3, 3) rotation matrices."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions with w >= 0.

    Uses the largest of the four candidate denominators (Shepperd's method) for stability.
    """
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    cand = np.stack([trace, m00, m11, m22], -1)
    pick = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    s = np.sqrt(np.maximum(1 + 2 * np.take_along_axis(cand, pick[..., None], -1)[..., 0] - trace, 1e-300)) * 2
    r21, r12, r02, r20, r10, r01 = (R[..., 2, 1], R[..., 1, 2], R[..., 0, 2], R[..., 2, 0], R[..., 1, 0],
                                    R[..., 0, 1])
    cases = [
        np.stack([s / 4, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s], -1),
        np.stack([(r21 - r12) / s, s / 4, (r01 + r10) / s, (r02 + r20) / s], -1),
        np.stack([(r02 - r20) / s, (r01 + r10) / s, s / 4, (r12 + r21) / s], -1),
        np.stack([(r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, s / 4], -1),
    ]
    for k in range(4):
        sel = pick == k
        q[sel] = cases[k][sel]
    q = quat_normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def quat_from_axis_angle(axis: np.ndarray, angle_rad) -> np.ndarray:
    """Rotation by ``angle_rad`` about ``axis``; (..., 3) and (...) -> (..., 4)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle_rad, dtype=np.float64)
    return np.concatenate([np.cos(half)[..., None], np.sin(half)[..., None] * axis], -1)


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle, radians, angle in [0, pi]) of unit quaternions.

    (..., 4) -> (..., 3).
    """
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2 * np.arctan2(s, q[..., 0])
    # angle / sin(angle / 2), which tends to 2 as the rotation vanishes
    scale = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[..., 1:] * scale[..., None]


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotation vectors (radians); (..., 3) -> (..., 4)."""
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half)[..., None], v * scale[..., None]], -1)


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle of the rotation from ``a`` to ``b``, radians, in [0, pi]; (..., 4) -> (...)."""
    # atan2 of the relative rotation's parts, not arccos of a dot product: exact for small angles too
    r = quat_multiply(quat_conjugate(quat_normalize(a)), quat_normalize(b))
    return 2 * np.arctan2(np.linalg.norm(r[..., 1:], axis=-1), np.abs(r[..., 0]))


def quat_make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along the time axis so that consecutive finite quaternions have a positive dot.

    Parameters
    ----------
    q : (T, 4) array, NaN rows allowed (skipped).

    Returns
    -------
    (T, 4) array, the same rotations.
    """
    q = np.array(q, dtype=np.float64)
    finite = np.flatnonzero(np.isfinite(q).all(axis=1))
    if finite.size < 2:
        return q
    seq = q[finite]
    dots = np.sum(seq[1:] * seq[:-1], axis=1)
    flips = np.concatenate([[0], np.cumsum(dots < 0) % 2])
    seq[flips == 1] *= -1
    q[finite] = seq
    return q


def quat_slerp(a: np.ndarray, b: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation from ``a`` (u = 0) to ``b`` (u = 1) along the shorter arc.

    Parameters
    ----------
    a, b : (..., 4) unit quaternions
    u : (...) fractions
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    wa = np.where(small, 1 - u, np.sin((1 - u) * theta) / safe)
    wb = np.where(small, u, np.sin(u * theta) / safe)
    return quat_normalize(wa * a + wb * b)


# --------------------------------------------------------------------------------------------------
# The seed's Euler angles: R = Rx(alpha) Rz(gamma) Ry(beta).

def _rx(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(b):
    c, s = np.cos(b), np.sin(b)
    o, z = np.ones_like(b), np.zeros_like(b)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rz(g):
    c, s = np.cos(g), np.sin(g)
    o, z = np.ones_like(g), np.zeros_like(g)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def matrix_from_euler_seed(euler_deg: np.ndarray) -> np.ndarray:
    """(..., 3) seed angles (alpha, beta, gamma) in degrees -> (..., 3, 3) ``Rx(a) Rz(g) Ry(b)``."""
    e = np.deg2rad(np.asarray(euler_deg, dtype=np.float64))
    return _rx(e[..., 0]) @ _rz(e[..., 2]) @ _ry(e[..., 1])


def euler_seed_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) seed angles (alpha, beta, gamma) in degrees.

    alpha and beta are in (-180, 180], gamma in [-90, 90]. At gamma = +-90 deg (gimbal lock) alpha
    and beta are not separable; beta is then set to 0.
    """
    R = np.asarray(R, dtype=np.float64)
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r11, r21 = R[..., 1, 1], R[..., 2, 1]
    cos_g = np.hypot(r00, r02)
    gamma = np.arctan2(-r01, cos_g)
    beta = np.arctan2(r02, r00)
    alpha = np.arctan2(r21, r11)
    lock = cos_g < 1e-9
    if np.any(lock):
        # At gamma = s * 90 deg, R10 = s cos(alpha - s beta) and R20 = s sin(alpha - s beta): only that
        # combination is defined, so put it all in alpha.
        sign = np.sign(-r01)
        alpha = np.where(lock, np.arctan2(sign * R[..., 2, 0], sign * R[..., 1, 0]), alpha)
        beta = np.where(lock, 0.0, beta)
    return np.rad2deg(np.stack([alpha, beta, gamma], -1))


def euler_seed_from_quat(q: np.ndarray) -> np.ndarray:
    """(..., 4) -> (..., 3) seed angles in degrees (NaN rows stay NaN)."""
    return euler_seed_from_matrix(matrix_from_quat(q))


def quat_from_euler_seed(euler_deg: np.ndarray) -> np.ndarray:
    """(..., 3) seed angles in degrees -> (..., 4) unit quaternions."""
    return quat_from_matrix(matrix_from_euler_seed(euler_deg))


# --------------------------------------------------------------------------------------------------
# Axis conventions.

#: Change of basis from OpenCV camera axes to Blender world axes for a camera that looks along
#: Blender's +y: camera x (right) -> +x, camera y (down) -> -z, camera z (forward) -> +y.
CAMERA_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: Camera axes to USD's Y-up axes for a camera looking along USD's -z:
#: x -> +x, y (down) -> -y, z (forward) -> -z.
CAMERA_TO_USD = np.diag([1.0, -1.0, -1.0])


def _change_basis(C: np.ndarray, R: np.ndarray) -> np.ndarray:
    return C @ np.asarray(R, dtype=np.float64) @ C.T


def rotation_camera_to_blender(R: np.ndarray) -> np.ndarray:
    """A rotation (..., 3, 3) written in camera axes -> the same rotation in Blender axes."""
    return _change_basis(CAMERA_TO_BLENDER, R)


def rotation_camera_to_usd(R: np.ndarray) -> np.ndarray:
    """A rotation (..., 3, 3) written in camera axes -> the same rotation in USD (Y-up) axes."""
    return _change_basis(CAMERA_TO_USD, R)


def points_camera_to_blender(p: np.ndarray) -> np.ndarray:
    """(..., 3) points in camera axes -> Blender axes."""
    return np.asarray(p, dtype=np.float64) @ CAMERA_TO_BLENDER.T


def points_camera_to_usd(p: np.ndarray) -> np.ndarray:
    """(..., 3) points in camera axes -> USD axes."""
    return np.asarray(p, dtype=np.float64) @ CAMERA_TO_USD.T


def rotation_in_basis(R: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """A rotation (..., 3, 3) written in world axes -> the same rotation in the frame whose axes are the
    columns of ``basis`` (3, 3), e.g. a Blender bone's rest orientation: ``B^T R B``."""
    B = np.asarray(basis, dtype=np.float64)
    return B.T @ np.asarray(R, dtype=np.float64) @ B
