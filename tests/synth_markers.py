"""Rendered head-rig sequences with known ground truth, for the segmenter and the 3-marker tracker.

Shaded spheres of the seed's 38 mm (ray-cast per pixel, 4 samples a pixel), on a cluttered
background, with motion blur (3 sub-frame positions averaged), a lighting change across the clip and
sensor noise, for each of the three segmentation modes:

- ``colour``: fluorescent-orange spheres on a colourful cluttered scene (including red and yellow
  objects near orange in hue, and orange specks too small to be markers);
- ``intensity``: a camera set to near-binary grey: dark scene, bright retro-reflective spheres,
  bright specks and one large bright lamp above the area bound;
- ``uv``: a dark UV-lit scene: glowing orange spheres, dim blue glow on the background.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mocap2anim.axes import matrix_from_quat, quat_multiply, quat_from_axis_angle
from mocap2anim.camera import Camera
from mocap2anim.head.three_point import HeadRig

WIDTH, HEIGHT = 640, 480
CAMERA = Camera(WIDTH, HEIGHT, 900.0, 900.0, 319.5, 239.5)
RIG = HeadRig(0.6, 0.3)
RADIUS_M = 0.019
ORANGE_BGR = np.array([20.0, 110.0, 255.0])


@dataclass
class MarkerClip:
    frames: list[np.ndarray]
    quat_wxyz: np.ndarray        # (T, 4) head rotation truth (camera frame)
    translation_m: np.ndarray    # (T, 3)
    points_px: np.ndarray        # (T, 3, 2) projected sphere centres: left, right, front
    euler_deg: np.ndarray        # (T, 3)


def head_path(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Yaw +-30, pitch +-20, roll +-30 deg, smooth and varied; translation around 2 m."""
    rng = np.random.default_rng(seed)
    u = np.linspace(0, 1, n)
    ph = rng.uniform(0, 2 * np.pi, 6)
    yaw = 30 * np.sin(2 * np.pi * 3.1 * u + ph[0]) * (0.7 + 0.3 * np.sin(2 * np.pi * 0.5 * u + ph[1]))
    pitch = 20 * np.sin(2 * np.pi * 2.3 * u + ph[2]) * (0.7 + 0.3 * np.cos(2 * np.pi * 0.7 * u + ph[3]))
    roll = 30 * np.sin(2 * np.pi * 1.7 * u + ph[4])
    qy = quat_from_axis_angle(np.array([0, 1.0, 0]), np.deg2rad(yaw))
    qx = quat_from_axis_angle(np.array([1.0, 0, 0]), np.deg2rad(pitch))
    qz = quat_from_axis_angle(np.array([0, 0, 1.0]), np.deg2rad(roll))
    q = quat_multiply(qy, quat_multiply(qx, qz))
    t = np.column_stack([0.05 * np.sin(2 * np.pi * 1.1 * u + ph[5]), 0.03 * np.sin(2 * np.pi * 0.9 * u),
                         2.0 + 0.1 * np.sin(2 * np.pi * 0.6 * u)])
    return q, t


def _orange_like(bgr: np.ndarray) -> bool:
    h, s_, _ = cv2.cvtColor(np.uint8([[bgr]]), cv2.COLOR_BGR2HSV)[0, 0]
    return abs(int(h) - 12) <= 10 and s_ > 60


def _scene(mode: str, rng) -> np.ndarray:
    img = np.zeros((HEIGHT, WIDTH, 3), np.float32)
    if mode == "colour":
        img[:] = (120, 130, 125)
        for _ in range(60):
            colour = rng.uniform(30, 230, 3)
            while _orange_like(colour):     # the seed's set-up: no other orange objects in view
                colour = rng.uniform(30, 230, 3)
            if rng.random() < 0.25:   # near orange: red and yellow objects, a separate hue
                colour = np.array([40, 40, 220]) if rng.random() < 0.5 else np.array([40, 210, 230])
            centre = (int(rng.uniform(0, WIDTH)), int(rng.uniform(0, HEIGHT)))
            if rng.random() < 0.5:
                cv2.rectangle(img, centre,
                              (centre[0] + int(rng.uniform(10, 90)), centre[1] + int(rng.uniform(10, 90))),
                              colour.tolist(), -1)
            else:
                cv2.circle(img, centre, int(rng.uniform(5, 40)), colour.tolist(), -1)
        for _ in range(40):             # orange specks below the erosion size
            x, y = int(rng.uniform(0, WIDTH - 2)), int(rng.uniform(0, HEIGHT - 2))
            img[y:y + 2, x:x + 1] = ORANGE_BGR
        img = cv2.GaussianBlur(img, (0, 0), 1.0)
    elif mode == "intensity":
        img[:] = 18
        img += cv2.GaussianBlur(rng.uniform(0, 30, (HEIGHT, WIDTH, 1)).astype(np.float32), (0, 0), 4)[...,
                                                                                                      None]
        for _ in range(30):             # glints on teeth, eyes, skin: 1-2 px
            x, y = int(rng.uniform(0, WIDTH - 2)), int(rng.uniform(0, HEIGHT - 2))
            img[y:y + int(rng.integers(1, 3)), x:x + 1] = 250
        cv2.circle(img, (560, 60), 45, (255, 255, 255), -1)    # a lamp: far above the marker area
    else:  # uv
        img[:] = 6
        glow = cv2.GaussianBlur(rng.uniform(0, 60, (HEIGHT // 8, WIDTH // 8)).astype(np.float32), (0, 0), 2)
        glow = cv2.resize(glow, (WIDTH, HEIGHT))
        img += glow[..., None] * np.array([0.9, 0.25, 0.15], np.float32)   # bluish UV spill
    return img


def _sphere_layer(centre_m: np.ndarray, colour: np.ndarray, mode: str):
    """Colour and coverage of one shaded sphere over its bounding box."""
    f = CAMERA.fx
    c = CAMERA.matrix @ centre_m
    u, v = c[:2] / c[2]
    r_px = f * RADIUS_M / centre_m[2]
    half = int(np.ceil(r_px * 1.3)) + 2
    x0, y0 = int(u) - half, int(v) - half
    size = 2 * half + 1
    offsets = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])
    ys, xs = np.mgrid[y0:y0 + size, x0:x0 + size].astype(np.float64)
    colour_acc = np.zeros((size, size, 3))
    cover = np.zeros((size, size))
    light = np.array([-0.4, -0.6, -0.7])
    light /= np.linalg.norm(light)
    for dx, dy in offsets:
        d = np.stack([(xs + dx - CAMERA.cx) / f, (ys + dy - CAMERA.cy) / f, np.ones_like(xs)], -1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        b = d @ centre_m
        disc = b * b - centre_m @ centre_m + RADIUS_M ** 2
        hit = disc >= 0
        s = b - np.sqrt(np.where(hit, disc, 0))
        n = (s[..., None] * d - centre_m) / RADIUS_M
        lambert = np.clip(n @ light, 0, 1)
        if mode == "intensity":
            shade = 0.92 + 0.08 * lambert        # retro-reflective: bright all over
        elif mode == "uv":
            shade = 0.75 + 0.25 * lambert         # fluorescence: glows, little shading
        else:
            shade = 0.45 + 0.55 * lambert
        spec = np.clip(np.sum((light - 2 * (n @ light)[..., None] * n) * d, axis=-1), 0, 1) ** 30
        col = colour * shade[..., None] + 40 * spec[..., None] * (mode == "colour")
        colour_acc += np.where(hit[..., None], col, 0)
        cover += hit
    return x0, y0, colour_acc / np.maximum(cover, 1)[..., None], cover / 4


def render_markers(n: int = 1000, mode: str = "colour", seed: int = 1, dt_s: float = 1 / 30) -> MarkerClip:
    rng = np.random.default_rng(seed)
    quats, trans = head_path(n + 2, seed)
    scene = _scene(mode, rng)
    colour = {"colour": ORANGE_BGR, "intensity": np.array([255.0, 255, 255]),
              "uv": np.array([40.0, 150, 255])}[mode]
    frames, points = [], []
    for k in range(1, n + 1):
        img = scene.copy()
        gain = 0.75 + 0.45 * (k / n)          # lighting change across the clip
        layers = []
        for sub in (-1 / 3, 0, 1 / 3):         # motion blur: three positions within the exposure
            qa, qb = (quats[k], quats[k + 1]) if sub >= 0 else (quats[k], quats[k - 1])
            w = abs(sub)
            q = (1 - w) * qa + w * qb
            q /= np.linalg.norm(q)
            tr = (1 - w) * trans[k] + w * (trans[k + 1] if sub >= 0 else trans[k - 1])
            R = matrix_from_quat(q)
            layers.append(RIG.points_m @ R.T + tr)
        acc = np.zeros_like(img)
        for centres in layers:
            layer = img.copy()
            for centre in sorted(centres, key=lambda c: -c[2]):          # far to near
                x0, y0, col, cov = _sphere_layer(centre, colour, mode)
                h, w = cov.shape
                ys, xs = slice(max(y0, 0), min(y0 + h, HEIGHT)), slice(max(x0, 0), min(x0 + w, WIDTH))
                sub_c = col[ys.start - y0:ys.stop - y0, xs.start - x0:xs.stop - x0]
                sub_a = cov[ys.start - y0:ys.stop - y0, xs.start - x0:xs.stop - x0, None]
                layer[ys, xs] = layer[ys, xs] * (1 - sub_a) + sub_c * sub_a
            acc += layer / 3
        img = acc * gain + rng.normal(0, 3.0, acc.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
        cam = RIG.points_m @ matrix_from_quat(quats[k]).T + trans[k]
        proj = cam @ CAMERA.matrix.T
        points.append(proj[:, :2] / proj[:, 2:])
    from mocap2anim.axes import euler_seed_from_quat

    q = quats[1:n + 1]
    return MarkerClip(frames, q, trans[1:n + 1], np.array(points), euler_seed_from_quat(q))
