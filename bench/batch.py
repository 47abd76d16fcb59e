"""Batch throughput: takes per minute and frames per second for 1 and 2 workers, and how the time of
one long take falls with the number of chunks.

    python bench/batch.py [--takes 4] [--frames 300]

The takes are rendered 11-marker UV faces (tests/synth_face_markers.py) written as H.264.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from synth_face_markers import render_face_markers  # noqa: E402

from mocap2anim.batch import load_batch, run_batch  # noqa: E402
from mocap2anim.frames import write_video  # noqa: E402
from mocap2anim.markers.layout import load_layout  # noqa: E402


class Quiet:
    def write(self, text):
        pass

    def flush(self):
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--takes", type=int, default=4)
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    layout_path = ROOT / "examples" / "layouts" / "seed_11_markers.json"
    layout = load_layout(layout_path)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for k in range(args.takes):
            clip = render_face_markers(layout, "uv", args.frames, static=True, seed=k)
            write_video(tmp / f"take{k}.mp4", clip.frames, fps=30, crf=14)
        long = render_face_markers(layout, "uv", 2 * args.frames, static=True, seed=99)
        write_video(tmp / "long.mp4", long.frames, fps=30, crf=14)
        for workers in (1, 2):
            (tmp / "b.toml").write_text(f'[defaults]\noutput_dir = "out{workers}"\nface_markers = '
                                        f'"{layout_path}"\n\n[[take]]\ninput = "take*.mp4"\n')
            start = time.perf_counter()
            results = run_batch(load_batch(tmp / "b.toml"), workers=workers, stream=Quiet())
            took = time.perf_counter() - start
            frames = sum(r["frames"] for r in results)
            print(f"{workers} worker(s): {len(results)} takes in {took:.1f} s = "
                  f"{60 * len(results) / took:.1f} takes/min, {frames / took:.1f} frames/s")
        base = None
        for chunks in (1, 2, 4):
            size = -(-2 * args.frames // chunks)
            extra = "" if chunks == 1 else f"chunk_frames = {size}\nchunk_overlap = 20\n"
            (tmp / "c.toml").write_text(f'[defaults]\noutput_dir = "chunks{chunks}"\nface_markers = '
                                        f'"{layout_path}"\n\n[[take]]\ninput = "long.mp4"\n{extra}')
            start = time.perf_counter()
            run_batch(load_batch(tmp / "c.toml"), workers=2, stream=Quiet())
            took = time.perf_counter() - start
            base = base or took
            print(f"one {2 * args.frames}-frame take in {chunks} chunk(s) on 2 workers: {took:.1f} s "
                  f"(x{base / took:.2f} against 1 chunk)")


if __name__ == "__main__":
    main()
