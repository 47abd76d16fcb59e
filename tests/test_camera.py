"""Camera files and calibration from rendered chessboard photos with known intrinsics."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from mocap2anim.axes import matrix_from_euler_seed
from mocap2anim.camera import ApproximateCameraWarning, Camera, load_camera, save_camera
from mocap2anim.cli import main
from mocap2anim.errors import InputError

TRUE = Camera(800, 600, 700.0, 700.0, 405.0, 296.0)


def render_views(folder, texture, texel_m, n=12, seed=5, name="board"):
    """Photos of a flat printed ``texture`` (texel size ``texel_m``) in varied poses through TRUE."""
    rng = np.random.default_rng(seed)
    h, w = texture.shape
    paths = []
    for k in range(n):
        R = matrix_from_euler_seed(np.array([rng.uniform(-30, 30), rng.uniform(-30, 30),
                                             rng.uniform(-20, 20)]))
        t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(0.35, 0.5)])
        # texture edges (pixel centres at integers) -> plane (centred, metres) -> image
        N = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        plane = (N + 0.5 - [w / 2, h / 2]) * texel_m
        pts3 = np.column_stack([plane, np.zeros(4)]) @ R.T + t
        img_pts = pts3 @ TRUE.matrix.T
        img_pts = img_pts[:, :2] / img_pts[:, 2:]
        H = cv2.getPerspectiveTransform(N.astype(np.float32), img_pts.astype(np.float32))
        img = cv2.warpPerspective(texture, H, (TRUE.width_px, TRUE.height_px), flags=cv2.INTER_AREA,
                                  borderValue=90)
        img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
        path = folder / f"{name}_{k:02d}.png"
        cv2.imwrite(str(path), img)
        paths.append(path)
    return paths


def render_chessboard_views(folder, cols=9, rows=6, square=0.025):
    """A chessboard with cols x rows inner corners and a white margin of one square."""
    px = 40
    board = np.kron((np.indices((rows + 1, cols + 1)).sum(0) % 2) * 255, np.ones((px, px))).astype(np.uint8)
    tex = np.pad(board, px, constant_values=255)
    return render_views(folder, tex, square / px)


def test_calibration_recovers_the_intrinsics(tmp_path, capsys):
    paths = render_chessboard_views(tmp_path)
    out = tmp_path / "camera.json"
    assert main(["calibrate", *map(str, paths), "--board", "9x6", "--square-m", "0.025", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "RMS reprojection error" in text
    cam = load_camera(out)
    assert cam.fx == pytest.approx(TRUE.fx, rel=0.01) and cam.fy == pytest.approx(TRUE.fy, rel=0.01)
    assert abs(cam.cx - TRUE.cx) < 4 and abs(cam.cy - TRUE.cy) < 4
    assert json.loads(out.read_text())["rms_px"] < 0.5


def test_too_few_views_is_a_clear_error(tmp_path, capsys):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((100, 100), 128, np.uint8))
    out = tmp_path / "camera.json"
    assert main(["calibrate", str(blank), "--board", "9x6", "--square-m", "0.025", "-o", str(out)]) == 2
    assert "found in 0 of 1 images" in capsys.readouterr().err
    assert not out.exists()


def test_camera_file_round_trip_and_errors(tmp_path):
    path = save_camera(TRUE, tmp_path / "c.json")
    assert load_camera(path) == TRUE
    doc = json.loads(path.read_text())
    doc["fx"] = -3
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="fx"):
        load_camera(path)
    path.write_text("{")
    with pytest.raises(InputError, match="not valid JSON"):
        load_camera(path)


def test_pinhole_from_fov_warns_and_scales():
    with pytest.warns(ApproximateCameraWarning, match="translation is only approximate"):
        cam = Camera.from_fov(640, 480, 60)
    assert cam.fx == pytest.approx(320 / np.tan(np.deg2rad(30)))
    half = TRUE.scaled_to(400, 300)
    assert half.fx == pytest.approx(350) and half.cx == pytest.approx((405 + 0.5) / 2 - 0.5)
    with pytest.raises(InputError, match="aspect"):
        TRUE.scaled_to(640, 360)


def test_charuco_calibration(tmp_path):
    from mocap2anim.camera import calibrate_chessboard
    from mocap2anim.head.fiducial import aruco_dictionary

    px, square = 60, 0.03
    board = cv2.aruco.CharucoBoard((7, 5), square, square * 0.75, aruco_dictionary("4x4_50"))
    tex = np.pad(board.generateImage((7 * px, 5 * px)), px // 2, constant_values=255)
    paths = render_views(tmp_path, tex, square / px, name="charuco")
    result = calibrate_chessboard(paths, (7, 5), square, charuco_dict="4x4_50")
    assert len(result.used) >= 10
    assert result.camera.fx == pytest.approx(TRUE.fx, rel=0.01)
    assert result.rms_px < 0.5
