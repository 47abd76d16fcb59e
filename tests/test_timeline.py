"""Timeline: every channel onto the animation rate, against known underlying motion."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap2anim import axes
from mocap2anim.take import HeadTrack, MarkerTracks, PupilTracks, SourceInfo, Take
from mocap2anim.timeline import (OutputGrid, ResampleOptions, Smoothing, one_euro, resample_flags,
                                 resample_quats, resample_scalars, resample_take)

NTSC = Fraction(30000, 1001)


def motion(t):
    """Known underlying motion: a slow sway plus drift (units: pixels)."""
    return 12 * np.sin(2 * np.pi * 0.6 * t) + 4 * np.cos(2 * np.pi * 1.3 * t + 0.4) + 2 * t


def source_times(kind: str, rng, duration=8.0) -> np.ndarray:
    if kind == "vfr":
        return np.cumsum(np.r_[0.0, rng.uniform(1 / 45, 1 / 22, int(duration * 32))])
    rate = {"29.97": NTSC, "30": Fraction(30), "60": Fraction(60)}[kind]
    n = int(duration * rate)
    return np.arange(n) * rate.denominator / rate.numerator


def damage(t: np.ndarray, rng) -> np.ndarray:
    """Drop a few frames and duplicate a few timestamps, as cameras do."""
    keep = np.ones(t.size, bool)
    keep[rng.choice(np.arange(5, t.size - 5), 6, replace=False)] = False
    t = t[keep]
    dup = np.sort(rng.choice(np.arange(5, t.size - 5), 3, replace=False))
    return np.sort(np.concatenate([t, t[dup]]))


@pytest.mark.parametrize("kind", ["29.97", "30", "60", "vfr"])
@pytest.mark.parametrize("fps", [Fraction(24), NTSC, Fraction(60)])
def test_resampled_curve_matches_the_motion_at_every_output_frame(rng, kind, fps):
    t = damage(source_times(kind, rng), rng)
    x = motion(t)
    grid = OutputGrid.covering(t, fps)
    # Error budget from the motion's largest acceleration: linear interpolation over the longest
    # source interval (a h^2 / 8) plus the anti-aliasing average over one output frame (a w^2 / 24).
    accel = 12 * (2 * np.pi * 0.6) ** 2 + 4 * (2 * np.pi * 1.3) ** 2
    tol = 0.02 + accel * np.diff(t).max() ** 2 / 8 + accel / float(fps) ** 2 / 24
    for method in ("linear", "cubic"):
        out, measured, gaps = resample_scalars(t, x, grid, options=ResampleOptions(method=method))
        truth = motion(grid.times_s)
        assert measured.all() and not gaps
        err = np.abs(out - truth)
        assert err[1:-1].max() < tol, (method, err.max(), tol)
        # The first and last frames average over the half window inside the take.
        assert err.max() < 0.6
    # Duration equals the source's to within one output frame.
    assert abs((grid.frame_count - 1) / float(fps) - (t[-1] - t[0])) < 1 / float(fps)


def test_output_grid_is_exact_for_rational_rates():
    grid = OutputGrid(NTSC, 0.0, 30001)
    assert grid.times_s[30000] == 1001.0   # frame 30000 at 29.97 is exactly 1001 s, no drift
    g = OutputGrid.covering(np.array([0.0, 10.0]), Fraction(24))
    assert g.frame_count == 241 and g.times_s[-1] == 10.0
    g = OutputGrid.covering(np.array([1.0, 10.01]), Fraction(24), start_s=2.0)
    assert g.times_s[0] == 2.0 and g.frame_count == 193


def test_a_change_lasting_one_source_frame_still_shows():
    t = np.arange(600) / 60.0
    x = np.zeros(600)
    x[301] = 10.0                     # one frame at 60 fps
    grid = OutputGrid.covering(t, Fraction(24))
    out, _, _ = resample_scalars(t, x, grid)
    assert out.max() > 2.0            # a nearest-pick or point sample at 24 fps can miss it entirely
    # ... and the area (what the eye integrates) is kept.
    assert out.sum() / 24 == pytest.approx(x.sum() / 60, rel=0.02)
    blink = np.zeros(600, bool)
    blink[301] = True
    flags = resample_flags(t, blink, grid)
    assert flags.sum() == 1 and abs(grid.times_s[flags][0] - t[301]) <= grid.interval_s / 2


def test_a_blink_in_a_takes_last_moment_is_kept():
    """A 60 fps take of 601 frames ends at 10 s; at 24 fps its last key is at 10 s too, but a take of 600
    ends at 9.983 s and its last key at 9.958 s, whose interval ends at 9.979 s: the last source frame
    lies after every interval, and a blink on it had been lost."""
    t = np.arange(600) / 60.0
    grid = OutputGrid.covering(t, Fraction(24))
    assert t[-1] > grid.times_s[-1] + grid.interval_s / 2
    for k, where in ((599, -1), (0, 0)):
        blink = np.zeros(600, bool)
        blink[k] = True
        out = resample_flags(t, blink, grid)
        assert out.sum() == 1 and out[where], (k, np.flatnonzero(out))
    # A grid that starts later than the take (an export of a part of it) takes nothing from before.
    late = OutputGrid(Fraction(24), 5.0, 100)
    blink = (t > 4.9) & (t < 4.95)
    assert not resample_flags(t, blink, late).any()


@pytest.mark.parametrize("fps", [Fraction(24), Fraction(60)])
def test_rotations_through_180_degrees_do_not_flip(rng, fps):
    t = damage(source_times("29.97", rng, 6.0), rng)
    truth = lambda tt: axes.quat_from_axis_angle(np.array([0, 1.0, 0]),          # yaw crosses 180 deg at 3 s
                                                 np.deg2rad(150 + 10 * tt + 3 * np.sin(3 * tt)))
    q = truth(t) * rng.choice([-1, 1], size=(t.size, 1))         # random signs, as trackers give
    grid = OutputGrid.covering(t, fps)
    out, measured, _ = resample_quats(t, q, grid)
    assert measured.all()
    err = np.rad2deg(axes.quat_angle_between(out, truth(grid.times_s)))
    assert err[1:-1].max() < 0.05 and err.max() < 0.3
    step = np.rad2deg(axes.quat_angle_between(out[1:], out[:-1]))
    assert step.max() < 2 * 13 / float(fps) + 0.1                # no frame-to-frame jump


def test_short_gaps_are_bridged_and_long_gaps_held_or_left_and_reported():
    t = np.arange(0, 6, 1 / 30)
    x = motion(t)
    lost = ((t > 1.0) & (t < 1.2)) | ((t > 3.0) & (t < 4.0))     # 0.2 s and 1.0 s
    x_lost = np.where(lost, np.nan, x)
    grid = OutputGrid.covering(t, Fraction(24))
    gt = grid.times_s
    out, measured, gaps = resample_scalars(t, x_lost, grid, options=ResampleOptions(filter="none"),
                                           name="jaw")
    short = (gt > 1.0) & (gt < 1.2)
    ok = ~lost
    # bridged: the interpolant through the samples on both sides of the gap
    assert measured[short].all()
    np.testing.assert_allclose(out[short], np.interp(gt[short], t[ok], x[ok]), atol=1e-9)
    cubic, _, _ = resample_scalars(t, x_lost, grid, options=ResampleOptions(method="cubic", filter="none"))
    assert np.abs(cubic[short] - motion(gt[short])).max() < 0.6 * np.abs(out[short] - motion(gt[short])).max()
    assert len(gaps) == 1 and gaps[0].channel == "jaw"
    assert gaps[0].start_s == pytest.approx(3.0, abs=0.04) and gaps[0].end_s == pytest.approx(4.0, abs=0.04)
    long = (gt > 3.05) & (gt < 3.95)
    assert gaps[0].output_frames >= long.sum()
    assert not measured[long].any()
    np.testing.assert_allclose(out[long], x[t <= 3.0][-1])      # held at the last value
    out2, _, _ = resample_scalars(t, x_lost, grid, options=ResampleOptions(long_gaps="none"))
    assert np.isnan(out2[long]).all() and np.isfinite(out2[~((gt > 3.0) & (gt < 4.0))]).all()


def test_lost_at_the_start_and_end_is_reported():
    t = np.arange(0, 3, 1 / 30)
    x = np.where((t < 0.5) | (t > 2.5), np.nan, 1.0)
    grid = OutputGrid.covering(t, Fraction(24))
    _, measured, gaps = resample_scalars(t, x, grid, options=ResampleOptions(long_gaps="none"), name="c")
    assert [(round(g.start_s, 2), round(g.end_s, 2)) for g in gaps] == [(0.0, 0.5), (2.5, 2.97)]


def test_smoothing_is_in_seconds_and_zero_phase_has_no_lag(rng):
    sm = Smoothing(min_cutoff_hz=4.0, zero_phase=True)
    results = []
    for fps in (30, 120):
        t = np.arange(0, 10, 1 / fps)
        clean = 5 * np.sin(2 * np.pi * 0.4 * t)
        noisy = clean + rng.normal(0, 0.5, t.size)
        smooth = one_euro(t, noisy[:, None], sm)[:, 0]
        inner = (t > 1) & (t < 9)
        assert np.std((smooth - clean)[inner]) < 0.5 * np.std((noisy - clean)[inner])
        grid = OutputGrid(Fraction(24), 1.0, 24 * 8)
        out, _, _ = resample_scalars(t, noisy, grid, options=ResampleOptions(smoothing=sm))
        results.append(out)
        # zero phase: the best alignment with the clean curve is at zero lag
        lags = np.arange(-10, 11)
        c = [np.dot(np.roll(smooth[inner], k), clean[inner]) for k in lags]
        assert abs(lags[int(np.argmax(c))]) <= 1
    # The same settings mean the same at 30 and 120 fps.
    assert np.abs(results[0] - results[1]).mean() < 0.25
    causal = one_euro(np.arange(0, 10, 1 / 30),
                      (5 * np.sin(2 * np.pi * 0.4 * np.arange(0, 10, 1 / 30)))[:, None],
                      Smoothing(min_cutoff_hz=0.5))
    assert causal.shape == (300, 1)


def test_resample_whole_take(rng):
    t = damage(source_times("vfr", rng, 4.0), rng)
    T, N = t.size, 2
    quat = axes.quat_from_axis_angle(np.array([1.0, 0, 0]), 0.3 * np.sin(t))
    valid = np.ones(T, bool)
    valid[40:45] = False
    quat[~valid] = np.nan
    euler = axes.euler_seed_from_quat(quat)
    xy = np.stack([np.stack([motion(t) + 100 * k, motion(t + 1)], -1) for k in range(N)], 1)
    vis = np.ones((T, N), bool)
    vis[100:200, 1] = False
    xy[~vis] = np.nan
    blink = np.zeros(T, bool)
    blink[60] = True
    lp = np.column_stack([motion(t), motion(t)])
    lp[blink] = np.nan
    take = Take(SourceInfo("x.mp4", "video", 640, 480, T, None), t,
                head=HeadTrack("fiducial", quat, euler, valid),
                markers=MarkerTracks(("8.4", "2.1"), xy, vis),
                pupils=PupilTracks(lp, lp, lp, lp, blink))
    r = resample_take(take, "30000/1001")
    F = r.grid.frame_count
    assert r.head_quat_wxyz.shape == (F, 4) and r.markers_xy_px.shape == (F, 2, 2) and r.blink.shape == (F,)
    assert r.blink.sum() == 1
    assert r.markers_measured[:, 0].all()
    assert [g.channel for g in r.gaps] == ["markers 2.1"]
    err = np.abs(r.markers_xy_px[1:-1, 0, 0] - motion(r.times_s[1:-1]))
    assert err.max() < 0.5   # VFR source with drops: intervals up to 90 ms
    assert np.isfinite(r.pupil_left_px).all()


# ---------------------------------------------------------------------------------------------------
# Property-based invariants of the resampler.

times_strategy = st.lists(st.floats(0.005, 0.2), min_size=2, max_size=60).map(
    lambda d: np.concatenate([[0.0], np.cumsum(d)]))
fps_strategy = st.sampled_from([Fraction(24), Fraction(25), NTSC, Fraction(60), Fraction(24000, 1001)])


@settings(max_examples=150, deadline=None)
@given(times_strategy, fps_strategy, st.sampled_from(["linear", "cubic"]),
       st.sampled_from(["auto", "box", "none"]), st.integers(0, 2**31 - 1))
def test_output_stays_within_the_input_range(t, fps, method, filt, seed):
    x = np.random.default_rng(seed).normal(size=t.size)
    grid = OutputGrid.covering(t, fps)
    out, _, _ = resample_scalars(t, x, grid,
                                 options=ResampleOptions(method=method, filter=filt, max_gap_s=1.0))
    assert np.all(out >= x.min() - 1e-9) and np.all(out <= x.max() + 1e-9)


def test_a_last_frame_a_rounding_error_past_the_last_sample_is_measured():
    # Hypothesis found it: the last source time a hair under 0.4 s; the 25 fps grid keeps its frame at 0.4.
    t = np.array([0.0, 0.2, np.nextafter(0.4, 0)])
    grid = OutputGrid.covering(t, Fraction(25))
    options = ResampleOptions(method="linear", filter="none", max_gap_s=1.0)
    out, measured, _ = resample_scalars(t, 2 * t, grid, options=options)
    assert grid.frame_count == 11 and measured.all()
    np.testing.assert_allclose(out, 2 * grid.times_s, atol=1e-9)


@settings(max_examples=150, deadline=None)
@given(times_strategy, fps_strategy, st.sampled_from(["linear", "cubic"]), st.floats(-5, 5), st.floats(-5, 5))
def test_linear_motion_is_reproduced_exactly_by_point_sampling(t, fps, method, a, b):
    grid = OutputGrid.covering(t, fps)
    out, measured, _ = resample_scalars(t, a + b * t, grid,
                                        options=ResampleOptions(method=method, filter="none", max_gap_s=1.0))
    assert measured.all()
    np.testing.assert_allclose(out, a + b * grid.times_s, atol=1e-9)


@settings(max_examples=150, deadline=None)
@given(times_strategy, fps_strategy, st.integers(0, 2**31 - 1))
def test_every_true_source_frame_sets_its_output_frame(t, fps, seed):
    rng = np.random.default_rng(seed)
    flags = rng.random(t.size) < 0.2
    grid = OutputGrid.covering(t, fps)
    out = resample_flags(t, flags, grid)
    # The output frame whose interval [t_k - h/2, t_k + h/2) holds each true source frame: the last
    # one starting at or before it (a source frame on an edge is the later frame's, not the nearest by
    # rounding half to even; hypothesis found t = [0, 0.01, 0.02] at 25 fps); a source frame after the
    # last interval (the grid ends up to a frame before the take) is the last frame's.
    k = np.searchsorted(grid.times_s - grid.interval_s / 2, t[flags], side="right") - 1
    assert out[np.clip(k, 0, grid.frame_count - 1)].all()
    assert grid.frame_count == int(np.floor((t[-1] - t[0]) * float(fps) + 1e-9)) + 1


@settings(max_examples=100, deadline=None)
@given(times_strategy, fps_strategy, st.floats(-3, 3))
def test_constant_input_gives_constant_output(t, fps, c):
    grid = OutputGrid.covering(t, fps)
    out, _, _ = resample_scalars(t, np.full(t.size, c), grid, options=ResampleOptions(max_gap_s=1.0))
    np.testing.assert_allclose(out, c, atol=1e-12)
    q = np.tile(axes.quat_from_euler_seed(np.array([c * 10, c, -c])), (t.size, 1))
    qo, _, _ = resample_quats(t, q, grid, options=ResampleOptions(max_gap_s=1.0))
    assert np.rad2deg(axes.quat_angle_between(qo, q[0])).max() < 1e-6


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_edge_keys_stand_for_their_own_time(method):
    """Downsampling averages over each output frame; at the ends of a take and beside a long gap the
    window must stay centred on the key (a half window would stand for a time a quarter frame away)."""
    t = np.arange(90) / 30.0
    t = np.delete(t, np.arange(40, 52))              # a 0.43 s hole: longer than the bridged maximum
    grid = OutputGrid.covering(t, Fraction(24))
    options = ResampleOptions(method=method, max_gap_s=0.25, long_gaps="none")
    ramp, measured, _ = resample_scalars(t, 3.0 * t + 1.0, grid, options=options)
    keys = grid.times_s[measured]
    assert measured[0] and measured[-1]
    np.testing.assert_allclose(ramp[measured], 3.0 * keys + 1.0, atol=1e-9)   # x(t) = 3t + 1, exactly


def test_edge_rotation_keys_stand_for_their_own_time():
    t = np.arange(60) / 30.0 + 0.37                  # a take that does not start at 0
    rate = np.deg2rad(40.0)                          # 40 deg/s about y
    q = axes.quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), rate * t)
    grid = OutputGrid.covering(t, Fraction(24))
    out, measured, _ = resample_quats(t, q, grid)
    assert measured.all()
    angle = 2 * np.arctan2(out[:, 2], out[:, 0])
    np.testing.assert_allclose(np.rad2deg(angle), np.rad2deg(rate * grid.times_s), atol=1e-3)
