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


def _turning_head(n: int = 90, seed: int = 4, noise_deg: float = 0.03):
    """A head that holds still, turns 40 deg in yaw in 0.6 s (smoothstep, up to 3.3 deg a frame at 30
    fps) and holds again, with ``noise_deg`` of noise per frame (0.03: the demo's tag while the head
    holds still): (truth (n, 4), measured (n, 4))."""
    from mocap2anim.axes import quat_from_rotvec

    k = np.arange(n, dtype=float)
    s = np.clip((k - 30) / 18, 0, 1)
    yaw = np.deg2rad(40.0) * s * s * (3 - 2 * s)
    truth = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), yaw)
    sigma = np.deg2rad(noise_deg) / np.sqrt(3)
    noise = quat_from_rotvec(np.random.default_rng(seed).normal(0, sigma, (n, 3)))
    return truth, quat_multiply(truth, noise)


def test_a_robust_fit_does_not_let_one_unlike_frame_pull_its_key():
    """A first frame 0.9 deg off the others (what an I-frame's pose is on a tag facing the camera) and
    one in the middle of a hold: the robust fit keys both near the truth; the plain fit keys the first
    one most of the way off. A fast turn is followed within 0.05 deg of the plain fit (no lag; measured
    0.15 against 0.10 deg at worst)."""
    from mocap2anim.animation import smooth_quats

    truth, measured = _turning_head()
    off = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.deg2rad(0.9))
    for k in (0, 70):
        measured[k] = quat_multiply(measured[k], off)
    plain = np.rad2deg(quat_angle_between(smooth_quats(measured, 1.5), truth))
    robust = np.rad2deg(quat_angle_between(smooth_quats(measured, 1.5, robust=True), truth))
    # Measured: the first frame 0.85 -> 0.02 deg, the one in the hold 0.33 -> 0.02.
    assert plain[0] > 0.6 and robust[0] < 0.1, (plain[0], robust[0])
    assert plain[70] > 0.25 and robust[70] < 0.1, (plain[70], robust[70])
    turn = slice(28, 52)
    assert robust[turn].max() <= plain[turn].max() + 0.05, (plain[turn].max(), robust[turn].max())
    assert np.median(robust) <= np.median(plain) + 0.005, (np.median(plain), np.median(robust))


def test_a_robust_fit_of_clean_frames_is_the_plain_fit():
    """Without an unlike frame the robustness step changes the keys by less than a tenth of a degree
    (measured: 0.07 deg where the turn sets off from the hold, whose frames the quadratic fits least
    well; 0.02 with 0.2 deg of noise)."""
    from mocap2anim.animation import smooth_quats

    for noise in (0.03, 0.2):
        _, measured = _turning_head(noise_deg=noise)
        a, b = smooth_quats(measured, 1.5), smooth_quats(measured, 1.5, robust=True)
        assert np.rad2deg(quat_angle_between(a, b)).max() < 0.1, noise
