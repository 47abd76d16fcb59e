"""Where the markerless FAPs lose their correlation with the truth (issue #17).

The markerless example (``examples/markerless``, or another clip rendered by ``tests/render3d.py``
without markers or tag, in a folder with its ``clip.mp4``, ``camera.json`` and ``truth.json``) is
tracked with ``--landmarks``; then parts of the take are replaced by the render's truth, and for each
variant the correlation of every FAP with the true FAP is printed (the measure of
``tests/test_landmarks.py``):

1. as tracked;
2. the rendered feature points (brows, lips, chin, nostrils) at their true image positions, the
   tracked eye corners, the model's head pose;
3. as 2, with the eye corners too at the true image positions of their skin (with the nostrils, the
   rigid points of a landmarks take, :data:`mocap2anim.fdp.LANDMARK_RIGID_FDPS`, whose mean offset
   from neutral is taken out of every point);
4. as 3, with the true head pose (rotation and translation).

Before them, each rendered feature point's vertical image error (its motion from the first frame
against the true motion, px) as the model tracks it. A variant that reaches the truth where the one
before it does not names what the tracker must get right.

Needs the landmarks extra.

    python bench/landmarks_budget.py [--clip FOLDER]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import fsolve

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import render3d  # noqa: E402
from fap_truth import fap_correlations  # noqa: E402
from mocap2anim.axes import matrix_from_quat, quat_conjugate, quat_multiply  # noqa: E402
from mocap2anim.landmarks.facemesh import check_installed  # noqa: E402
from mocap2anim.track import TrackOptions, track  # noqa: E402

#: The eye corners (rigid points of a landmarks take), whose skin variant 3 puts at its true place.
EYE_CORNER_FDPS = ("3.7", "3.8", "3.11", "3.12")


def true_skin_tracks(first_px: np.ndarray, truth: dict) -> np.ndarray:
    """Where the skin seen at ``first_px`` (M, 2) in the first frame is in every frame, (T, M, 2) px.

    The skin point is found on the rendered head's surface (``render3d.surface_y``) at the first
    frame's pose and carried rigidly by the true head pose (expressions ignored: at the eye corners
    they move the skin by under 0.3 mm)."""
    rot = np.asarray(truth["head_rot_deg"], float)
    pos = np.asarray(truth["head_t_m"], float) @ render3d.BLENDER_TO_CV     # camera axes -> Blender world
    R0 = render3d.head_matrix(rot[0])
    out = np.empty((len(rot), len(first_px), 2))
    for m, u in enumerate(np.asarray(first_px, float)):
        def miss(p, u=u):
            local = np.array([p[0], render3d.surface_y(p[0], p[1]), p[1]])
            return render3d.project(pos[0] + R0 @ local) - u

        x, z = fsolve(miss, [0.0, 0.03])
        local = np.array([x, render3d.surface_y(x, z), z])
        for k in range(len(rot)):
            out[k, m] = render3d.project(pos[k] + render3d.head_matrix(rot[k]) @ local)
    return out


def with_points(take, columns: dict[str, np.ndarray]):
    """The take with the given feature points' tracks replaced ((T, 2) each; all NaN drops the point)."""
    xy = take.markers.xy_px.copy()
    for name, track_px in columns.items():
        xy[:, take.markers.names.index(name)] = track_px
    visible = np.isfinite(xy).all(axis=2)
    return dataclasses.replace(take, markers=dataclasses.replace(take.markers, xy_px=xy, visible=visible))


def with_true_pose(take, truth: dict):
    """The take's head pose replaced by the true one, on the take's own head axes and origin (the
    rotation offset of the first frame, the origin's offset fitted over the take)."""
    q_true = np.asarray(truth["head_quat_wxyz"], float)
    q_true /= np.linalg.norm(q_true, axis=1, keepdims=True)
    offset = quat_multiply(quat_conjugate(q_true[:1]), take.head.quat_wxyz[:1])
    q = quat_multiply(q_true, np.repeat(offset, len(q_true), axis=0))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = np.array([matrix_from_quat(x) for x in q])
    t_true = np.asarray(truth["head_t_m"], float)
    origin = np.mean(np.einsum("fji,fj->fi", R, take.head.translation_m - t_true), axis=0)
    head = dataclasses.replace(take.head, quat_wxyz=q, translation_m=t_true + R @ origin)
    return dataclasses.replace(take, head=head)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clip", default=str(ROOT / "examples" / "markerless"),
                    help="a folder with clip.mp4, camera.json and truth.json (default: the markerless "
                         "example)")
    args = ap.parse_args()
    check_installed()
    folder = Path(args.clip)
    truth = json.loads((folder / "truth.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        options = TrackOptions(landmarks=True, camera=str(folder / "camera.json"))
        take = track(str(folder / "clip.mp4"), options, progress=False)
    names = take.markers.names
    true_px = {n: np.asarray(truth["markers_px"], float)[:, i] for i, n in enumerate(truth["marker_fdps"])}
    print(f"{folder}: {len(truth['time_s'])} frames")
    print("vertical image error of the feature points' motion from the first frame, as tracked (px):")
    for n, tr in true_px.items():
        xy = take.markers.xy_px[:, names.index(n)]
        e = np.abs((xy[:, 1] - xy[0, 1]) - (tr[:, 1] - tr[0, 1]))
        print(f"  {n:5s} median {np.nanmedian(e):5.2f}  95th percentile {np.nanpercentile(e, 95):5.2f}")

    true_points = with_points(take, true_px)
    first = take.markers.xy_px[0, [names.index(n) for n in EYE_CORNER_FDPS]]
    corners = true_skin_tracks(first, truth)
    true_rigid = with_points(true_points, {n: corners[:, k] for k, n in enumerate(EYE_CORNER_FDPS)})
    variants = {
        "1 as tracked": take,
        "2 true points": true_points,
        "3 + true corners": true_rigid,
        "4 + true pose": with_true_pose(true_rigid, truth),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = {label: fap_correlations(t, truth) for label, t in variants.items()}
    faps = list(truth["faps"])
    print("\ncorrelation with the true FAP:")
    print(f"  {'FAP':24s}" + "".join(f"{label:>16s}" for label in table))
    for f in faps:
        print(f"  {f:24s}" + "".join(f"{table[label][f]:16.2f}" for label in table))


if __name__ == "__main__":
    main()
