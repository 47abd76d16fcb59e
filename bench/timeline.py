"""Time to resample one hour of 60 fps source with 80 channels onto 24 fps (aim: under one second).

    python bench/timeline.py [--minutes 60] [--channels 80] [--fps 24]

The source has a variable frame rate, dropped frames and lost stretches, as real takes do; every
source frame is used (anti-aliasing average over each output frame, since 60 -> 24 is downsampling).
Also prints the same for 4 rotation channels (slerp path) and the blink flags.
"""

from __future__ import annotations

import argparse
import time
from fractions import Fraction

import numpy as np

from mocap2anim.axes import quat_from_axis_angle
from mocap2anim.timeline import OutputGrid, ResampleOptions, resample_flags, resample_quats, resample_scalars


def best_of(n, fn):
    times = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60)
    parser.add_argument("--channels", type=int, default=80)
    parser.add_argument("--fps", default="24")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    n = int(args.minutes * 60 * 60)
    t = np.cumsum(rng.uniform(0.9, 1.1, n) / 60)              # 60 fps, +-10 % jitter
    t = np.delete(t, rng.choice(n, n // 500, replace=False))  # 0.2 % dropped frames
    x = np.sin(t[:, None] * rng.uniform(0.5, 3, args.channels)) * 10
    lost = np.zeros(t.size, bool)
    for start in rng.choice(t.size - 100, 40, replace=False):   # lost stretches (short and long)
        lost[start:start + rng.integers(3, 60)] = True
    x[lost] = np.nan
    fps = Fraction(args.fps)
    grid = OutputGrid.covering(t, fps)
    opts = ResampleOptions()
    s_scalar = best_of(args.repeat, lambda: resample_scalars(t, x, grid, options=opts))
    q = quat_from_axis_angle(np.array([0, 1.0, 0]), np.sin(t))
    q[lost] = np.nan
    s_quat = best_of(args.repeat, lambda: resample_quats(t, q, grid, options=opts))
    blink = rng.random(t.size) < 0.01
    s_flag = best_of(args.repeat, lambda: resample_flags(t, blink, grid))
    print(f"source: {t.size} frames ({args.minutes:g} min at ~60 fps, VFR, drops, {lost.mean():.2%} lost), "
          f"{args.channels} scalar channels -> {grid.frame_count} frames at {fps} fps")
    print(f"scalars ({args.channels} channels): {s_scalar:.3f} s  "
          f"({t.size * args.channels / s_scalar / 1e6:.1f} M source samples/s)")
    print(f"head rotation (quaternion):      {s_quat:.3f} s")
    print(f"blink flags:                     {s_flag:.3f} s")
    total = s_scalar + s_quat + s_flag
    print(f"total: {total:.3f} s  (aim < 1 s: {'met' if total < 1 else 'NOT met'}, ratio to aim "
          f"{total / 1.0:.2f})")


if __name__ == "__main__":
    main()
