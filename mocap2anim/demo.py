"""``mocap2anim demo``: the whole pipeline on the shipped example, with pictures and an accuracy summary.

track (head fiducial, 11 facial markers, pupils; or, with ``--markerless``, the face landmarks alone on
``examples/markerless``) -> take.json -> 24 fps -> demo.usda (on the sample rig) and demo.blend (when
bpy is installed) -> overlay.mp4, curves.png, summary.txt (accuracy against the example's ground truth).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from .atomic import check_output_path
from .errors import InputError, OutputError

__all__ = ["run_demo", "find_repo_dir", "DemoResult", "OUTPUTS"]

OUTPUTS = ("take.json", "demo.usda", "demo.blend", "demo.wav", "demo.reference.mp4", "overlay.mp4",
           "curves.png", "summary.txt")


def find_repo_dir(relative: str) -> Path:
    """``examples/demo`` or ``rigs``: in the current folder, else beside the installed package's source."""
    for base in (Path.cwd(), Path(__file__).resolve().parents[1]):
        if (base / relative).is_dir():
            return base / relative
    raise InputError(f"cannot find {relative!r}: run 'mocap2anim demo' from the mocap2anim repository folder")


@dataclass
class DemoResult:
    folder: Path
    written: list[Path] = field(default_factory=list)
    accuracy: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def _accuracy(take, anim, truth: dict) -> dict:
    """Every tracker and the exported animation against the example's ground truth."""
    from .axes import quat_angle_between
    from .mpeg4 import AU_RAD

    acc: dict = {}
    h = take.head
    if h is not None:
        q = np.array(truth["head_quat_wxyz"])
        measured = h.quat_wxyz
        if h.method == "landmarks":
            # Its head frame is the camera's at the first frame with a face: compare rotations from there.
            from .axes import quat_conjugate, quat_multiply

            first = int(np.flatnonzero(h.valid)[0]) if h.valid.any() else 0
            measured = quat_multiply(quat_conjugate(measured[first]), measured)
            q = quat_multiply(quat_conjugate(q[first]), q)
        e = np.rad2deg(quat_angle_between(measured[h.valid], q[h.valid]))
        acc["head_method"] = h.method
        acc["head_found"] = float(h.valid.mean())
        acc["head_median_deg"], acc["head_p95_deg"] = float(np.median(e)), float(np.percentile(e, 95))
        if anim.head_quat_wxyz is not None and len(anim.grid.times_s) == len(q):
            # What the rig gets: rotation from the neutral pose (the truth's first frames are neutral).
            from .axes import quat_conjugate, quat_multiply

            rel_truth = quat_multiply(quat_conjugate(np.array(truth["head_quat_wxyz"])[:1]),
                                      np.array(truth["head_quat_wxyz"]))
            ok = np.isfinite(anim.head_quat_wxyz).all(axis=1)
            e = np.rad2deg(quat_angle_between(anim.head_quat_wxyz[ok], rel_truth[ok]))
            acc["head_keyed_median_deg"], acc["head_keyed_max_deg"] = float(np.median(e)), float(e.max())
    m = take.markers
    if m is not None:
        # The truth's feature points, as the take names them (a landmark take tracks more).
        cols = [m.names.index(n) for n in truth["marker_fdps"]]
        xy, tr = m.xy_px[:, cols], np.array(truth["markers_px"])
        d = np.linalg.norm(xy - tr, axis=2)
        acc["markers_visible"] = float(m.visible[:, cols].mean())
        acc["markers_median_px"], acc["markers_max_px"] = float(np.nanmedian(d)), float(np.nanmax(d))
        # The motion from the first frame: a landmark model's point is its own idea of where a feature
        # point lies (millimetres from where the render marks it), and what is animated is how it moves.
        moved = np.linalg.norm((xy - xy[:1]) - (tr - tr[:1]), axis=2)
        acc["markers_motion_median_px"] = float(np.nanmedian(moved))
    p = take.pupils
    if p is not None:
        blink = np.array(truth["blink"])
        open_ = np.array(truth.get("eyes_open", ~blink))
        left, right = np.array(truth["pupils_left_px"]), np.array(truth["pupils_right_px"])
        es = np.linalg.norm(left - right, axis=1)
        e = np.maximum(np.linalg.norm(p.left_px - left, axis=1), np.linalg.norm(p.right_px
                                                                                - right, axis=1)) / es
        acc["pupils_within_005"] = float(np.mean(e[open_] <= 0.05))
        acc["pupils_median_px"] = float(np.nanmedian(np.concatenate(
            [np.linalg.norm(getattr(p, f"{s}_px") - np.array(truth[f"pupils_{s}_px"]), axis=1)[open_]
             for s in ("left", "right")])))
        scored = blink | open_
        tp = int(np.sum(p.blink & blink))
        acc["blink_recall"] = tp / max(int(blink.sum()), 1)
        acc["blink_precision"] = tp / max(int(np.sum(p.blink & scored)), 1)
        if "yaw_l_eyeball" in anim.faps and len(anim.grid.times_s) == len(blink):
            gaze = np.array(truth["gaze_deg"])
            deg = lambda n: np.rad2deg(anim.faps[n] * AU_RAD)
            errs = [np.abs(deg(f"{axis}_{side}_eyeball") - gaze[:, i])[open_]
                    for side in ("l", "r") for i, axis in enumerate(("yaw", "pitch"))]
            acc["gaze_median_deg"] = float(np.nanmedian(np.concatenate(errs)))
    if "faps" in truth and len(anim.grid.times_s) == len(truth["time_s"]):
        corr = {}
        for name, values in truth["faps"].items():
            t = np.array(values)
            if np.ptp(t) >= 80 and name in anim.faps and np.isfinite(anim.faps[name]).sum() > 2:
                v = anim.faps[name]
                ok = np.isfinite(v)
                corr[name] = float(np.corrcoef(v[ok], t[ok])[0, 1])
        if corr:
            acc["fap_correlation"] = corr
    return acc


def run_demo(out_dir: str | Path, force: bool = False, progress: bool | None = None,
             example: str = "demo") -> DemoResult:
    """Run the demo into ``out_dir`` (created if missing).

    Parameters
    ----------
    example : {"demo", "markerless"}
        ``examples/demo`` (fiducial, 11 facial markers, pupils) or ``examples/markerless`` (the face
        landmarks alone; needs the landmarks extra).

    Raises
    ------
    OutputError
        An output exists and ``force`` is false (checked before any work).
    NotAvailableError
        The markerless example without the landmarks extra.
    """
    from .animation import animation_from_take
    from .camera import load_camera
    from .export.take_export import ExportSpec, animation_for, export_take
    from .export.usd import validate_stage
    from .media import media_beside
    from .overlay import write_overlay
    from .plot import plot_take
    from .take import save_take
    from .track import TrackOptions, track

    folder = find_repo_dir(f"examples/{example}")
    rigs = find_repo_dir("rigs")
    manifest = json.loads((folder / "demo.json").read_text())
    options = TrackOptions(head=manifest.get("head", "none"), camera=str(folder / manifest["camera"]),
                           fiducial_dict=manifest.get("fiducial_dict", "apriltag_36h11"),
                           marker_size_m=manifest.get("marker_size_m"),
                           face_markers=str(folder / manifest["layout"]) if "layout" in manifest else None,
                           pupils=manifest.get("pupils", False), landmarks=manifest.get("landmarks", False))
    options.check()
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"demo output {str(out)!r} is a file, expected a folder")
    out.mkdir(parents=True, exist_ok=True)
    for name in OUTPUTS:
        check_output_path(out / name, force)
    result = DemoResult(out)
    start = time.perf_counter()
    video = folder / manifest["video"]
    take = track(str(video), options, progress=progress)
    result.seconds["track"] = time.perf_counter() - start
    result.written.append(save_take(take, out / "take.json", force=force))
    t0 = time.perf_counter()
    # What export_take keys onto the sample rig, for the summary and the sound.
    from .export.usd import rig_blend_shapes

    anim = animation_for(take, 24).for_rig(rig_blend_shapes(rigs / "head_rig.usda"))
    # The sound and reference video beside both writers' outputs (demo.wav, demo.reference.mp4).
    media = media_beside(out / "demo.usda", take.source, anim.grid.times_s, anim.grid.fps, force=force)
    result.written += [p for p in (media.sound.path if media.sound else None, media.reference)
                       if p is not None]
    if media.sound is not None:
        result.notes.append(f"sound: {media.sound.path.name} from frame {1 + media.sound.frame_offset} in "
                            f"demo.blend and demo.usda (a tone as each blink begins); reference video: "
                            f"{media.reference.name if media.reference else 'none'}")
    # Both outputs through the command line's export path, sharing one sound and reference video.
    usd = export_take(take, ExportSpec(out / "demo.usda", Fraction(24), "fap", str(rigs / "head_rig.usda")),
                      force=force, media=media)
    result.written.append(usd.output)
    problems = validate_stage(out / "demo.usda")
    if problems:
        result.notes.append(f"USD validation: {problems}")
    result.seconds["usd"] = time.perf_counter() - t0
    try:
        import bpy  # noqa: F401  (the .blend writer needs it)
    except ImportError:
        result.notes.append("demo.blend skipped: the bpy module is not installed (pip install "
                            "'mocap2anim[blender]')")
    else:
        t0 = time.perf_counter()
        blend = export_take(take,
                            ExportSpec(out / "demo.blend", Fraction(24), "fap", str(rigs / "head_rig.blend")),
                            force=force, media=media)
        result.written.append(blend.output)
        result.notes.append(f"demo.blend: {blend.text}")
        result.seconds["blend"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    result.written.append(write_overlay(take, video, out
                                        / "overlay.mp4", load_camera(folder / manifest["camera"]),
                                        force=force))
    result.written.append(plot_take(take, out / "curves.png", force=force))
    result.seconds["pictures"] = time.perf_counter() - t0
    truth = json.loads((folder / manifest["truth"]).read_text())
    # At the example's own rate the exported channels line up frame for frame with the truth.
    result.accuracy = _accuracy(take, animation_from_take(take, truth.get("fps", 24), "fap"), truth)
    lines = [f"mocap2anim demo on {video.name}: {take.frame_count} frames ({take.duration_s:.2f} s)",
             f"animation: {anim.frame_count} frames at 24 fps, {len(anim.shape_keys)} shape keys, head and "
             f"eye joints",
             "accuracy against the example's ground truth:"]
    a = result.accuracy
    if "head_median_deg" in a:
        how = " from the first frame" if a["head_method"] == "landmarks" else ""
        lines.append(f"  head rotation ({a['head_method']}{how}): found in {a['head_found']:.0%} of "
                     f"frames, error median {a['head_median_deg']:.2f} deg, 95th percentile "
                     f"{a['head_p95_deg']:.2f} deg")
    if "head_keyed_median_deg" in a:
        lines.append(f"  head rotation keyed on the rig (from neutral, smoothed): error median "
                     f"{a['head_keyed_median_deg']:.2f} deg, max {a['head_keyed_max_deg']:.2f} deg")
    if "markers_median_px" in a:
        what = "feature points (landmarks)" if take.options["track"].get("landmarks") else "facial markers"
        lines.append(f"  {what}: visible {a['markers_visible']:.1%}, error median "
                     f"{a['markers_median_px']:.2f} px, max {a['markers_max_px']:.2f} px; their motion from "
                     f"the first frame {a['markers_motion_median_px']:.2f} px off (median)")
    if "pupils_median_px" in a:
        lines.append(f"  pupils: e <= 0.05 on {a['pupils_within_005']:.0%} of open-eye frames, error median "
                     f"{a['pupils_median_px']:.2f} px; blinks recall {a['blink_recall']:.0%}, precision "
                     f"{a['blink_precision']:.0%}")
    if "gaze_median_deg" in a:
        lines.append(f"  gaze (exported, eyeballs carried by the head's pose): error median "
                     f"{a['gaze_median_deg']:.1f} deg")
    if "fap_correlation" in a:
        c = a["fap_correlation"]
        lines.append(f"  FAPs against the rendered face: correlation "
                     f"{min(c.values()):.2f}..{max(c.values()):.2f} over "
                     f"{len(c)} driven FAPs (lowest: {min(c, key=c.get)})")
    lines += [f"time: {', '.join(f'{k} {v:.1f} s' for k, v in result.seconds.items())}"] + result.notes
    from .atomic import atomic_output

    with atomic_output(out / "summary.txt", force) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    result.written.append(out / "summary.txt")
    return result
