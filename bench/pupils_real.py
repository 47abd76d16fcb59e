"""Pupils on real group photographs: dlib's example faces with 68-point landmarks
(``../shared/data/real_faces``).

    python bench/pupils_real.py [--data ../shared/data/real_faces/dlib-examples]

Each of the 43 faces (11-43 px between the eyes, varied pose and light) is cut out with a margin of 0.6
box widths and scaled to 240 px wide, so the face finder sees one face; the pupils are compared with the
eye centres from the landmarks (the mean of each eye's six contour points: model-made, good to a few
pixels, so e <= 0.1 is the fairer mark at these sizes). Prints how many faces are found and the share
within e <= 0.05 / 0.1 / 0.25 (BioID's e: the worse eye's error over the eye separation).
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import cv2
import numpy as np

from mocap2anim.eyes.pupils import PupilTracker

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_faces" / "dlib-examples"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DEFAULT))
    args = parser.parse_args()
    root = Path(args.data)
    if not (root / "faces.json").is_file():
        raise SystemExit(f"error: {root / 'faces.json'} not found (use --data)")
    faces = json.loads((root / "faces.json").read_text())["faces"]
    errors, found_face = [], 0
    for f in faces:
        img = cv2.imread(str(root / f["file"]))
        left, right = np.array(f["left_eye_centre_px"]), np.array(f["right_eye_centre_px"])
        es = np.linalg.norm(left - right)
        x, y, w, h = f["box_xywh"]
        m = 0.6 * w
        x0, y0 = int(max(x - m, 0)), int(max(y - m, 0))
        crop = img[y0:int(min(y + h + m, img.shape[0])), x0:int(min(x + w + m, img.shape[1]))]
        s = 240 / crop.shape[1]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = PupilTracker()(cv2.resize(crop, None, fx=s, fy=s, interpolation=cv2.INTER_CUBIC))
        found_face += bool(np.isfinite(r.face).all())
        pl, pr = r.left_px / s + [x0, y0], r.right_px / s + [x0, y0]
        errors.append(max(np.linalg.norm(pl - left), np.linalg.norm(pr - right)) / es)
    e = np.array(errors)
    print(f"{len(faces)} faces: face found {found_face}, pupils reported {np.isfinite(e).sum()}; "
          + ", ".join(f"e <= {t}: {np.mean(e <= t):.0%}" for t in (0.05, 0.1, 0.25)))


if __name__ == "__main__":
    main()
