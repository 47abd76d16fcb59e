"""Make the demo take in ``examples/demo/``: a real portrait with a head-band AprilTag, facial markers and
rendered eyes, with its ground truth.

    python examples/make_demo.py [--force]

The face is scikit-image's astronaut portrait (Eileen Collins), upscaled; on it, per frame:
- a 35 mm AprilTag 36h11 on a head band, warped in perspective with the head's known 3D rotation;
- 11 coloured markers at their MPEG-4 feature points (the seed's set-up), moving with an expression
  (jaw, smile, brows) and with the head;
- rendered eyes with known gaze and blinks.
The whole face moves with the head's roll and position (a photo cannot turn in depth; the tag shows
the full rotation). Written: ``demo.mp4`` (4 s, 30 fps, H.264), ``camera.json``, ``layout.json`` and
``truth.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from synth_face import express, neutral_face, true_fapus  # noqa: E402
from synth_face_markers import expression_at  # noqa: E402

from mocap2anim.axes import matrix_from_quat, quat_from_axis_angle, quat_multiply  # noqa: E402
from mocap2anim.camera import Camera, save_camera  # noqa: E402
from mocap2anim.frames import write_video  # noqa: E402
from mocap2anim.head.fiducial import MARKER_TO_HEAD, aruco_dictionary  # noqa: E402

OUT = ROOT / "examples" / "demo"
W, H, FPS, N = 640, 480, 30, 120
CAMERA = Camera(W, H, 900.0, 900.0, 319.5, 239.5)
TAG_M = 0.035
LAYOUT = [("4.1", "green"), ("4.2", "green"), ("4.5", "green"), ("4.6", "green"), ("8.1", "blue"), ("8.2", "blue"),
          ("8.3", "blue"), ("8.4", "blue"), ("2.1", "blue"), ("9.1", "magenta"), ("9.2", "magenta")]
COLOURS = {"green": (60, 200, 40), "blue": (230, 90, 20), "magenta": (200, 40, 210)}


def head_motion(n):
    t = np.arange(n) / FPS
    yaw = 14 * np.sin(2 * np.pi * t / 2.7)
    pitch = 9 * np.sin(2 * np.pi * t / 3.3 + 0.6)
    roll = 7 * np.sin(2 * np.pi * t / 3.9 + 1.1)
    q = quat_multiply(quat_from_axis_angle(np.array([0, 1.0, 0]), np.deg2rad(yaw)),
                      quat_multiply(quat_from_axis_angle(np.array([1.0, 0, 0]), np.deg2rad(pitch)),
                                    quat_from_axis_angle(np.array([0, 0, 1.0]), np.deg2rad(roll))))
    shift = np.column_stack([10 * np.sin(2 * np.pi * t / 3.1), 6 * np.sin(2 * np.pi * t / 2.3)])
    return t, q, roll, shift


def main() -> None:
    import skimage.data

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(11)
    labels = json.loads((ROOT / "tests" / "data" / "face_labels.json").read_text())["skimage.data.astronaut"]
    big = cv2.resize(cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR), None, fx=2, fy=2,
                     interpolation=cv2.INTER_CUBIC)
    x0, y0 = 130, 10
    base = big[y0:y0 + H, x0:x0 + W].copy()
    pupils0 = {s: np.array(labels[s]) * 2 - [x0, y0] for s in ("left", "right")}
    mid = (pupils0["left"] + pupils0["right"]) / 2
    es = float(np.linalg.norm(pupils0["left"] - pupils0["right"]))
    # Feature points of this face: the test face model scaled to its eye separation, put at its pupils.
    model = neutral_face(es=es, mw=0.8 * es, mns=0.33 * es, ens=0.62 * es, irisd=0.17 * es)
    fapus = true_fapus(es=es, mw=0.8 * es, mns=0.33 * es, ens=0.62 * es, irisd=0.17 * es)
    model_mid = (model["3.5"] + model["3.6"]) / 2
    t, quats, roll, shift = head_motion(N)
    tag = cv2.aruco.generateImageMarker(aruco_dictionary("apriltag_36h11"), 3, 200)
    tag = np.pad(tag, 40, constant_values=255)
    face_centre = mid + [0, 0.6 * es]
    # The head's 3D centre for the tag: its image position and a 0.5 m distance.
    head_depth = 0.5
    band_offset = np.array([0.0, -0.078, -0.05])      # the tag on the head band, above the forehead
    blink = np.zeros(N, bool)
    for s in (30, 71, 100):
        blink[s:s + 4] = True
    gaze = np.column_stack([np.where(t < 0.6, 0, 12 * np.sin(2 * np.pi * (t - 0.6) / 2.2)),
                            np.where(t < 0.6, 0, 6 * np.sin(2 * np.pi * (t - 0.6) / 1.7))])
    frames, truth_markers, truth_pupils, truth_tag = [], [], [], []
    radius = 0.09 * es / 0.32     # eyeball radius: the tracker's model (face width ~ es / 0.32)
    for k in range(N):
        a = np.deg2rad(roll[k])
        M = cv2.getRotationMatrix2D(tuple(face_centre), np.rad2deg(-a), 1.0)
        M[:, 2] += shift[k]
        warp = lambda p: M[:, :2] @ p + M[:, 2]
        img = cv2.warpAffine(base, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT).astype(np.float32)
        # Eyes: sclera, iris at the gaze, lids for blinks (drawn in the face's frame, then warped).
        pts = {}
        for side, sign in (("left", 1), ("right", -1)):
            c = warp(pupils0[side])
            p = c + radius * np.array([np.sin(np.deg2rad(gaze[k, 0])), np.sin(np.deg2rad(gaze[k, 1]))])
            pts[side] = p
            ax = (int(0.30 * es * 16), int(0.12 * es * 16))
            skin = img[int(c[1] + 0.3 * es), int(c[0])].tolist()
            c16 = (int(round(c[0] * 16)), int(round(c[1] * 16)))
            if blink[k]:
                cv2.ellipse(img, c16, ax, -np.rad2deg(a), 0, 360, skin, -1, cv2.LINE_AA, 4)
                continue
            cv2.ellipse(img, c16, ax, -np.rad2deg(a), 0, 360, (215, 220, 225), -1, cv2.LINE_AA, 4)
            p16 = (int(round(p[0] * 16)), int(round(p[1] * 16)))
            cv2.circle(img, p16, int(0.09 * es * 16), (40, 70, 110), -1, cv2.LINE_AA, 4)
            cv2.circle(img, p16, int(0.04 * es * 16), (15, 15, 20), -1, cv2.LINE_AA, 4)
        truth_pupils.append([pts["left"], pts["right"]])
        # Facial markers.
        moved = express(model, fapus, expression_at(k / N))
        mk = []
        for fdp, colour in LAYOUT:
            p = warp(moved[fdp] - model_mid + mid)
            mk.append(p)
            cv2.circle(img, (int(round(p[0] * 16)), int(round(p[1] * 16))), int(0.045 * es * 16), COLOURS[colour],
                       -1, cv2.LINE_AA, 4)
        truth_markers.append(mk)
        # The head-band tag: its 3D pose from the head rotation, projected and warped in.
        head_px = warp(face_centre) - [0, 0.2 * es]
        centre = np.array([(head_px[0] - CAMERA.cx) / CAMERA.fx * head_depth,
                           (head_px[1] - CAMERA.cy) / CAMERA.fy * head_depth, head_depth])
        R = matrix_from_quat(quats[k])
        tag_centre = centre + R @ band_offset
        R_marker = R @ MARKER_TO_HEAD
        n_t = tag.shape[0]
        inner = TAG_M * n_t / 200.0
        corners3 = np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]]) * inner / 2
        proj = (corners3 @ R_marker.T + tag_centre) @ CAMERA.matrix.T
        proj = proj[:, :2] / proj[:, 2:]
        src = np.array([[-0.5, -0.5], [n_t - 0.5, -0.5], [n_t - 0.5, n_t - 0.5], [-0.5, n_t - 0.5]], np.float32)
        Hm = cv2.getPerspectiveTransform(src, proj.astype(np.float32))
        warped = cv2.warpPerspective(tag, Hm, (W, H), flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.full_like(tag, 255), Hm, (W, H), flags=cv2.INTER_LINEAR)[..., None] / 255.0
        img = img * (1 - mask) + warped[..., None] * mask
        truth_tag.append(tag_centre)
        img = img * (0.9 + 0.15 * k / N) + rng.normal(0, 2.0, img.shape)
        frames.append(np.clip(img, 0, 255).astype(np.uint8))
    write_video(OUT / "demo.mp4", frames, fps=FPS, crf=24, force=args.force)
    save_camera(CAMERA, OUT / "camera.json", force=True)
    layout_mid = model_mid
    layout = {"format": "mocap2anim.layout", "name": "demo: 11 coloured markers, static camera", "camera": "static",
              "mode": "colour", "max_area_px": 400,
              "markers": [{"fdp": f, "colour": c,
                           "neutral_xy": [round(float((model[f][0] - layout_mid[0]) / es), 3),
                                          round(float((model[f][1] - layout_mid[1]) / es), 3)]} for f, c in LAYOUT]}
    (OUT / "layout.json").write_text(json.dumps(layout, indent=1))
    truth = {"time_s": t.tolist(), "head_quat_wxyz": quats.round(8).tolist(), "tag_size_m": TAG_M,
             "marker_names": [f for f, _ in LAYOUT], "markers_px": np.array(truth_markers).round(3).tolist(),
             "pupils_left_px": np.array(truth_pupils)[:, 0].round(3).tolist(),
             "pupils_right_px": np.array(truth_pupils)[:, 1].round(3).tolist(),
             "blink": blink.tolist(), "gaze_deg": gaze.round(4).tolist()}
    (OUT / "truth.json").write_text(json.dumps(truth))
    (OUT / "demo.json").write_text(json.dumps({"video": "demo.mp4", "camera": "camera.json", "layout": "layout.json",
                                               "truth": "truth.json", "head": "fiducial", "fiducial_dict": "apriltag_36h11",
                                               "marker_size_m": TAG_M, "pupils": True}, indent=1))
    print(f"wrote {OUT}: demo.mp4 ({N} frames), camera.json, layout.json, truth.json")


if __name__ == "__main__":
    main()
