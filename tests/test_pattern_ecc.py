"""Inverse-compositional ECC (mocap2anim.head.pattern_ecc) against pictures whose homography is known.

The pictures are rendered independently of the aligner: the tag's pattern at 8 pixels per template
pixel, warped by the true homography at that resolution and averaged down (``INTER_AREA``), blurred and
noisy, so every pixel is an area sample as a camera's is.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mocap2anim.head.pattern_ecc import PatternModel, align_pattern

CELL, SUPER = 6, 8


def _template(cell: int) -> np.ndarray:
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    return np.pad(cv2.aruco.generateImageMarker(d, 11, 8 * cell), cell, constant_values=255)


def _scene(rng, tilt_deg: float):
    """(picture (W, W) uint8, true homography template px -> picture px, template (S, S))."""
    tpl = _template(CELL)
    hi = _template(CELL * SUPER).astype(np.float32)
    S = tpl.shape[0]
    W = int(1.5 * S + 60)
    a, scale, f = rng.uniform(-0.6, 0.6), rng.uniform(0.8, 1.2), 600.0
    t = np.deg2rad(tilt_deg)
    R = (np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])
         @ np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]))
    c = (S - 1) / 2
    plane = np.array([[scale, 0, -c * scale], [0, scale, -c * scale], [0, 0, 1.0]])
    H = np.diag([f, f, 1.0]) @ np.column_stack([R[:, 0], R[:, 1], [0, 0, f]]) @ plane
    shift = W / 2 + rng.uniform(-0.5, 0.5, 2)
    H = np.array([[1, 0, shift[0]], [0, 1, shift[1]], [0, 0, 1]]) @ (H / H[2, 2])
    # Pixel centre i at low resolution is (i + 0.5) * SUPER - 0.5 at high resolution (both images).
    up = np.array([[SUPER, 0, (SUPER - 1) / 2], [0, SUPER, (SUPER - 1) / 2], [0, 0, 1.0]])
    big = cv2.warpPerspective(hi, up @ H @ np.linalg.inv(up), (W * SUPER, W * SUPER), flags=cv2.INTER_LINEAR,
                              borderValue=130)
    img = cv2.resize(big, (W, W), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.6) * rng.uniform(0.5, 1.0) + rng.uniform(0, 60)
    img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
    return img, H, tpl


def _corner_errors(H_est: np.ndarray, H_true: np.ndarray, S: int) -> np.ndarray:
    corners = np.array([[[CELL - 0.5] * 2, [S - CELL - 0.5, CELL - 0.5], [S - CELL - 0.5] * 2,
                         [CELL - 0.5, S - CELL - 0.5]]])
    return np.linalg.norm(cv2.perspectiveTransform(corners, H_est)[0]
                          - cv2.perspectiveTransform(corners, H_true)[0], axis=1)


@pytest.mark.parametrize("tilt_deg, median_px", [(0.0, 0.04), (45.0, 0.065)])
def test_the_pattern_is_aligned_to_a_tenth_of_a_pixel(tilt_deg, median_px):
    """From a start 1 px and a little perspective off, the marker's corners land within a tenth of a
    pixel of the truth (measured: 0.026 px median frontal, 0.043 at 45 deg; the picture smoothed in its
    own pixels before the warp: 0.055 and 0.085, and OpenCV's forward-additive ``findTransformECC``
    from the same starts: 0.15 and 0.15, both of which fail this test)."""
    rng = np.random.default_rng(3)
    errors = []
    model = None
    for _ in range(20):
        img, H, tpl = _scene(rng, tilt_deg)
        model = model or PatternModel.of(tpl, 5)
        start = H.copy()
        start[:2, 2] += rng.choice([-1, 1], 2) * rng.uniform(0.7, 1.2, 2)
        start[2, :2] += rng.uniform(-3e-4, 3e-4, 2)
        found = align_pattern(model, img, start)
        assert found is not None
        correlation, H_est = found
        assert correlation > 0.95
        errors.append(_corner_errors(H_est, H, tpl.shape[0]))
        assert _corner_errors(start, H, tpl.shape[0]).max() > 0.5      # the start was off
    errors = np.concatenate(errors)
    assert np.median(errors) < median_px and errors.max() < 4 * median_px, (np.median(errors), errors.max())


def test_a_picture_without_the_pattern_is_not_aligned_to_it():
    """Noise, or the pattern's negative, does not correlate: no alignment (None) or a low correlation,
    which the caller refuses."""
    rng = np.random.default_rng(4)
    img, H, tpl = _scene(rng, 0.0)
    model = PatternModel.of(tpl, 5)
    found = align_pattern(model, 255 - img, H)
    assert found is None or found[0] < 0.3
    noise = rng.integers(0, 255, img.shape).astype(np.uint8)
    found = align_pattern(model, noise, H)
    assert found is None or found[0] < 0.3
