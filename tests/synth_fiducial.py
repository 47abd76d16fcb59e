"""Rendered square-fiducial sequences with known pose (ground truth for the fiducial tracker).

A real marker image (OpenCV's AprilTag 36h11) with a white quiet zone is warped in perspective onto a
textured background, rendered at 2x and averaged down (as a sensor integrates), then blurred along
the motion, lit with a gain that changes across the clip and a gradient, and given sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mocap2anim.axes import matrix_from_quat, quat_multiply, quat_from_axis_angle
from mocap2anim.camera import Camera
from mocap2anim.head.fiducial import MARKER_TO_HEAD, aruco_dictionary

WIDTH, HEIGHT = 640, 480
CAMERA = Camera(WIDTH, HEIGHT, 620.0, 620.0, 319.5, 239.5)


@dataclass
class FiducialClip:
    frames: list[np.ndarray]       # BGR uint8
    quat_wxyz: np.ndarray          # (T, 4) head rotation truth
    translation_m: np.ndarray      # (T, 3)
    width_px: np.ndarray           # (T,) apparent marker width (max side, px)
    marker_size_m: float
    marker_id: int


def head_rotation(yaw_deg, pitch_deg, roll_deg) -> np.ndarray:
    """Head rotation in camera axes: roll about z (view axis), then pitch about x, then yaw about y."""
    qy = quat_from_axis_angle(np.array([0, 1.0, 0]), np.deg2rad(yaw_deg))
    qx = quat_from_axis_angle(np.array([1.0, 0, 0]), np.deg2rad(pitch_deg))
    qz = quat_from_axis_angle(np.array([0, 0, 1.0]), np.deg2rad(roll_deg))
    return quat_multiply(qy, quat_multiply(qx, qz))


def pose_path(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Yaw +-50, pitch +-40, roll +-180 deg, with near-frontal stretches; translation in metres."""
    u = np.linspace(0, 1, n)
    envelope = np.clip(np.abs(np.sin(np.pi * 3 * u)) * 1.4, 0, 1)        # returns to frontal 4 times
    yaw = 50 * np.sin(2 * np.pi * 2.0 * u) * envelope
    pitch = 40 * np.sin(2 * np.pi * 1.3 * u + 0.7) * envelope
    roll = 180 * np.sin(2 * np.pi * 0.5 * u)
    q = np.array([head_rotation(a, b, c) for a, b, c in zip(yaw, pitch, roll)])
    t = np.column_stack([0.04 * np.sin(2 * np.pi * u), 0.03 * np.cos(2 * np.pi * 1.5 * u),
                         0.42 + 0.06 * np.sin(2 * np.pi * 0.7 * u)])
    return q, t


def marker_texture(marker_id: int, pixels: int = 320) -> tuple[np.ndarray, float]:
    """Marker with a white quiet zone; returns the texture and the black square's side in texels."""
    tag = cv2.aruco.generateImageMarker(aruco_dictionary("apriltag_36h11"), marker_id, pixels)
    margin = pixels // 4
    tex = np.full((pixels + 2 * margin, pixels + 2 * margin), 255, np.uint8)
    tex[margin:margin + pixels, margin:margin + pixels] = tag
    return tex, margin


def background(rng) -> np.ndarray:
    noise = rng.integers(0, 255, (HEIGHT * 2 // 8, WIDTH * 2 // 8, 3), dtype=np.uint8)
    bg = cv2.resize(noise, (WIDTH * 2, HEIGHT * 2), interpolation=cv2.INTER_CUBIC)
    bg = cv2.GaussianBlur(bg, (0, 0), 6)
    y, x = np.mgrid[0:HEIGHT * 2, 0:WIDTH * 2]
    stripes = (40 * np.sin(x / 23.0) * np.cos(y / 31.0)).astype(np.int16)
    return np.clip(bg.astype(np.int16) * 0.6 + 60 + stripes[..., None], 0, 255).astype(np.uint8)


def render_clip(n: int = 300, seed: int = 4, marker_size_m: float = 0.07, marker_id: int = 7,
                noise_sigma: float = 3.0) -> FiducialClip:
    rng = np.random.default_rng(seed)
    quats, trans = pose_path(n)
    tex, margin = marker_texture(marker_id)
    side = tex.shape[0] - 2 * margin
    texel_m = marker_size_m / side
    K2 = CAMERA.matrix.copy()
    K2[:2] *= 2
    K2[0, 2] = (CAMERA.cx + 0.5) * 2 - 0.5
    K2[1, 2] = (CAMERA.cy + 0.5) * 2 - 0.5
    bg = background(rng)
    frames, widths = [], []
    prev_corners = None
    for k in range(n):
        R_marker = matrix_from_quat(quats[k]) @ MARKER_TO_HEAD
        # Texture edge coordinates (pixel centres at integers, so edges at -0.5 and N-0.5) -> marker plane.
        N = tex.shape[0]
        tex_pts = np.array([[-0.5, -0.5], [N - 0.5, -0.5], [N - 0.5, N - 0.5], [-0.5, N - 0.5]])
        plane = np.column_stack([(tex_pts[:, 0] + 0.5 - N / 2) * texel_m, -(tex_pts[:, 1] + 0.5 - N / 2)
                                 * texel_m,
                                 np.zeros(4)])
        cam = plane @ R_marker.T + trans[k]
        img_pts = (cam @ K2.T)
        img_pts = img_pts[:, :2] / img_pts[:, 2:]
        H = cv2.getPerspectiveTransform(tex_pts.astype(np.float32), img_pts.astype(np.float32))
        warped = cv2.warpPerspective(tex, H, (WIDTH * 2, HEIGHT * 2), flags=cv2.INTER_LINEAR, borderValue=0)
        mask = cv2.warpPerspective(np.full_like(tex, 255), H, (WIDTH * 2, HEIGHT
                                                               * 2), flags=cv2.INTER_LINEAR) / 255.0
        img = bg * (1 - mask[..., None]) + warped[..., None] * mask[..., None]
        img = cv2.resize(img.astype(np.float32), (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
        # Square corners in the output image for the width measure and the blur direction.
        h = marker_size_m / 2
        sq = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]]) @ R_marker.T + trans[k]
        corners = (sq @ CAMERA.matrix.T)
        corners = corners[:, :2] / corners[:, 2:]
        widths.append(max(np.linalg.norm(np.roll(corners, -1, 0) - corners, axis=1)))
        if prev_corners is not None:     # motion blur along the marker's motion since the last frame
            d = (corners - prev_corners).mean(axis=0) * 0.5
            length = int(min(7, round(np.hypot(*d))))
            if length >= 2:
                kern = np.zeros((length * 2 + 1, length * 2 + 1), np.float32)
                cv2.line(kern, (length - int(d[0] / 2), length - int(d[1] / 2)),
                         (length + int(d[0] / 2), length + int(d[1] / 2)), 1.0, 1)
                kern /= kern.sum()
                img = cv2.filter2D(img, -1, kern)
        prev_corners = corners
        gain = 0.65 + 0.5 * k / max(n - 1, 1)                         # lighting change across the clip
        ramp = np.linspace(0.85, 1.1, WIDTH, dtype=np.float32)[None, :, None]
        img = img * gain * ramp + rng.normal(0, noise_sigma, img.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return FiducialClip(frames, quats, trans, np.array(widths), marker_size_m, marker_id)


def band_picture(board, q_head: np.ndarray, t: np.ndarray, rng) -> np.ndarray:
    """A board of tags (:class:`mocap2anim.head.tag_board.TagBoard`) in pose (head rotation ``q_head``,
    board origin ``t``) on the textured background, each tag warped in perspective (its picture is the
    homography of its four projected corners), at 2x and averaged down, with noise; BGR uint8."""
    dictionary = aruco_dictionary(board.dictionary)
    K2 = CAMERA.matrix.copy()
    K2[:2] *= 2
    K2[0, 2], K2[1, 2] = (CAMERA.cx + 0.5) * 2 - 0.5, (CAMERA.cy + 0.5) * 2 - 0.5
    R = matrix_from_quat(q_head) @ MARKER_TO_HEAD            # board frame -> camera
    img = background(rng).astype(np.float64)
    cells = dictionary.markerSize + 2
    for marker_id, corners in zip(board.ids, board.corners_m):
        tag = cv2.aruco.generateImageMarker(dictionary, marker_id, cells * 20)
        tag = np.pad(tag, 20, constant_values=255)
        n = tag.shape[0]
        # The tag image's outer edges in the board frame: the square grown by the quiet zone.
        c = corners.mean(axis=0)
        grown = c + (corners - c) * n / (cells * 20)
        cam = grown @ R.T + t
        px = cam @ K2.T
        px = (px[:, :2] / px[:, 2:]).astype(np.float32)
        edges = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
        H = cv2.getPerspectiveTransform(edges, px)
        warped = cv2.warpPerspective(tag, H, (WIDTH * 2, HEIGHT * 2), flags=cv2.INTER_AREA)
        mask = cv2.warpPerspective(np.full_like(tag, 255), H, (WIDTH * 2, HEIGHT * 2)) / 255.0
        img = img * (1 - mask[..., None]) + warped[..., None] * mask[..., None]
    img = cv2.resize(img.astype(np.float32), (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    return np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
