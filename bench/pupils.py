"""Pupil tracking speed on a 320x240 clip: frames per second, share of time in Haar, ratio to decode-only.

    python bench/pupils.py [--frames 240]

The clip: the rendered-gaze portrait (tests/synth_eyes.py) scaled to 320x240 and written as H.264.
Printed next to the seed's 4.75 fps (Haar on every frame took over 80 % of its time). Where MediaPipe
is installed (the landmarks extra), its FaceMesh with irises (``refine_landmarks=True``) runs on the same
file in the same run, and both are timed including decode, best of 3: the ratio is #21's measure.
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
from mocap2anim.errors import NotAvailableError  # noqa: E402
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
        against_facemesh(video)


def _fps_with_decode(video: Path, make) -> float:
    """Frames a second of decoding ``video`` and calling ``make()``'s callable on each picture, best of 3
    (a fresh one each time: the trackers follow the face from frame to frame)."""
    best = 0.0
    for _ in range(3):
        per_frame = make()
        start = time.perf_counter()
        with open_frames(video) as src:
            n = 0
            for f in src:
                per_frame(f.image)
                n += 1
        best = max(best, n / (time.perf_counter() - start))
    return best


def against_facemesh(video: Path) -> None:
    from mocap2anim.landmarks.facemesh import FaceMesh, check_installed

    try:
        check_installed()
    except NotAvailableError:
        print("MediaPipe is not installed (pip install '.[landmarks]'): no FaceMesh ratio")
        return
    ours = _fps_with_decode(video, pupils.PupilTracker)

    def facemesh():
        model = FaceMesh(video=True)
        return lambda im: model(cv2.cvtColor(im, cv2.COLOR_BGR2RGB))

    theirs = _fps_with_decode(video, facemesh)
    print(f"including decode, best of 3: mocap2anim pupils {ours:.1f} fps, MediaPipe FaceMesh with irises "
          f"{theirs:.1f} fps: {ours / theirs:.2f}x (the aim: 2x)")


if __name__ == "__main__":
    main()
