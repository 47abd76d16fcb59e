"""The skin follower (mocap2anim/landmarks/skin.py) on a real photograph's skin carried by a known
plane: a face turned 20 degrees, a patch of skin slid by a known amount, a landmark model's point a
few millimetres off. The pictures are made here by projecting the photograph through the plane's own
homography (no landmark model needed)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from skimage import data

from mocap2anim.landmarks.skin import SKIN_PATCHES, SkinFollower

F = 900.0
K = np.array([[F, 0, 319.5], [0, F, 239.5], [0, 0, 1.0]])
TEXTURE_M_PER_PX = 0.0004                 # the photograph laid on the face: 0.4 mm a pixel
DEPTH_M = 0.5


def _texture() -> np.ndarray:
    """A grey real picture, 400 x 400 px (the astronaut's face and suit): 16 x 16 cm of 'skin'."""
    grey = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY)
    return np.ascontiguousarray(grey[20:420, 60:460])


def _yaw(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _picture(texture: np.ndarray, R: np.ndarray, t: np.ndarray, slide_m=(0.0, 0.0)) -> np.ndarray:
    """The texture on the face plane z = 0 of the head frame (x right, y down, its middle at the head
    origin), seen through K at pose (R, t); ``slide_m`` moves the texture on the plane."""
    h, w = texture.shape
    s = TEXTURE_M_PER_PX
    # texture pixel -> plane metres -> camera pixels
    T = np.array([[s, 0, -w / 2 * s + slide_m[0]], [0, s, -h / 2 * s + slide_m[1]], [0, 0, 1.0]])
    H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ T
    return cv2.warpPerspective(texture, H, (640, 480), flags=cv2.INTER_LINEAR, borderValue=128)


def _project(R, t, X):
    p = K @ (R @ X + t)
    return p[:2] / p[2]


@pytest.fixture(scope="module")
def texture():
    return _texture()


def _follower(point_m: np.ndarray, name: str = "4.1") -> SkinFollower:
    # The head model's frame is the first frame's camera frame: the face plane faces the camera there.
    return SkinFollower([name], point_m[None], K)


def test_a_slid_patch_of_skin_is_found_where_it_went(texture):
    P = np.array([0.012, -0.02, 0.0])                       # a point on the face plane (head frame)
    t = np.array([0.0, 0.0, DEPTH_M])
    I0 = np.eye(3)
    skin = _follower(P)
    first = _project(I0, t, P)
    assert np.allclose(skin(_picture(texture, I0, t), I0, t, first[None]), first[None])
    R = _yaw(20.0) @ cv2.Rodrigues(np.array([0.1, 0.0, 0.05]))[0]
    t1 = np.array([0.02, -0.01, DEPTH_M + 0.05])
    slide = np.array([0.001, -0.004])                       # the skin moved 4 mm up, 1 mm right
    truth = _project(R, t1, P + np.array([*slide, 0.0]))
    model = _project(R, t1, P + np.array([0.002, 0.001, 0.0]))   # the landmark model 2 mm off, the wrong way
    found = skin(_picture(texture, R, t1, slide), R, t1, model[None])[0]
    # Measured 0.76 px (0.17 vertically): the follower takes the skin's plane to slope as a rounded
    # face's does there, 8 degrees off this flat one, so the turned patch is resampled a little askew.
    assert np.linalg.norm(found - truth) < 1.0, (found, truth, model)
    assert abs(found[1] - truth[1]) < 0.3
    # The model's point is 8 px away.
    assert np.linalg.norm(model - truth) > 8


def test_a_pose_error_is_absorbed_by_the_search(texture):
    """The pose given to the follower is 3 degrees off: the skin is still found where it is."""
    P = np.array([-0.01, 0.01, 0.0])
    t = np.array([0.0, 0.0, DEPTH_M])
    skin = _follower(P, "8.3")
    skin(_picture(texture, np.eye(3), t), np.eye(3), t, _project(np.eye(3), t, P)[None])
    R = _yaw(-15.0)
    truth = _project(R, t, P)
    R_off = _yaw(-12.0)
    found = skin(_picture(texture, R, t), R_off, t, _project(R_off, t, P)[None])[0]
    assert np.linalg.norm(found - truth) < 0.35, (found, truth)


def test_skin_that_is_not_there_leaves_the_models_point(texture):
    """Where the patch does not match (the skin covered by a hand: noise), or the reference had no
    texture to follow, the model's point is returned as it is."""
    P = np.array([0.0, 0.0, 0.0])
    t = np.array([0.0, 0.0, DEPTH_M])
    I0 = np.eye(3)
    skin = _follower(P)
    skin(_picture(texture, I0, t), I0, t, _project(I0, t, P)[None])
    covered = _picture(texture, I0, t)
    rng = np.random.default_rng(3)
    c = _project(I0, t, P).astype(int)
    covered[c[1] - 40:c[1] + 40, c[0] - 40:c[0] + 40] = rng.integers(0, 255, (80, 80))
    model = _project(I0, t, P)[None] + 1.5
    assert np.array_equal(skin(covered, I0, t, model), model)
    flat = _follower(P)
    grey = np.full((480, 640), 140, np.uint8)
    flat(grey, I0, t, model)
    assert np.array_equal(flat(grey, I0, t, model + 1.0), model + 1.0)


def test_only_the_tabled_points_are_followed_and_unseen_ones_stay_unseen(texture):
    names = ["4.1", "9.3", "8.4"]
    assert "9.3" not in SKIN_PATCHES
    P = np.array([[0.01, -0.02, 0.0], [0.0, 0.0, 0.0], [-0.01, 0.02, 0.0]])
    t = np.array([0.0, 0.0, DEPTH_M])
    skin = SkinFollower(names, P, K)
    assert skin.followed == [0, 2]
    pts = np.array([_project(np.eye(3), t, p) for p in P])
    skin(_picture(texture, np.eye(3), t), np.eye(3), t, pts)
    moved = pts + 2.0
    moved[2] = np.nan
    out = skin(_picture(texture, np.eye(3), t), np.eye(3), t, moved)
    assert np.array_equal(out[1], moved[1]) and np.isnan(out[2]).all()
    assert np.linalg.norm(out[0] - pts[0]) < 0.2          # the skin did not move: found where it was
