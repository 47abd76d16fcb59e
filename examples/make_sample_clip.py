"""Make ``examples/sample_vfr.mp4``: a 3 s clip with a variable frame rate and dropped frames.

It shows what the frame source promises: every decoded frame comes back with its real timestamp, and
the take reports the variable rate and the gap. Run from the repository root:

    python examples/make_sample_clip.py [--force]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from mocap2anim.frames import write_video

WIDTH, HEIGHT = 320, 240


def sample_times_s(seed: int = 2006) -> np.ndarray:
    """A phone-like variable rate around 30 fps (on a 1 ms grid), with six frames dropped at 1.2 s."""
    rng = np.random.default_rng(seed)
    steps_ms = rng.choice([33, 33, 34, 40, 50], size=89)
    t = np.concatenate([[0], np.cumsum(steps_ms)]) / 1000.0
    return np.concatenate([t[t < 1.2], t[t >= 1.2] + 0.2])


def render(index: int, time_s: float) -> np.ndarray:
    """A textured background with a disc moving on a circle and the timestamp printed."""
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH]
    image = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    image[..., 0] = 90 + 30 * np.sin(x / 17.0)
    image[..., 1] = 110 + 25 * np.cos(y / 13.0)
    image[..., 2] = 120
    cx = WIDTH / 2 + 90 * np.cos(2 * np.pi * 0.5 * time_s)
    cy = HEIGHT / 2 + 70 * np.sin(2 * np.pi * 0.5 * time_s)
    cv2.circle(image, (int(round(cx)), int(round(cy))), 14, (40, 140, 250), -1, cv2.LINE_AA)
    cv2.putText(image, f"frame {index}  t={time_s:.3f} s", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (255, 255, 255), 1, cv2.LINE_AA)
    return image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default=str(Path(__file__).with_name("sample_vfr.mp4")))
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    times = sample_times_s()
    write_video(args.output, (render(i, t) for i, t in enumerate(times)), times, fps=30, crf=28,
                force=args.force)
    print(f"wrote {args.output}: {len(times)} frames, {times[-1]:.3f} s")


if __name__ == "__main__":
    main()
