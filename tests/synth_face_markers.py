"""Rendered facial-marker sequences with known marker paths, for each segmentation mode.

A shaded face (skin ellipse with texture) carries the markers of a layout at their feature points;
the face performs expressions (jaw open, smile, brow raise) given in FAP units, a static camera adds
head motion (a similarity in the image), markers are hidden for up to 10 frames, and the lighting
changes across the clip. Marker discs are drawn anti-aliased at sub-pixel positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mocap2anim.markers.layout import MarkerLayout
from synth_face import express, neutral_face, true_fapus

WIDTH, HEIGHT = 640, 480
MARKER_BGR = {"colour": {"green": (60, 200, 40), "blue": (230, 90, 20), "yellow": (20, 220, 230),
                         "magenta": (200, 40, 210)},
              "uv": {"green": (70, 255, 90), "blue": (255, 140, 40), "yellow": (40, 240, 255)}}


@dataclass
class FaceMarkerClip:
    frames: list[np.ndarray]
    time_s: np.ndarray
    truth_px: np.ndarray        # (T, N, 2)
    hidden: np.ndarray          # (T, N) bool: not drawn
    names: tuple[str, ...]


def expression_at(u: float) -> dict[str, float]:
    """Jaw opening, then a smile, then brows raised, overlapping."""
    bump = lambda c, w: float(np.exp(-((u - c) / w) ** 2))
    jaw = 500 * (bump(0.2, 0.07) + bump(0.75, 0.05))
    smile = 150 * bump(0.45, 0.1)
    brows = 160 * (bump(0.6, 0.08) + 0.5 * bump(0.9, 0.05))
    return {"open_jaw": jaw, "raise_l_cornerlip_o": smile, "raise_r_cornerlip_o": smile,
            "stretch_l_cornerlip_o": 0.6 * smile, "stretch_r_cornerlip_o": 0.6 * smile,
            "raise_l_i_eyebrow": brows, "raise_r_i_eyebrow": brows, "raise_l_o_eyebrow": 0.8 * brows,
            "raise_r_o_eyebrow": 0.8 * brows, "lower_t_midlip_o": -0.1 * jaw, "raise_b_midlip_o": -0.5 * jaw}


def render_face_markers(layout: MarkerLayout, mode: str, n: int = 1000, static: bool = False, seed: int = 2,
                        fps: float = 30.0) -> FaceMarkerClip:
    rng = np.random.default_rng(seed)
    neutral = neutral_face(es=110.0, mw=90.0, mns=38.0, ens=70.0, irisd=18.0)
    fapus = true_fapus(es=110.0, mw=90.0, mns=38.0, ens=70.0, irisd=18.0)
    names = layout.names
    colours = [m.colour for m in layout.markers]
    # Occlusions: each marker hidden 3 times for 1..10 frames.
    hidden = np.zeros((n, len(names)), bool)
    for k in range(len(names)):
        for start in rng.choice(np.arange(20, n - 20), 3, replace=False):
            hidden[start:start + rng.integers(1, 11), k] = True
    # The face image (static part).
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    face_mask = (((xx - 320) / 150.0) ** 2 + ((yy - 250) / 200.0) ** 2) <= 1.0
    texture = cv2.GaussianBlur(rng.normal(0, 1, (HEIGHT, WIDTH)).astype(np.float32), (0, 0), 3) * 25
    shade = (1.05 - 0.35 * ((xx - 250) / 300.0) ** 2).astype(np.float32)
    frames, truth = [], []
    u_all = np.linspace(0, 1, n)
    for k, u in enumerate(u_all):
        pts = express(neutral, fapus, expression_at(u))
        p = np.array([pts[f] for f in names])
        if static:      # head motion seen by a static camera: rotate, scale, move the whole face
            a = np.deg2rad(8 * np.sin(2 * np.pi * 1.3 * u))
            s = 1 + 0.05 * np.sin(2 * np.pi * 0.7 * u)
            R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) * s
            p = (p - [320, 240]) @ R.T + [320, 240] + [30 * np.sin(2 * np.pi * 0.9 * u),
                                                       20 * np.sin(2 * np.pi * 1.1 * u)]
        truth.append(p)
        gain = 0.8 + 0.35 * u
        if mode == "intensity":
            img = np.full((HEIGHT, WIDTH, 3), 14, np.float32)
            img[face_mask] += 18 + 0.3 * texture[face_mask, None]
        elif mode == "uv":
            img = np.full((HEIGHT, WIDTH, 3), 5, np.float32)
            img[face_mask] += np.array([22, 6, 10], np.float32) + 0.15 * texture[face_mask, None]
        else:
            img = np.empty((HEIGHT, WIDTH, 3), np.float32)
            img[:] = (110, 120, 115)
            skin = np.array([140, 165, 215], np.float32)
            img[face_mask] = (skin * shade[face_mask, None] + texture[face_mask, None])
        for j, (x, y) in enumerate(p):
            if hidden[k, j]:
                continue
            colour = (250, 250, 250) if mode == "intensity" else MARKER_BGR[mode][colours[j]]
            cv2.circle(img, (int(round(x * 16)), int(round(y * 16))), 5 * 16, colour, -1, cv2.LINE_AA,
                       shift=4)
        if mode == "intensity":
            for _ in range(6):      # glints on teeth and eyes: one or two pixels
                gx, gy = int(rng.uniform(200, 440)), int(rng.uniform(150, 400))
                img[gy:gy + 2, gx:gx + 1] = 250
        img = img * gain + rng.normal(0, 2.5, img.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    return FaceMarkerClip(frames, np.arange(n) / fps, np.array(truth), hidden, names)
