"""Decode-only frames per second for a 640x480 clip: the ceiling every tracker is compared against.

    python bench/frames.py [--frames 600]

Prints the rate of mocap2anim's frame source (PyAV, exact PTS, BGR arrays) next to OpenCV's
``VideoCapture`` on the same file, and the ratio between them.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from mocap2anim.frames import open_frames, write_video


def make_clip(path: Path, n: int, width: int = 640, height: int = 480) -> Path:
    """A moving textured clip (H.264, like a webcam recording)."""
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (height + 64, width + 64, 3), dtype=np.uint8)
    texture = cv2.GaussianBlur(texture, (0, 0), 3)

    def images():
        for i in range(n):
            dx, dy = int(32 + 30 * np.sin(i / 20)), int(32 + 30 * np.cos(i / 25))
            yield np.ascontiguousarray(texture[dy:dy + height, dx:dx + width])

    return write_video(path, images(), fps=30, crf=23)


def decode_fps_ours(path: Path) -> tuple[float, int]:
    start = time.perf_counter()
    with open_frames(path) as src:
        n = sum(1 for _ in src)
    return n / (time.perf_counter() - start), n


def decode_fps_opencv(path: Path) -> tuple[float, int]:
    start = time.perf_counter()
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n / (time.perf_counter() - start), n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        clip = make_clip(Path(tmp) / "bench_640x480.mp4", args.frames)
        ours = max(decode_fps_ours(clip) for _ in range(args.repeat))
        cv = max(decode_fps_opencv(clip) for _ in range(args.repeat))
    assert ours[1] == cv[1] == args.frames, (ours, cv)
    print(f"clip: {args.frames} frames, 640x480, H.264")
    print(f"decode-only, mocap2anim frame source (PyAV, exact PTS): {ours[0]:8.1f} fps")
    print(f"decode-only, OpenCV VideoCapture (for comparison):     {cv[0]:8.1f} fps")
    print(f"ratio mocap2anim / OpenCV: {ours[0] / cv[0]:.2f}")


if __name__ == "__main__":
    main()
