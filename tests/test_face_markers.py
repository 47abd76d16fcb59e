"""Facial markers -> MPEG-4 FDP tracks on rendered sequences with known marker paths."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from mocap2anim.cli import main
from mocap2anim.errors import InputError
from mocap2anim.frames import write_video
from mocap2anim.markers.face_tracker import FaceMarkerTracker, fit_similarity, label_first_frame
from mocap2anim.markers.layout import load_layout
from mocap2anim.take import load_take
from mocap2anim.timeline import OutputGrid, ResampleOptions, resample_scalars
from synth_face_markers import render_face_markers

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = ROOT / "examples" / "layouts"
HIT_PX = 2.0

CASES = [("seed_8_markers", "intensity", False), ("seed_11_markers", "uv", True),
         ("seed_11_markers", "colour", True), ("seed_8_markers", "colour", False)]


@pytest.fixture(scope="module", params=CASES,
                ids=[f"{c[0]}-{c[1]}-{'static' if c[2] else 'head-mounted'}" for c in CASES])
def tracked(request):
    name, mode, static = request.param
    layout = load_layout(LAYOUTS / f"{name}.json")
    clip = render_face_markers(layout, mode, 1000, static)
    tracker = FaceMarkerTracker(layout, mode)
    if tracker.needs_warmup:
        tracker.warm_up(clip.frames[:10])
    results = [tracker(f, t) for f, t in zip(clip.frames, clip.time_s)]
    xy = np.array([r.xy_px for r in results])
    vis = np.array([r.visible for r in results])
    return layout, clip, xy, vis


@pytest.mark.slow
def test_hits_labels_and_no_identity_swaps(tracked):
    layout, clip, xy, vis = tracked
    d = np.linalg.norm(xy - clip.truth_px, axis=2)
    shown = ~clip.hidden
    correct = np.where(shown, vis & (d < HIT_PX), ~vis)
    print(f"\n{layout.name}: correct {correct.mean():.4f}, "
          f"visible error median {np.nanmedian(d[vis]):.3f} px")
    assert correct.mean() >= 0.999
    # Every FDP label right in the first frame, and no estimate ever sits on another marker.
    assert np.all(d[0][vis[0]] < HIT_PX)
    others = np.linalg.norm(xy[:, :, None] - clip.truth_px[:, None], axis=3)   # (T, N, N)
    own = np.take_along_axis(others, np.arange(len(layout.names))[None, :, None], axis=2)[..., 0]
    for k in range(len(xy)):
        np.fill_diagonal(others[k], np.inf)
    swaps = vis & (others.min(axis=2) < own)
    assert swaps.sum() == 0


@pytest.mark.slow
def test_occlusions_are_bridged_within_2_px(tracked):
    layout, clip, xy, vis = tracked
    # The source rate (one output row per frame); bridging up to 0.35 s covers the 10-frame occlusions.
    grid = OutputGrid(Fraction(30), 0.0, len(clip.time_s))
    T, N = vis.shape
    out, measured, _ = resample_scalars(clip.time_s, xy.reshape(T, 2 * N), grid, np.repeat(vis, 2, axis=1),
                                        ResampleOptions(filter="none", method="cubic", max_gap_s=0.35))
    out = out.reshape(T, N, 2)
    err = np.linalg.norm(out - clip.truth_px, axis=2)[clip.hidden]
    assert measured.reshape(T, N, 2)[..., 0][clip.hidden].all()
    assert err.max() < 2.0, err.max()


def test_similarity_fit_is_the_least_squares_one():
    """A known similarity is recovered exactly; under noise, and for a mirrored set no proper similarity
    can fit, no rotation, scale or shift near the fitted one fits better (the fit is the least-squares
    optimum, checked against a brute search around it rather than a second closed form)."""
    rng = np.random.default_rng(4)
    src = rng.normal(size=(11, 2))
    th = 2.5
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    scale, R_fit, t = fit_similarity(src, 3.0 * src @ R.T + [5.0, -2.0])
    assert scale == pytest.approx(3.0) and np.allclose(R_fit, R) and np.allclose(t, [5.0, -2.0])

    def cost(s, angle, shift, dst):
        Ra = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        return float(((s * src @ Ra.T + shift - dst) ** 2).sum())

    for dst in (3.0 * src @ R.T + rng.normal(scale=0.3, size=src.shape), src * [1.0, -1.0]):
        s, R_fit, t = fit_similarity(src, dst)
        angle = float(np.arctan2(R_fit[1, 0], R_fit[0, 0]))
        assert np.isclose(np.linalg.det(R_fit), 1.0)
        best = cost(s, angle, t, dst)
        for ds, da, dx, dy in rng.normal(scale=0.02, size=(300, 4)):
            assert cost(s + ds, angle + da, t + [dx, dy], dst) >= best - 1e-9


def test_first_frame_labelling_survives_clutter_and_rotation():
    layout = load_layout(LAYOUTS / "seed_11_markers.json")
    rng = np.random.default_rng(0)
    L = layout.neutral
    a = np.deg2rad(12)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    truth = L @ (110 * R).T + [330, 220]
    colours = [m.colour for m in layout.markers]
    detections = {}
    for c in dict.fromkeys(colours):
        own = truth[[i for i, k in enumerate(colours) if k == c]]
        clutter = rng.uniform([100, 50], [560, 430], (2, 2))
        detections[c] = rng.permutation(np.concatenate([own, clutter]))
    labelled = label_first_frame(L, colours, detections)
    np.testing.assert_allclose(labelled, truth, atol=1e-9)


@pytest.mark.parametrize("mode", ["uv", "colour", "intensity"])
def test_labels_come_back_after_the_face_jumps(mode):
    """A cut (or a gap in the recording) moves the face to another pose between two frames: same-coloured
    markers each caught the other's detection and kept it for good. The layout check labels them afresh
    in the next frame."""
    layout = load_layout(LAYOUTS / "seed_11_markers.json")
    clip = render_face_markers(layout, mode, 300, static=True, seed=3, fps=30)
    order = list(range(300)) + list(range(150, 300)) + list(range(150))      # two jumps
    tracker = FaceMarkerTracker(layout, mode)
    if tracker.needs_warmup:
        tracker.warm_up(clip.frames[:10])
    wrong = []
    for k, j in enumerate(order):
        r = tracker(clip.frames[j], k / 30)
        wrong.append(bool((np.nan_to_num(np.linalg.norm(r.xy_px - clip.truth_px[j], axis=1)) > 5).any()))
    wrong = np.array(wrong)
    # Measured: 0 / 1 / 0 frames with a wrong label (the frame at the first jump); before the check,
    # every frame after the first jump (150 + 149).
    assert not wrong[:300].any() and wrong[300:450].sum() <= 2 and wrong[450:].sum() <= 2, \
        (wrong[:300].sum(), wrong[300:450].sum(), wrong[450:].sum())


def test_layout_errors(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "mocap2anim.layout", "markers": [
        {"fdp": "8.3", "colour": "blue", "neutral_xy": [0.2, 0.8]},
        {"fdp": "12.1", "colour": "blue", "neutral_xy": [0, 0]}]}))
    with pytest.raises(InputError, match=r"markers\[1\]\.fdp '12.1' is not an MPEG-4 feature point"):
        load_layout(bad)
    bad.write_text(json.dumps({"format": "mocap2anim.layout", "markers": [
        {"fdp": "8.3", "colour": "blue", "neutral_xy": [0.2, 0.8]},
        {"fdp": "8.3", "colour": "blue", "neutral_xy": [0, 0]}]}))
    with pytest.raises(InputError, match="repeat"):
        load_layout(bad)


def test_track_command_fills_the_markers_block(tmp_path, capsys):
    layout = load_layout(LAYOUTS / "seed_11_markers.json")
    clip = render_face_markers(layout, "uv", 400, static=True, seed=5)
    n = 90
    clip.truth_px, clip.hidden = clip.truth_px[:n], clip.hidden[:n]
    video = write_video(tmp_path / "uv.mp4", clip.frames[:n], fps=30, crf=12)
    out = tmp_path / "take.json"
    layout_path = str(LAYOUTS / "seed_11_markers.json")
    assert main(["track", str(video), "--face-markers", layout_path, "-o", str(out)]) == 0
    assert "face markers 'green'" in capsys.readouterr().err
    m = load_take(out).markers
    assert m.names == layout.names
    shown = ~clip.hidden
    d = np.linalg.norm(m.xy_px - clip.truth_px, axis=2)
    assert (m.visible & (d < HIT_PX))[shown].mean() > 0.99
    assert m.xy_face_px is not None        # a static camera: stabilised tracks on the nose markers
    # Head motion removed: the stabilised nose markers stay put.
    nose = [layout.names.index("9.1"), layout.names.index("9.2")]
    assert np.nanmax(np.nanstd(m.xy_face_px[:, nose], axis=0)) < 0.5
    assert np.nanmax(np.nanstd(m.xy_px[:, nose], axis=0)) > 5


def test_a_first_frame_without_any_marker_labels_none():
    """(It was an internal error: a take whose first frame shows none of the markers.)"""
    layout = load_layout(LAYOUTS / "seed_11_markers.json")
    colours = [m.colour for m in layout.markers]
    none = {c: np.zeros((0, 2)) for c in set(colours)}
    fitted, projected = label_first_frame(layout.neutral, colours, none, return_projection=True)
    assert np.isnan(fitted).all() and np.isnan(projected).all()


def test_a_take_that_opens_on_a_slate_calibrates_its_markers_when_they_come(tmp_path, capsys):
    """20 frames of a clapperboard, then the markers: the ranges come from frames 21-30, and every frame
    is tracked (the slate's markers not seen, the face's where they are)."""
    from synth_slate import slate

    layout = load_layout(LAYOUTS / "seed_11_markers.json")
    clip = render_face_markers(layout, "uv", 400, static=True, seed=5)
    n, lead = 60, 20
    frames = [slate(clip.frames[0], k) for k in range(lead)] + list(clip.frames[:n])
    video = write_video(tmp_path / "uv.mp4", frames, fps=30, crf=12)
    out = tmp_path / "take.json"
    assert main(["track", str(video), "--face-markers", str(LAYOUTS / "seed_11_markers.json"), "-o",
                 str(out)]) == 0
    assert "calibrated on frames 21-30 (no markers found in frames 1-20)" in capsys.readouterr().err
    m = load_take(out).markers
    assert len(m.visible) == lead + n and not m.visible[:lead].any()
    d = np.linalg.norm(m.xy_px[lead:] - clip.truth_px[:n], axis=2)
    shown = ~clip.hidden[:n]
    assert (m.visible[lead:] & (d < HIT_PX))[shown].mean() > 0.99


def test_rendered_face_gives_the_known_fap_values(tmp_path):
    """Rendered markers on a face performing known FAP values -> tracked -> FAPs (mpeg4) back."""
    from mocap2anim.animation import animation_from_take
    from mocap2anim.markers.layout import MarkerLayout, LayoutMarker
    from mocap2anim.take import MarkerTracks, SourceInfo, Take
    from synth_face import neutral_face
    from synth_face_markers import expression_at

    faces = neutral_face()
    mid, es = (faces["3.5"] + faces["3.6"]) / 2, 120.0
    colours = {"3.5": "green", "3.6": "green", "9.15": "magenta", "4.1": "green", "4.2": "green",
               "8.3": "blue", "8.4": "blue", "8.1": "blue", "8.2": "blue", "2.1": "blue"}
    layout = MarkerLayout("fap test",
                          tuple(LayoutMarker(f, c, tuple((faces[f] - mid) / es)) for f, c in colours.items()),
                          camera="head-mounted")
    n = 200
    clip = render_face_markers(layout, "colour", n, static=False, seed=8)
    tracker = FaceMarkerTracker(layout, "colour")
    tracker.warm_up(clip.frames[:10])
    res = [tracker(f, t) for f, t in zip(clip.frames, clip.time_s)]
    xy = np.array([r.xy_px for r in res])
    vis = np.array([r.visible for r in res])
    take = Take(SourceInfo("r", "video", 640, 480, n, Fraction(30)), clip.time_s,
                markers=MarkerTracks(layout.names, xy, vis))
    anim = animation_from_take(take, 30, "fap", neutral_window_s=(0.0, 0.05))
    u = np.linspace(0, 1, n)
    for name in ("open_jaw", "raise_l_cornerlip_o", "stretch_l_cornerlip_o", "raise_l_i_eyebrow"):
        truth = np.array([expression_at(x)[name] for x in u])
        got = anim.faps[name][: n]
        err = np.abs(got - truth)[~clip.hidden.any(axis=1)]
        print(f"{name}: peak {truth.max():.0f}, median error {np.nanmedian(err):.1f}, p95 "
              f"{np.nanpercentile(err, 95):.1f} FAP units")
        assert np.nanmedian(err) < 0.05 * truth.max() + 5, (name, np.nanmedian(err), truth.max())
        assert np.nanpercentile(err, 95) < 0.2 * truth.max() + 5, (name, np.nanpercentile(err, 95))
