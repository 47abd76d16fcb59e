"""Markerless tracking: speed, and whether a held expression holds still without softening a snap.

1. Frames a second at 640x480, excluding decode, for the face-landmark tracker (``track --landmarks``:
   model, feature points, head pose, eyes) beside the model alone (compare the marker trackers'
   figures of ``bench/pipeline.py``).
2. The rendered performer of ``tests/render3d.py`` (no markers, no tag, head still) holds a smile for
   0.8 s and then snaps its jaw open within one frame: the spread of the FAPs over the hold (in mm on
   this face) and the jaw's 10-90 % rise time, raw and with the timeline's zero-phase One-Euro
   smoothing (``export --smooth``).
3. The same performer turning its head up to 42 deg in yaw: head rotation error (from the first frame)
   and pupils (e <= 0.05, the share of open-eye frames) by how far the head is turned, for the landmarks
   and for the pupil tracker (``--pupils``) side by side.

2 and 3 need ``bpy`` (the renders, cached in the temp folder).

Needs the landmarks extra.

    python bench/landmarks.py
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mocap2anim.camera import Camera  # noqa: E402
from mocap2anim.frames import open_frames  # noqa: E402
from mocap2anim.landmarks.facemesh import FaceMesh, check_installed, quiet_descriptor  # noqa: E402
from mocap2anim.landmarks.tracker import LandmarkTracker  # noqa: E402


def main() -> None:
    check_installed()
    video = Path(__file__).resolve().parents[1] / "examples" / "demo" / "demo.mp4"
    with open_frames(str(video)) as src:
        frames = [cv2.resize(f.image, (640, 480)) for f in src]
    rgb = [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames]
    best_model = best_tracker = np.inf
    for _ in range(3):
        model = FaceMesh(video=True)
        t = time.perf_counter()
        for im in rgb:
            model(im)
        best_model = min(best_model, time.perf_counter() - t)
        tracker = LandmarkTracker(Camera.from_fov(640, 480, warn=False))
        t = time.perf_counter()
        for im in frames:
            tracker(im)
        best_tracker = min(best_tracker, time.perf_counter() - t)
    n = len(frames)
    print(f"{n} frames of examples/demo/demo.mp4 at 640x480, best of 3, decode excluded")
    print(f"  FaceMesh alone            {n / best_model:7.1f} fps")
    print(f"  landmark tracker (all)    {n / best_tracker:7.1f} fps   (target >= 100)")
    hold_and_snap_figures()
    turned_head_figures()


def _bare_render(what: str, name: str, **kwargs):
    """(clip, camera file) of the performer without markers or tag (``tests/render3d.py``, cached in the
    temp folder), or None without ``bpy``."""
    try:
        import bpy  # noqa: F401
    except ImportError:
        print(f"(no bpy: the {what} render is skipped)")
        return None
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import render3d

    print(f"\nrendering the {what} (once; cached in the temp folder) ...", flush=True)
    with quiet_descriptor(1):                 # Blender reports every frame it saves
        clip = render3d.cached_clip(Path(tempfile.gettempdir()) / "mocap2anim-bench", name, markers=False,
                                    tag=False, **kwargs)
    return clip, render3d.write_camera(clip.video.parent / "camera.json")


def hold_and_snap(n: int = 66):
    """Neutral for 0.5 s, a smile rising to 0.8 by 0.8 s and held, the jaw open 0.9 from 1.6 s on (one
    frame half way); head, eyes and brows still."""
    from render3d import FPS, HEAD_DISTANCE_M, Performance

    t = np.arange(n) / FPS
    smile = np.clip((t - 0.5) / 0.3, 0, 1) * 0.8
    jaw = np.where(t >= 1.6, 0.9, 0.0)
    jaw[np.argmax(t >= 1.6)] = 0.45
    zeros = np.zeros(n)
    return Performance(t, np.zeros((n, 3)), np.tile([0.0, HEAD_DISTANCE_M, 0.0], (n, 1)),
                       {"jaw_open": jaw, "smile_L": smile, "smile_R": smile, "brow_up_L": zeros,
                        "brow_up_R": zeros, "upper_lip_up": zeros}, np.zeros((n, 2)), zeros)


def hold_and_snap_figures() -> None:
    from mocap2anim.animation import animation_for
    from mocap2anim.mpeg4 import FAP_BY_NAME
    from mocap2anim.track import TrackOptions, track

    rendered = _bare_render("held expression", "hold", make=hold_and_snap)
    if rendered is None:
        return
    clip, camera = rendered
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        take = track(str(clip.video), TrackOptions(landmarks=True, camera=str(camera)), progress=False)
    fapus_m = clip.truth["fapus_m"]
    t_truth = np.array(clip.truth["time_s"])
    jaw_truth = np.array(clip.truth["faps"]["open_jaw"])
    print("\nheld smile 0.9-1.55 s, jaw snap at 1.6 s (rendered, head still; FAP spread in mm on this face)")
    print(f"  {'smoothing':<12}{'corner stretch':>15}{'corner raise':>13}{'jaw':>7}{'inner brow':>11}"
          f"{'jaw step':>10}{'rise 10-90%':>13}")
    for smooth in (None, "3", "1.5", "0.5,0.2"):
        anim = animation_for(take, 30, smooth=smooth)
        ts, f = anim.grid.times_s, anim.faps
        hold = (ts >= 0.9) & (ts < 1.55)
        row = []
        for name in ("stretch_l_cornerlip_o", "raise_l_cornerlip_o", "open_jaw", "raise_l_i_eyebrow"):
            unit = fapus_m[FAP_BY_NAME[name].unit]           # metres per FAP unit
            row.append(np.std(f.values[hold, f.names.index(name)]) * unit * 1000)
        jaw = f.values[:, f.names.index("open_jaw")]
        before, after = np.median(jaw[(ts > 1.2) & (ts < 1.55)]), np.median(jaw[ts > 1.75])
        u = (jaw - before) / (after - before)
        late = ts > 1.3
        rise = ts[np.argmax((u > 0.9) & late)] - ts[np.argmax((u > 0.1) & late)]
        step = (after - before) / (np.median(jaw_truth[t_truth > 1.75])
                                   - np.median(jaw_truth[(t_truth > 1.2) & (t_truth < 1.55)]))
        print(f"  {smooth or 'none':<12}" + "".join(f"{v:>{w}.2f}" for v, w in zip(row, (15, 13, 7, 11)))
              + f"{step:>9.0%} {rise * 1000:>9.0f} ms")
    print("  (truth: the jaw's rise 10-90 % is one frame, 33 ms)")



def turned_head_figures() -> None:
    from mocap2anim.axes import quat_angle_between, quat_conjugate, quat_multiply
    from mocap2anim.track import TrackOptions, track

    rendered = _bare_render("turning head", "turn", perf_kwargs={"head_deg": 2.6})
    if rendered is None:
        return
    clip, camera = rendered
    truth = clip.truth
    yaw = np.abs(np.array(truth["head_rot_deg"])[:, 0])
    left, right = np.array(truth["pupils_left_px"]), np.array(truth["pupils_right_px"])
    eyes = np.linalg.norm(left - right, axis=1)
    open_eyes = np.array(truth["eyes_open"])
    bands = ((0, 15), (15, 25), (25, 35), (35, 50))
    print(f"head turning up to {yaw.max():.0f} deg in yaw (rendered; e: the worse eye's error over the eye "
          f"distance)")
    print(f"  {'|yaw|, deg':<12}" + "".join(f"{f'{lo}-{hi}':>12}" for lo, hi in bands))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        marks = track(str(clip.video), TrackOptions(landmarks=True, camera=str(camera)), progress=False)
        seed = track(str(clip.video), TrackOptions(pupils=True), progress=False)
    q, qt = marks.head.quat_wxyz, np.array(truth["head_quat_wxyz"])
    err = np.degrees(quat_angle_between(quat_multiply(quat_conjugate(q[0]), q),
                                        quat_multiply(quat_conjugate(qt[0]), qt)))
    print(f"  {'head, median':<12}" + "".join(f"{np.nanmedian(err[(yaw >= lo) & (yaw < hi)]):>10.1f} °"
                                              for lo, hi in bands) + "   (landmarks)")
    for name, take in (("landmarks", marks), ("--pupils", seed)):
        p = take.pupils
        e = np.maximum(np.linalg.norm(p.left_px - left, axis=1), np.linalg.norm(p.right_px - right, axis=1))
        e = e / eyes
        cells = []
        for lo, hi in bands:
            m = open_eyes & (yaw >= lo) & (yaw < hi)
            cells.append(f"{np.mean(e[m] <= 0.05):>11.0%}" if m.any() else f"{'-':>11}")
        print(f"  {'pupils':<12}" + " ".join(cells) + f"   ({name})")


if __name__ == "__main__":
    main()
