"""A head band of fiducial tags: the board file, its generator and print, and one pose from all its tags.

The band's pose is checked on pictures made here by warping each tag onto its place in perspective
(a flat tag's picture is the homography of its four projected corners, at 2x and averaged down), so
the truth is plain projective geometry, not the tracker's IPPE or Levenberg-Marquardt. The 3D-rendered
band swaying through frontal is in ``tests/test_render3d.py``.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from synth_fiducial import CAMERA, band_picture, head_rotation

from mocap2anim.axes import quat_angle_between
from mocap2anim.cli import main
from mocap2anim.errors import InputError
from mocap2anim.head.fiducial import FiducialTracker, aruco_dictionary
from mocap2anim.head.tag_board import TagBoard, band_spacing_deg, load_board


def test_a_head_band_is_squares_on_a_circle_at_the_spacing():
    board = TagBoard.head_band((4, 5, 6), 0.03, 0.09, 25.0)
    centres = board.corners_m.mean(axis=1)
    np.testing.assert_allclose(np.linalg.norm(centres - [0, 0, -0.09], axis=1), 0.09, atol=1e-12)
    np.testing.assert_allclose(board.corners_m[1], [[-0.015, 0.015, 0], [0.015, 0.015, 0],
                                                    [0.015, -0.015, 0], [-0.015, -0.015, 0]], atol=1e-12)
    normals = [np.cross(c[1] - c[0], c[3] - c[0]) for c in board.corners_m]   # right x down: into the tag
    normals = [-n / np.linalg.norm(n) for n in normals]
    angle = lambda a, b: np.rad2deg(np.arccos(np.clip(a @ b, -1, 1)))
    assert angle(normals[0], normals[1]) == pytest.approx(25.0)
    assert angle(normals[1], normals[2]) == pytest.approx(25.0)
    assert normals[0][0] < 0 < normals[2][0]                 # the first id on the camera's left
    for c in board.corners_m:
        sides = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)
        np.testing.assert_allclose(sides, 0.03, atol=1e-12)
    assert not board.planar and TagBoard.head_band((1, 2), 0.03, 0.09, 0.0).planar


def test_the_default_spacing_leaves_the_quiet_zones_clear():
    # 30 mm 36h11 tags have 3.75 mm cells: 37.5 mm with their margins, + 3 mm gap; on a 90 mm band the
    # tag planes meet r tan(a/2) from each centre.
    a = band_spacing_deg(0.03, 0.09)
    assert 0.09 * np.tan(np.deg2rad(a) / 2) == pytest.approx(0.02025)
    with pytest.raises(InputError, match="at least"):
        band_spacing_deg(0.03, 0.09, spacing_deg=a - 1)
    with pytest.raises(InputError, match="too small"):
        band_spacing_deg(0.03, 0.015)


def test_board_files_round_trip_and_bad_ones_are_one_error_line(tmp_path, capsys):
    path = tmp_path / "band.json"
    assert main(["board", "-o", str(path), "--ids", "7,8,9", "--size-m", "0.025"]) == 0
    board = load_board(path)
    assert board.ids == (7, 8, 9) and board.tag_pose(0)[2] == pytest.approx(0.025)
    doc = json.loads(path.read_text())
    doc["tags"][1]["corners_m"][2][0] += 0.003          # not a square any more
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    for board_file, says in [(bad, "not a square"), (tmp_path / "none.json", "does not exist"),
                             (tmp_path / "band.json", None)]:
        out = tmp_path / "take.json"
        args = ["track", "x.mp4", "--head", "fiducial", "--tag-board", str(board_file), "-o", str(out)]
        code = main(args)
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and not out.exists(), err
        assert says is None or says in err[0], err       # the good board: the video is what is missing
    assert main(["track", "x.mp4", "--tag-board", str(path), "-o", str(tmp_path / "t.json")]) == 2
    assert "needs --head fiducial" in capsys.readouterr().err


def test_the_printed_tags_are_their_true_size(tmp_path):
    png = tmp_path / "tags.png"
    assert main(["board", "-o", str(tmp_path / "b.json"), "--ids", "0,1,2", "--size-m", "0.03",
                 "--image", str(png), "--dpi", "300"]) == 0
    image = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    corners, ids, _ = cv2.aruco.ArucoDetector(aruco_dictionary("apriltag_36h11")).detectMarkers(image)
    assert sorted(ids.ravel().tolist()) == [0, 1, 2]
    order = np.argsort([c.reshape(4, 2)[:, 0].mean() for c in corners])
    assert ids.ravel()[order].tolist() == [0, 1, 2]             # left to right
    for c in corners:
        side = np.linalg.norm(np.roll(c.reshape(4, 2), -1, axis=0) - c.reshape(4, 2), axis=1).mean()
        assert side == pytest.approx(0.03 / 0.0254 * 300, abs=1.5)
    assert b"pHYs" in png.read_bytes()[:64]                     # prints at 300 dpi


def test_one_pose_from_every_tag_of_the_band_through_frontal():
    """A 30 mm band 0.45 m away swept through frontal in yaw and pitch: every frame posed from at least two
    tags, within 0.4 deg of the truth (measured: 0.19 median, 0.27 at worst), translation within 2 mm;
    the single middle tag beside it, tracked the same way, is worse near frontal (its tilt is least
    determined there)."""
    rng = np.random.default_rng(3)
    board = TagBoard.head_band((10, 11, 12), 0.03, 0.09, 28.0)
    middle = TagBoard(board.dictionary, (11,), board.corners_m[[1]])
    band, alone = FiducialTracker(CAMERA, None, board=board), FiducialTracker(CAMERA, None, board=middle)
    errors, single = [], []
    for k, yaw in enumerate(np.linspace(-30, 30, 13)):
        q = head_rotation(yaw, 8 * np.sin(k), 5.0)
        t = np.array([0.01, -0.02, 0.45])
        image = band_picture(board, q, t, rng)
        pose = band(image)
        assert pose.found and pose.tags >= 2, (yaw, pose.reason, pose.tags)
        errors.append(np.rad2deg(quat_angle_between(pose.quat_wxyz, q)))
        assert np.abs(pose.translation_m - t).max() < 0.002, (yaw, pose.translation_m)
        if abs(yaw) <= 10:
            single.append(np.rad2deg(quat_angle_between(alone(image).quat_wxyz, q)))
    # Followed between detections from where its motion puts it: a jump of 40 px must not fool it.
    for shift in (0.04, 0.0):
        q = head_rotation(12.0, 4.0, 5.0)
        t = np.array([0.01 + shift, -0.02, 0.45])
        pose = band(band_picture(board, q, t, rng))
        assert pose.found and np.rad2deg(quat_angle_between(pose.quat_wxyz, q)) < 0.4
        assert np.abs(pose.translation_m - t).max() < 0.002, (shift, pose.translation_m)
    print(f"band: median {np.median(errors):.3f}, max {np.max(errors):.3f} deg; middle tag alone within "
          f"10 deg of frontal: median {np.median(single):.3f}")
    assert np.median(errors) < 0.25 and np.max(errors) < 0.4, errors
    assert np.median(single) > np.median(errors), (single, errors)


def test_a_followed_single_tag_survives_a_jump_and_a_frame_without_it():
    """One tag followed between detections from where its motion puts it: a 40 px jump, a frame where
    it is gone and its return are all measured right (the detector takes over where the alignment
    cannot hold)."""
    rng = np.random.default_rng(5)
    board = TagBoard.head_band((11,), 0.03, 0.09, 0.0)
    tracker = FiducialTracker(CAMERA, 0.03, marker_id=11)
    path = [(yaw, 0.0) for yaw in np.linspace(20, 35, 6)] + [(35.0, 0.04), (35.0, None), (30.0, 0.0)]
    for yaw, shift in path:
        q = head_rotation(yaw, 5.0, 3.0)
        t = np.array([0.01 + (shift or 0.0), -0.02, 0.45])
        image = band_picture(board, q, t, rng) if shift is not None else band_picture(
            board, q, t + [0.5, 0, 0], rng)                     # the tag out of the picture
        pose = tracker(image)
        if shift is None:
            assert not pose.found
            continue
        assert pose.found, (yaw, shift, pose.reason)
        assert np.rad2deg(quat_angle_between(pose.quat_wxyz, q)) < 1.0, (yaw, shift)
        assert np.abs(pose.translation_m - t).max() < 0.003, (yaw, shift, pose.translation_m)


@pytest.mark.parametrize("suffix", [".json", ".npz"])
def test_a_band_take_from_the_command_line_records_its_board(tmp_path, suffix):
    """`track --head fiducial --tag-board` on a video of the band: every frame posed near the truth, and
    the take carries the board it was measured on (JSON and the binary form alike)."""
    from mocap2anim.camera import save_camera
    from mocap2anim.frames import write_video
    from mocap2anim.take import load_take

    rng = np.random.default_rng(8)
    board = TagBoard.head_band((0, 1, 2), 0.03, 0.09, 28.0)
    quats = [head_rotation(yaw, 4.0, 2.0) for yaw in np.linspace(-20, 20, 15)]
    frames = [band_picture(board, q, np.array([0.0, -0.01, 0.45]), rng) for q in quats]
    video = write_video(tmp_path / "band.mp4", frames, fps=30, crf=16)
    camera = save_camera(CAMERA, tmp_path / "camera.json")
    assert main(["board", "-o", str(tmp_path / "band.json"), "--ids", "0,1,2", "--size-m", "0.03",
                 "--spacing-deg", "28"]) == 0
    out = tmp_path / f"take{suffix}"
    assert main(["track", str(video), "--head", "fiducial", "--tag-board", str(tmp_path / "band.json"),
                 "--camera", str(camera), "-o", str(out)]) == 0
    head = load_take(out).head
    assert head.valid.all()
    err = np.rad2deg(quat_angle_between(head.quat_wxyz, np.array(quats)))
    assert np.median(err) < 0.3, err
    assert head.tag_board == json.loads((tmp_path / "band.json").read_text())


@pytest.mark.parametrize("band", [False, True])
def test_a_finger_over_a_followed_tag_loses_the_frame_rather_than_guess(band):
    """A skin-coloured bar slides over the middle tag while it is followed between detections: a tag
    that is partly covered still correlates 0.8-0.9 with its pattern and would be aligned degrees off,
    so it must not be believed. Every frame is either lost or posed within 1.2 deg (one tag), and the
    band is posed from its other tags throughout, never from the covered one, within 1.8 deg: from
    frame 15 on the bar covers the frontal tag too and the pose rests on the left one alone, seen
    55-60 deg from its axis (measured 0.1-1.7 deg, the last frame the worst: 1.63-1.74 over scene seeds
    1-6, median 0.42 over frames 15-23. Believing the covered tags poses frames 10-11 on all three and
    gives up to 8.7 deg on the band, 1.2-4.8 with one tag)."""
    rng = np.random.default_rng(1)
    board = TagBoard.head_band((10, 11, 12) if band else (11,), 0.03, 0.09, 28.0)
    tracker = FiducialTracker(CAMERA, None, board=board) if band else FiducialTracker(CAMERA, 0.03,
                                                                                      marker_id=11)
    lost = 0
    for k in range(24):
        q = head_rotation(10.0 + k, 5.0, 3.0)
        image = band_picture(board, q, np.array([0.0, -0.02, 0.45]), rng)
        if k >= 10:                     # the finger, moving in over the middle tag's right half
            x0 = 350 - 3 * (k - 10)
            cv2.rectangle(image, (x0, 0), (x0 + 25, 479), (120, 150, 200), -1)
        pose = tracker(image)
        if not pose.found:
            lost += 1
            continue
        err = np.rad2deg(quat_angle_between(pose.quat_wxyz, q))
        assert err < (1.8 if band else 1.2), (k, err)
        if band and k >= 10:
            assert pose.tags < 3, k            # the covered middle tag is not in the pose
    assert lost == 0 if band else lost >= 5
