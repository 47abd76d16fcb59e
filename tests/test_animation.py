"""Take -> animation channels: resampling, neutral pose, FAPs and shape-key weights together."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from mocap2anim import axes
from mocap2anim.animation import animation_from_take, neutral_points, neutral_quat, relative_rotation
from mocap2anim.axes import quat_angle_between, quat_from_axis_angle, quat_multiply
from mocap2anim.take import HeadTrack, MarkerTracks, PupilTracks, SourceInfo, Take
from mocap2anim.axes import euler_seed_from_quat
from synth_face import POINTS, express, neutral_face, true_fapus


def performance_take(n=120, fps=30):
    """Neutral for the first 0.5 s, then the jaw opens linearly to 512 MNS units; the head turns."""
    t = np.arange(n) / fps
    jaw = np.clip((t - 0.5) / 3.0, 0, 1) * 512
    neutral = neutral_face()
    fapus = true_fapus()
    xy = np.array([[express(neutral, fapus, {"open_jaw": j})[p] for p in POINTS] for j in jaw])
    rest = quat_from_axis_angle(np.array([0, 0, 1.0]), 0.1)      # the camera sees the rest pose rolled
    yaw = quat_from_axis_angle(np.array([0, 1.0, 0]), np.deg2rad(-20) * np.clip((t - 0.5) / 3, 0, 1))
    q = quat_multiply(rest, yaw)
    blink = (t > 2.0) & (t < 2.1)
    gaze = np.column_stack([np.full(n, 10.0), np.zeros(n)])
    pupils = np.column_stack([np.full(n, 300.0), np.full(n, 200.0)])
    pupils[blink] = np.nan
    take = Take(SourceInfo("perf.mp4", "video", 640, 480, n, Fraction(fps)), t,
                head=HeadTrack("fiducial", q, euler_seed_from_quat(q), np.ones(n, bool)),
                # The markers do not follow the head's turn: a head-mounted camera's view.
                markers=MarkerTracks(POINTS, xy, np.ones((n, len(POINTS)), bool), camera="head-mounted"),
                pupils=PupilTracks(pupils, pupils, gaze, gaze, blink))
    return take, jaw


def test_animation_from_take_fap_map():
    take, jaw = performance_take()
    anim = animation_from_take(take, 24, "fap")
    t = anim.grid.times_s
    w = anim.weights[:, anim.shape_keys.index("open_jaw")]
    expected = np.clip((t - 0.5) / 3.0, 0, 1) * 512 / 1024
    assert np.abs(w - expected)[1:-1].max() < 0.01
    blink = anim.weights[:, anim.shape_keys.index("close_t_l_eyelid")]
    assert blink.max() == 1.0 and abs(blink.min()) < 1e-9
    # Head yaw relative to the neutral pose: 20 deg to the face's left at the end (head_yaw positive).
    assert anim.faps["head_yaw"][-1] == pytest.approx(np.deg2rad(20) / 1e-5, rel=1e-3)
    assert np.rad2deg(quat_angle_between(anim.head_quat_wxyz[0], np.array([1.0, 0, 0, 0]))) < 1e-6
    assert anim.eye_left_quat_wxyz.shape == (anim.frame_count, 4)
    assert anim.frame_count == 96


def test_animation_arkit_and_unmapped():
    take, _ = performance_take()
    anim = animation_from_take(take, Fraction(30000, 1001), "arkit")
    assert "jawOpen" in anim.shape_keys and "eyeBlinkLeft" in anim.shape_keys
    assert "tongueOut" in anim.unmapped
    assert np.nanmax(anim.weights[:, anim.shape_keys.index("eyeLookOutLeft")]) == pytest.approx(
        np.deg2rad(10) / 1e-5 / 52360)


def test_neutral_pose_and_relative_rotation(rng):
    T = 100
    t = np.arange(T) / 30
    rest = axes.quat_from_euler_seed(np.array([5.0, -10.0, 3.0]))
    q = np.tile(rest, (T, 1))
    q[50:] = axes.quat_multiply(q[50:], axes.quat_from_axis_angle(np.array([0, 1.0, 0]), np.deg2rad(20)))
    q[3] = -q[3]
    valid = np.ones(T, bool)
    n = neutral_quat(t, q, valid, window_s=(0.0, 1.0))
    assert np.rad2deg(axes.quat_angle_between(n, rest)) < 1e-6
    rel = relative_rotation(q, n)
    assert np.rad2deg(axes.quat_angle_between(rel[60], axes.quat_from_axis_angle(np.array([0, 1.0, 0]),
                                                                                  np.deg2rad(20)))) < 1e-6
    xy = rng.normal(size=(T, 2, 2))
    vis = np.ones((T, 2), bool)
    np.testing.assert_allclose(neutral_points(t, xy, vis, frame=7), xy[7])
    from mocap2anim.errors import InputError
    valid[7] = False
    with pytest.raises(InputError, match="neutral frame 7"):
        neutral_quat(t, q, valid, frame=7)
