"""Square-fiducial head pose on rendered sequences with known pose, through real video files."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mocap2anim.axes import euler_seed_from_quat, quat_angle_between
from mocap2anim.camera import save_camera
from mocap2anim.cli import main
from mocap2anim.errors import InputError
from mocap2anim.frames import open_frames, write_video
from mocap2anim.head.fiducial import REFINEMENTS, FiducialTracker
from mocap2anim.take import load_take
from synth_fiducial import CAMERA, render_clip

#: Measured 0.05 / 0.13-0.15 deg median / p95, 2.2 at worst (a blurred frame).
MEDIAN_DEG, P95_DEG, FLIP_DEG = 0.1, 0.3, 5.0


@pytest.fixture(scope="module")
def clip():
    return render_clip(300)


@pytest.fixture(scope="module")
def tracked(clip, tmp_path_factory):
    """The clip as an H.264 video, tracked through the command line."""
    folder = tmp_path_factory.mktemp("fiducial")
    video = write_video(folder / "marker.mp4", clip.frames, fps=30, crf=16)
    cam = save_camera(CAMERA, folder / "camera.json")
    out = folder / "take.json"
    assert main(["track", str(video), "--head", "fiducial", "--marker-size-m", str(clip.marker_size_m),
                 "--camera", str(cam), "-o", str(out)]) == 0
    return load_take(out)


@pytest.mark.slow
def test_rotation_accuracy_and_no_flips(clip, tracked):
    head = tracked.head
    assert head.method == "fiducial" and tracked.frame_count == len(clip.frames)
    assert head.valid.mean() >= 0.99
    err = np.rad2deg(quat_angle_between(head.quat_wxyz[head.valid], clip.quat_wxyz[head.valid]))
    print(f"fiducial rotation error: median {np.median(err):.3f} deg, p95 {np.percentile(err, 95):.3f} deg, "
          f"max {err.max():.3f} deg")
    assert np.median(err) <= MEDIAN_DEG
    assert np.percentile(err, 95) <= P95_DEG
    assert err.max() < FLIP_DEG


@pytest.mark.slow
def test_translation_and_euler_angles(clip, tracked):
    head = tracked.head
    v = head.valid
    terr = np.linalg.norm(head.translation_m[v] - clip.translation_m[v], axis=1)
    assert np.median(terr) < 0.003           # 3 mm at 0.4 m
    np.testing.assert_allclose(head.euler_deg[v], euler_seed_from_quat(head.quat_wxyz[v]), atol=1e-9)
    assert np.all(head.error_px[v] < 1.5)


def test_lost_frames_are_rows_not_holes(clip):
    tracker = FiducialTracker(CAMERA, clip.marker_size_m)
    blank = np.full_like(clip.frames[0], 128)
    poses = [tracker(f) for f in (clip.frames[0], blank, clip.frames[2])]
    assert [p.found for p in poses] == [True, False, True]
    assert np.isnan(poses[1].quat_wxyz).all() and "not found" in poses[1].reason


@pytest.mark.slow
def test_small_markers_are_still_detected():
    small = render_clip(120, seed=9, marker_size_m=0.035)
    tracker = FiducialTracker(CAMERA, small.marker_size_m)
    found = np.array([tracker(f).found for f in small.frames])
    big_enough = small.width_px >= 40
    assert big_enough.sum() > 60
    assert found[big_enough].mean() >= 0.99


def test_continuity_prevents_near_frontal_flips():
    """With noisy corners, picking the lower-error IPPE pose alone flips to the mirror pose; continuity
    does not.

    A flip is a frame whose chosen pose is the mirror solution: more than 3 deg farther from the truth
    than the other solution of the same frame. At 18 deg yaw the two poses are ~36 deg apart: a flip
    is a visible jerk of the head.
    """
    from mocap2anim.axes import matrix_from_quat, quat_from_matrix
    from mocap2anim.head.fiducial import MARKER_TO_HEAD
    from synth_fiducial import head_rotation

    rng = np.random.default_rng(3)
    s = 0.07
    obj = np.array([[-s / 2, s / 2, 0], [s / 2, s / 2, 0], [s / 2, -s / 2, 0], [-s / 2, -s / 2, 0]])
    truth = head_rotation(18.0, 2.0, 20.0)
    pts = (obj @ (matrix_from_quat(truth) @ MARKER_TO_HEAD).T + [0, 0, 0.5]) @ CAMERA.matrix.T
    pts = pts[:, :2] / pts[:, 2:]
    tracker = FiducialTracker(CAMERA, s, refine="edges")     # the branch choice on the given corners
    naive_flips = ours_flips = 0
    for k in range(400):
        noisy = pts + rng.normal(0, 1.0, pts.shape)
        _, rvecs, _, errs = cv2.solvePnPGeneric(obj, noisy, CAMERA.matrix, None,
                                                flags=cv2.SOLVEPNP_IPPE_SQUARE)
        sols = [quat_from_matrix(cv2.Rodrigues(r)[0] @ MARKER_TO_HEAD) for r in rvecs]
        to_truth = [np.rad2deg(quat_angle_between(q, truth)) for q in sols]
        mirror = lambda q: np.rad2deg(quat_angle_between(q, truth)) > min(to_truth) + 3
        naive_flips += mirror(sols[int(np.argmin(np.ravel(errs)))])
        tracker._detect = lambda grey, c=noisy: (c, 0, 1)  # the tracker's own choice on the same corners
        pose = tracker(np.zeros((8, 8), np.uint8))
        ours_flips += k > 0 and mirror(pose.quat_wxyz)       # frame 0 has no history to go by
    assert naive_flips > 10
    assert ours_flips == 0


def test_bad_dictionary_and_size():
    with pytest.raises(InputError, match="fiducial-dict"):
        FiducialTracker(CAMERA, 0.05, dictionary="6x6_9999")
    with pytest.raises(InputError, match="marker-size-m"):
        FiducialTracker(CAMERA, 0.0)


def test_fiducial_needs_a_marker_size(tmp_path, capsys):
    assert main(["track", "whatever.mp4", "--head", "fiducial", "-o", str(tmp_path / "t.json")]) == 2
    assert "--marker-size-m" in capsys.readouterr().err


def test_without_camera_file_a_warning_is_one_line(clip, tmp_path, capsys):
    video = write_video(tmp_path / "short.mp4", clip.frames[:10], fps=30)
    assert main(["track", str(video), "--head", "fiducial", "--marker-size-m", "0.07",
                 "-o", str(tmp_path / "t.json")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mocap2anim: warning: no camera file")
    head = load_take(tmp_path / "t.json").head
    e = np.rad2deg(quat_angle_between(head.quat_wxyz, clip.quat_wxyz[:10]))
    assert np.median(e) < 3.0    # rotation barely depends on the focal length


@pytest.fixture(scope="module")
def small_clip(tmp_path_factory):
    """The hard case: a 3.5 cm tag, 39-60 px a side, sweeping through frontal, blur, noise, H.264."""
    clip = render_clip(240, seed=9, marker_size_m=0.035)
    video = write_video(tmp_path_factory.mktemp("small") / "small.mp4", clip.frames, fps=30, crf=20)
    with open_frames(video) as src:
        clip.frames = [f.image for f in src]
    assert 38 <= clip.width_px.min() and clip.width_px.max() <= 62
    return clip


def _rotation_errors(clip, tracker) -> np.ndarray:
    poses = [tracker(f) for f in clip.frames]
    found = np.array([p.found for p in poses])
    q = np.array([p.quat_wxyz for p in poses])
    err = np.full(len(poses), np.inf)
    err[found] = np.rad2deg(quat_angle_between(q[found], clip.quat_wxyz[found]))
    return err


@pytest.mark.slow
def test_small_tags_pattern_aligned_corners_beat_edges_and_plain_cv2(small_clip):
    """The hard case (#20): 40-60 px tags through frontal. Aligning the marker's pattern must beat both
    AprilTag 3's edge fit alone and plain cv2.aruco (sub-pixel corners) on the same frames."""
    clip = small_clip
    errs = {r: _rotation_errors(clip, FiducialTracker(CAMERA, clip.marker_size_m, refine=r))
            for r in REFINEMENTS}
    print("\nsmall tags: " + "; ".join(f"{r} median {np.median(e):.3f} p95 {np.percentile(e, 95):.3f} deg"
                                      for r, e in errs.items()))
    ours = errs["pattern"]
    assert np.isfinite(ours).mean() >= 0.99
    # Measured 0.18 / 0.48 deg (edges 0.28 / 1.2, plain cv2 0.63 / 2.2); the aim 0.25 / 2.
    assert np.median(ours) <= 0.25 and np.percentile(ours, 95) <= 1.0
    assert np.median(ours) < 0.8 * np.median(errs["edges"])
    assert np.percentile(ours, 95) < 0.6 * np.percentile(errs["edges"], 95)
    assert np.median(ours) < 0.5 * np.median(errs["subpixel"])
