"""Markerless tracking speed: frames a second at 640x480, excluding decode, for the face-landmark
tracker (``track --landmarks``: model, feature points, head pose, eyes) beside the model alone and the
marker trackers' figures of ``bench/pipeline.py``. Needs the landmarks extra.

    python bench/landmarks.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mocap2anim.camera import Camera  # noqa: E402
from mocap2anim.frames import open_frames  # noqa: E402
from mocap2anim.landmarks.facemesh import FaceMesh, check_installed  # noqa: E402
from mocap2anim.landmarks.tracker import LandmarkTracker  # noqa: E402


def main() -> None:
    check_installed()
    video = Path(__file__).resolve().parents[1] / "examples" / "demo" / "demo.mp4"
    with open_frames(str(video)) as src:
        frames = [cv2.resize(f.image, (640, 480)) for f in src]
    rgb = [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames]
    best_model = best_tracker = np.inf
    for _ in range(3):
        model = FaceMesh(video=True)
        t = time.perf_counter()
        for im in rgb:
            model(im)
        best_model = min(best_model, time.perf_counter() - t)
        tracker = LandmarkTracker(Camera.from_fov(640, 480, warn=False))
        t = time.perf_counter()
        for im in frames:
            tracker(im)
        best_tracker = min(best_tracker, time.perf_counter() - t)
    n = len(frames)
    print(f"{n} frames of examples/demo/demo.mp4 at 640x480, best of 3, decode excluded")
    print(f"  FaceMesh alone            {n / best_model:7.1f} fps")
    print(f"  landmark tracker (all)    {n / best_tracker:7.1f} fps   (target >= 100)")


if __name__ == "__main__":
    main()
