"""One long take through the batch runner: one worker on the whole take against chunks on two workers.

    python bench/long_take.py [--minutes 5] [--fps 60] [--chunks 2,4] [--workers 2] [--trackers all]

Writes a long H.264 take (B-frames, a key frame every 2 s, 640x480) played forwards and backwards in
turn from a short performance: the 11-marker UV face of tests/synth_face_markers.py (20 s), tracked
with ``--face-markers``; or with ``--trackers all`` the shipped demo (the rendered performer, 4 s),
tracked with every tracker the demo uses (fiducial head, 11 coloured markers, pupils). It is tracked
once as one job on one worker, then split into chunks (``chunk_frames``, overlap 20) on two workers;
prints the wall time of each (set-up, decoding and stitching included), the ratio to the single run,
and how the stitched take compares with the single run frame for frame (timestamps, visibility,
positions, head rotation, pupils). #23's target: >= 1.7x on 2 workers for 5 minutes at 60 fps.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from synth_face_markers import render_face_markers  # noqa: E402

from mocap2anim.axes import quat_angle_between  # noqa: E402
from mocap2anim.batch import load_batch, run_batch  # noqa: E402
from mocap2anim.frames import open_frames  # noqa: E402
from mocap2anim.markers.layout import load_layout  # noqa: E402
from mocap2anim.take import load_take  # noqa: E402

LAYOUT = ROOT / "examples" / "layouts" / "seed_11_markers.json"
DEMO = ROOT / "examples" / "demo"
#: What each run tracks: batch-file lines.
TRACKERS = {"markers": f'face_markers = "{LAYOUT}"\n',
            "all": (f'face_markers = "{DEMO / "layout.json"}"\nhead = "fiducial"\n'
                    f'camera = "{DEMO / "camera.json"}"\nmarker_size_m = 0.03\npupils = true\n')}


class Quiet:
    def write(self, text):
        pass

    def flush(self):
        pass


def write_long_take(path: Path, frames: int, fps: int, trackers: str) -> None:
    """``frames`` frames at ``fps`` of a short performance played forwards and backwards in turn (a
    loop would jump back: a cut, where labels may be lost)."""
    if trackers == "all":
        with open_frames(DEMO / "demo.mp4") as src:
            pictures = [f.image for f in src]
    else:
        clip = render_face_markers(load_layout(LAYOUT), "uv", 20 * fps, static=True, seed=3, fps=fps)
        pictures = clip.frames
    tb = Fraction(1, 90000)
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        h, w = pictures[0].shape[:2]
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        stream.codec_context.time_base = tb
        stream.options = {"g": str(2 * fps), "bf": "3", "preset": "ultrafast", "crf": "16"}
        for k in range(frames):
            j = k % (2 * len(pictures) - 2)
            j = j if j < len(pictures) else 2 * len(pictures) - 2 - j
            frame = av.VideoFrame.from_ndarray(pictures[j], format="bgr24")
            frame.pts, frame.time_base = int(round(k / fps / tb)), tb
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def run(tmp: Path, name: str, workers: int, chunk_frames: int | None, trackers: str) -> tuple[float, Path]:
    extra = "" if chunk_frames is None else f"chunk_frames = {chunk_frames}\nchunk_overlap = 20\n"
    (tmp / f"{name}.toml").write_text(f'[defaults]\noutput_dir = "{name}"\n{TRACKERS[trackers]}'
                                      f'\n[[take]]\ninput = "long.mp4"\n{extra}')
    start = time.perf_counter()
    results = run_batch(load_batch(tmp / f"{name}.toml"), workers=workers, stream=Quiet())
    took = time.perf_counter() - start
    if results[0]["error"]:
        raise SystemExit(f"{name}: {results[0]['error']}")
    return took, Path(results[0]["outputs"][0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--fps", type=int, default=60)
    parser.add_argument("--chunks", default="2,4")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--trackers", choices=tuple(TRACKERS), default="markers")
    args = parser.parse_args()
    frames = int(round(args.minutes * 60 * args.fps))
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        start = time.perf_counter()
        write_long_take(tmp / "long.mp4", frames, args.fps, args.trackers)
        print(f"long take: {frames} frames ({args.minutes:g} min at {args.fps} fps, 640x480, trackers: "
              f"{args.trackers}), written in {time.perf_counter() - start:.1f} s; "
              f"{cv2.getNumThreads()} cores")
        single_s, single_path = run(tmp, "single", 1, None, args.trackers)
        single = load_take(single_path)
        print(f"1 worker, whole take:      {single_s:6.1f} s ({frames / single_s:.0f} frames/s)")
        for n in (int(v) for v in args.chunks.split(",")):
            took, path = run(tmp, f"chunks{n}", args.workers, -(-frames // n), args.trackers)
            print(f"{args.workers} workers, {n} chunks:     {took:6.1f} s "
                  f"(x{single_s / took:.2f} against 1 worker); {compare(single, load_take(path))}")


def compare(single, take) -> str:
    """How a stitched take differs from the single run, frame for frame."""
    a, b = single.markers, take.markers
    both = a.visible & b.visible
    diff = np.abs(a.xy_px[both] - b.xy_px[both]).max() if both.any() else float("nan")
    out = (f"timestamps {'identical' if np.array_equal(take.time_s, single.time_s) else 'DIFFER'}; markers: "
           f"visibility agrees on {100 * np.mean(a.visible == b.visible):.3f} % of frames, positions within "
           f"{diff:.3g} px")
    if single.head is not None:
        ha, hb = single.head, take.head
        ok = ha.valid & hb.valid
        turn = np.rad2deg(quat_angle_between(ha.quat_wxyz[ok], hb.quat_wxyz[ok]))
        out += (f"; head: found alike on {100 * np.mean(ha.valid == hb.valid):.3f} %, within "
                f"{turn.max():.3g} deg ({100 * np.mean(turn > 1e-6):.2f} % of frames differ)")
    if single.pupils is not None:
        pa, pb = single.pupils, take.pupils
        d = np.abs(np.r_[pa.left_px - pb.left_px, pa.right_px - pb.right_px])
        same = np.isnan(np.r_[pa.left_px, pa.right_px]) == np.isnan(np.r_[pb.left_px, pb.right_px])
        out += (f"; pupils: found alike on {100 * same.mean():.3f} %, within {np.nanmax(d):.3g} px "
                f"({100 * np.mean(np.nan_to_num(d) > 1e-6):.2f} % differ), blinks agree on "
                f"{100 * np.mean(pa.blink == pb.blink):.3f} %")
    return out


if __name__ == "__main__":
    main()
