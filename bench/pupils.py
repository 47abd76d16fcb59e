"""Pupil tracking speed on a 320x240 clip: frames per second, share of time in Haar, ratio to decode-only.

    python bench/pupils.py [--frames 240]

The clip: the rendered-gaze portrait (tests/synth_eyes.py) scaled to 320x240 and written as H.264.
Printed next to the seed's 4.75 fps (Haar on every frame took over 80 % of its time).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synth_eyes import render_gaze_clip  # noqa: E402

import mocap2anim.eyes.pupils as pupils  # noqa: E402
from mocap2anim.frames import open_frames, write_video  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=240)
    args = parser.parse_args()
    frames = [cv2.resize(f, (320, 240), interpolation=cv2.INTER_AREA)
              for f in render_gaze_clip(args.frames)[0]]
    haar = [0.0]
    detect = pupils.detect_faces

    def timed_detect(*a, **kw):
        start = time.perf_counter()
        try:
            return detect(*a, **kw)
        finally:
            haar[0] += time.perf_counter() - start

    pupils.detect_faces = timed_detect
    with tempfile.TemporaryDirectory() as tmp:
        video = write_video(Path(tmp) / "eyes.mp4", frames, fps=30, crf=16)
        start = time.perf_counter()
        with open_frames(video) as src:
            decoded = [f.image for f in src]
        decode = len(decoded) / (time.perf_counter() - start)
        for seed in (False, True):
            tracker = pupils.PupilTracker(seed_method=seed)
            haar[0] = 0.0
            start = time.perf_counter()
            results = [tracker(img) for img in decoded]
            took = time.perf_counter() - start
            name = "the seed's steps 3-4 (SAD, plain threshold)" if seed else "mocap2anim"
            print(f"{name:44s} {len(decoded) / took:8.1f} fps excluding decode, Haar {haar[0] / took:.0%} of "
                  f"the time ({tracker.haar_full} full-frame, {tracker.haar_local} near the face); "
                  f"pupils found in {sum(r.left_px[0] == r.left_px[0] for r in results)}/{len(results)} "
                  f"frames")
    print(f"decode-only: {decode:.1f} fps; the seed: 4.75 fps at 320x240")


if __name__ == "__main__":
    main()
