"""Three-marker head tracking: frames per second of segmentation + pose at 640x480, and the ratio to decode-only.

    python bench/markers.py [--frames 300] [--mode colour|intensity|uv]

Renders a head-rig clip with known pose (tests/synth_markers.py), writes it as H.264, and times
decode-only, tracking alone (on decoded frames) and decode + tracking on the same file.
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
from mocap2anim.head.three_point import ThreePointTracker  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--mode", default="colour", choices=("colour", "intensity", "uv"))
    args = parser.parse_args()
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
        poses = [tracker(img) for img in decoded]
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
