"""A smoothing spline on the rotation group, each frame weighted by how well it was measured.

A square fiducial measures its rotation well about the axis it faces the camera along and badly about
the two in its plane while it faces the camera (a tilt of a degree moves its corners by a hundredth of a
pixel there), and those two are the axes a performer turns the head about. A smoother that weighs
every frame alike must either leave the near-frontal frames' tenths of a degree in the keys or smooth
the well-measured turns away with them. :func:`spline_quats` takes each frame's precision (the inverse
covariance of its rotation, ``head.rotation_precision`` of a take) and fits one trajectory to all of
them: where a frame is well measured the trajectory follows it, where it is not the trajectory is
carried by its neighbours, through the frames that saw the turn well.

The fit is the rotation analogue of a cubic smoothing spline (Reinsch 1967): it minimises

    sum_k e_k' P_k e_k + lam * sum_k |a_{k+1} - a_k|^2

over the trajectory x, with e_k = log(x_k^-1 q_k) each frame's residual in its own axes, P_k its
precision and a_k = log(x_k^-1 x_{k+1}) the turn from one frame to the next: the change of angular
velocity is penalised, as a spline penalises curvature. Its equivalent kernel is symmetric (zero phase)
and of fourth order inside a take. At an end of a take (or of a run between gaps) measured badly it
follows the frames near the end with a straight line, not a polynomial extrapolated from one side:
that is where a local polynomial fit is noisiest, and an animator measures every key from a take's
first one. At an end measured well the change of angular acceleration is penalised instead, so that
a take cut off mid-swing keeps its last keys (:func:`_penalty_rows`). What the fit takes off a curve
its penalty will not follow is given back by fitting its residuals again over a longer reach
(:func:`_fit_twice`, Tukey's twicing): a noise-free sway's first key, carried by frames on one side of
it, 0.21 -> 0.12 deg.
"""

from __future__ import annotations

import numpy as np

from .axes import (matrix_from_quat, quat_conjugate, quat_from_rotvec, quat_make_continuous,
                   quat_multiply, rotvec_from_quat)

#: Gauss-Newton steps of the fit, at most (each one linearises about the last trajectory), and the
#: step (degrees) after which the fit stops: the turns between frames are a few degrees, so the second
#: step is about a hundredth of a degree and the third ten thousandths.
ITERATIONS = 3
STEP_TOLERANCE_DEG = 0.02
#: :func:`_penalty_rows`: an end of a run bends (its last ``END_FRAMES`` bandwidths penalise the change of
#: angular acceleration, not of velocity) where its frames' median worst-direction precision is at least
#: this, in a typical frame's (a tag facing the camera has 0.1; a board of tags, or a tag turned 30
#: deg, about 1).
END_FRAMES = 2.0
END_BEND_PRECISION = 0.5
#: No frame weighs less in any direction than this fraction of a typical frame's worst-measured one, so
#: the spline reaches at most 1/0.25 ** 1/4 = 1.4 bandwidths from a frame. A tag facing the camera at a
#: take's first frame is measured ten times worse than a typical frame; carried by frames that far off
#: the end of a take, a turn's curvature biases it (a noise-free sway's first key by 0.41 deg without
#: the floor, 0.21 with it; on rendered sways the keys are as good either way).
PRECISION_FLOOR = 0.25
#: The second pass of :func:`_fit_twice` reaches this many times as far (0: one pass). On seven rendered
#: sways through frontal (``bench/sway_export.py --clips 7``) the keys measured from the first key were
#: 0.32 deg off (median over the clips; 2 of 7 within 0.3) with one pass, 0.28-0.29 (5 of 7) with a
#: second over 1.5-3 times the bandwidth, 0.30 (4 of 7) over 4.
RESIDUAL_BANDWIDTH = 2.5


def spline_quats(q: np.ndarray, precision: np.ndarray | None, bandwidth_frames: float,
                 weights: np.ndarray | None = None) -> np.ndarray:
    """Rotations smoothed by a precision-weighted smoothing spline (zero phase).

    Parameters
    ----------
    q : (T, 4) float array
        Unit quaternions (w, x, y, z), NaN rows where lost. Each run of finite rows between NaN rows is
        fitted on its own; NaN rows stay NaN, and a run with fewer than two weighted frames (or three
        frames) is returned as it is.
    precision : (T, 3, 3) float array or None
        Each frame's precision (inverse covariance) of its rotation, in the rotation's own axes (a
        perturbation q exp(d)); any common scale. None: the same in every direction and frame.
        Rows that are not finite, or not positive definite, weigh nothing.
    bandwidth_frames : float
        How far the spline reaches, in frames, for a direction measured with the take's typical
        precision in its worst-measured direction (the median over frames of the smallest eigenvalue):
        the penalty is ``bandwidth_frames ** 4`` times that precision (``** 6`` at an end that bends). A
        direction measured n times better is smoothed over n ** -1/4 of it, one measured n times worse
        over n ** 1/4 of it (at most :data:`PRECISION_FLOOR` ** -1/4). <= 0 returns a copy.
    weights : (T,) float array, optional
        Each frame's weight besides its precision, in [0, 1]: a robustness weight
        (:func:`mocap2anim.animation.robust_weights`), so that a frame unlike its neighbours (a take's
        first frame is an I-frame, coded unlike the frames after it) does not pull its key.

    Returns
    -------
    (T, 4) float array
    """
    q = quat_make_continuous(np.asarray(q, np.float64))
    if bandwidth_frames <= 0:
        return q
    T = len(q)
    finite = np.isfinite(q).all(axis=1)
    P = normalised_precision(precision, finite, T)
    if weights is not None:
        P = P * np.clip(np.nan_to_num(np.asarray(weights, np.float64)), 0.0, 1.0)[:, None, None]
    out = q.copy()
    weighted = np.trace(P, axis1=1, axis2=2) > 0
    for start, stop in _runs(finite):
        if stop - start < 3 or weighted[start:stop].sum() < 2:
            continue
        out[start:stop] = _fit_twice(q[start:stop], P[start:stop], float(bandwidth_frames))
    return quat_make_continuous(out)


def _fit_twice(q: np.ndarray, P: np.ndarray, bandwidth_frames: float) -> np.ndarray:
    """:func:`_fit`, then its residuals fitted again (Tukey's twicing) over :data:`RESIDUAL_BANDWIDTH`
    times the bandwidth and put back: what the first fit took off a curve that its penalty would not
    follow (a turn's curvature near an end of the take, where the spline is carried by frames on one
    side) comes back, the noise mostly does not."""
    x = _fit(q, P, bandwidth_frames)
    if RESIDUAL_BANDWIDTH <= 0:
        return x
    z = quat_multiply(quat_conjugate(x), q)                   # each frame's residual, in its own axes
    z = z * np.where(z[:, :1] < 0, -1.0, 1.0)
    return quat_multiply(x, _fit(z, P, RESIDUAL_BANDWIDTH * bandwidth_frames))


def normalised_precision(precision: np.ndarray | None, finite: np.ndarray, T: int) -> np.ndarray:
    """(T, 3, 3) precisions over the median of their smallest eigenvalue, none below
    :data:`PRECISION_FLOOR` in any direction (identity rows for None; zero rows where a precision is
    missing or not positive definite)."""
    if precision is None:
        return np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
    P = np.asarray(precision, np.float64).reshape(T, 3, 3)
    P = 0.5 * (P + P.transpose(0, 2, 1))
    rows = np.flatnonzero(finite & np.isfinite(P).all(axis=(1, 2)))
    w, v = np.linalg.eigh(P[rows])                              # ascending eigenvalues
    keep = w[:, 0] > 0                                          # positive definite
    rows, w, v = rows[keep], w[keep], v[keep]
    if not rows.size:
        return np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
    w = np.maximum(w / float(np.median(w[:, 0])), PRECISION_FLOOR)
    out = np.zeros((T, 3, 3))
    out[rows] = (v * w[:, None, :]) @ v.transpose(0, 2, 1)
    return out


def _runs(finite: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True."""
    edges = np.diff(np.concatenate([[0], finite.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def _penalty_rows(P: np.ndarray, bandwidth_frames: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The penalised differences of one run of n frames (precisions P (n, 3, 3)): (first frame (R,),
    coefficients on the corrections of frames k .. k+3 (R, 4), weights (R,)).

    The change of angular velocity ((1, -2, 1), weight bandwidth^4) everywhere, except at an end whose
    frames are measured well (their median worst-direction precision at least :data:`END_BEND_PRECISION`):
    there, over the last :data:`END_FRAMES` bandwidths, the change of angular acceleration ((-1, 3, -3,
    1), weight bandwidth^6), so that the fit bends there as the frames do (a sway cut off mid-swing) rather
    than go straight. At an end measured badly (a tag facing the camera) it goes straight: a curve
    through one side's noisy frames would swing."""
    n = len(P)
    second = np.arange(n - 2)
    ends = max(2, int(np.ceil(END_FRAMES * bandwidth_frames)))
    worst = np.linalg.eigvalsh(P)[:, 0]
    bend_start = bend_end = False
    if n >= 2 * ends + 6:
        bend_start = bool(np.median(worst[: ends + 3]) >= END_BEND_PRECISION)
        bend_end = bool(np.median(worst[-(ends + 3):]) >= END_BEND_PRECISION)
    third = []
    if bend_start:
        second = second[second >= ends]
        third.append(np.arange(ends))
    if bend_end:
        second = second[second <= n - 3 - ends]
        third.append(np.arange(n - 3 - ends, n - 3))
    k3 = np.concatenate(third) if third else np.zeros(0, int)
    first = np.concatenate([second, k3])
    coeffs = np.concatenate([np.tile([1.0, -2.0, 1.0, 0.0], (len(second), 1)),
                             np.tile([-1.0, 3.0, -3.0, 1.0], (len(k3), 1))])
    weights = np.concatenate([np.full(len(second), float(bandwidth_frames) ** 4),
                              np.full(len(k3), float(bandwidth_frames) ** 6)])
    return first, coeffs, weights


def _fit(meas: np.ndarray, P: np.ndarray, bandwidth_frames: float) -> np.ndarray:
    """(n, 4) the spline through one run of measurements (n, 4) with precisions (n, 3, 3): Gauss-Newton
    on the corrections d_k of the trajectory x_k exp(d_k), from the measurements themselves."""
    n = len(meas)
    x = meas.copy()
    first, coeffs, weights = _penalty_rows(P, bandwidth_frames)
    # A row's coefficients on the turns between frames (g with c_j = g_{j-1} - g_j): (-1, 1, 0) for the
    # change of angular velocity, (1, -2, 1) for the change of acceleration.
    g = -np.cumsum(coeffs[:, :3], axis=1)
    frames = first[:, None] + np.arange(4)[None, :]
    for _ in range(ITERATIONS):
        rel = quat_multiply(quat_conjugate(x), meas)            # x_k^-1 q_k
        e = rotvec_from_quat(rel)                               # (n, 3) residuals, x_k's axes
        A = matrix_from_quat(rel)
        W = A @ P @ A.transpose(0, 2, 1)                        # each precision in x_k's axes
        turns = np.vstack([rotvec_from_quat(quat_multiply(quat_conjugate(x[:-1]), x[1:])), np.zeros((2, 3))])
        b = np.einsum("rj,rjk->rk", g, turns[frames[:, :3]])   # (R, 3) the penalised differences
        # Normal equations (W + D' L D) d = W e - D' L b, L the rows' weights (to first order a turn
        # moves by d_{k+1} - d_k).
        rhs = np.zeros((n + 1, 3))
        rhs[:n] = np.einsum("kij,kj->ki", W, e)
        for j in range(4):
            np.add.at(rhs, np.minimum(frames[:, j], n), -(weights * coeffs[:, j])[:, None] * b)
        d = _solve_banded_system(W, first, coeffs, weights, rhs[:n].ravel()).reshape(n, 3)
        x = quat_multiply(x, quat_from_rotvec(d))
        if np.abs(d).max() < np.deg2rad(STEP_TOLERANCE_DEG):
            break
    return x


def _solve_banded_system(W: np.ndarray, first: np.ndarray, coeffs: np.ndarray, weights: np.ndarray,
                         rhs: np.ndarray) -> np.ndarray:
    """Solve (blockdiag(W) + kron(D' L D, I3)) d = rhs, W (n, 3, 3), D's rows ``coeffs`` (R, 4) on frames
    ``first`` .. ``first`` + 3 weighted by ``weights`` (R,), as a symmetric band: frames k and k+3 are
    nine unknowns apart."""
    n = len(W)
    u = 11
    ab = np.zeros((u + 1, 3 * n))                   # upper form: ab[u + i - j, j] = M[i, j], i <= j
    for i in range(3):                              # each frame's own precision
        for j in range(i, 3):
            ab[u - (j - i), np.arange(n) * 3 + j] += W[:, i, j]
    # D'LD by frames: dtd[off, j] = (D'LD)[j - off, j] (zero-padded past the last frame).
    dtd = np.zeros((4, n + 3))
    for r in range(4):
        for s_ in range(r, 4):
            np.add.at(dtd[s_ - r], first + s_, weights * coeffs[:, r] * coeffs[:, s_])
    for off in range(4):
        for axis in range(3):
            ab[u - 3 * off, np.arange(off, n) * 3 + axis] += dtd[off, off:n]
    ab[u] += 1e-12 * max(1.0, float(ab[u].max()))
    return solve_symmetric_band(ab, rhs)


def solve_symmetric_band(ab: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with M x = rhs for a symmetric positive definite band matrix M in LAPACK's upper form
    (``ab[u + i - j, j] = M[i, j]``, (u + 1, N)): ``scipy.linalg.solveh_banded`` where scipy is
    installed, else :func:`_solve_band_numpy` (the take path needs numpy only: Blender's Python)."""
    try:
        from scipy.linalg import solveh_banded
    except ImportError:
        return _solve_band_numpy(ab, rhs)
    return solveh_banded(ab, rhs, lower=False, check_finite=False)


def _solve_band_numpy(ab: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """:func:`solve_symmetric_band` by a band Cholesky factorisation, column by column in plain Python
    floats (a band this narrow is a few dozen multiply-adds per unknown: numpy's per-call cost would
    be most of the time)."""
    u, N = ab.shape[0] - 1, ab.shape[1]
    # cols[j][d] = M[j + d, j] (lower form), becoming L[j + d, j]; zero-padded past the end.
    lower = np.zeros((N + u, u + 1))
    for d in range(min(u, N - 1) + 1):
        lower[: N - d, d] = ab[u - d, d:]
    cols = lower.tolist()
    for j in range(N):
        c = cols[j]
        root = c[0] ** 0.5
        c[0] = root
        for d in range(1, u + 1):
            c[d] /= root
        for p in range(1, u + 1):              # the trailing band loses column j's outer product
            cp = c[p]
            if cp != 0.0:
                target = cols[j + p]
                for q in range(u + 1 - p):
                    target[q] -= c[p + q] * cp
    y = [float(v) for v in rhs]
    for j in range(N):                          # L y = rhs
        c = cols[j]
        y[j] /= c[0]
        yj = y[j]
        for d in range(1, min(u, N - 1 - j) + 1):
            y[j + d] -= c[d] * yj
    for j in range(N - 1, -1, -1):              # L' x = y
        c = cols[j]
        acc = y[j]
        for d in range(1, min(u, N - 1 - j) + 1):
            acc -= c[d] * y[j + d]
        y[j] = acc / c[0]
    return np.array(y)
