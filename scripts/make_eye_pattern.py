"""Make the generic low-resolution grey eye pattern for the pupil tracker's SAD matching (seed eq. 3.15).

    python scripts/make_eye_pattern.py

Renders 400 varied eyes (skin tone, sclera, iris size and colour, gaze, lid opening, a brow line
kept out of the pattern), averages them and writes ``mocap2anim/eyes/data/eye_pattern.png``
(24 x 12 px grey). The pattern covers the eye opening only, so the minimum-SAD position lands on
the eye and not on the eyebrow, as the seed intended.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

OUT = Path(__file__).resolve().parents[1] / "mocap2anim" / "eyes" / "data" / "eye_pattern.png"
W, H = 96, 48          # rendered at 4x the pattern size


def render_eye(rng) -> np.ndarray:
    skin = rng.uniform(120, 210)
    img = np.full((H, W), skin, np.float32)
    cx, cy = W / 2 + rng.normal(0, 1.5), H / 2 + rng.normal(0, 1.0)
    ax, ay = W * rng.uniform(0.40, 0.46), H * rng.uniform(0.22, 0.32)
    mask = np.zeros((H, W), np.uint8)
    cv2.ellipse(mask, (int(cx), int(cy)), (int(ax), int(ay)), 0, 0, 360, 255, -1, cv2.LINE_AA)
    sclera = rng.uniform(170, 230)
    img = np.where(mask > 0, sclera, img)
    r = ay * rng.uniform(1.0, 1.25)
    ix = cx + rng.normal(0, ax * 0.15)
    iris = np.zeros((H, W), np.uint8)
    cv2.circle(iris, (int(ix), int(cy)), int(r), 255, -1, cv2.LINE_AA)
    iris &= mask
    img = np.where(iris > 0, rng.uniform(40, 110), img)
    pupil = np.zeros((H, W), np.uint8)
    cv2.circle(pupil, (int(ix), int(cy)), int(r * 0.45), 255, -1, cv2.LINE_AA)
    pupil &= mask
    img = np.where(pupil > 0, rng.uniform(10, 35), img)
    cv2.ellipse(img, (int(cx), int(cy)), (int(ax), int(ay)), 0, 180, 360, float(rng.uniform(20, 60)), 2,
                cv2.LINE_AA)
    return cv2.GaussianBlur(img, (0, 0), 1.2)


def main() -> None:
    rng = np.random.default_rng(3153)
    mean = np.mean([render_eye(rng) for _ in range(400)], axis=0)
    small = cv2.resize(mean, (W // 4, H // 4), interpolation=cv2.INTER_AREA)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(OUT), np.clip(small, 0, 255).astype(np.uint8))
    print(f"wrote {OUT} ({small.shape[1]}x{small.shape[0]})")


if __name__ == "__main__":
    main()
