"""A clapperboard held before the camera: the frames a take opens on before any marker is in view."""

from __future__ import annotations

import cv2
import numpy as np


def slate(like: np.ndarray, k: int) -> np.ndarray:
    """Frame ``k`` of a slate the size of ``like`` (H, W, 3) uint8: a grey card with black and white
    stripes and chalk text, shaking a pixel or two from frame to frame; no colour, nothing round."""
    h, w = like.shape[:2]
    img = np.full_like(like, 70)
    x0, y0 = w // 4 + (k % 3), h // 4 + (k % 2)
    cv2.rectangle(img, (x0, y0), (x0 + w // 2, y0 + h // 2), (40, 40, 40), -1)
    for i in range(8):
        c = (235, 235, 235) if i % 2 else (15, 15, 15)
        cv2.rectangle(img, (x0 + i * w // 16, y0 - 40), (x0 + (i + 1) * w // 16, y0), c, -1)
    cv2.putText(img, f"TAKE 3  SC 12  {k:02d}", (x0 + 20, y0 + 80), cv2.FONT_HERSHEY_SIMPLEX, 1.2,
                (230, 230, 230), 2)
    return img
