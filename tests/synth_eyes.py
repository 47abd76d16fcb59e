"""Real portraits for the pupil tracker, and rendered eyes with known gaze and blinks composited onto one.

Real faces: scikit-image's astronaut (Eileen Collins) and matplotlib's Grace Hopper, with pupils
marked by hand (``tests/data/face_labels.json``); "frames" are random similarity warps, lighting
changes, noise and JPEG compression of each photo, with the labels warped along.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

LABELS = json.loads((Path(__file__).with_name("data") / "face_labels.json").read_text())


def real_faces() -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """[(BGR image, left pupil (2,), right pupil (2,))] for the portraits that are installed."""
    out = []
    try:
        import skimage.data

        img = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
        lab = LABELS["skimage.data.astronaut"]
        out.append((img, np.array(lab["left"]), np.array(lab["right"])))
    except ImportError:
        pass
    try:
        import matplotlib

        img = cv2.imread(os.path.join(matplotlib.get_data_path(), "sample_data", "grace_hopper.jpg"))
        lab = LABELS["matplotlib sample_data/grace_hopper.jpg"]
        out.append((img, np.array(lab["left"]), np.array(lab["right"])))
    except ImportError:
        pass
    return out


def warp_frames(image, left, right, n, rng):
    """n variations of a photo: rotation +-5 deg, scale 0.9-1.3, shifts, lighting, noise, JPEG."""
    h, w = image.shape[:2]
    frames = []
    for _ in range(n):
        a, s = rng.uniform(-5, 5), rng.uniform(0.9, 1.3)
        M = cv2.getRotationMatrix2D((w / 2, h / 2), a, s)
        M[:, 2] += rng.uniform(-20, 20, 2)
        img = cv2.warpAffine(image, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        img = np.clip(img * rng.uniform(0.7, 1.2) + rng.uniform(-20, 20) + rng.normal(0, 3, img.shape), 0,
                      255)
        ok, buf = cv2.imencode(".jpg", img.astype(np.uint8),
                               [cv2.IMWRITE_JPEG_QUALITY, int(rng.uniform(60, 95))])
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        warp = lambda p: M[:, :2] @ p + M[:, 2]
        frames.append((img, warp(left), warp(right)))
    return frames


def render_gaze_clip(n: int = 240, seed: int = 7):
    """The astronaut, upscaled, with rendered eyes: known pupil positions, gaze and blinks.

    Returns frames, left/right pupil truth (n, 2), gaze truth (n, 2) in degrees (yaw to the subject's
    left, pitch down), blink truth (n,), and the eyeball radius in pixels.
    """
    import skimage.data

    from mocap2anim.eyes.pupils import EYEBALL_RADIUS_OF_FACE, detect_faces

    rng = np.random.default_rng(seed)
    base = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    base = cv2.resize(base, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)[60:540, 100:740]
    lab = LABELS["skimage.data.astronaut"]
    centres = {side: (np.array(lab[side]) * 2 - [100, 60]) for side in ("left", "right")}
    face = detect_faces(cv2.cvtColor(base, cv2.COLOR_BGR2GRAY))[0]
    radius = EYEBALL_RADIUS_OF_FACE * face[2]           # the eyeball model's radius, in pixels
    eye_half_w, eye_half_h = 0.55 * radius * 2.0, 0.30 * radius * 2.0
    iris_r = 0.42 * radius
    t = np.arange(n)
    yaw = np.where(t < 20, 0, 15 * np.sin(2 * np.pi * (t - 20) / 90))
    pitch = np.where(t < 20, 0, 8 * np.sin(2 * np.pi * (t - 20) / 70 + 0.5))
    blink = np.zeros(n, bool)
    for start in (40, 75, 110, 150, 185, 215):
        blink[start:start + int(rng.integers(3, 6))] = True
    frames, left, right = [], np.zeros((n, 2)), np.zeros((n, 2))
    skin = base[int(centres["left"][1]) + 18, int(centres["left"][0])].astype(float)
    for k in range(n):
        img = base.astype(np.float32).copy()
        for side, out in (("left", left), ("right", right)):
            c = centres[side]
            p = c + radius * np.array([np.sin(np.deg2rad(yaw[k])), np.sin(np.deg2rad(pitch[k]))])
            out[k] = p
            centre16 = lambda q: (int(round(q[0] * 16)), int(round(q[1] * 16)))
            axes16 = (int(eye_half_w * 16), int(eye_half_h * 16))
            cv2.ellipse(img, centre16(c), axes16, 0, 0, 360, skin.tolist(), -1, cv2.LINE_AA, 4)
            if blink[k]:
                cv2.ellipse(img, centre16(c), axes16, 0, 20, 160, (60, 50, 45), 2, cv2.LINE_AA, 4)
                continue
            eye = np.zeros(img.shape[:2], np.uint8)
            cv2.ellipse(eye, centre16(c), axes16, 0, 0, 360, 255, -1, cv2.LINE_AA, 4)
            layer = img.copy()
            layer[eye > 0] = (215, 220, 225)
            cv2.circle(layer, centre16(p), int(iris_r * 16), (40, 70, 110), -1, cv2.LINE_AA, 4)
            cv2.circle(layer, centre16(p), int(iris_r * 0.45 * 16), (15, 15, 20), -1, cv2.LINE_AA, 4)
            m = (eye / 255.0)[..., None]
            img = img * (1 - m) + layer * m
            cv2.ellipse(img, centre16(c), axes16, 0, 180, 360, (40, 35, 30), 2, cv2.LINE_AA, 4)
        img = img + rng.normal(0, 2.0, img.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    gaze = np.column_stack([yaw, pitch])
    return frames, left, right, gaze, blink, radius
