"""Peak memory of tracking against the take's length: does it stay flat?

    python bench/memory.py [--minutes 1,10]

The demo (a performer with 11 coloured facial markers) is looped into takes of each length at 60
frames a second and 320x240, then tracked (facial markers, colours calibrated beforehand) and saved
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

from mocap2anim.demo import find_repo_dir
from mocap2anim.frames import open_frames, write_video
from mocap2anim.markers.face_tracker import FaceMarkerTracker
from mocap2anim.markers.layout import load_layout

SIZE = (320, 240)
FPS = 60


def _status_mb(key: str) -> float:
    status = Path("/proc/self/status").read_text().split()
    return int(status[status.index(key + ":") + 1]) / 1024


def _child(video: str, layout: str, out: str) -> None:
    from mocap2anim.take import save_take
    from mocap2anim.track import TrackOptions, track

    take = track(video, TrackOptions(face_markers=layout), progress=False)
    rss_mb = _status_mb("VmRSS")
    save_take(take, out, force=True)
    peak_mb = _status_mb("VmHWM")
    print(json.dumps({"frames": take.frame_count, "rss_mb": rss_mb, "peak_mb": peak_mb}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", default="1,10")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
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
                                      str(tmp / f"take{suffix}")], capture_output=True, text=True, check=True)
                r = json.loads(out.stdout.strip().splitlines()[-1]) | {"suffix": suffix}
                rows.append(r)
                print(f"{minutes:g} min ({r['frames']} frames), saved as {suffix}: "
                      f"{r['rss_mb']:.0f} MB in use after tracking, peak {r['peak_mb']:.0f} MB after saving")
            video.unlink()
        for suffix in (".json", ".npz"):
            mine = [r for r in rows if r["suffix"] == suffix]
            if len(mine) >= 2:
                a, b = mine[0], mine[-1]
                per_frame = (b["peak_mb"] - a["peak_mb"]) * 1024 * 1024 / (b["frames"] - a["frames"])
                hour = a["peak_mb"] + per_frame * (216_000 - a["frames"]) / 1024 / 1024
                print(f"{suffix}: peak grows {per_frame:.0f} bytes a frame; an hour at {FPS} fps: about "
                      f"{hour:.0f} MB ({hour - a['peak_mb']:.0f} MB above the {a['frames']}-frame take)")


if __name__ == "__main__":
    main()
