"""Peak memory of tracking against the take's length: does it stay flat?

    python bench/memory.py [--minutes 1,10]

The demo (a performer with 11 coloured facial markers) is looped into takes of each length at 60
frames a second and 320x240, then tracked (facial markers, colours calibrated beforehand; with
``--trackers all`` also the head tag and the pupils) and saved
as JSON and as a binary take, each in a fresh process: the memory in use after tracking and the peak
after saving are printed, and the peak's growth per frame extrapolated to an hour (216,000 frames;
``--minutes 1,60`` measures the hour itself).

The peak is the process's high-water mark (``VmHWM``), not ``getrusage``'s ``ru_maxrss``, which on
Linux keeps the parent's peak across ``exec`` (this bench's parent holds the looped frames).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from mocap2anim.demo import find_repo_dir
from mocap2anim.frames import open_frames, write_video
from mocap2anim.markers.face_tracker import FaceMarkerTracker
from mocap2anim.markers.layout import load_layout
from mocap2anim.spool import BLOCK_ROWS, MEMORY_BLOCKS

SIZE = (320, 240)
FPS = 60


def _status_mb(key: str) -> float:
    status = Path("/proc/self/status").read_text().split()
    return int(status[status.index(key + ":") + 1]) / 1024


def _options(layout: str, trackers: str):
    from mocap2anim.track import TrackOptions

    if trackers == "markers":
        return TrackOptions(face_markers=layout)
    folder = find_repo_dir("examples/demo")
    manifest = json.loads((folder / "demo.json").read_text())
    return TrackOptions(head="fiducial", camera=str(folder / manifest["camera"]),
                        fiducial_dict=manifest["fiducial_dict"], marker_size_m=manifest["marker_size_m"],
                        face_markers=layout, pupils=True)


def _child(video: str, layout: str, out: str, trackers: str) -> None:
    from mocap2anim.take import save_take
    from mocap2anim.track import track

    take = track(video, _options(layout, trackers), progress=False)
    rss_mb = _status_mb("VmRSS")
    save_take(take, out, force=True)
    peak_mb = _status_mb("VmHWM")
    found = {name: float(np.mean(seen)) for name, seen in (
        ("head", None if take.head is None else take.head.valid),
        ("markers", take.markers.visible), ("pupils", None if take.pupils is None else ~take.pupils.blink
                                              & np.isfinite(take.pupils.left_px[:, 0]))) if seen is not None}
    print(json.dumps({"frames": take.frame_count, "rss_mb": rss_mb, "peak_mb": peak_mb, "found": found}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", default="1,10")
    parser.add_argument("--trackers", choices=("markers", "all"), default="markers",
                        help="the 11 facial markers, or with them the demo's tag and the pupils")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(*args.child)
        return
    example = find_repo_dir("examples/demo")
    with open_frames(example / "demo.mp4") as src:
        loop = [cv2.resize(f.image, SIZE, interpolation=cv2.INTER_AREA) for f in src]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        doc = json.loads((example / "layout.json").read_text())
        doc["max_area_px"] = int(doc.get("max_area_px", 600) * (SIZE[0] / 640) ** 2)
        layout_path = tmp / "layout.json"
        layout_path.write_text(json.dumps(doc))
        tracker = FaceMarkerTracker(load_layout(layout_path), doc.get("mode", "colour"))
        tracker.warm_up(loop[:tracker.warmup_frames])
        assert tracker.classes is not None
        doc["ranges"] = {n: {k: getattr(c.range, k) for k in ("h_min", "h_max", "s_min", "s_max", "v_min",
                                                               "v_max")}
                         for n, c in tracker.classes.items()}
        layout_path.write_text(json.dumps(doc))
        rows = []
        for minutes in (float(v) for v in args.minutes.split(",")):
            n = int(round(minutes * 60 * FPS))
            video = tmp / f"take_{n}.mp4"
            # Forwards then backwards: the markers never jump from the last frame to the first.
            cycle = loop + loop[-2:0:-1]
            write_video(video, (cycle[k % len(cycle)] for k in range(n)), fps=FPS, crf=23)
            for suffix in (".json", ".npz"):
                out = subprocess.run([sys.executable, __file__, "--child", str(video), str(layout_path),
                                      str(tmp / f"take{suffix}"), args.trackers],
                                     capture_output=True, text=True, check=True)
                r = json.loads(out.stdout.strip().splitlines()[-1]) | {"suffix": suffix}
                rows.append(r)
                print(f"{minutes:g} min ({r['frames']} frames), saved as {suffix}: "
                      f"{r['rss_mb']:.0f} MB in use after tracking, peak {r['peak_mb']:.0f} MB after saving "
                      f"(found: " + ", ".join(f"{k} {v:.0%}" for k, v in r["found"].items()) + ")")
            video.unlink()
        for suffix in (".json", ".npz"):
            mine = [r for r in rows if r["suffix"] == suffix]
            if len(mine) >= 2:
                a, b = mine[0], mine[-1]
                per_frame = (b["peak_mb"] - a["peak_mb"]) * 1024 * 1024 / (b["frames"] - a["frames"])
                hour = a["peak_mb"] + per_frame * (216_000 - a["frames"]) / 1024 / 1024
                if b["frames"] >= 216_000:
                    print(f"{suffix}: an hour's peak is {b['peak_mb'] - a['peak_mb']:.0f} MB above the "
                          f"{a['frames']}-frame take's")
                else:
                    print(f"{suffix}: peak grows {per_frame:.0f} bytes a frame from {a['frames']} to "
                          f"{b['frames']} frames; at that rate an hour at {FPS} fps would be about "
                          f"{hour:.0f} MB ({hour - a['peak_mb']:.0f} MB above the {a['frames']}-frame take; "
                          f"an upper bound: a column goes to disk after {MEMORY_BLOCKS * BLOCK_ROWS} rows)")


if __name__ == "__main__":
    main()
