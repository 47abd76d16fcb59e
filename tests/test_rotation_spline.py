"""The precision-weighted smoothing spline on rotations (``mocap2anim.rotation_spline``).

The noisy material is measured, not modelled: a 30 mm tag's corners are projected through a pinhole
camera along a sway through frontal, given pixel noise, and posed by OpenCV's IPPE solver; each frame's
precision is the fiducial tracker's own (``rotation_precision``) at the pose it measured. The end-to-end
case (rendered, compressed, tracked and exported) is ``tests/test_render3d.py``'s sway."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from mocap2anim.animation import robust_weights, smooth_quats  # noqa: E402
from mocap2anim.axes import (quat_angle_between, quat_conjugate, quat_from_matrix, quat_from_rotvec,  # noqa: E402
                             quat_multiply)
from mocap2anim.head.fiducial import MARKER_TO_HEAD, rotation_precision  # noqa: E402
from mocap2anim.head.tag_board import square_corners  # noqa: E402
from mocap2anim.rotation_spline import spline_quats  # noqa: E402

K = np.array([[900.0, 0, 320], [0, 900, 240], [0, 0, 1]])
TAG = square_corners(0.03)
CENTRE = np.array([0.01, -0.08, 0.55])


def _sway(seed: int, n: int = 72, fps: float = 24.0, noise_px: float = 0.06):
    """A tag swaying +-35 deg in yaw (2.4 s period) through frontal at t = 0: (true quats (n, 4),
    measured quats (n, 4), precisions (n, 3, 3)). The measured pose is the IPPE solution nearer the
    truth (the branch choice is :func:`choose_branches`'s business, not the smoother's)."""
    rng = np.random.default_rng(seed)
    yaw = np.deg2rad(35.0) * np.sin(2 * np.pi * (np.arange(n) / fps) / 2.4)
    truth, measured, precision = [], [], []
    for y in yaw:
        R_tag = cv2.Rodrigues(np.array([0.0, y, 0.0]))[0] @ MARKER_TO_HEAD      # facing the camera at 0
        q_true = quat_from_matrix(R_tag @ MARKER_TO_HEAD)
        X = TAG @ R_tag.T + CENTRE
        corners = X[:, :2] / X[:, 2:] * K[0, 0] + K[:2, 2] + rng.normal(0, noise_px, (4, 2))
        _, rvecs, tvecs, _ = cv2.solvePnPGeneric(TAG, corners, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        poses = [(quat_from_matrix(cv2.Rodrigues(r)[0] @ MARKER_TO_HEAD), np.ravel(t), cv2.Rodrigues(r)[0])
                 for r, t in zip(rvecs, tvecs)]
        q, t, R_solved = min(poses, key=lambda p: quat_angle_between(p[0], q_true))
        q = q if np.dot(q, q_true) >= 0 else -q
        truth.append(q_true)
        measured.append(q)
        precision.append(rotation_precision(TAG, R_solved, t, K))
    return np.array(truth), np.array(measured), np.array(precision)


def _errors_deg(q: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.rad2deg(quat_angle_between(q, truth))


def test_the_precision_is_the_covariance_ippe_poses_scatter_with():
    """Corners with 0.1 px of noise, posed 3,000 times by IPPE at 0, 10 and 35 deg of yaw: the rotation's
    spread per axis is the one the precision predicts (within 10 %): a tag facing the camera is
    measured ten times worse about the axes in its plane than about its normal."""
    rng = np.random.default_rng(3)
    for yaw_deg in (0.0, 10.0, 35.0):
        R_tag = cv2.Rodrigues(np.array([0.0, np.deg2rad(yaw_deg), 0.0]))[0] @ MARKER_TO_HEAD
        q_true = quat_from_matrix(R_tag @ MARKER_TO_HEAD)
        X = TAG @ R_tag.T + CENTRE
        image = X[:, :2] / X[:, 2:] * K[0, 0] + K[:2, 2]
        offsets = []
        for _ in range(3000):
            _, rvecs, _, _ = cv2.solvePnPGeneric(TAG, image + rng.normal(0, 0.1, image.shape), K, None,
                                                 flags=cv2.SOLVEPNP_IPPE_SQUARE)
            qs = [quat_from_matrix(cv2.Rodrigues(r)[0] @ MARKER_TO_HEAD) for r in rvecs]
            q = min(qs, key=lambda c: quat_angle_between(c, q_true))
            off = quat_multiply(quat_conjugate(q_true), q)
            off = off if off[0] >= 0 else -off
            offsets.append(2 * off[1:])                           # the rotation vector, small angles
        measured = np.sqrt(np.diag(np.cov(np.array(offsets).T)))
        predicted = np.sqrt(np.diag(np.linalg.inv(rotation_precision(TAG, R_tag, CENTRE, K))) * 0.1 ** 2)
        np.testing.assert_allclose(measured, predicted, rtol=0.1)
        if yaw_deg == 0.0:
            assert predicted[:2].min() > 8 * predicted[2], predicted


def test_a_steady_turn_is_kept_exactly_to_the_ends():
    """A turn at constant angular velocity is what the spline does not penalise: kept to the first
    and last key, whatever the precisions."""
    rng = np.random.default_rng(1)
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    step = quat_from_rotvec(axis * np.deg2rad(3.0))
    q = [quat_from_rotvec(np.array([0.2, 0.1, -0.4]))]
    for _ in range(59):
        q.append(quat_multiply(q[-1], step))
    q = np.array(q)
    half = rng.normal(size=(60, 3, 3))
    out = spline_quats(q, half @ half.transpose(0, 2, 1), 3.0)
    assert _errors_deg(out, q).max() < 1e-6


def test_a_sway_through_frontal_is_smoothed_where_it_was_measured_badly():
    """Eight measured sways: the spline weighted by each frame's precision against the raw frames,
    the local-quadratic smoother used before it and the spline told the wrong precisions (each
    frame's badly measured axes swapped with its well measured one)."""
    runs = [_sway(seed) for seed in range(8)]

    def spline(q, p):
        return spline_quats(q, p, 1.2, robust_weights(q, 1.2, precision=p))

    stats = {}
    for name, smooth in (("raw", lambda q, p: q),
                         ("local quadratic", lambda q, p: smooth_quats(q, 1.2, robust=True)),
                         ("spline", spline),
                         ("wrong precisions", lambda q, p: spline(q, SWAP @ p @ SWAP.T))):
        errs = [_errors_deg(smooth(q, p), truth) for truth, q, p in runs]
        stats[name] = (np.median([np.median(e) for e in errs]), np.median([e.max() for e in errs]))
    print({k: tuple(round(float(x), 3) for x in v) for k, v in stats.items()})
    # Measured (median over the sways of the median / worst key): raw 0.28 / 1.36 deg, local quadratic
    # 0.17 / 0.98, spline 0.13 / 0.67 (0.13 / 0.73 with its first pass alone), wrong precisions 0.17 / 1.04.
    assert stats["spline"][0] < 0.6 * stats["raw"][0] and stats["spline"][1] < 0.7 * stats["raw"][1]
    assert stats["spline"][1] < 0.85 * stats["local quadratic"][1]
    assert stats["spline"][0] < 0.9 * stats["wrong precisions"][0]
    assert stats["spline"][1] < 0.85 * stats["wrong precisions"][1]


#: Turns each frame's precision so that the axis it is measured best about (the tag's normal, z)
#: becomes one in its plane (x), and back.
SWAP = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])


def test_a_sway_is_followed_without_lag_or_flattening():
    """Noise-free, the spline leaves the sway where it is: its peaks and its crossing of frontal within
    hundredths of a degree, its first key (facing the camera, the least well measured frame, at the
    end of the take) within 0.17 (measured 0.12 deg; 0.21 with the spline's first pass alone and 0.41
    without ``PRECISION_FLOOR`` too: the price of reaching past the end's badly measured frames)."""
    truth, _, precision = _sway(0, noise_px=0.0)
    weights = robust_weights(truth, 1.2, precision=precision)
    err = _errors_deg(spline_quats(truth, precision, 1.2, weights=weights), truth)
    assert err.max() < 0.17 and np.median(err) < 0.02, (err.max(), np.median(err))
    assert weights.min() > 0.9, weights.min()


def test_lost_frames_stay_lost_and_split_the_take():
    """NaN rows stay NaN; each run between them is fitted alone, and a run too short for a fit is
    left as it was."""
    truth, measured, precision = _sway(2)
    q = measured.copy()
    q[30:33] = np.nan
    q[34:36] = np.nan                      # frame 33 alone between gaps
    out = spline_quats(q, precision, 1.2)
    assert np.isnan(out[30:33]).all() and np.isnan(out[34:36]).all()
    np.testing.assert_array_equal(out[33], q[33])
    turned = q.copy()
    turned[36:] = quat_multiply(turned[36:], quat_from_rotvec(np.array([0.0, 0.5, 0.0])))
    again = spline_quats(turned, precision, 1.2)
    np.testing.assert_array_equal(again[:36], out[:36])        # nothing after a gap reaches before it
    assert not np.allclose(out[:30], measured[:30])


@pytest.mark.parametrize("bandwidth", [0.0, -1.0])
def test_no_bandwidth_returns_the_rotations(bandwidth):
    _, measured, precision = _sway(4, n=10)
    np.testing.assert_array_equal(spline_quats(measured, precision, bandwidth), measured)


def test_a_first_frame_unlike_the_others_does_not_pull_its_key():
    """A head held still facing the camera (each frame's noise as its precision has it, 0.02 deg rms
    in tilt), its first frame 0.9 deg off in tilt (the demo's I-frame): weighed by its robustness
    (``animation.robust_weights``, as the export path does), it is keyed where the other frames are."""
    rng = np.random.default_rng(6)
    still = np.tile([1.0, 0, 0, 0], (40, 1))
    precision = rotation_precision(TAG, MARKER_TO_HEAD, CENTRE, K)           # facing the camera
    cov = np.linalg.inv(precision)
    cov *= np.deg2rad(0.02) ** 2 / np.linalg.eigvalsh(cov)[-1]
    q = quat_from_rotvec(rng.multivariate_normal(np.zeros(3), cov, 40))
    q[0] = quat_multiply(q[0], quat_from_rotvec(np.deg2rad([0.9, 0.0, 0.0])))
    prec = np.repeat(precision[None], 40, axis=0)
    plain = _errors_deg(spline_quats(q, prec, 1.2), still)
    robust = _errors_deg(spline_quats(q, prec, 1.2, weights=robust_weights(q, 1.2, precision=prec)), still)
    assert plain[0] > 0.3, plain[:3]
    assert robust[0] < 0.1, robust[:3]


def test_without_scipy_the_spline_is_the_same(monkeypatch):
    """Blender's Python has numpy and no scipy: the band solver's numpy fallback gives the same keys."""
    truth, measured, precision = _sway(7, n=50)
    with_scipy = spline_quats(measured, precision, 1.2)
    monkeypatch.setitem(sys.modules, "scipy.linalg", None)            # import scipy.linalg fails
    without = spline_quats(measured, precision, 1.2)
    np.testing.assert_allclose(without, with_scipy, atol=1e-10)
    assert _errors_deg(with_scipy, measured).max() > 0.05            # the fit did something


@pytest.mark.parametrize("n", [1, 4, 9, 40])
def test_the_numpy_band_solver_solves_the_system(n):
    from mocap2anim.rotation_spline import _solve_band_numpy

    rng = np.random.default_rng(n)
    u = 8
    M = np.eye(n) * 20.0
    for d in range(1, min(u, n - 1) + 1):
        v = rng.normal(size=n - d)
        M += np.diag(v, d) + np.diag(v, -d)
    ab = np.zeros((u + 1, n))
    for d in range(min(u, n - 1) + 1):
        ab[u - d, d:] = np.diag(M, d)
    b = rng.normal(size=n)
    np.testing.assert_allclose(_solve_band_numpy(ab, b), np.linalg.solve(M, b), atol=1e-12)


def test_a_well_measured_take_cut_off_mid_swing_keeps_its_last_key(monkeypatch):
    """A sway that ends mid-swing (its last frame 35 deg out and turning back hard), measured equally
    well in every direction (a board of tags): the fit bends at that end as the frames do. Without the
    bend (the change of angular velocity penalised up to the end) the last key is cut short."""
    from mocap2anim import rotation_spline

    truth, _, _ = _sway(0, n=72, noise_px=0.0)
    bent = _errors_deg(spline_quats(truth, None, 1.2), truth)
    monkeypatch.setattr(rotation_spline, "END_BEND_PRECISION", np.inf)
    straight = _errors_deg(spline_quats(truth, None, 1.2), truth)
    # Measured: bent 0.07 deg at worst, straight 0.26 at the last key (0.09 and 0.31 without the
    # spline's second pass).
    assert bent.max() < 0.12, bent[-3:]
    assert straight[-1] > 0.2 and straight[-1] > 3 * bent.max(), straight[-3:]
