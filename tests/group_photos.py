"""dlib's example group photographs with 68-point landmarks (``../shared/data/real_faces``, outside the
repository: its README says what they are), as face crops for the pupil tracker."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

#: Where the photographs are: $MOCAP2ANIM_REAL_FACES, else beside the repository's folder.
ROOT = Path(os.environ.get("MOCAP2ANIM_REAL_FACES", Path(__file__).resolve().parents[2] / "shared" / "data"
                           / "real_faces" / "dlib-examples"))


def available(root: Path = ROOT) -> bool:
    return (root / "faces.json").is_file()


#: Pupils marked by hand on the same faces (``tests/data/group_photo_pupils.json`` says how).
MARKS = Path(__file__).resolve().parent / "data" / "group_photo_pupils.json"


def _crop(img: np.ndarray, box: list[int], width: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The face in ``box`` with a margin of 0.6 box widths, scaled to ``width``: (crop, origin, scale)."""
    x, y, w, h = box
    m = 0.6 * w
    x0, y0 = int(max(x - m, 0)), int(max(y - m, 0))
    crop = img[y0:int(min(y + h + m, img.shape[0])), x0:int(min(x + w + m, img.shape[1]))]
    s = width / crop.shape[1]
    return cv2.resize(crop, None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC), np.array([x0, y0], float), s


def _to_crop(point, origin: np.ndarray, s: float) -> np.ndarray:
    # Pixel centres: a point p of the photograph is at (p - origin + 0.5) * s - 0.5 in the crop.
    return (np.asarray(point, float) - origin + 0.5) * s - 0.5


def marked_faces(root: Path = ROOT, width: int = 240, eyes: tuple[str, ...] = ("open, pupils seen",
                                                                             "open, pupils soft"),
                 face: tuple[str, int] | None = None):
    """The faces whose eyes are of the kinds in ``eyes`` (the marks file's classes), or the one face
    ``(file, box x)``, cut out as :func:`face_crops` does.

    Yields
    ------
    crop : (h, width, 3) uint8 BGR
    left, right : (2,) float
        The subject's left and right pupils marked by hand, in the crop's pixels (NaN for closed eyes).
    kind : str
        The face's class in the marks file.
    """
    for f in json.loads(MARKS.read_text())["faces"]:
        chosen = (f["file"], f["box_xywh"][0]) == face if face else f["eyes"] in eyes
        if not chosen:
            continue
        crop, origin, s = _crop(cv2.imread(str(root / f["file"])), f["box_xywh"], width)
        left, right = (_to_crop(f[k], origin, s) if k in f else np.full(2, np.nan)
                       for k in ("left_pupil_px", "right_pupil_px"))
        yield crop, left, right, f["eyes"]


def face_crops(root: Path = ROOT, width: int = 240) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each of the 43 faces (11-43 px between the eyes) cut out with a margin of 0.6 box widths and scaled
    to ``width`` px wide, so a face finder sees one face.

    Yields
    ------
    crop : (h, width, 3) uint8 BGR
    left, right : (2,) float
        The subject's left and right eye centres in the crop's pixels: the mean of each eye's six
        contour landmarks (model-made, good to a few pixels of the photograph).
    """
    for f in json.loads((root / "faces.json").read_text())["faces"]:
        scaled, origin, s = _crop(cv2.imread(str(root / f["file"])), f["box_xywh"], width)
        left, right = (_to_crop(f[k], origin, s) for k in ("left_eye_centre_px", "right_eye_centre_px"))
        yield scaled, left, right


def moving_faces(root: Path = ROOT, frames: int = 30, quality: int = 85, face: tuple[str, int] | None = None):
    """Each hand-marked face with open eyes (:func:`marked_faces`) as a short clip of a face that moves
    as a performer's does while held in view: over ``frames`` frames, one slow cycle of a shift of
    up to 4 px across and 3 down, a 4 % change of size and a roll of up to 3 deg (an affine warp of the
    crop, its edges reflected), each frame JPEG-compressed at ``quality``. A tracker then follows the
    eyes from frame to frame, where a single photograph only ever shows it a first frame. ``face``: only
    that one (:func:`marked_faces`).

    Yields
    ------
    clip : list of (h, w, 3) uint8 BGR
    left, right : (frames, 2) float
        The hand-marked pupils carried through each frame's warp.
    kind : str
    """
    for crop, left, right, kind in marked_faces(root, face=face):
        h, w = crop.shape[:2]
        clip, lefts, rights = [], [], []
        for i in range(frames):
            a = 2 * np.pi * i / frames
            m = cv2.getRotationMatrix2D((w / 2, h / 2), 3 * np.sin(a + 0.5), 1 + 0.04 * np.sin(a + 2))
            m[:, 2] += [4 * np.sin(a), 3 * np.sin(2 * a + 1)]
            image = cv2.warpAffine(crop, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            clip.append(cv2.imdecode(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1],
                                     cv2.IMREAD_COLOR))
            lefts.append(m[:, :2] @ left + m[:, 2])
            rights.append(m[:, :2] @ right + m[:, 2])
        yield clip, np.array(lefts), np.array(rights), kind
