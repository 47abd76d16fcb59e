"""Tracking overlays: the source video with what was tracked drawn on every frame."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .axes import matrix_from_quat
from .camera import Camera
from .frames import open_frames, write_video
from .take import Take

__all__ = ["write_overlay", "draw_frame"]


def draw_frame(image: np.ndarray, take: Take, k: int, camera: Camera | None = None) -> np.ndarray:
    """Draw row ``k`` of ``take`` on a copy of ``image`` (BGR): markers with their FDP labels, the head
    axes (x red, y green, z blue; at the tracked translation when the camera is known), pupils, blinks."""
    out = image.copy()
    h, w = out.shape[:2]
    if take.markers is not None:
        m = take.markers
        for name, (x, y), seen in zip(m.names, m.xy_px[k], m.visible[k]):
            if seen:
                cv2.circle(out, (int(round(x)), int(round(y))), 6, (0, 255, 255), 1, cv2.LINE_AA)
                cv2.putText(out, name, (int(x) + 7, int(y) - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                            (0, 255, 255), 1, cv2.LINE_AA)
    if take.head is not None and take.head.valid[k]:
        R = matrix_from_quat(take.head.quat_wxyz[k])
        if camera is not None and take.head.translation_m is not None:
            origin = take.head.translation_m[k]
            axes3 = origin + 0.04 * R.T
            pts = np.vstack([origin, axes3]) @ camera.matrix.T
            pts = pts[:, :2] / pts[:, 2:]
        else:
            centre = np.array([w - 60.0, 60.0])
            pts = np.vstack([centre, centre + 40 * R.T[:, :2]])
        o = tuple(int(v) for v in pts[0])
        for p, colour in zip(pts[1:], ((0, 0, 255), (0, 200, 0), (255, 0, 0))):
            cv2.arrowedLine(out, o, tuple(int(v) for v in p), colour, 2, cv2.LINE_AA, tipLength=0.2)
        a, b, g = take.head.euler_deg[k]
        cv2.putText(out, f"head a={a:+.1f} b={b:+.1f} g={g:+.1f} deg", (8, h - 12), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45, (255, 255, 255), 1, cv2.LINE_AA)
    if take.pupils is not None:
        p = take.pupils
        for xy in (p.left_px[k], p.right_px[k]):
            if np.isfinite(xy).all():
                x, y = int(round(xy[0])), int(round(xy[1]))
                cv2.line(out, (x - 5, y), (x + 5, y), (255, 0, 255), 1, cv2.LINE_AA)
                cv2.line(out, (x, y - 5), (x, y + 5), (255, 0, 255), 1, cv2.LINE_AA)
        if p.blink[k]:
            cv2.putText(out, "BLINK", (8, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 0, 255), 2, cv2.LINE_AA)
    cv2.putText(out, f"frame {k}  t={take.time_s[k]:.3f} s", (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (255, 255, 255), 1, cv2.LINE_AA)
    return out


def write_overlay(take: Take, video: str | os.PathLike, out: str | os.PathLike, camera: Camera | None = None,
                  force: bool = False) -> Path:
    """Decode ``video`` again and write every frame with the take's row drawn on it (same timestamps).

    The video is decoded as it was for tracking (rotation, deinterlacing: the take's track options).
    """
    opts = dict(take.options.get("track", {})) if isinstance(take.options, dict) else {}
    with open_frames(video, autorotate=bool(opts.get("autorotate", True)),
                     deinterlace=str(opts.get("deinterlace", "auto")),
                     field_rate=bool(opts.get("field_rate", False))) as src:
        frames = (draw_frame(f.image, take, f.index, camera) for f in src)
        return write_video(out, frames, take.time_s.tolist(), fps=src.fps_nominal or 30, force=force)
