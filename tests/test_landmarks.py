"""Markerless faces (``track --landmarks``): the FDP table, the head pose and eye arithmetic on
synthetic landmarks (no model needed), and, where the ``landmarks`` extra is installed (CI's third
pass), the model on hand-marked real photographs and on the rendered performer (tests/render3d.py)
against its 3D truth.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap2anim.axes import (matrix_from_euler_seed, quat_angle_between, quat_conjugate, quat_from_matrix,
                             quat_multiply)
from mocap2anim.camera import Camera
from mocap2anim.errors import InputError
from mocap2anim.fdp import FDP_IDS
from mocap2anim.gaze import EYEBALL_RADIUS_M
from mocap2anim.landmarks.table import (EYE_CORNERS, EYELIDS, FDP_FROM_MESH, IRIS_CENTRES, MESH_POINTS,
                                        ORIGIN_MESH, RIGID_MESH)
from mocap2anim.landmarks.tracker import (EYE_WIDTH_M, LandmarkTracker, blinks_from_openness,
                                          gaze_from_iris_offsets)
from mocap2anim.track import TrackOptions

from fap_truth import fap_correlations

HAVE_MEDIAPIPE = importlib.util.find_spec("mediapipe") is not None
needs_model = pytest.mark.skipif(not HAVE_MEDIAPIPE, reason="the landmarks extra is not installed")
DATA = Path(__file__).with_name("data")


def test_table_names_standard_points_and_real_landmarks():
    assert set(FDP_FROM_MESH) <= set(FDP_IDS)
    used = [i for v in FDP_FROM_MESH.values() for i in v] + list(ORIGIN_MESH) + list(IRIS_CENTRES)
    used += [i for pair in EYE_CORNERS + EYELIDS for i in pair]
    assert all(0 <= i < MESH_POINTS for i in used)
    # The subject's left is one side of the mesh: each left/right pair uses mirrored landmarks, never one.
    for left, right in (("8.3", "8.4"), ("4.1", "4.2"), ("3.5", "3.6"), ("9.1", "9.2"), ("3.7", "3.12")):
        assert not set(FDP_FROM_MESH[left]) & set(FDP_FROM_MESH[right])


# --------------------------------------------------------------------------------------------------
# Pose and eyes from synthetic landmarks: a face-shaped point cloud seen in perspective by a known
# camera, with the model's depth channel imitated (depth in pixels of the same scale as x).

def _face_cloud(rng) -> np.ndarray:
    """(478, 3) points on a 15 x 20 cm half-ellipsoid facing -z (metres, head frame: x right, y down)."""
    u = rng.uniform(-1, 1, (MESH_POINTS, 2))
    x, y = 0.075 * u[:, 0], 0.1 * u[:, 1]
    z = -0.09 * np.sqrt(np.clip(1 - u[:, 0] ** 2 - 0.5 * u[:, 1] ** 2, 0.05, None))
    pts = np.column_stack([x, y, z])
    (lo, _), (ro, _) = EYE_CORNERS
    pts[lo], pts[ro] = (0.045, -0.03, -0.075), (-0.045, -0.03, -0.075)      # outer eye corners, 90 mm
    return pts


def _seen(pts: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    cam = pts @ R.T + t
    px = cam[:, :2] / cam[:, 2:] * (K[0, 0], K[1, 1]) + K[:2, 2]
    depth = (cam[:, 2] - t[2]) * K[0, 0] / t[2]
    return np.column_stack([px, depth])


class _Replay:
    def __init__(self, frames):
        self.frames = iter(frames)

    def __call__(self, rgb):
        return next(self.frames)


def test_head_pose_from_synthetic_landmarks_follows_the_true_rotation():
    rng = np.random.default_rng(3)
    pts = _face_cloud(rng)
    camera = Camera(640, 480, 800.0, 800.0, 320.0, 240.0)
    K = camera.matrix
    poses = [np.zeros(3)] + [rng.uniform([-15, -30, -20], [15, 30, 20]) for _ in range(20)]
    ts = [np.array([0.0, 0.0, 0.6])] + [np.array([*rng.uniform(-0.08, 0.08, 2), rng.uniform(0.45, 0.8)])
                                        for _ in range(20)]
    Rs = [matrix_from_euler_seed(p) for p in poses]
    tracker = LandmarkTracker(camera, model=_Replay([_seen(pts, R, t, K) for R, t in zip(Rs, ts)]))
    image = np.zeros((480, 640, 3), np.uint8)
    results = [tracker(image) for _ in Rs]
    assert all(r.posed for r in results)
    q0 = results[0].quat_wxyz
    err = np.degrees([quat_angle_between(quat_multiply(quat_conjugate(q0), r.quat_wxyz), quat_from_matrix(R))
                      for r, R in zip(results, Rs)])
    # Perspective is undone (a head 8 cm off the axis is seen from the side): the same rotation.
    assert err.max() < 0.05, err
    for r, t, R in zip(results, ts, Rs):
        # The origin is the centroid of ORIGIN_MESH (the cloud's true eye span is the assumed one).
        centroid = pts[list(ORIGIN_MESH)].mean(axis=0)
        assert np.linalg.norm(r.translation_m - (R @ centroid + t)) < 0.002


def test_a_non_face_is_not_posed_and_no_face_is_lost():
    rng = np.random.default_rng(4)
    camera = Camera(640, 480, 800.0, 800.0, 320.0, 240.0)
    pts = _face_cloud(rng)
    good = _seen(pts, np.eye(3), np.array([0, 0, 0.6]), camera.matrix)
    scrambled = good.copy()
    scrambled[list(RIGID_MESH)] = rng.permutation(scrambled[list(RIGID_MESH)])
    tracker = LandmarkTracker(camera, model=_Replay([good, scrambled, None]))
    image = np.zeros((480, 640, 3), np.uint8)
    assert tracker(image).posed
    bad = tracker(image)
    assert not bad.posed
    lost = tracker(image)
    assert not lost.visible.any() and np.isnan(lost.points_px).all() and np.isnan(lost.pupils_px).all()


def test_gaze_from_iris_offsets_is_the_eyeball_rotation():
    yaw, pitch = np.deg2rad(20.0), np.deg2rad(-10.0)
    neutral = np.array([[0.02, -0.01], [-0.015, 0.0]])
    off = np.repeat(neutral[None], 30, axis=0)
    shift = np.array([np.sin(yaw), np.sin(pitch)]) * EYEBALL_RADIUS_M / EYE_WIDTH_M
    off[15:] += shift
    open_eyes = np.ones(30, bool)
    open_eyes[20] = False
    g = gaze_from_iris_offsets(off, open_eyes)
    assert np.allclose(g[:15], 0, atol=1e-9)
    assert np.allclose(g[15:20], [20.0, -10.0], atol=1e-6) and np.allclose(g[21:], [20.0, -10.0], atol=1e-6)
    assert np.isnan(g[20]).all()


def test_blinks_are_dips_of_the_opening_not_a_narrow_eye():
    t = np.arange(120) / 30
    openness = np.full((120, 2), 0.40)
    openness[60:] = 0.28                    # looking down from 2 s on: narrower, for good
    openness[30:33] = 0.27                  # a blink that does not shut all the way (as the model reads it)
    openness[90:93] = 0.16                  # a blink while looking down
    blink = blinks_from_openness(openness, t)
    assert np.flatnonzero(blink).tolist() == [30, 31, 32, 90, 91, 92]


def test_landmarks_and_face_markers_are_one_or_the_other():
    with pytest.raises(InputError, match="choose one"):
        TrackOptions(landmarks=True, face_markers="layout.json").check()


@pytest.mark.skipif(HAVE_MEDIAPIPE, reason="the landmarks extra is installed")
def test_without_the_extra_the_command_says_how_to_install_it(tmp_path):
    out = tmp_path / "take.json"
    r = subprocess.run([sys.executable, "-m", "mocap2anim", "track", "examples/demo/demo.mp4", "--landmarks",
                        "-o", str(out)], capture_output=True, text=True, cwd=Path(__file__).parents[1])
    assert r.returncode != 0 and not out.exists()
    assert r.stderr.strip().splitlines() == [
        "mocap2anim: error: markerless tracking needs the landmarks extra: "
        "pip install 'mocap2anim[landmarks]'"]


# --------------------------------------------------------------------------------------------------
# The model on real photographs, against points marked by hand.

def _portraits():
    import matplotlib
    import skimage.data

    return {"skimage.data.astronaut": cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR),
            "matplotlib sample_data/grace_hopper.jpg":
                cv2.imread(os.path.join(matplotlib.get_data_path(), "sample_data", "grace_hopper.jpg"))}


@needs_model
def test_feature_points_on_real_faces_against_hand_marks():
    from mocap2anim.landmarks.facemesh import FaceMesh

    marks = json.loads((DATA / "face_fdps.json").read_text())
    model = FaceMesh(video=False)
    errors = []
    for name, image in _portraits().items():
        lm = model(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        assert lm is not None, name
        points = marks[name]
        eyes = np.linalg.norm(np.subtract(points["3.5"], points["3.6"]))
        for fdp, xy in points.items():
            e = np.linalg.norm(lm[list(FDP_FROM_MESH[fdp]), :2].mean(axis=0) - xy) / eyes
            assert e < (0.03 if fdp in ("3.5", "3.6") else 0.2), (name, fdp, e)
            errors.append(e)
    assert np.median(errors) < 0.08


# --------------------------------------------------------------------------------------------------
# The rendered performer without markers or tag (examples/markerless, made by examples/make_demo.py
# --markerless with tests/render3d.py): every truth is known in 3D.

MARKERLESS = Path(__file__).parents[1] / "examples" / "markerless"


@pytest.fixture(scope="module")
def bare_take():
    if not HAVE_MEDIAPIPE:
        pytest.skip("the landmarks extra is not installed")
    from mocap2anim.track import track

    take = track(str(MARKERLESS / "clip.mp4"),
                 TrackOptions(landmarks=True, camera=str(MARKERLESS / "camera.json")), progress=False)
    return take, json.loads((MARKERLESS / "truth.json").read_text())


def _relative(q: np.ndarray, frames: int = 15) -> np.ndarray:
    n = q[:frames].mean(axis=0)
    return quat_multiply(quat_conjugate(n / np.linalg.norm(n)), q)


@needs_model
def test_rendered_performer_head_rotation(bare_take):
    take, truth = bare_take
    assert take.head.method == "landmarks" and take.head.valid.all()
    err = np.degrees(quat_angle_between(_relative(take.head.quat_wxyz),
                                        _relative(np.array(truth["head_quat_wxyz"]))))
    # Measured 1.7 median, 5.6 at p95 (issue #17 asks 2.0); 2.1 while the pose was also fitted to the
    # face's outline at the cheeks (127, 356, 234, 454), which the model keeps on the silhouette as the
    # head turns. The rest: the painted portrait is a face photographed slightly pitched, which the
    # model reads as a face whose chin lies 2-3 cm behind its brows, on a surface that has no such
    # relief; the lifted shape then turns a little unlike the surface does.
    assert np.median(err) <= 2.0 and np.percentile(err, 95) <= 6.0, (np.median(err), np.percentile(err, 95))


@needs_model
def test_rendered_performer_pupils_and_blinks(bare_take):
    take, truth = bare_take
    open_eyes = np.array(truth["eyes_open"])
    for side in ("left", "right"):
        e = np.linalg.norm(getattr(take.pupils, f"{side}_px") - np.array(truth[f"pupils_{side}_px"]), axis=1)
        assert np.nanmedian(e[open_eyes]) < 3.5 and np.isfinite(e[open_eyes]).mean() > 0.95, side
    # Both blinks come with the head turned 15 deg. The second (the mouth closed) is found; the first
    # (the jaw open 0.88) FaceMesh reads as lids 20 % lower, short of the dip a blink needs: the strict
    # xfail below.
    assert _blink_events_found(take, truth) == [False, True]
    assert not take.pupils.blink[open_eyes].any()


@needs_model
@pytest.mark.xfail(strict=True, reason="issue #21's blinks: FaceMesh reads the first rendered blink (jaw "
                                       "open 0.88) as an opening 0.76-0.83 of the "
                                       "eye's usual, where a blink is under 0.72")
def test_rendered_performer_every_blink_found(bare_take):
    assert all(_blink_events_found(*bare_take))


def _blink_events_found(take, truth) -> list[bool]:
    """Per rendered blink (a run of shut frames): whether the take has a blink within two frames of it."""
    blinks = np.flatnonzero(truth["blink"])
    found = np.flatnonzero(take.pupils.blink)
    events = np.split(blinks, np.flatnonzero(np.diff(blinks) > 1) + 1)
    return [bool(len(found)) and bool(np.abs(found[:, None] - ev[None]).min() <= 2) for ev in events]


#: What the tracker follows on the rendered performer (r with the true FAP), measured; the lower limits
#: are a little under the measured values, so a regression fails. Since the feature points follow their
#: skin (mocap2anim/landmarks/skin.py) and a landmarks take's rigid points are the followed eye corners
#: and nostrils: open_jaw 0.93 -> 0.96, the lower lip 0.93 -> 0.97, the corners' stretch 0.72 / 0.76 ->
#: 0.93 / 0.79 and raise 0.79 / 0.80 -> 0.77 / 0.86, the inner brows 0.27 / 0.68 -> 0.94 / 0.81, the
#: outer brows 0.52 / 0.55 -> 0.95 / 0.79.
HOLDS = {"open_jaw": 0.93, "raise_b_midlip_o": 0.94, "stretch_l_cornerlip_o": 0.9,
         "stretch_r_cornerlip_o": 0.77, "raise_l_cornerlip_o": 0.74, "raise_r_cornerlip_o": 0.83,
         "raise_l_i_eyebrow": 0.9, "raise_r_i_eyebrow": 0.77, "raise_l_o_eyebrow": 0.92,
         "raise_r_o_eyebrow": 0.75}


@needs_model
def test_rendered_feature_points_follow_the_skin(bare_take):
    """The brows and the chin move as the rendered skin does (their vertical motion from the first
    frame against the true one); the landmark model alone was 0.9-2.7 px off (median), 1.8 on average."""
    take, truth = bare_take
    true_px = np.asarray(truth["markers_px"], float)
    errors = []
    for name in ("4.1", "4.2", "4.5", "4.6", "2.1"):
        xy = take.markers.xy_px[:, take.markers.names.index(name)]
        tr = true_px[:, truth["marker_fdps"].index(name)]
        errors.append(np.nanmedian(np.abs((xy[:, 1] - xy[0, 1]) - (tr[:, 1] - tr[0, 1]))))
    # Measured 0.31, 0.45, 1.23, 0.71, 0.43 px (the outer brows' patches lie 5-17 mm in from their ends).
    assert max(errors) < 1.4 and np.mean(errors) < 0.8, errors


@needs_model
def test_rendered_performer_faps_that_hold(bare_take):
    r = fap_correlations(*bare_take)
    assert all(r[name] >= limit for name, limit in HOLDS.items()), r


@needs_model
@pytest.mark.xfail(strict=True, reason="issue #17's target, not met: on the rendered performer the jaw, "
                                       "the left lip corner and the left brows reach it, the right brows "
                                       "(0.81 / 0.79) and the right corner's stretch (0.79) do not: with "
                                       "the true feature points and the model's head pose they reach only "
                                       "0.80-0.87 (bench/landmarks_budget.py)")
def test_rendered_performer_jaw_lip_and_brow_faps_reach_the_target(bare_take):
    r = fap_correlations(*bare_take)
    names = ["open_jaw", "stretch_l_cornerlip_o", "stretch_r_cornerlip_o", "raise_l_i_eyebrow",
             "raise_r_i_eyebrow", "raise_l_o_eyebrow", "raise_r_o_eyebrow"]
    assert all(r[n] >= 0.9 for n in names), r


@needs_model
def test_markerless_demo_reports_its_accuracy(tmp_path):
    from mocap2anim.demo import run_demo

    result = run_demo(tmp_path / "out", example="markerless", progress=False)
    a = result.accuracy
    assert a["head_method"] == "landmarks" and a["head_found"] == 1.0 and a["head_median_deg"] <= 2.4
    # The feature points lie where the model puts them, a few pixels from where the render's FDPs were
    # marked (the chin's bottom, a brow's end): measured 8 px median.
    assert a["markers_median_px"] < 10 and a["pupils_median_px"] < 3.5 and a["blink_recall"] > 0
    # How they move is what is animated: measured 1.67 px off (median over the 11 points and frames;
    # the render's marked points lie 3 mm out from the skin, so a turn moves them a little more).
    assert a["markers_motion_median_px"] < 2.0
    summary = (tmp_path / "out" / "summary.txt").read_text()
    assert "head rotation (landmarks from the first frame)" in summary
    assert "feature points (landmarks)" in summary and "FAPs against" in summary


@pytest.mark.skipif(HAVE_MEDIAPIPE, reason="the landmarks extra is installed")
def test_markerless_demo_without_the_extra_says_so_before_any_work(tmp_path):
    from mocap2anim.demo import run_demo
    from mocap2anim.errors import NotAvailableError

    with pytest.raises(NotAvailableError, match="pip install"):
        run_demo(tmp_path / "out", example="markerless", progress=False)
    assert not (tmp_path / "out").exists()


@needs_model
def test_a_video_without_a_face_is_lost_data_and_says_so():
    from mocap2anim.track import TrackerInfo, track

    with pytest.warns(TrackerInfo, match="no face found in any of the 90 frames"):
        take = track(str(Path(__file__).parents[1] / "examples" / "sample_vfr.mp4"),
                     TrackOptions(landmarks=True), progress=False)
    assert not take.markers.visible.any() and not take.head.valid.any() and not take.pupils.blink.any()
    assert np.isnan(take.pupils.left_px).all()


@needs_model
def test_a_chunked_markerless_take_follows_the_same_skin(bare_take):
    """Each chunk's tracker takes its head model and its points' skin from the take's first face, as
    the whole run does (a chunk that started with the jaw open took that chin as the chin's skin: 25 px
    off once the jaw closed), and stitching keeps one origin for the points."""
    from mocap2anim.chunks import chunk_ranges, stitch_takes
    from mocap2anim.track import track

    whole, truth = bare_take
    options = TrackOptions(landmarks=True, camera=str(MARKERLESS / "camera.json"))
    ranges = chunk_ranges(len(whole.time_s), 30, 15)
    clip = str(MARKERLESS / "clip.mp4")
    parts = [track(clip, options, progress=False, frames=(a, b)) for a, _, b in ranges]
    take = stitch_takes(parts, ranges)
    d = np.linalg.norm(take.markers.xy_px - whole.markers.xy_px, axis=2)
    # Measured 0.06 px median, 8 px at worst (an outer eye corner in a blink, where the model, which
    # follows the face from frame to frame, put its point elsewhere after the chunk's start).
    assert np.nanmedian(d) < 0.2 and np.nanpercentile(d, 99) < 3.0, (np.nanmedian(d), np.nanmax(d))
    a, b = fap_correlations(whole, truth), fap_correlations(take, truth)
    assert all(abs(a[n] - b[n]) < 0.1 for n in a), (a, b)
