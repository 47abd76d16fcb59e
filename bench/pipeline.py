"""Speed of the whole pipeline: each tracker alone and all together, at three frame sizes, against
decode-only, then the export.

    python bench/pipeline.py [--sizes 320x240,640x480,1280x960] [--long 5]

The shipped demo (a performer rendered in 3D: head-band AprilTag, 11 coloured facial markers, pupils)
is re-encoded at each size (H.264, crf 18; 4:3 like the demo, so 1280x960 stands for the 720p class),
with the camera and the layout's largest marker area scaled to it. Every tracking figure includes
decoding (``track`` decodes as it goes) and excludes the one-off start-up: the modules are imported
and the colours calibrated before the clock starts (both are printed first). Each figure is the best
of ``--repeat`` runs (this machine's timings vary by a quarter from run to run).

The demo is 4 s long, so its one-off costs in the take (the pupil tracker's first search of the whole
frame, the fiducial's first detection) weigh on its rates as they would not on a real take's. All
together is therefore also timed on a long take: the demo's frames played forward and back ``--long``
times over (the performance goes on without a cut, at 30 fps), decoding included.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path

import cv2

from mocap2anim.animation import animation_from_take
from mocap2anim.demo import find_repo_dir
from mocap2anim.errors import InputError
from mocap2anim.export.usd import write_usd
from mocap2anim.frames import open_frames, write_video
from mocap2anim.markers.face_tracker import FaceMarkerTracker
from mocap2anim.markers.layout import load_layout
from mocap2anim.track import TrackOptions, track


def _decode_fps(path: Path, repeat: int) -> tuple[int, float]:
    best = 0.0
    for _ in range(repeat):
        start = time.perf_counter()
        with open_frames(path) as src:
            n = sum(1 for _ in src)
        best = max(best, n / (time.perf_counter() - start))
    return n, best


def _calibrated_layout(video: Path, layout_path: Path, scale: float, out: Path) -> tuple[Path, float]:
    """The layout with its colour ranges calibrated on the first frames (as a batch gives chunks)."""
    doc = json.loads(layout_path.read_text())
    doc["max_area_px"] = int(doc.get("max_area_px", 600) * scale * scale)
    out.write_text(json.dumps(doc))
    tracker = FaceMarkerTracker(load_layout(out), doc.get("mode", "colour"))
    with open_frames(video) as src:
        frames = [f.image for _, f in zip(range(tracker.warmup_frames), src)]
    start = time.perf_counter()
    tracker.warm_up(frames)
    took = time.perf_counter() - start
    assert tracker.classes is not None
    doc["ranges"] = {name: {k: getattr(c.range, k) for k in ("h_min", "h_max", "s_min", "s_max", "v_min",
                                                              "v_max")}
                     for name, c in tracker.classes.items()}
    out.write_text(json.dumps(doc))
    return out, took


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="320x240,640x480,1280x960")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    parser.add_argument("--long", type=int, default=5,
                        help="the long take is the demo played forward and back this many times (0: none)")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    example, rigs = find_repo_dir("examples/demo"), find_repo_dir("rigs")
    m = json.loads((example / "demo.json").read_text())
    with open_frames(example / m["video"]) as src:
        source = [(f.image, f.time_s) for f in src]
    head = dict(head="fiducial", camera=str(example / m["camera"]), fiducial_dict=m["fiducial_dict"],
                marker_size_m=m["marker_size_m"])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        start = time.perf_counter()
        track(example / m["video"], TrackOptions(**head, pupils=True), progress=False, frames=(0, 2))
        print(f"start-up: imports and first frames {time.perf_counter() - start:.2f} s (once per process)")
        for size in args.sizes.split(","):
            w, h = (int(v) for v in size.split("x"))
            video = tmp / f"demo_{w}x{h}.mp4"
            write_video(video, (cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA) for img, _ in source),
                        [t for _, t in source], fps=30, crf=18)
            n, decode = _decode_fps(video, args.repeat)
            try:
                layout, calibration = _calibrated_layout(video, example / m["layout"], w / 640,
                                                         tmp / f"layout_{w}.json")
            except InputError as e:     # the markers are a few pixels across at the smallest sizes
                print(f"\n{w}x{h}, {n} frames: decode-only {decode:.0f} fps; facial markers left out: {e}")
                layout = None
            else:
                print(f"\n{w}x{h}, {n} frames: decode-only {decode:.0f} fps; colour calibration "
                      f"{calibration:.2f} s (once per take)")
            markers = {} if layout is None else {"face_markers": str(layout)}
            runs = {"fiducial head": TrackOptions(**head),
                    **({} if layout is None else {"11 facial markers": TrackOptions(**markers)}),
                    "pupils": TrackOptions(pupils=True),
                    "all together": TrackOptions(**head, **markers, pupils=True)}
            for name, options in runs.items():
                best = 0.0
                for _ in range(args.repeat):
                    start = time.perf_counter()
                    take = track(video, options, progress=False)
                    best = max(best, take.frame_count / (time.perf_counter() - start))
                print(f"  {name:18s} {best:7.1f} fps with decode, {best / decode:.2f} of decode-only")
            if args.long > 0:
                images = [cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA) for img, _ in source]
                played = [img for k in range(args.long) for img in (images if k % 2 == 0 else images[::-1])]
                long_video = write_video(tmp / f"long_{w}x{h}.mp4", played,
                                         [i / 30 for i in range(len(played))], fps=30, crf=18)
                start = time.perf_counter()
                long_take = track(long_video, runs["all together"], progress=False)
                rate = long_take.frame_count / (time.perf_counter() - start)
                print(f"  {'all, a long take':18s} {rate:7.1f} fps with decode ({long_take.frame_count} "
                      f"frames: the demo forward and back {args.long} times, one run)")
        start = time.perf_counter()
        anim = animation_from_take(take, 24, "fap")
        write_usd(anim, tmp / "demo.usda", rigs / "head_rig.usda")
        print(f"\nexport of the last take (resample + FAPs + retarget + USD): "
              f"{time.perf_counter() - start:.3f} s")


if __name__ == "__main__":
    main()
