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

__all__ = ["write_overlay", "draw_frame", "draw_rig_search", "write_rig_debug_overlay"]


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


_CHOSEN = ((0, 220, 0), (0, 160, 255), (255, 80, 255))          # left, right, front (BGR)


def draw_rig_search(image: np.ndarray, pose, search) -> np.ndarray:
    """What the head-rig tracker saw in one frame, on a copy of ``image``: every candidate blob (grey,
    with its score), the windows searched while tracking (cyan), the chosen triple labelled L, R, F with
    the rig's lines, and why: how it was found, how many triples were plausible, the range, or why the
    frame is lost."""
    out = image.copy()
    h = out.shape[0]
    font = cv2.FONT_HERSHEY_SIMPLEX
    if search is not None:
        for box in search.roi or ():
            x0, y0, x1, y1 = (int(round(v)) for v in box)
            cv2.rectangle(out, (x0, y0), (x1, y1), (255, 255, 0), 1, cv2.LINE_AA)
        c = search.candidates
        for (x, y), r, score in zip(c.xy_px, c.radius_px, c.score):
            centre = (int(round(x)), int(round(y)))
            cv2.circle(out, centre, int(round(r)) + 3, (170, 170, 170), 1, cv2.LINE_AA)
            cv2.putText(out, f"{score:.2f}", (centre[0] + int(r) + 4, centre[1] + 4), font, 0.35,
                        (200, 200, 200), 1, cv2.LINE_AA)
        if search.chosen is not None:
            pts = [tuple(int(round(v)) for v in c.xy_px[i]) for i in search.chosen]
            mid = ((pts[0][0] + pts[1][0]) // 2, (pts[0][1] + pts[1][1]) // 2)
            cv2.line(out, pts[0], pts[1], (255, 255, 255), 1, cv2.LINE_AA)
            cv2.line(out, mid, pts[2], (255, 255, 255), 1, cv2.LINE_AA)
            for (x, y), i, label, colour in zip(pts, search.chosen, "LRF", _CHOSEN):
                cv2.circle(out, (x, y), int(round(c.radius_px[i])) + 5, colour, 2, cv2.LINE_AA)
                cv2.putText(out, label, (x - 4, y - int(c.radius_px[i]) - 9), font, 0.5, colour, 2,
                            cv2.LINE_AA)
        _outlined(out, f"{search.how}: {len(c)} candidate(s), {search.hypotheses} plausible triple(s); "
                       f"range {search.range.text()}", (8, h - 30), 0.4, (255, 255, 255))
    if pose.found:
        text = "posed" + ("" if pose.translation_m is None else
                          f", {float(np.linalg.norm(pose.translation_m)):.2f} m away")
    else:
        text = f"lost: {pose.reason}"
    _outlined(out, text, (8, h - 12), 0.45, (255, 255, 255) if pose.found else (80, 80, 255))
    return out


def _outlined(image: np.ndarray, text: str, org: tuple[int, int], scale: float, colour) -> None:
    """Text with a dark outline, readable on any background."""
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def write_rig_debug_overlay(uri: str | os.PathLike, options, out: str | os.PathLike,
                            force: bool = False) -> Path:
    """Track the head rig again and write every frame with :func:`draw_rig_search` drawn on it (the
    source's timestamps); ``options`` are the take's :class:`~mocap2anim.track.TrackOptions`."""
    from .track import head_rig_search

    times: list[float] = []

    def frames():
        for frame, pose, search in head_rig_search(uri, options):
            times.append(frame.time_s)
            drawn = draw_rig_search(frame.image, pose, search)
            cv2.putText(drawn, f"frame {frame.index}  t={frame.time_s:.3f} s", (8, 18),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
            yield drawn

    # The writer reads each frame's time after drawing it: the list grows as the frames are drawn.
    return write_video(out, frames(), times, fps=30, force=force)
