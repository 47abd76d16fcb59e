"""End-to-end speed of the demo pipeline: frames per second and the ratio to decode-only.

    python bench/pipeline.py

Runs what ``mocap2anim demo`` runs on the shipped example (fiducial head, 11 facial markers, pupils,
then 24 fps animation, USD on the sample rig), timing tracking and export separately.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from mocap2anim.animation import animation_from_take
from mocap2anim.demo import find_repo_dir
from mocap2anim.export.usd import write_usd
from mocap2anim.frames import open_frames
from mocap2anim.track import TrackOptions, track


def main() -> None:
    example = find_repo_dir("examples/demo")
    rigs = find_repo_dir("rigs")
    m = json.loads((example / "demo.json").read_text())
    video = example / m["video"]
    start = time.perf_counter()
    with open_frames(video) as src:
        n = sum(1 for _ in src)
    decode = n / (time.perf_counter() - start)
    options = TrackOptions(head=m["head"], camera=str(example / m["camera"]),
                           fiducial_dict=m["fiducial_dict"],
                           marker_size_m=m["marker_size_m"], face_markers=str(example / m["layout"]),
                           pupils=m["pupils"])
    start = time.perf_counter()
    take = track(str(video), options, progress=False)
    tracked = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        anim = animation_from_take(take, 24, "fap")
        write_usd(anim, Path(tmp) / "demo.usda", rigs / "head_rig.usda")
        exported = time.perf_counter() - start
    total = tracked + exported
    print(f"demo take: {n} frames 640x480")
    print(f"decode-only:                                   {decode:8.1f} fps")
    print(f"track (fiducial + 11 markers + pupils), decode included: {n / tracked:8.1f} fps")
    print(f"export (resample + FAPs + retarget + USD):     {exported:.3f} s")
    print(f"end to end: {n / total:.1f} fps, ratio to decode-only {n / total / decode:.2f}")


if __name__ == "__main__":
    main()
