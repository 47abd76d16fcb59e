"""Fiducial head tracking: frames per second at 640x480 and the ratio to decode-only.

    python bench/fiducial.py [--frames 300] [--small | --band]

Renders a marker clip with known pose (tests/synth_fiducial.py), writes it as H.264, then times
decode-only and decode + detection + pose on the same file, and prints the rotation error, per band
of tilt from frontal, beside AprilTag 3's edge fit alone and plain ``cv2.aruco`` (sub-pixel corner
refinement + IPPE) on the same frames. ``--small``: the hard case, a 3.5 cm tag 39-60 px a side.
``--band``: a head band of three 30 mm tags 28 deg apart (``mocap2anim board``) on the same path, beside
its middle tag alone and plain ``cv2.aruco`` on that tag.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synth_fiducial import CAMERA, FiducialClip, band_picture, pose_path, render_clip  # noqa: E402

from mocap2anim.axes import matrix_from_quat, quat_angle_between  # noqa: E402
from mocap2anim.frames import open_frames, write_video  # noqa: E402
from mocap2anim.head.fiducial import FiducialTracker  # noqa: E402
from mocap2anim.head.tag_board import TagBoard  # noqa: E402
from mocap2anim.threads import one_blas_thread  # noqa: E402


def band_clip(n: int, seed: int = 9) -> tuple[FiducialClip, TagBoard]:
    """The synthetic pose path (yaw +-50, pitch +-40, roll +-180 deg, 0.36-0.48 m) with a head band."""
    board = TagBoard.head_band((10, 11, 12), 0.03, 0.09, 28.0)
    rng = np.random.default_rng(seed)
    quats, trans = pose_path(n)
    frames = [band_picture(board, q, t, rng) for q, t in zip(quats, trans)]
    width = 0.03 * CAMERA.fx / trans[:, 2]
    return FiducialClip(frames, quats, trans, width, 0.03, 11), board


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--small", action="store_true", help="a 3.5 cm tag, 39-60 px a side")
    parser.add_argument("--band", action="store_true", help="a head band of three 30 mm tags")
    args = parser.parse_args()
    one_blas_thread()              # as `mocap2anim track` runs the trackers (mocap2anim/threads.py)
    if args.band:
        clip, board = band_clip(args.frames)
        names = ("band", "middle tag alone", "plain cv2")
        make = {"band": lambda: FiducialTracker(CAMERA, None, board=board),
                "middle tag alone": lambda: FiducialTracker(CAMERA, 0.03, marker_id=11),
                "plain cv2": lambda: FiducialTracker(CAMERA, 0.03, marker_id=11, refine="subpixel")}
    else:
        clip = (render_clip(args.frames, seed=9, marker_size_m=0.035) if args.small
                else render_clip(args.frames))
        names = ("mocap2anim", "edges only", "plain cv2")
        make = {name: (lambda r=refine: FiducialTracker(CAMERA, clip.marker_size_m, refine=r))
                for name, refine in zip(names, ("pattern", "edges", "subpixel"))}
    with tempfile.TemporaryDirectory() as tmp:
        video = write_video(Path(tmp) / "fiducial.mp4", clip.frames, fps=30, crf=16)
        start = time.perf_counter()
        with open_frames(video) as src:
            n = sum(1 for _ in src)
        decode = n / (time.perf_counter() - start)
        tracker = make[names[0]]()
        start = time.perf_counter()
        with open_frames(video) as src:
            poses = [tracker(frame.image) for frame in src]
        total = n / (time.perf_counter() - start)
        with open_frames(video) as src:
            decoded = [f.image for f in src]
    # Pose alone, on decoded frames, each tracker the best of three runs (this machine's load varies).
    rates, others = {}, {}
    for name in names:
        best = 0.0
        for _ in range(3):
            other = make[name]()
            start = time.perf_counter()
            others[name] = [other(f) for f in decoded]
            best = max(best, len(decoded) / (time.perf_counter() - start))
        rates[name] = best
    found = np.array([p.found for p in poses])
    err = np.rad2deg(quat_angle_between(np.array([p.quat_wxyz for p in poses])[found], clip.quat_wxyz[found]))
    print(f"clip: {n} frames 640x480, marker {clip.marker_size_m * 1000:.0f} mm, "
          f"{clip.width_px.min():.0f}-{clip.width_px.max():.0f} px wide")
    print(f"decode-only:                 {decode:8.1f} fps")
    print(f"decode + fiducial pose:      {total:8.1f} fps  (ratio to decode-only {total / decode:.2f})")
    print(f"fiducial pose alone:         {rates[names[0]]:8.1f} fps  ({names[1]} {rates[names[1]]:.1f}, "
          f"{names[2]} {rates[names[2]]:.1f}; decoded frames, best of 3)")
    print(f"detected {found.mean():.1%}; rotation error median {np.median(err):.3f} deg, "
          f"p95 {np.percentile(err, 95):.3f} deg, max {err.max():.3f} deg (seed's ARToolKit: up to 7.3 deg)")
    tilt = np.degrees(np.arccos(np.abs([matrix_from_quat(q)[2, 2] for q in clip.quat_wxyz])))
    print(f"{'tilt from frontal':20s} {'frames':>6s}   " + "   ".join(f"{name + ' median / p95':>24s}"
                                                              for name in names))
    for lo, hi in ((0, 10), (10, 30), (30, 90), (0, 90)):
        band = (tilt >= lo) & (tilt < hi)
        row = []
        for ps in (poses, others[names[1]], others[names[2]]):
            ok = band & np.array([p.found for p in ps])
            e = np.rad2deg(quat_angle_between(np.array([p.quat_wxyz for p in ps])[ok], clip.quat_wxyz[ok]))
            row.append(f"{np.median(e):8.3f} / {np.percentile(e, 95):6.3f} deg" if e.size else " " * 24)
        print(f"{lo:3d}-{hi:2d} deg{'':11s} {int(band.sum()):6d}   " + "   ".join(f"{r:>24s}" for r in row))


if __name__ == "__main__":
    main()
