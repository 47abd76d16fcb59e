"""Perspective-three-point for many problems at once: every pose of one triangle of known shape from the
rays to its corners, for a whole batch of labelled triples in a few array operations.

The three-marker head tracker tries every labelling of every triple of candidate blobs (hundreds in a
cluttered frame, each with up to four solutions). OpenCV's solvers take one problem a call, and the
calls, not the arithmetic, were most of a lost frame's time (28 ms of a 67 ms frame on the espresso
scene). Here Grunert's formulation (Haralick et al. 1994, "Review and analysis of solutions of the
three point perspective pose estimation problem", section 2) gives each problem's quartic, all
quartics are solved together as the eigenvalues of their companion matrices, and each real root's
three distances along the rays become a pose by the absolute orientation of two congruent triangles
(Kabsch). Degenerate problems (a quartic whose leading coefficient vanishes, a root where the ratio
of the first two distances is undefined) give no pose from this solver; the caller checks every pose
against its points anyway.
"""

from __future__ import annotations

import numpy as np

__all__ = ["p3p_poses"]

#: A quartic root is real when its imaginary part is below this, relative to 1 + its modulus (two
#: real roots that nearly coincide come out of the eigenvalue solver as a complex pair this close).
REAL_ROOT_TOLERANCE = 1e-6


def p3p_poses(rays: np.ndarray, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pose that puts the triangle ``points_m`` on the rays ``rays`` of each problem.

    Parameters
    ----------
    rays : (M, 3, 3) float array
        Per problem, the directions (any length, pointing in front of the camera) from the camera centre
        through the images of the three points, in the camera frame.
    points_m : (3, 3) float array
        The three points in the object's frame, in the same order as the rays.

    Returns
    -------
    R : (K, 3, 3) float array
        Rotations taking object points into the camera frame (``X_cam = R @ X + t``).
    t : (K, 3) float array
    problem : (K,) int array
        The problem each pose solves, ascending; a problem has 0 to 4 poses, in the order of their
        quartic roots (not of their quality).
    """
    rays = np.asarray(rays, dtype=np.float64)
    P = np.asarray(points_m, dtype=np.float64)
    j = rays / np.linalg.norm(rays, axis=2, keepdims=True)                 # (M, 3, 3) unit rays
    # Grunert's notation: a, b, c the sides opposite points 1, 2, 3; alpha, beta, gamma the angles between
    # the rays to points 2-3, 1-3 and 1-2.
    a2 = float(np.sum((P[1] - P[2]) ** 2))
    b2 = float(np.sum((P[0] - P[2]) ** 2))
    c2 = float(np.sum((P[0] - P[1]) ** 2))
    ca = np.einsum("mi,mi->m", j[:, 1], j[:, 2])
    cb = np.einsum("mi,mi->m", j[:, 0], j[:, 2])
    cg = np.einsum("mi,mi->m", j[:, 0], j[:, 1])
    d = (a2 - c2) / b2                        # (a^2 - c^2) / b^2
    s = (a2 + c2) / b2
    A4 = (d - 1) ** 2 - 4 * c2 / b2 * ca ** 2
    A3 = 4 * (d * (1 - d) * cb - (1 - s) * ca * cg + 2 * c2 / b2 * ca ** 2 * cb)
    A2 = 2 * (d ** 2 - 1 + 2 * d ** 2 * cb ** 2 + 2 * (b2 - c2) / b2 * ca ** 2
              - 4 * s * ca * cb * cg + 2 * (b2 - a2) / b2 * cg ** 2)
    A1 = 4 * (-d * (1 + d) * cb + 2 * a2 / b2 * cg ** 2 * cb - (1 - s) * ca * cg)
    A0 = (1 + d) ** 2 - 4 * a2 / b2 * cg ** 2
    coeffs = np.stack([A3, A2, A1, A0], axis=1)                            # (M, 4), over A4
    scale = np.maximum(np.abs(np.column_stack([A4, coeffs])).max(axis=1), 1e-300)
    ok = np.abs(A4) > 1e-12 * scale
    M = len(rays)
    companion = np.zeros((M, 4, 4))
    companion[:, 0, :] = -coeffs / np.where(ok, A4, 1.0)[:, None]
    companion[:, 1, 0] = companion[:, 2, 1] = companion[:, 3, 2] = 1.0
    roots = np.linalg.eigvals(companion)                                   # (M, 4) complex
    real = (np.abs(roots.imag) <= REAL_ROOT_TOLERANCE * (1 + np.abs(roots))) & ok[:, None]
    problem, which = np.nonzero(real)
    v = roots.real[problem, which]
    ca, cb, cg = ca[problem], cb[problem], cg[problem]
    denominator = 2 * (cg - v * ca)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = ((d - 1) * v ** 2 - 2 * d * cb * v + 1 + d) / denominator
        s1 = np.sqrt(b2 / (1 + v ** 2 - 2 * v * cb))
    valid = (np.abs(denominator) > 1e-12) & np.isfinite(u) & np.isfinite(s1) & (u > 0) & (v > 0)
    problem, u, v, s1 = problem[valid], u[valid], v[valid], s1[valid]
    Q = j[problem] * np.stack([s1, u * s1, v * s1], axis=1)[:, :, None]    # (K, 3, 3) points, camera frame
    R, t = _absolute_orientation(P, Q)
    return R, t, problem


def _absolute_orientation(P: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotations and translations (K, 3, 3), (K, 3) that best take the points ``P`` (3, 3) onto each
    of ``Q`` (K, 3, 3) in the least-squares sense (Kabsch; exact for congruent triangles)."""
    p0 = P.mean(axis=0)
    q0 = Q.mean(axis=1)
    H = np.einsum("ni,knj->kij", P - p0, Q - q0[:, None, :])               # (K, 3, 3)
    U, _, Vt = np.linalg.svd(H)
    sign = np.sign(np.linalg.det(U) * np.linalg.det(Vt))                  # det(V U^T): no reflection
    D = np.zeros_like(H)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.where(sign == 0, 1.0, sign)
    R = np.einsum("kji,kjl,klm->kim", Vt, D, U.transpose(0, 2, 1))
    t = q0 - np.einsum("kij,j->ki", R, p0)
    return R, t
