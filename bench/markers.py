"""Three-marker head tracking: frames per second of segmentation + pose at 640x480, and the ratio to
decode-only.

    python bench/markers.py [--frames 300] [--mode colour|intensity|uv]
    python bench/markers.py --scenes [--frames 120] [--seed 7] [--jpeg 40,70]

Renders a head-rig clip with known pose (tests/synth_markers.py), writes it as H.264, and times
decode-only, tracking alone (on decoded frames) and decode + tracking on the same file.

``--scenes``: the rig in real places (tests/synth_rig_scenes.py: 3D renders at 720x576 on real
photographs with skin, an orange ball, a hand, a light dip, blur, extreme yaw, lens distortion),
through H.264; per condition the share of eligible frames posed, the frames posed wrong (> 5 deg),
the per-axis error against 3D truth and segmentation + pose frames per second, easy scene first.
Each clip's range is calibrated as ``track`` calibrates it (its first 10 frames, or the next 10 when no
rig is found there; the line then says which).
``--jpeg Q1,Q2``: each frame JPEG-compressed at those qualities instead (deterministic, where x264's
output and with it the tracker's luck differ from run to run; 40 is heavy).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synth_markers import CAMERA, RIG, render_markers  # noqa: E402

from mocap2anim.frames import open_frames, write_video  # noqa: E402
from mocap2anim.head.three_point import ThreePointTracker, follow  # noqa: E402


def scenes(frames: int, seed: int, jpeg: list[int]) -> None:
    import cv2
    from rig_eval import score_rig, warm_up_as_track_does
    from synth_rig_scenes import CONDITIONS, render_rig_clip

    from mocap2anim.errors import InputError
    from mocap2anim.head.three_point import ThreePointTracker as Tracker

    how = f"JPEG quality {', '.join(map(str, jpeg))}" if jpeg else "H.264 (crf 20)"
    print(f"rig in real places: {frames} frames per condition, 720x576, {how}, head path seed {seed}")
    with tempfile.TemporaryDirectory() as tmp:
        for condition in CONDITIONS:
            clip = render_rig_clip(condition, n=frames, seed=seed)
            if jpeg:
                versions = [(f"q{q}", [cv2.imdecode(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, q])[1],
                                                    cv2.IMREAD_COLOR) for f in clip.frames]) for q in jpeg]
            else:
                video = write_video(Path(tmp) / f"{condition}.mp4", clip.frames, fps=30, crf=20)
                with open_frames(video) as src:
                    versions = [("", [f.image for f in src])]
            for label, decoded in versions:
                for method in ("markers3", "markers3-approx"):
                    tracker = Tracker(clip.camera, approx=method == "markers3-approx")
                    try:
                        calibrated = warm_up_as_track_does(tracker, decoded)
                    except InputError as e:
                        print(f"{condition:12s} {method:16s} {label}: {e}")
                        continue
                    start = time.perf_counter()
                    s = score_rig(clip, decoded, method, tracker)
                    fps = len(decoded) / (time.perf_counter() - start)
                    note = "" if calibrated.startswith("from the first") else f"  (calibrated {calibrated})"
                    print(f"{s.line()}  {fps:6.0f} fps  {label}{note}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None)
    parser.add_argument("--mode", default="colour", choices=("colour", "intensity", "uv"))
    parser.add_argument("--scenes", action="store_true", help="the rig in real places, per condition")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--jpeg", default="", help="with --scenes: JPEG qualities, not H.264 (e.g. 40,70)")
    args = parser.parse_args()
    if args.scenes:
        scenes(args.frames or 120, args.seed, [int(q) for q in args.jpeg.split(",") if q])
        return
    args.frames = args.frames or 300
    clip = render_markers(args.frames, args.mode)
    with tempfile.TemporaryDirectory() as tmp:
        video = write_video(Path(tmp) / "rig.mp4", clip.frames, fps=30, crf=16)
        start = time.perf_counter()
        with open_frames(video) as src:
            decoded = [f.image for f in src]
        decode = len(decoded) / (time.perf_counter() - start)
        tracker = ThreePointTracker(CAMERA, RIG, None, args.mode)
        tracker.warm_up(decoded[:10])
        start = time.perf_counter()
        poses = follow(tracker, decoded)
        alone = len(decoded) / (time.perf_counter() - start)
        tracker = ThreePointTracker(CAMERA, RIG, tracker.marker, args.mode)
        start = time.perf_counter()
        with open_frames(video) as src:
            for frame in src:
                tracker(frame.image)
        both = len(decoded) / (time.perf_counter() - start)
    found = np.mean([p.found for p in poses])
    print(f"clip: {len(decoded)} frames 640x480, mode {args.mode}, markers found in {found:.1%} of frames")
    print(f"decode-only:                        {decode:8.1f} fps")
    print(f"segmentation + pose (markers3):     {alone:8.1f} fps  (aim >= 400; the seed: not reported)")
    print(f"decode + segmentation + pose:       {both:8.1f} fps  (ratio to decode-only {both / decode:.2f})")


if __name__ == "__main__":
    main()
