"""The take file: size, save and load time of JSON against the binary form (.npz), by take length.

    python bench/take_file.py [--frames 10000,216000]

A take with every tracker (fiducial head, 11 facial markers, pupils) at 60 fps, random values with
lost frames; 216,000 frames is an hour.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

from mocap2anim.take import HeadTrack, MarkerTracks, PupilTracks, SourceInfo, Take, load_take, save_take
from mocap2anim.timestamps import analyse_timestamps


def long_take(n: int, rng: np.random.Generator) -> Take:
    t = np.arange(n) / 60
    valid = rng.random(n) > 0.01
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[~valid] = np.nan
    lost = lambda a: np.where(valid.reshape(-1, *[1] * (a.ndim - 1)), a, np.nan)  # noqa: E731
    head = HeadTrack("fiducial", q, lost(rng.normal(size=(n, 3))), valid, lost(rng.normal(size=(n, 3))),
                     lost(rng.random(n)), np.eye(3))
    names = ("2.1", "2.2", "2.3", "4.1", "4.2", "8.1", "8.2", "8.3", "8.4", "9.1", "9.2")
    seen = rng.random((n, 11)) > 0.02
    xy = np.where(seen[..., None], rng.random((n, 11, 2)) * 640, np.nan)
    markers = MarkerTracks(names, xy, seen, xy.copy(), camera="static")
    pupils = PupilTracks(rng.random((n, 2)) * 640, rng.random((n, 2)) * 480, rng.normal(size=(n, 2)),
                         rng.normal(size=(n, 2)), rng.random(n) > 0.95)
    source = SourceInfo(uri="long.mp4", kind="video", width_px=640, height_px=480, frame_count=n,
                        fps_nominal=Fraction(60), timing=analyse_timestamps(t, Fraction(60)))
    return Take(source, t, head, markers, pupils, {})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", default="10000,216000")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(v) for v in args.frames.split(",")):
            take = long_take(n, rng)
            times = {}
            for suffix in (".json", ".npz"):
                path = Path(tmp) / f"take{suffix}"
                start = time.perf_counter()
                save_take(take, path, force=True)
                saved = time.perf_counter() - start
                start = time.perf_counter()
                load_take(path)
                loaded = time.perf_counter() - start
                times[suffix] = loaded
                print(f"{n:7d} frames {suffix:5s}: {path.stat().st_size / 1e6:7.1f} MB, save {saved:6.3f} s, "
                      f"load {loaded:6.3f} s")
            print(f"{n:7d} frames: .npz loads {times['.json'] / times['.npz']:.0f}x faster than JSON")


if __name__ == "__main__":
    main()
