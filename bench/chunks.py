"""Chunks of a long take: decoding with a seek to each chunk against decoding from the start.

    python bench/chunks.py [--minutes 3] [--fps 60] [--size 320x240]

Generates a long H.264 take (B-frames, a key frame every 2 s, variable frame times), then for 1, 2,
4 and 8 chunks decodes every chunk's frames the way a batch worker does: opened at the key frame
before the chunk (``FrameSource.skip_to``), and, for comparison, decoded from the start with the
frames before the chunk dropped (what chunks did before). Prints the decoding time summed over the
chunks, its ratio to one pass over the take, and checks that the chunks' frame indices and times
together are exactly the single pass's.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from mocap2anim.chunks import chunk_ranges
from mocap2anim.frames import open_frames


def write_long_take(path: Path, frames: int, fps: int, width: int, height: int) -> None:
    rng = np.random.default_rng(0)
    tb = Fraction(1, 90000)
    t = np.cumsum(np.r_[0.0, rng.choice([0.9, 1.0, 1.1], frames - 1) / fps])
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.codec_context.time_base = tb
        stream.options = {"g": str(2 * fps), "bf": "3", "preset": "ultrafast", "crf": "28"}
        base = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
        for k in range(frames):
            image = np.roll(base, 2 * k, axis=1)
            frame = av.VideoFrame.from_ndarray(image, format="bgr24")
            frame.pts, frame.time_base = int(round(t[k] / tb)), tb
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def decode_chunk(path: Path, track_from: int, stop: int, seek: bool) -> tuple[list[tuple[int, float]], float]:
    start = time.perf_counter()
    out = []
    with open_frames(path) as source:
        if seek and track_from > 0:
            source.skip_to(track_from)
        for frame in source:
            if frame.index < track_from:
                continue
            if frame.index >= stop:
                break
            out.append((frame.index, frame.time_s))
    return out, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=3.0)
    parser.add_argument("--fps", type=int, default=60)
    parser.add_argument("--size", default="320x240")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    frames = int(round(args.minutes * 60 * args.fps))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.mp4"
        t0 = time.perf_counter()
        write_long_take(path, frames, args.fps, width, height)
        print(f"long take: {frames} frames ({args.minutes:g} min at {args.fps} fps, {width}x{height}), "
              f"written in {time.perf_counter() - t0:.1f} s")
        whole, one_pass = decode_chunk(path, 0, frames, seek=False)
        print(f"one pass: {one_pass:.2f} s ({len(whole) / one_pass:.0f} frames/s)")
        for n in (2, 4, 8):
            size = -(-frames // n)
            ranges = chunk_ranges(frames, size, 30)
            for seek in (True, False):
                got, total = [], 0.0
                for track_from, own_start, stop in ranges:
                    part, took = decode_chunk(path, track_from, stop, seek)
                    got += [f for f in part if f[0] >= own_start]
                    total += took
                exact = "exact" if got == whole else "NOT EXACT"
                how = "seek to each chunk  " if seek else "decode from the start"
                print(f"{n} chunks, {how}: {total:6.2f} s summed over the chunks, x{total / one_pass:.2f} "
                      f"of one pass; indices and times {exact}")


if __name__ == "__main__":
    main()
