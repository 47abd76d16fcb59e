"""Draw ``docs/images/overview.png`` for the README from the shipped sample clip.

    python docs/make_readme_picture.py

Top: the pipeline. Middle: three decoded frames of ``examples/sample_vfr.mp4``. Bottom: every
decoded frame's real timestamp (variable intervals, the dropped-frame gap) above the 24 fps grid the
animation is keyed on.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from mocap2anim.frames import open_frames
from mocap2anim.timestamps import analyse_timestamps

ROOT = Path(__file__).resolve().parents[1]
W, H = 1200, 640
FONT = cv2.FONT_HERSHEY_SIMPLEX
INK, MUTED, ACCENT, WARN = (40, 40, 40), (130, 130, 130), (200, 120, 30), (40, 60, 220)


def text(img, s, org, scale=0.55, color=INK, thick=1):
    cv2.putText(img, s, org, FONT, scale, color, thick, cv2.LINE_AA)


def pipeline(img, y):
    boxes = ["video / images", "trackers", "Take (JSON)", "timeline", "FAPs + retarget", "USD / .blend"]
    notes = ["every frame + PTS", "head, markers, pupils", "numpy-only from here", "resample, no frame lost",
             "MPEG-4, ARKit-52", "UsdSkel, shape keys"]
    bw, gap = 170, 26
    x = (W - (len(boxes) * bw + (len(boxes) - 1) * gap)) // 2
    for i, (b, n) in enumerate(zip(boxes, notes)):
        x0 = x + i * (bw + gap)
        cv2.rectangle(img, (x0, y), (x0 + bw, y + 54), ACCENT, 2, cv2.LINE_AA)
        (tw, _), _ = cv2.getTextSize(b, FONT, 0.55, 1)
        text(img, b, (x0 + (bw - tw) // 2, y + 24))
        (tw, _), _ = cv2.getTextSize(n, FONT, 0.42, 1)
        text(img, n, (x0 + (bw - tw) // 2, y + 44), 0.42, MUTED)
        if i:
            cv2.arrowedLine(img, (x0 - gap + 3, y + 27), (x0 - 3, y + 27), INK, 2, cv2.LINE_AA,
                            tipLength=0.35)


def main() -> None:
    img = np.full((H, W, 3), 250, np.uint8)
    text(img, "mocap2anim: one camera's footage of a face -> animation on a rig", (30, 40), 0.8, INK, 2)
    pipeline(img, 70)
    clip = ROOT / "examples" / "sample_vfr.mp4"
    times, shots = [], {}
    with open_frames(clip) as src:
        for f in src:
            times.append(f.time_s)
            if f.index in (0, 31, 32):
                shots[f.index] = f.image
    times = np.array(times)
    findings = analyse_timestamps(times, src.fps_nominal)
    for k, (idx, shot) in enumerate(sorted(shots.items())):
        x0 = 120 + k * 340
        img[160:400, x0:x0 + 320] = shot
        text(img, f"decoded frame {idx}, t = {times[idx]:.3f} s", (x0, 420), 0.5, MUTED)
    # Timeline strip.
    x0, x1, y_src, y_out = 60, W - 40, 500, 580
    scale = (x1 - x0) / (times[-1] - times[0])
    text(img, f"source: {len(times)} decoded frames at their own timestamps ({findings.summary()})",
         (x0, y_src - 28), 0.5)
    for t in times:
        x = int(round(x0 + (t - times[0]) * scale))
        cv2.line(img, (x, y_src - 12), (x, y_src + 12), ACCENT, 2, cv2.LINE_AA)
    for g in findings.gaps:
        xa, xb = (int(round(x0 + (t - times[0]) * scale)) for t in (g.start_s, g.end_s))
        cv2.rectangle(img, (xa + 3, y_src - 16), (xb - 3, y_src + 16), WARN, 1, cv2.LINE_AA)
        text(img, f"gap: ~{g.missing_frames} frames missing in the source", (xa - 40, y_src + 34), 0.45, WARN)
    grid = np.arange(0, times[-1] - times[0] + 1e-9, 1 / 24)
    text(img, f"animation: {len(grid)} keys on the 24 fps grid, every source frame counted", (x0, y_out - 20),
         0.5)
    for t in grid:
        x = int(round(x0 + t * scale))
        cv2.line(img, (x, y_out - 8), (x, y_out + 8), INK, 1, cv2.LINE_AA)
    out = ROOT / "docs" / "images" / "overview.png"
    cv2.imwrite(str(out), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
