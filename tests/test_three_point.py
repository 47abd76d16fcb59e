"""Marker segmentation and the 3-marker head tracker on rendered sequences with known ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mocap2anim.axes import euler_seed_from_quat, matrix_from_quat, quat_from_axis_angle
from mocap2anim.camera import save_camera
from mocap2anim.cli import main
from mocap2anim.frames import write_video
from mocap2anim.head.three_point import (Correspondence, ThreePointTracker, follow, order_seed_rule,
                                         pose_approx, pose_perspective)
from mocap2anim.markers.segment import MarkerClass, MarkerRange, segment
from mocap2anim.take import load_take
from synth_markers import CAMERA, RIG, render_markers

HIT_PX = 2.5


def angle_errors(est_deg, true_deg):
    return np.abs((est_deg - true_deg + 180) % 360 - 180)


def longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for m in mask:
        run = run + 1 if m else 0
        best = max(best, run)
    return best


@pytest.fixture(scope="module", params=["colour", "intensity", "uv"])
def clip(request):
    return request.param, render_markers(1000, request.param)


@pytest.mark.slow
def test_hits_and_pose_accuracy_on_1000_rendered_frames(clip):
    mode, c = clip
    results = {}
    for method in ("markers3", "markers3-approx"):
        tracker = ThreePointTracker(CAMERA, RIG, None, mode, approx=method == "markers3-approx")
        tracker.warm_up(c.frames[:10])
        poses = follow(tracker, c.frames)
        found = np.array([p.found for p in poses])
        pts = np.array([p.points_px for p in poses])
        hit = found & (np.linalg.norm(pts - c.points_px, axis=2).max(axis=1) < HIT_PX)
        err = angle_errors(np.array([p.euler_deg for p in poses]), c.euler_deg)
        results[method] = (hit, err)
    hit, err = results["markers3"]
    _, err_seed = results["markers3-approx"]
    print(f"\n{mode}: hits {hit.mean():.4f}, longest wrong run {longest_run(~hit)}; markers3 median "
          f"{np.nanmedian(err, 0).round(3)} p95 {np.nanpercentile(err, 95, 0).round(3)} deg; seed approx "
          f"median "
          f"{np.nanmedian(err_seed, 0).round(2)} p95 {np.nanpercentile(err_seed, 95, 0).round(2)} deg "
          f"(alpha, beta, gamma)")
    assert hit.mean() >= 0.999
    assert longest_run(~hit) <= 1
    assert np.all(np.nanmedian(err, axis=0) <= 1.0)
    assert np.all(np.nanpercentile(err, 95, axis=0) <= 3.0)
    # The seed's approximation on the same frames: its y axis (beta) is its worst.
    assert np.nanmedian(err_seed[:, 1]) > 2 * np.nanmedian(err_seed[:, 0])


def _project(points_cam, orthographic_z=None):
    z = points_cam[:, 2:] if orthographic_z is None else orthographic_z
    return points_cam[:, :2] / z * CAMERA.fx + [CAMERA.cx, CAMERA.cy]


@pytest.mark.parametrize("angle", [10.0, 20.0, 30.0])
def test_the_seed_y_axis_error_is_the_foreshortened_baseline(angle):
    """Orthographic camera, so perspective plays no part: pitch comes back exact, yaw as asin(tan(yaw))."""
    t = np.array([0, 0, 2.0])
    for axis, column, expected in (([1.0, 0, 0], 0, angle),
                                   ([0, 1.0, 0], 1, np.rad2deg(np.arcsin(np.tan(np.deg2rad(angle)))))):
        R = matrix_from_quat(quat_from_axis_angle(np.array(axis), np.deg2rad(angle)))
        pts = _project(RIG.points_m @ R.T + t, orthographic_z=2.0)
        approx = euler_seed_from_quat(pose_approx(pts, RIG))
        assert approx[column] == pytest.approx(expected, abs=1e-6)
        exact = pose_perspective(_project(RIG.points_m @ R.T + t), RIG, CAMERA)
        assert euler_seed_from_quat(exact[0])[column] == pytest.approx(angle, abs=1e-3)
        np.testing.assert_allclose(exact[1], t, atol=1e-5)


def test_the_exact_pose_is_among_the_p3p_solutions_at_every_head_pose():
    """2,000 head poses (yaw +-80, pitch +-20, roll +-30 deg, 1.2-2 m away) and 200 level with the
    camera (yaw only: the three markers on one image row), projected by OpenCV: the solution nearest
    the truth is the truth. OpenCV's Gao P3P alone misses it for 43 of the 2,000 (yaw 27-80 deg, median
    37; its nearest solution up to 4.6 deg off); AP3P alone finds no solution for a level rig."""
    from mocap2anim.axes import quat_angle_between, quat_from_matrix

    rng = np.random.default_rng(3)
    worst = 0.0
    for k in range(2200):
        level = k >= 2000
        yaw, pitch, roll = np.deg2rad([rng.uniform(-80, 80), 0.0 if level else rng.uniform(-20, 20),
                                       0.0 if level else rng.uniform(-30, 30)])
        R = (cv2.Rodrigues(np.array([pitch, 0.0, 0.0]))[0] @ cv2.Rodrigues(np.array([0.0, 0.0, roll]))[0]
             @ cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0])
        t = np.array([rng.uniform(-0.1, 0.1), 0.0 if level else rng.uniform(-0.1, 0.1),
                      rng.uniform(1.2, 2.0)])
        uv = cv2.projectPoints(RIG.points_m, cv2.Rodrigues(R)[0], t, CAMERA.matrix, None)[0].reshape(3, 2)
        truth = quat_from_matrix(R)
        found = pose_perspective(uv, RIG, CAMERA, previous_wxyz=truth)
        worst = max(worst, 180.0 if found is None else float(np.rad2deg(quat_angle_between(found[0], truth))))
    assert worst < 0.01, worst                        # degrees


def test_tracked_correspondence_relaxes_the_seed_assumption():
    """Past 45 deg of yaw (a = 2b) the front marker leaves the L-R interval and the seed's rule mislabels."""
    yaw = 60 * np.sin(np.linspace(0, 2 * np.pi, 400))
    corr = Correspondence()
    seed_wrong = tracked_wrong = 0
    for y in yaw:
        R = matrix_from_quat(quat_from_axis_angle(np.array([0, 1.0, 0]), np.deg2rad(y)))
        truth = _project(RIG.points_m @ R.T + [0, 0, 2.0])
        shuffled = truth[[2, 0, 1]]                      # detection order means nothing
        seed_wrong += not np.allclose(shuffled[order_seed_rule(shuffled)], truth)
        order, _ = corr(shuffled)
        tracked_wrong += not np.allclose(shuffled[order], truth)
    assert seed_wrong > 50 and tracked_wrong == 0


def test_segment_basics():
    img = np.zeros((120, 160, 3), np.uint8)
    red = (0, 0, 230)
    cv2.circle(img, (40, 60), 8, red, -1, cv2.LINE_AA)
    cv2.circle(img, (120, 30), 5, red, -1, cv2.LINE_AA)
    img[100:102, 10:12] = red                          # a 2x2 speck: removed by the opening
    cv2.rectangle(img, (100, 80), (150, 115), red, -1)  # too big for the class
    wrap = MarkerClass("red", 3, MarkerRange(h_min=170, h_max=8, s_min=120, v_min=100), max_area_px=600)
    b = segment(img, wrap, "colour")
    assert list(b.found) == [True, True, False]            # n < m: the rest missing
    np.testing.assert_allclose(b.xy_px[0], [40, 60], atol=0.05)   # sub-pixel, largest first
    np.testing.assert_allclose(b.xy_px[1], [120, 30], atol=0.05)
    assert np.isnan(b.xy_px[2]).all() and b.area_px[2] == 0
    assert b.confidence[0] > 0.8
    no_wrap = MarkerClass("red", 3, MarkerRange(h_min=10, h_max=30, s_min=120, v_min=100), max_area_px=600)
    assert not segment(img, no_wrap, "colour").found.any()
    grey = MarkerClass("bright", 2, MarkerRange(v_min=50), max_area_px=600)
    assert segment(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), grey, "intensity").found.all()


def test_track_command_with_markers3(tmp_path, capsys):
    c = render_markers(90, "colour", seed=3)
    video = write_video(tmp_path / "rig.mp4", c.frames, fps=30, crf=14)
    cam = save_camera(CAMERA, tmp_path / "cam.json")
    for method in ("markers3", "markers3-approx"):
        out = tmp_path / f"{method}.json"
        assert main(["track", str(video), "--head", method, "--camera", str(cam), "-o", str(out)]) == 0
        assert "head markers: H" in capsys.readouterr().err      # the automatic ranges are printed
        head = load_take(out).head
        # A frame may be lost while the rig is acquired (a lost frame is data); none is posed wrong.
        # Measured 94.4 % (97.8 when the sizes were the blobs' areas: three frames where a highlight
        # has the front marker's steepest fall inside it, 5 px of its 9.5).
        assert head.method == method and head.valid.mean() >= 0.93
        err = angle_errors(head.euler_deg, c.euler_deg)[head.valid]
        if method == "markers3":
            assert np.all(np.median(err, axis=0) < 1.0) and err.max() < 5.0
            assert np.median(np.linalg.norm(head.translation_m[head.valid]
                                            - c.translation_m[head.valid], axis=1)) < 0.02
        else:
            assert head.translation_m is None


def test_debug_overlay_shows_what_the_tracker_chose(tmp_path, capsys):
    from synth_rig_scenes import render_rig_clip

    from mocap2anim.frames import open_frames
    from mocap2anim.track import TrackOptions, head_rig_search

    clip = render_rig_clip("orange_ball", n=40, seed=11)        # an orange ball and cat fur in the range
    video = tmp_path / "frames"                                  # lossless, so every run sees the same
    video.mkdir()
    for k, image in enumerate(clip.frames):
        cv2.imwrite(str(video / f"f{k:03d}.png"), image)
    cam = save_camera(clip.camera, tmp_path / "cam.json")
    take_path, debug = tmp_path / "t.json", tmp_path / "debug.mp4"
    assert main(["track", str(video), "--head", "markers3", "--camera", str(cam), "-o", str(take_path),
                 "--debug-overlay", str(debug)]) == 0
    head = load_take(take_path).head
    with open_frames(debug) as src:
        assert sum(1 for _ in src) == len(clip.frames)
    # The overlay's search is the tracker's: the same poses, and the chosen triple on the true markers.
    rows = list(head_rig_search(video, TrackOptions(head="markers3", camera=str(cam))))
    posed = np.array([pose.found for _, pose, _ in rows])
    np.testing.assert_array_equal(posed, head.valid)
    assert posed.mean() >= 0.85                                  # the ball hides a marker at times
    for (frame, pose, search), truth in zip(rows, clip.points_px):
        if pose.found:
            c = search.candidates
            np.testing.assert_array_equal(c.xy_px[search.chosen], pose.points_px)   # what was posed
            # ... and on the markers (a blob merged with the ball may pull a centroid off by a few px).
            assert np.all(np.linalg.norm(pose.points_px - truth, axis=1) < c.radius_px[search.chosen])
            assert len(search.candidates) > 3                    # clutter was there to be rejected
    assert main(["track", str(video), "-o", str(tmp_path / "u.json"), "--debug-overlay",
                 str(tmp_path / "x.mp4")]) == 2
    assert "needs --head markers3" in capsys.readouterr().err
    assert not (tmp_path / "u.json").exists()
