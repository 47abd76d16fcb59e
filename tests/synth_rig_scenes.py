"""The seed's three-marker head rig filmed in real places: 3D renders (``raycast``) on real photographs.

Each condition is a short clip at 720x576 with its truth (head rotation and translation, the projected
marker centres and whether each is visible). The photographs ship with scikit-image; the hard parts
are what a real room has: skin and orange fur in the picture, an orange ball and a red cup moving
through the view in 3D, a hand over a marker, the light dipping by half, motion blur, markers merging
under extreme yaw, and a lens whose distortion the calibration gets close to but not exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from mocap2anim.axes import matrix_from_quat, quat_from_axis_angle, quat_multiply
from mocap2anim.camera import Camera
from mocap2anim.head.three_point import HeadRig
from raycast import Ellipsoid, Lens, Sphere, project, render, visible_centres
from synth_markers import head_path

WIDTH, HEIGHT = 720, 576
F_PX = 950.0
RIG = HeadRig(0.6, 0.3)
RADIUS_M = 0.019
#: Fluorescent orange: a saturated albedo that also glows (fluorescence does not follow the light).
MARKER = dict(albedo=(1.0, 0.22, 0.02), glow=0.45, specular=0.6, shininess=60.0)
SKIN = (0.62, 0.36, 0.25)
CONDITIONS = ("easy", "clutter", "skin", "orange_ball", "dip", "blur", "hand", "merge", "distortion")


@dataclass
class RigClip:
    condition: str
    frames: list[np.ndarray]
    quat_wxyz: np.ndarray          # (T, 4) head rotation in the camera frame
    translation_m: np.ndarray      # (T, 3)
    points_px: np.ndarray          # (T, 3, 2) left, right, front centres, through the lens
    visible: np.ndarray            # (T, 3) nothing in front of the centre, inside the image
    apart: np.ndarray              # (T,) the three projected spheres do not touch
    camera: Camera                 # what the tracker is told (close to the lens, not always equal)
    lens: Lens = field(repr=False)


def _photo(name: str) -> np.ndarray:
    import skimage.data

    rgb = getattr(skimage.data, name)()
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[..., None], 3, axis=2)
    return cv2.cvtColor(rgb[..., :3], cv2.COLOR_RGB2BGR)


def _backgrounds(name: str, n: int, pan_px: int = 60) -> list[np.ndarray]:
    """The photograph scaled to cover the frame, panning slowly (the scene moves, as with a hand-held
    camera)."""
    photo = _photo(name)
    h, w = photo.shape[:2]
    s = max((WIDTH + pan_px) / w, (HEIGHT + pan_px) / h)
    big = cv2.resize(photo, (int(np.ceil(w * s)), int(np.ceil(h * s))), interpolation=cv2.INTER_LINEAR)
    out = []
    for k in range(n):
        u = k / max(n - 1, 1)
        x = int(round(pan_px / 2 * (1 + np.sin(2 * np.pi * u))))
        y = int(round(pan_px / 2 * (1 + np.sin(2 * np.pi * 0.7 * u + 1.0))))
        out.append(np.ascontiguousarray(big[y:y + HEIGHT, x:x + WIDTH]))
    return out


def _rig_spheres(q: np.ndarray, t: np.ndarray) -> list[Sphere]:
    R = matrix_from_quat(q)
    return [Sphere(R @ p + t, RADIUS_M, **MARKER) for p in RIG.points_m]


def _extreme_path(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A slow yaw out to +-80 deg: the front marker passes in front of a side marker."""
    u = np.linspace(0, 1, n)
    yaw = 80 * np.sin(2 * np.pi * u)
    pitch = 3 * np.sin(2 * np.pi * 2 * u)
    qy = quat_from_axis_angle(np.array([0, 1.0, 0]), np.deg2rad(yaw))
    qx = quat_from_axis_angle(np.array([1.0, 0, 0]), np.deg2rad(pitch))
    t = np.column_stack([np.zeros(n), np.full(n, 0.02), np.full(n, 2.0)])
    return quat_multiply(qy, qx), t


def render_rig_clip(condition: str, n: int = 120, seed: int = 7) -> RigClip:
    """Render one condition (see :data:`CONDITIONS`)."""
    if condition not in CONDITIONS:
        raise ValueError(f"condition {condition!r}, expected one of {CONDITIONS}")
    rng = np.random.default_rng(seed + CONDITIONS.index(condition))
    lens = Lens(WIDTH, HEIGHT, F_PX)
    camera = Camera(WIDTH, HEIGHT, F_PX, F_PX, (WIDTH - 1) / 2, (HEIGHT - 1) / 2)
    photo = {"easy": "hubble_deep_field", "clutter": "coffee", "skin": "astronaut", "orange_ball": "chelsea",
             "dip": "rocket", "blur": "coffee", "hand": "astronaut", "merge": "rocket",
             "distortion": "chelsea"}[condition]
    if condition == "easy":
        backgrounds = [np.full((HEIGHT, WIDTH, 3), 70, np.uint8)] * n
    else:
        backgrounds = _backgrounds(photo, n)
    if condition == "distortion":
        lens = Lens(WIDTH, HEIGHT, F_PX, (-0.24, 0.08, 0.0, 0.0, 0.0))
        # A calibration that is close, not exact: 1 % focal length, k1 off by 0.02.
        camera = Camera(WIDTH, HEIGHT, F_PX * 1.01, F_PX * 1.01, (WIDTH - 1) / 2 + 1.5,
                        (HEIGHT - 1) / 2 - 1.0, distortion=np.array([-0.22, 0.07, 0.0, 0.0, 0.0]))
    if condition == "merge":
        q, t = _extreme_path(n)
    else:
        q, t = head_path(n, seed=seed)
    blur_steps = {"blur": 7, "orange_ball": 3, "hand": 3}.get(condition, 1)
    frames, points, visible, apart = [], [], [], []
    for k in range(n):
        u = k / max(n - 1, 1)
        gain = 1.0
        if condition == "dip":
            gain = 1.0 - 0.5 * np.exp(-((u - 0.5) / 0.15) ** 2)       # the light dips by half mid-clip
        elif condition != "easy":
            gain = 1.0 + 0.3 * np.sin(2 * np.pi * 0.8 * u)             # slow daylight change
        subframes = []
        for j in range(blur_steps):
            # The shutter is open for half the frame interval (all of it in "blur").
            du = 0.0 if blur_steps == 1 else (j / (blur_steps - 1) - 0.5) * (1.0 if condition == "blur"
                                                                             else 0.5) / n
            kk = min(max(u + du, 0.0), 1.0) * (n - 1)
            i0 = int(np.floor(kk))
            i1 = min(i0 + 1, n - 1)
            a = kk - i0
            qq = q[i0] * (1 - a) + q[i1] * a
            qq /= np.linalg.norm(qq)
            tt = t[i0] * (1 - a) + t[i1] * a
            subframes.append(_rig_spheres(qq, tt) + _distractors(condition, u + du, t[k]))
        image = render(lens, subframes, backgrounds[k], gain=gain)
        noise = rng.normal(0, 3.0, image.shape)
        frames.append(np.clip(image + noise, 0, 255).astype(np.uint8))
        spheres = _rig_spheres(q[k], t[k])
        others = _distractors(condition, u, t[k])
        centres = np.array([s.centre for s in spheres])
        pts = project(lens, centres)
        points.append(pts)
        visible.append(visible_centres(lens, spheres, spheres + others))
        r_px = F_PX * RADIUS_M / centres[:, 2]
        gaps = [np.linalg.norm(pts[i] - pts[j]) - r_px[i] - r_px[j] for i, j in ((0, 1), (0, 2), (1, 2))]
        apart.append(min(gaps) > 3.0)
    return RigClip(condition, frames, q, t, np.array(points), np.array(visible), np.array(apart), camera,
                   lens)


def _distractors(condition: str, u: float, head_t: np.ndarray) -> list:
    """3D things in the room that look like markers, in camera coordinates."""
    objs: list = []
    if condition == "orange_ball":
        # An orange ball, a bit bigger than a marker and without its glow, crossing the view in front;
        # and a red cup (an upright ellipsoid) drifting behind the head.
        x = -0.9 + 1.8 * u
        objs.append(Sphere(np.array([x, 0.12 * np.sin(6 * u), 1.6]), 0.03, albedo=(0.95, 0.3, 0.03),
                           specular=0.4, shininess=30.0))
        objs.append(Ellipsoid(np.array([0.5 - 0.8 * u, 0.25, 2.6]), np.array([0.04, 0.06, 0.04]),
                              albedo=(0.8, 0.08, 0.03), specular=0.3, shininess=20.0))
    if condition in ("skin", "hand"):
        # A hand: a skin-coloured ellipsoid near the head; in "hand" it covers the right marker for a while.
        if condition == "hand" and 0.35 < u < 0.5:
            R_side = head_t + np.array([0.3, 0.0, -0.12])
            objs.append(Ellipsoid(R_side, np.array([0.05, 0.09, 0.03]), albedo=SKIN))
        else:
            objs.append(Ellipsoid(head_t + np.array([0.45 * np.cos(3 * u), 0.28, -0.2]),
                                  np.array([0.05, 0.09, 0.03]), albedo=SKIN))
    return objs
