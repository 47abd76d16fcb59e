"""Pupils on real group photographs: dlib's example faces with 68-point landmarks
(``../shared/data/real_faces``).

    python bench/pupils_real.py [--data ../shared/data/real_faces/dlib-examples]

Each of the 43 faces (11-43 px between the eyes, varied pose and light) is cut out with a margin of 0.6
box widths and scaled to 240 px wide (``tests/group_photos.py``), so the face finder sees one face.
First the 24 faces whose pupils can be seen, against pupils marked by hand
(``tests/data/group_photo_pupils.json``), and the 2 with both eyes shut (reported as blinks or not);
then the same 24 as short clips of a face held in view and moving a little (``moving_faces``: a slow
shift, zoom and roll, JPEG-compressed), tracked frame after frame as a video is; then all 43 against the
eye centres from the landmarks (the mean of each eye's six contour points:
model-made, and they mark the lids, not the iris: within e <= 0.05 of the hand marks on 5 of the 24).
Prints how many faces are found and the share within e <= 0.05 / 0.1 / 0.25 (BioID's e: the worse eye's
error over the eye separation).

Where MediaPipe is installed (the landmarks extra), the same crops are also measured against the centres
of the irises its FaceMesh finds (``refine_landmarks=True``), a second and independent opinion that
looks at the iris itself rather than the lids: the contour centres and MediaPipe's irises agree within
e <= 0.05 on only about a third of these faces, within 0.1 on most.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from group_photos import ROOT, available, face_crops, marked_faces, moving_faces  # noqa: E402

from mocap2anim.errors import NotAvailableError  # noqa: E402
from mocap2anim.eyes.pupils import PupilTracker  # noqa: E402


def _shares(e: np.ndarray) -> str:
    return ", ".join(f"e <= {t}: {np.mean(e <= t):.0%}" for t in (0.05, 0.1, 0.25))


def _irises():
    """A function of an RGB picture giving MediaPipe's iris centres (left, right) (2, 2), or None."""
    try:
        from mocap2anim.landmarks.facemesh import FaceMesh
        from mocap2anim.landmarks.table import IRIS_CENTRES

        mesh = FaceMesh(video=False)
    except NotAvailableError:
        return None

    def irises(rgb: np.ndarray) -> np.ndarray | None:
        points = mesh(rgb)
        return None if points is None else points[list(IRIS_CENTRES), :2]
    return irises


def _error(left, right, left_px, right_px) -> float:
    # np.maximum, not max(): a lost eye (NaN) makes the face a miss whichever eye it is.
    worse = np.maximum(np.linalg.norm(left_px - left), np.linalg.norm(right_px - right))
    return worse / np.linalg.norm(left - right)


def _against_hand_marks(root: Path, irises) -> None:
    errors, mesh, kinds, open_blinks = [], [], [], 0
    for crop, left, right, kind in marked_faces(root):
        kinds.append(kind)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = PupilTracker()(crop)
        errors.append(_error(left, right, r.left_px, r.right_px))
        open_blinks += r.blink
        seen = None if irises is None else irises(cv2.cvtColor(crop, cv2.COLOR_BGR2RGB))
        mesh.append(np.inf if seen is None else _error(left, right, *seen))
    e = np.nan_to_num(np.array(errors), nan=np.inf)
    shut = [PupilTracker()(crop).blink for crop, *_ in marked_faces(root, eyes=("closed",))]
    print(f"{len(e)} faces with pupils marked by hand: pupils reported {np.isfinite(e).sum()}; {_shares(e)}; "
          f"median e {np.median(e):.3f}; blinks: {sum(shut)} of the {len(shut)} faces with both eyes shut, "
          f"{open_blinks} of these {len(e)} open ones")
    for kind in dict.fromkeys(kinds):
        mine = e[np.array(kinds) == kind]
        print(f"  eyes {kind}: {len(mine)} faces, {_shares(mine)}")
    if irises is not None:
        print(f"MediaPipe's irises against the same marks: {_shares(np.array(mesh))}")


def _moving(root: Path) -> None:
    """The hand-marked faces as short clips of a face held in view and moving a little
    (``group_photos.moving_faces``): every frame of each, one tracker a clip."""
    errors, kinds, firsts = [], [], []
    for clip, lefts, rights, kind in moving_faces(root):
        tracker = PupilTracker()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for k, (frame, left, right) in enumerate(zip(clip, lefts, rights)):
                r = tracker(frame)
                errors.append(_error(left, right, r.left_px, r.right_px))
                kinds.append(kind)
                if k == 0:
                    firsts.append(errors[-1])
    e = np.nan_to_num(np.array(errors), nan=np.inf)
    print(f"the same faces moving a little, {len(firsts)} clips of {len(e) // len(firsts)} frames: "
          f"{_shares(e)}; an eye lost in {np.mean(~np.isfinite(e)):.0%} of the frames; first frames alone: "
          f"{_shares(np.nan_to_num(np.array(firsts), nan=np.inf))}")
    for kind in dict.fromkeys(kinds):
        print(f"  eyes {kind}: {_shares(e[np.array(kinds) == kind])}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(ROOT))
    args = parser.parse_args()
    root = Path(args.data)
    if not available(root):
        raise SystemExit(f"error: {root / 'faces.json'} not found (use --data)")
    irises = _irises()
    _against_hand_marks(root, irises)
    _moving(root)
    errors, against_mesh, mesh_vs_contours, found_face = [], [], [], 0
    for crop, left, right in face_crops(root):
        es = np.linalg.norm(left - right)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = PupilTracker()(crop)
        found_face += bool(np.isfinite(r.face).all())
        errors.append(_error(left, right, r.left_px, r.right_px))
        seen = None if irises is None else irises(cv2.cvtColor(crop, cv2.COLOR_BGR2RGB))
        if seen is not None:
            ml, mr = seen
            against_mesh.append(np.maximum(np.linalg.norm(r.left_px - ml),
                                           np.linalg.norm(r.right_px - mr)) / es)
            mesh_vs_contours.append(_error(left, right, ml, mr))
    e = np.array(errors)
    print(f"{len(e)} faces: face found {found_face}, pupils reported {np.isfinite(e).sum()}; "
          f"against the landmarks' eye centres {_shares(e)}")
    if irises is None:
        print("(MediaPipe is not installed: pip install '.[landmarks]' to measure against its irises too)")
        return
    print(f"against MediaPipe's irises ({len(against_mesh)} faces it found): "
          f"{_shares(np.array(against_mesh))}; MediaPipe's irises against the landmarks' eye centres: "
          f"{_shares(np.array(mesh_vs_contours))}")


if __name__ == "__main__":
    main()
