"""Facial-marker tracking: frames per second for 11 markers at 640x480 and the ratio to decode-only.

    python bench/face_markers.py [--frames 300] [--mode uv|colour|intensity]

Renders the seed's 11-marker set-up (tests/synth_face_markers.py), writes it as H.264, and times
decode-only, tracking alone and decode + tracking on the same file.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from synth_face_markers import render_face_markers  # noqa: E402

from mocap2anim.frames import open_frames, write_video  # noqa: E402
from mocap2anim.markers.face_tracker import FaceMarkerTracker  # noqa: E402
from mocap2anim.markers.layout import load_layout  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--mode", default="uv", choices=("colour", "intensity", "uv"))
    args = parser.parse_args()
    layout = load_layout(ROOT / "examples" / "layouts" / "seed_11_markers.json")
    clip = render_face_markers(layout, args.mode, args.frames, static=True)
    with tempfile.TemporaryDirectory() as tmp:
        video = write_video(Path(tmp) / "face.mp4", clip.frames, fps=30, crf=14)
        start = time.perf_counter()
        with open_frames(video) as src:
            decoded = [(f.image, f.time_s) for f in src]
        decode = len(decoded) / (time.perf_counter() - start)
        tracker = FaceMarkerTracker(layout, args.mode)
        tracker.warm_up([img for img, _ in decoded[:10]])
        classes = tracker.classes
        start = time.perf_counter()
        results = [tracker(img, t) for img, t in decoded]
        alone = len(decoded) / (time.perf_counter() - start)
        tracker = FaceMarkerTracker(layout, args.mode, classes=classes)
        start = time.perf_counter()
        with open_frames(video) as src:
            for f in src:
                tracker(f.image, f.time_s)
        both = len(decoded) / (time.perf_counter() - start)
    vis = np.array([r.visible for r in results])
    print(f"clip: {len(decoded)} frames 640x480, {len(layout.names)} markers, mode {args.mode}; "
          f"visible {vis[~clip.hidden].mean():.1%} of shown marker-frames")
    print(f"decode-only:                 {decode:8.1f} fps")
    print(f"tracking (11 markers):       {alone:8.1f} fps  (aim >= 300)")
    print(f"decode + tracking:           {both:8.1f} fps  (ratio to decode-only {both / decode:.2f})")


if __name__ == "__main__":
    main()
