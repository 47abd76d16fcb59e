"""Gaze from pupils and the head's pose, and the gaze a rig can use (mocap2anim/gaze.py).

Truth here is built from plain geometry (an eyeball of known radius carried by a known head pose, its
pupil projected through a pinhole), with the eyes at the head origin's depth as the module assumes;
the rendered performer (test_render3d.py), whose eyes sit elsewhere, is the independent check."""

from __future__ import annotations

import numpy as np
import pytest

from mocap2anim.axes import matrix_from_euler_seed
from mocap2anim.gaze import MAX_VERGENCE_DEG, gaze_from_pose, plausible_gaze

K = np.array([[900.0, 0, 319.5], [0, 900.0, 239.5], [0, 0, 1]])


def _look(yaw_deg, pitch_deg):
    """Unit look direction in the head frame (camera axes at neutral): yaw to +x, pitch to +y (down),
    looking back at the camera (-z) at zero."""
    y, p = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    return np.array([np.sin(y) * np.cos(p), np.sin(p), -np.cos(y) * np.cos(p)])


def _scene(n=60, radius=0.0115, seed=2):
    rng = np.random.default_rng(seed)
    t0 = np.array([0.01, -0.02, 0.55])
    head_rot = np.zeros((n, 3))
    head_rot[10:] = rng.uniform(-15, 15, (n - 10, 3))
    R = matrix_from_euler_seed(head_rot)
    t = t0 + np.concatenate([np.zeros((10, 3)), rng.uniform(-0.03, 0.03, (n - 10, 3))])
    gaze = np.zeros((n, 2))
    gaze[10:] = np.column_stack([rng.uniform(-25, 25, n - 10), rng.uniform(-15, 15, n - 10)])
    # Eye centres in the head frame: behind the neutral pupils, which look at the camera.
    pupils_px = np.zeros((n, 2, 2))
    centres_head = []
    for side, x in ((0, 0.031), (1, -0.031)):
        pupil0 = t0 + [x, 0.03, 0.0]                      # at the head origin's depth
        ray0 = pupil0 / np.linalg.norm(pupil0)
        centres_head.append(pupil0 + radius * ray0 - t0)   # head frame = camera axes at neutral
    for k in range(n):
        for side, c in enumerate(centres_head):
            # The eye turns relative to the neutral direction (looking at the camera).
            to_cam = -(c + t0) / np.linalg.norm(c + t0)
            base = np.array([np.rad2deg(np.arctan2(to_cam[0], -to_cam[2])),
                             np.rad2deg(np.arctan2(to_cam[1], np.hypot(to_cam[0], to_cam[2])))])
            look = _look(*(base + gaze[k]))
            p_cam = R[k] @ (c + radius * look) + t[k]
            uv = K @ p_cam
            pupils_px[k, side] = uv[:2] / uv[2]
    return pupils_px, R, t, gaze


def test_gaze_from_pose_recovers_the_eye_rotation_under_head_motion():
    pupils, R, t, gaze = _scene()
    got = gaze_from_pose(pupils, pupils[:10].mean(axis=0), R, t, K, np.eye(3), t[0])
    err = np.abs(got - gaze[:, None, :])
    assert np.isfinite(got).all()
    # The eyes sit at the head origin's depth in the model and in the scene: what is left is how
    # angles from a slightly off-axis neutral compose (a few hundredths of a degree).
    assert err.max() < 0.3, err.max()


def test_a_wrong_radius_or_a_lost_pose_shows():
    pupils, R, t, gaze = _scene()
    wrong = gaze_from_pose(pupils, pupils[:10].mean(axis=0), R, t, K, np.eye(3), t[0], radius_m=0.018)
    assert np.nanmedian(np.abs(wrong - gaze[:, None, :])[10:]) > 2.0
    R_lost = R.copy()
    R_lost[20] = np.nan
    got = gaze_from_pose(pupils, pupils[:10].mean(axis=0), R_lost, t, K, np.eye(3), t[0])
    assert np.isnan(got[20]).all() and np.isfinite(got[21]).all()


def test_plausible_gaze_keeps_eyes_together_and_in_range():
    left = np.array([[10.0, 5], [30, 0], [50, 0], [10, 2], [np.nan, np.nan]])
    right = np.array([[8.0, 5], [10, 0], [48, 0], [10, 9], [0, 0]])
    l2, r2, rejected = plausible_gaze(left, right)
    np.testing.assert_array_equal(l2[0], left[0])                          # together: kept
    assert np.isnan(l2[1]).all() and np.isnan(r2[1]).all()                 # 20 deg apart: cross-eyed
    assert np.isnan(l2[2]).all()                                           # 50 deg: out of range
    assert np.isnan(l2[3]).all()                                           # pitch 7 deg apart
    assert rejected.tolist() == [False, True, True, True, False]           # frame 4 was already lost
    assert MAX_VERGENCE_DEG < 20


@pytest.mark.parametrize("fps", [24, 30])
def test_exported_gaze_of_the_demo_never_goes_cross_eyed(fps):
    """The demo's .blend once turned one eye 64 deg and the other 20 deg in the same frame."""
    from mocap2anim.animation import animation_from_take
    from mocap2anim.demo import find_repo_dir
    from mocap2anim.mpeg4 import AU_RAD
    from mocap2anim.track import TrackOptions, track
    import json
    import warnings

    example = find_repo_dir("examples/demo")
    m = json.loads((example / "demo.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        take = track(str(example / m["video"]),
                     TrackOptions(head=m["head"], camera=str(example / m["camera"]),
                                                              marker_size_m=m["marker_size_m"], pupils=True),
                     progress=False)
    anim = animation_from_take(take, fps, "fap")
    deg = {n: np.rad2deg(anim.faps[n] * AU_RAD) for n in ("yaw_l_eyeball", "yaw_r_eyeball", "pitch_l_eyeball",
                                                           "pitch_r_eyeball")}
    ok = np.isfinite(deg["yaw_l_eyeball"])
    assert ok.mean() > 0.8
    assert np.abs(deg["yaw_l_eyeball"][ok] - deg["yaw_r_eyeball"][ok]).max() <= MAX_VERGENCE_DEG + 1e-6
    assert np.abs(deg["pitch_l_eyeball"][ok] - deg["pitch_r_eyeball"][ok]).max() <= 5.0 + 1e-6
    assert max(np.abs(v[ok]).max() for v in deg.values()) <= 45.0
