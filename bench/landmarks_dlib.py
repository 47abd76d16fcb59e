"""FaceMesh against dlib's 68-point model on the rendered performer's brows and lip corners (#17's choice).

    python bench/landmarks_dlib.py        # in the landmarks environment, with dlib added:
    pip install '.[landmarks]' dlib-bin face-recognition-models

The markerless example (``examples/markerless``, the rendered performer with known FAPs) is tracked
with ``--landmarks`` as it is (FaceMesh), then with the brows' six feature points, the lip corners' four,
or those and the rest of the mouth taken from dlib's 68 landmarks instead (its HOG face detector and the
iBUG-300W shape predictor that ``face-recognition-models`` ships), everything else FaceMesh's: the head
pose, the eyes, the FAPs. dlib gives whole pixels; it runs on the face cut out and scaled up four times,
so its points are placed to a quarter pixel. Printed: each FAP's correlation with the truth (#17 asks
0.9 for open_jaw, the lip corners and the brows) and each model's time a frame.
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import cv2
import numpy as np

from mocap2anim.animation import animation_from_take
from mocap2anim.demo import find_repo_dir
from mocap2anim.errors import NotAvailableError
from mocap2anim.track import TrackOptions, track

#: dlib's 68-point index of each FDP (the subject's left is the image's right: dlib's 22-26 and 54).
BROWS = {"4.1": 22, "4.2": 21, "4.3": 24, "4.4": 19, "4.5": 26, "4.6": 17}
CORNERS = {"8.3": 54, "8.4": 48, "2.4": 64, "2.5": 60}
MOUTH = {"8.1": 51, "8.2": 57, "2.2": 62, "2.3": 66, "2.1": 8, "8.5": 53, "8.6": 49, "8.7": 55, "8.8": 59,
         "8.9": 50, "8.10": 52, "2.6": 63, "2.7": 61, "2.8": 65, "2.9": 67}
UPSCALE = 4
NAMES = ("open_jaw", "stretch_l_cornerlip_o", "stretch_r_cornerlip_o", "raise_l_cornerlip_o",
         "raise_r_cornerlip_o", "raise_l_i_eyebrow", "raise_r_i_eyebrow", "raise_l_o_eyebrow",
         "raise_r_o_eyebrow")


def _dlib_points(detector, predictor, grey: np.ndarray) -> np.ndarray | None:
    """(68, 2) dlib landmarks of the largest face, pixels, placed on the face scaled up UPSCALE times."""
    import dlib

    faces = detector(grey, 0)
    if not len(faces):
        return None
    box = max(faces, key=lambda b: b.area())
    m = (box.right() - box.left()) // 2
    x0, y0 = max(box.left() - m, 0), max(box.top() - m, 0)
    crop = grey[y0:box.bottom() + m, x0:box.right() + m]
    big = cv2.resize(crop, None, fx=UPSCALE, fy=UPSCALE, interpolation=cv2.INTER_CUBIC)
    shape = predictor(big, dlib.rectangle((box.left() - x0) * UPSCALE, (box.top() - y0) * UPSCALE,
                                          (box.right() - x0) * UPSCALE, (box.bottom() - y0) * UPSCALE))
    pts = np.array([(p.x, p.y) for p in shape.parts()], float)
    return (pts + 0.5) / UPSCALE - 0.5 + (x0, y0)


def main() -> None:
    try:
        import dlib
        import face_recognition_models
        from mocap2anim.landmarks import facemesh
        from mocap2anim.landmarks.table import FDP_FROM_MESH
        facemesh.check_installed()
    except (ImportError, NotAvailableError) as e:
        sys.exit(f"bench/landmarks_dlib.py needs the landmarks extra and dlib ({e}): "
                 "pip install '.[landmarks]' dlib-bin face-recognition-models")
    warnings.simplefilter("ignore")
    detector = dlib.get_frontal_face_detector()
    predictor = dlib.shape_predictor(face_recognition_models.pose_predictor_model_location())
    example = find_repo_dir("examples/markerless")
    truth = json.loads((example / "truth.json").read_text())
    t_true = np.array(truth["time_s"])
    plain = facemesh.FaceMesh
    took = {"FaceMesh": [], "dlib": []}

    def mesh_with(points: dict[str, int]):
        class Mesh(plain):
            def __call__(self, rgb):
                start = time.perf_counter()
                lm = super().__call__(rgb)
                took["FaceMesh"].append(time.perf_counter() - start)
                if lm is None or not points:
                    return lm
                start = time.perf_counter()
                found = _dlib_points(detector, predictor, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
                took["dlib"].append(time.perf_counter() - start)
                if found is None:
                    return lm
                lm = lm.copy()
                for fdp, k in points.items():
                    lm[list(FDP_FROM_MESH[fdp]), :2] = found[k]
                return lm
        return Mesh

    short = [n.replace("_cornerlip_o", "").replace("_eyebrow", "") for n in NAMES]
    print(f"{'feature points from dlib':<28}" + "".join(f"{n:>13}" for n in short))
    for label, points in (("none (FaceMesh alone)", {}), ("brows", BROWS), ("lip corners", CORNERS),
                          ("brows, corners, mouth", {**BROWS, **CORNERS, **MOUTH})):
        facemesh.FaceMesh = mesh_with(points)
        try:
            take = track(Path(example / "clip.mp4"), TrackOptions(landmarks=True,
                                                                  camera=str(example / "camera.json")),
                         progress=False)
        finally:
            facemesh.FaceMesh = plain
        anim = animation_from_take(take, fps=30)
        row = []
        for name in NAMES:
            v = anim.faps.values[:, anim.faps.names.index(name)]
            ok = np.isfinite(v)
            true = np.interp(anim.grid.times_s, t_true, truth["faps"][name])
            row.append(np.corrcoef(v[ok], true[ok])[0, 1])
        print(f"{label:<28}" + "".join(f"{r:>13.2f}" for r in row))
    print(f"\ntime a frame (640x480): FaceMesh {1e3 * np.median(took['FaceMesh']):.1f} ms, dlib (HOG "
          f"detector + 68-point predictor on the face x{UPSCALE}) {1e3 * np.median(took['dlib']):.1f} ms")


if __name__ == "__main__":
    main()
