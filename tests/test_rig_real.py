"""The three-marker head rig in real places: 3D renders on real photographs (``synth_rig_scenes``).

The scenes use a head path (seed 11) that the tracker was not tuned on (``bench/markers.py`` and
development used seed 7). Per condition: how many frames with all three markers visible and apart
are posed, how many frames are posed wrong (more than 5 deg off: a defect, where a lost frame is
data), and the per-axis accuracy. ``python bench/markers.py --scenes`` prints the same table.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

from mocap2anim.axes import quat_angle_between
import synth_slate
from rig_eval import score_rig, warm_up_as_track_does
from synth_rig_scenes import CONDITIONS, render_rig_clip

FRAMES = 72
SEED = 11
#: Posed share of the eligible frames, per condition (measured on this material, with a margin). With
#: the markers' sizes from their edges (``candidates.edge_radii``) rather than their blobs' areas:
#: blur 45.8 -> 68.1 %, hand 98.6 -> 100, orange ball 98.6 -> 100, clutter 72.2 -> 61.1 (a marker's
#: size on the crema measured a fifth off in one frame, and the next frames lost with it). Following
#: the rig backwards into lost frames: clutter 61.1 -> 75.0 %, blur 68.1 -> 72.2 %. A followed marker on
#: the crema found by its outline (``candidates.find_circle_near``): clutter 75.0 -> 100 %, blur 73.6 -> 86.1.
MIN_POSED = {"easy": 0.99, "clutter": 0.95, "skin": 0.97, "orange_ball": 0.95, "dip": 0.99, "blur": 0.8,
             "hand": 0.95, "merge": 0.95, "distortion": 0.99}
#: The README's figures for markers3 over the posed frames of every condition.
MEDIAN_DEG, P95_DEG = 0.5, 1.5


def _cache(request, tmp_path_factory) -> Path:
    return (Path(str(request.config.cache.mkdir("rig_scenes"))) if getattr(request.config, "cache", None)
            else tmp_path_factory.mktemp("rig_scenes"))


def _clip_and_frames(cache: Path, condition: str, frames: int, quality: int = 80, seed: int = SEED):
    """One condition rendered (cached across runs in pytest's cache) and its frames compressed."""
    path = cache / f"{condition}_{seed}_{frames}.pkl"
    if path.exists():
        clip = pickle.loads(path.read_bytes())
    else:
        clip = render_rig_clip(condition, n=frames, seed=seed)
        path.write_bytes(pickle.dumps(clip))
    # Compression artefacts, deterministically: JPEG per frame (x264's output differs from run to
    # run by a few levels, and the tracker's margins must not depend on that luck).
    return clip, [cv2.imdecode(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, quality])[1],
                               cv2.IMREAD_COLOR) for f in clip.frames]


def _scored(request, tmp_path_factory, condition: str, frames: int, **kwargs):
    """One condition's clip (:func:`_clip_and_frames`, its keywords) tracked with ``markers3`` and
    scored against the 3D truth; the score's line is printed."""
    clip, compressed = _clip_and_frames(_cache(request, tmp_path_factory), condition, frames, **kwargs)
    s = score_rig(clip, compressed, "markers3")
    print(s.line())
    return s


@pytest.fixture(scope="module")
def scores(request, tmp_path_factory):
    """Render each condition, compress it, track it."""
    cache = _cache(request, tmp_path_factory)
    out = {}
    for condition in CONDITIONS:
        clip, frames = _clip_and_frames(cache, condition, FRAMES)
        out[condition] = {m: score_rig(clip, frames, m) for m in ("markers3", "markers3-approx")}
    print()
    for condition in CONDITIONS:
        for s in out[condition].values():
            print(s.line())
    return out


@pytest.mark.slow
@pytest.mark.parametrize("condition", CONDITIONS)
def test_no_frame_is_posed_wrong(scores, condition):
    for method in ("markers3", "markers3-approx"):
        assert scores[condition][method].wrong == 0, scores[condition][method].line()


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["blur", "clutter", "orange_ball"])
def test_no_frame_is_posed_wrong_under_heavy_compression(request, tmp_path_factory, condition):
    """JPEG at quality 40 (blocky blobs, bleeding colour): 14 frames of these three were posed 25-85 deg
    wrong (labels swapped on a blurred acquisition or re-acquisition, an orange ball or a dull blob of
    clutter taken for a marker far from its prediction); none may be."""
    s = _scored(request, tmp_path_factory, condition, FRAMES, quality=40)
    assert s.wrong == 0, s.line()
    assert s.posed_rate >= 0.25, s.line()


@pytest.mark.slow
def test_a_blob_found_twice_does_not_stand_for_two_markers(request, tmp_path_factory):
    """Head path 7's espresso scene at JPEG 40, frame 50: the front marker's blob, found by the range and
    again by the near search for the front marker (its prediction 14 px off), stood for the front and
    the right marker at once, 0.2 px apart, and the frame was posed 15 deg wrong. Two markers' images
    centred within the larger one's radius are one blob; measured posed 95.8 %."""
    s = _scored(request, tmp_path_factory, "clutter", FRAMES, quality=40, seed=7)
    assert s.wrong == 0, s.line()
    assert s.posed_rate >= 0.9, s.line()


@pytest.mark.slow
def test_an_orange_ball_passing_over_the_front_marker_does_not_take_its_place(request, tmp_path_factory):
    """The orange-ball scene over 120 frames at JPEG 40: the ball passes over the front marker at frame
    65. Their merged blob (ragged, 15 px off the prediction, a third larger) stood for the marker for a
    frame and became the size it was expected to keep; the ball, of that size, was then followed away
    from it: 14 frames posed 5-77 deg wrong. None may be (a marker keeps the median of its last sizes, a
    ragged blob stands for it only centred on its prediction); measured posed 89 %."""
    s = _scored(request, tmp_path_factory, "orange_ball", 120, quality=40)
    assert s.wrong == 0, s.line()
    assert s.posed_rate >= 0.8, s.line()


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["hand", "merge", "skin"])
def test_a_fast_head_is_never_posed_wrong(request, tmp_path_factory, condition):
    """The same head path in 30 frames instead of 72 (10-16 deg and 20-45 px a frame): a hand over a
    marker, markers merging and skin near them gave 2 + 2 + 0 frames posed 20-60 deg wrong; none may
    be, and the rig must still be followed (posed as measured, with a margin)."""
    s = _scored(request, tmp_path_factory, condition, 30)
    assert s.wrong == 0, s.line()
    # Measured 51.7 / 96.2 / 93.3 % (41.4 / 88.5 / 90.0 with the blobs' sizes).
    assert s.posed_rate >= {"hand": 0.35, "merge": 0.85, "skin": 0.85}[condition], s.line()


@pytest.mark.slow
@pytest.mark.parametrize("condition", CONDITIONS)
def test_markers_are_posed_where_visible(scores, condition):
    s = scores[condition]["markers3"]
    assert s.posed_rate >= MIN_POSED[condition], s.line()


@pytest.mark.slow
def test_accuracy_against_3d_truth(scores):
    for condition in CONDITIONS:
        if condition == "blur":
            continue
        s = scores[condition]["markers3"]
        assert np.all(s.median_deg <= MEDIAN_DEG), s.line()
        assert np.all(s.p95_deg <= P95_DEG), s.line()
        # Measured 1.06 deg at worst (the hand); a weak outline taken anywhere near a prediction (an orange
        # ball's arc over the front marker, 11 px off it) had put a frame of the orange ball 3.7 deg off.
        assert s.max_angle_deg <= 2.5, s.line()
    # The seed's approximation picks the same triples; its error is its own model's (yaw worst).
    approx = scores["easy"]["markers3-approx"]
    assert approx.median_deg[1] > 5 * scores["easy"]["markers3"].median_deg[1]


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["easy", "skin"])
def test_a_head_that_turns_back_where_the_front_marker_meets_a_side_one_keeps_its_labels(
        request, tmp_path_factory, condition):
    """Head path seed 5 (not one the tracker was developed on): the head turns 33 deg to one side, where
    the front marker runs into the right one, and turns back while they are merged. Found again, the two
    are where the turn carried on past them would also put them, labels swapped (the mirror pose, 12-30
    deg off). Was: 2 frames posed wrong on a plain background, 3 beside skin; the markers' sizes must
    choose between the two futures, or the frame stays lost."""
    s = _scored(request, tmp_path_factory, condition, 72, seed=5)
    assert s.wrong == 0 and s.posed_rate >= 0.9, s.line()                  # measured 98.6 / 95.7 %


@pytest.mark.slow
@pytest.mark.parametrize("condition, seed, measured", [("easy", 13, 1.0), ("skin", 5, 0.971)])
def test_markers_predicted_to_merge_that_stay_apart_are_posed(request, tmp_path_factory, condition, seed,
                                                              measured):
    """Head paths 13 and 5 at JPEG 80: the front marker slows as it nears a side one, so the markers'
    speed predicts them touching where they are two round blobs 6 px apart. Those frames were lost (98.6
    and 95.7 % posed); a pair told apart (each round, of its size, clear of the other, nearer its own
    prediction and its own last place than the other's) is posed, and followed on as if lost (a head
    that turned back as they met, seed 5's skin scene, keeps its labels)."""
    s = _scored(request, tmp_path_factory, condition, 72, seed=seed)
    assert s.wrong == 0 and s.posed_rate >= measured - 0.001, s.line()


@pytest.mark.slow
def test_followed_backwards_a_front_marker_predicted_past_a_side_one_keeps_its_label(request,
                                                                                    tmp_path_factory):
    """Head path 5's orange-ball scene at JPEG 80: followed back from where the rig was found again after
    the front marker met the right one, the reversed speed put the front marker past the right one, and
    the frame was posed with their labels swapped (14.5 deg off). Two markers predicted past each other
    since they were last seen now count as merging there."""
    s = _scored(request, tmp_path_factory, "orange_ball", 72, seed=5)
    assert s.wrong == 0 and s.posed_rate >= 0.99, s.line()                  # measured 100 %


@pytest.mark.slow
def test_clutter_does_not_stand_in_for_a_marker_the_frame_after_an_acquisition(request, tmp_path_factory):
    """Held-out head path seed 5 over the espresso cup at JPEG 40: the frame after an acquisition (the
    markers' speed not known yet) a blob of crema 14 px from a marker stood in for it, and the pose
    drifted 2-3 deg a frame while followed (12 frames posed 6-31 deg wrong; 9 at the start of this round,
    from an acquisition with front and side swapped). Beyond its own radius a
    blob must now look like a marker from that first frame on; and 4 frames of the blur scene's went
    with it."""
    s = _scored(request, tmp_path_factory, "clutter", 72, quality=40, seed=5)
    assert s.wrong == 0 and s.posed_rate >= 0.45, s.line()    # measured 56.5 % (24.6 with the blobs' sizes)


@pytest.mark.slow
#: Measured with weaker outlines taken near a good prediction (0.965); at 0.975 everywhere: 0.62, 0.66 and
#: 0.65 (before that 0.61, 0.53).
@pytest.mark.parametrize("seed, quality, measured", [(13, 80, 1.0), (17, 40, 0.847), (17, 80, 0.917)])
def test_markers_over_the_crema_are_not_believed_for_their_size_or_place(request, tmp_path_factory, seed,
                                                                          quality, measured):
    """The espresso scene on two more head paths. Seed 13: the front marker crossed the left one over
    the crema and the head turned back; found again, the blobs' sizes (grown into the crema, or short of
    their rim) chose the mirror labelling, the turn carried on through the merge: 2 frames 60-75 deg
    off. The sizes of blobs that stand out from their surround less than the calibrated markers did no
    longer choose that. Seed 17 (at JPEG 40): the left marker hidden in the crema, a blob of crema 23 px
    from its prediction, no more vivid than its surround, was followed (7 deg off); at JPEG 80 its right
    and front markers pass wholly inside the crema, found there by their outline."""
    s = _scored(request, tmp_path_factory, "clutter", 72, quality=quality, seed=seed)
    assert s.wrong == 0 and s.posed_rate >= measured - 0.05, s.line()


@pytest.mark.slow
def test_a_followed_marker_whose_blob_measures_off_its_size_is_believed_for_its_place(request,
                                                                                     tmp_path_factory):
    """The espresso scene on head path 13 at JPEG 40: a marker frayed by the compression or smeared by
    its motion measures a third to half of its size (5 px against 9) or half again, right where it was
    predicted; the triple's size tests refused it and the frame was lost, and the frames after it with
    it (70.8 % posed). A blob centred on its prediction whose size is off the marker's, with no blob of
    the marker's size there, now stands for the marker at its followed size (81.9 %), none wrong."""
    s = _scored(request, tmp_path_factory, "clutter", 72, quality=40, seed=13)
    assert s.wrong == 0 and s.posed_rate >= 0.78 and s.max_angle_deg < 2.0, s.line()


@pytest.mark.slow
def test_a_blob_duller_than_its_surround_does_not_stand_in_for_a_followed_marker(request, tmp_path_factory):
    """The blurred espresso scene on head path 7 (JPEG 80): the front marker lost for two frames while
    the head turned back, its prediction carried the old motion onto a blob of the cup's rim, duller
    than what is around it (contrast -0.04) and centred where the marker was expected, so no size or
    distance rule refused it; the front marker itself, blurred, 33 px away, stood out by 0.24. The
    pose drifted 14 -> 65 deg over 8 frames. A followed marker is now more vivid than its surround,
    wherever it is found."""
    s = _scored(request, tmp_path_factory, "blur", 72, quality=80, seed=7)
    # Measured 61.1 % (38.9 with the blobs' sizes; 45.8 with 8 wrong before the rule).
    assert s.wrong == 0 and s.posed_rate >= 0.55, s.line()


@pytest.mark.slow
# Measured with the blobs' sizes: 0.96, 0.75.
@pytest.mark.parametrize("condition, quality, measured", [("easy", 40, 1.0), ("skin", 40, 0.94)])
def test_a_head_that_turned_back_while_the_front_marker_met_a_side_one_is_found_again_by_size(
        request, tmp_path_factory, condition, quality, measured):
    """Head path 17: the front marker ran into the left one, and the head turned back while they were
    merged. Found again, the two futures (the turn carried on, the head turned back) each preferred
    its own labelling of the same three blobs, and the cheaper in all (the turn carried on, measured
    from the places it expected) was taken although the sizes said the other: on the plain background
    52 frames were posed 30-111 deg wrong, on skin 1. When the futures disagree, the sizes choose (the
    front marker is the nearest, so the largest) or the frame stays lost."""
    s = _scored(request, tmp_path_factory, condition, 72, quality=quality, seed=17)
    assert s.wrong == 0 and s.posed_rate >= measured - 0.05, s.line()


@pytest.mark.slow
def test_a_fast_turn_through_merged_markers_is_never_posed_wrong(request, tmp_path_factory):
    """The yaw sweep to +-80 deg in 60 frames, up to 8.4 deg a frame (a quick look over the shoulder):
    the front marker passes a side one at speed. Found again after the merge, the markers keep the
    motion they had (was: no velocity, so the next frame's search window fitted the triple with front
    and side swapped, and 19 frames were posed 20-100 deg wrong)."""
    s = _scored(request, tmp_path_factory, "merge", 60)
    # Measured 94.4 %, lost while merging (75.9 with the blobs' sizes).
    assert s.wrong == 0 and s.posed_rate >= 0.88, s.line()


def _track_as_a_user_does(clip, frames, tmp_path: Path):
    """``frames`` written as images and tracked by ``mocap2anim track --head markers3`` with the clip's
    camera: the take's head block, and the debug overlay's ``(frame, pose, search)`` rows."""
    from mocap2anim.camera import save_camera
    from mocap2anim.cli import main
    from mocap2anim.take import load_take
    from mocap2anim.track import TrackOptions, head_rig_search

    folder = tmp_path / "frames"
    folder.mkdir()
    for k, image in enumerate(frames):
        cv2.imwrite(str(folder / f"f{k:03d}.png"), image)
    cam = save_camera(clip.camera, tmp_path / "cam.json")
    assert main(["track", str(folder), "--head", "markers3", "--camera", str(cam), "-o",
                 str(tmp_path / "t.json")]) == 0
    head = load_take(tmp_path / "t.json").head
    return head, list(head_rig_search(folder, TrackOptions(head="markers3", camera=str(cam))))


@pytest.mark.slow
def test_an_acquisition_confirmed_by_the_next_frame_is_posed_in_the_take_and_the_overlay(
        request, tmp_path_factory, tmp_path):
    """The distorted scene's first frame shows markers that are not all round: its acquisition waits for
    the second frame to agree, and then the first is posed too, in the take as in the debug overlay."""
    from mocap2anim.head.three_point import ThreePointTracker, follow

    clip, frames = _clip_and_frames(_cache(request, tmp_path_factory), "distortion", FRAMES)
    tracker = ThreePointTracker(clip.camera)
    tracker.warm_up(frames[:tracker.warmup_frames])
    live = [tracker(f) for f in frames[:2]]
    assert not live[0].found and live[1].confirms is not None       # the case this test is about
    head, rows = _track_as_a_user_does(clip, frames, tmp_path)
    again = ThreePointTracker(clip.camera)
    again.warm_up(frames[:again.warmup_frames])
    expected = follow(again, frames)
    np.testing.assert_array_equal(head.valid, [p.found for p in expected])
    assert head.valid[0]
    angle = np.rad2deg(quat_angle_between(head.quat_wxyz[0], clip.quat_wxyz[0]))
    assert angle < 1.0, angle
    np.testing.assert_array_equal([pose.found for _, pose, _ in rows], head.valid)
    _, pose, search = rows[0]
    np.testing.assert_array_equal(search.candidates.xy_px[search.chosen], pose.points_px)


@pytest.mark.slow
def test_frames_lost_forwards_are_found_by_following_the_rig_backwards(request, tmp_path_factory, tmp_path,
                                                                       monkeypatch):
    """The espresso scene on head path 23: its first 8 frames are lost forwards (no triple stands out
    as the rig there, so the calibration took frames 11-20 and the first acquisition is confirmed at
    frame 9); followed backwards from the first two posed frames, they are posed, close to the truth, in
    the take as in the debug overlay. (Paths 11 and 5 had stretches lost forwards mid-take, a marker
    merged with the crema; their markers on the crema are now found by their outline.)"""
    import mocap2anim.head.three_point as three_point

    clip, frames = _clip_and_frames(_cache(request, tmp_path_factory), "clutter", FRAMES, seed=23)

    def poses():
        tracker = three_point.ThreePointTracker(clip.camera)
        warm_up_as_track_does(tracker, frames)        # its first 10 frames show no rig in most of them
        return three_point.follow(tracker, frames)

    both = poses()
    with monkeypatch.context() as m:
        m.setattr(three_point, "BACKFILL_FRAMES", 0)
        forwards = poses()
    found = np.array([p.found for p in both])
    gained = np.flatnonzero(found & ~np.array([p.found for p in forwards]))
    angle = np.rad2deg([float(quat_angle_between(both[k].quat_wxyz, clip.quat_wxyz[k])) for k in gained])
    print(f"posed forwards {sum(p.found for p in forwards)}, with the backward pass {found.sum()} of "
          f"{len(frames)}; found again: {gained.tolist()}, {angle.round(2).tolist()} deg off")
    assert len(gained) >= 8 and angle.max() < 1.0         # measured: 8 frames, at most 0.55 deg
    assert all(both[k].reason == "tracked backwards" for k in gained)
    head, rows = _track_as_a_user_does(clip, frames, tmp_path)
    np.testing.assert_array_equal(head.valid, found)
    np.testing.assert_allclose(head.quat_wxyz[found], [p.quat_wxyz for p in both if p.found], atol=1e-9)
    np.testing.assert_array_equal([pose.found for _, pose, _ in rows], found)
    for k in gained:
        _, pose, search = rows[k]
        assert search.how == "tracked backwards"
        np.testing.assert_array_equal(search.candidates.xy_px[search.chosen], pose.points_px)


def _crema_markers(request, tmp_path_factory):
    """The espresso scene's markers that the range's candidates miss (none within 2 px of the truth: the
    marker merged with the crema in the range), as (image, range, true place (2,), true radius in px)."""
    from mocap2anim.axes import matrix_from_quat
    from mocap2anim.head.three_point import ThreePointTracker
    from mocap2anim.markers.candidates import find_candidates
    from synth_rig_scenes import F_PX, RADIUS_M, RIG

    clip, frames = _clip_and_frames(_cache(request, tmp_path_factory), "clutter", FRAMES)
    tracker = ThreePointTracker(clip.camera)
    cls = tracker.warm_up(frames[:tracker.warmup_frames])
    for k, image in enumerate(frames):
        cands = find_candidates(image, cls.range, "colour", cls.min_area_px, cls.max_area_px)
        cam = RIG.points_m @ matrix_from_quat(clip.quat_wxyz[k]).T + clip.translation_m[k]
        for xy, point, seen in zip(clip.points_px[k], cam, clip.visible[k]):
            if seen and not (len(cands) and np.min(np.linalg.norm(cands.xy_px - xy, axis=1)) <= 2.0):
                yield image, cls.range, xy, F_PX * RADIUS_M / float(np.linalg.norm(point))


@pytest.mark.slow
def test_a_marker_on_a_surface_of_its_own_hue_is_found_by_its_contrast(request, tmp_path_factory):
    """On the espresso crema a marker's range takes in the crema with it, and the range's floor cannot
    cut it out; near its prediction the centre-surround search finds it (what keeps the rig followed
    across the cup)."""
    from mocap2anim.markers.candidates import find_candidate_near

    merged, found, astray = 0, 0, 0
    for image, rng, xy, radius in _crema_markers(request, tmp_path_factory):
        merged += 1
        near = find_candidate_near(image, rng, "colour", xy + (2.0, -2.0), radius, radius)
        off = float(np.linalg.norm(near.xy_px[0] - xy)) if len(near) else None
        found += off is not None and off <= 1.5
        astray += off is not None and off > 3.0
    print(f"markers missing from the range's candidates: {merged}; found by contrast: {found}; "
          f"a blob elsewhere: {astray}")
    assert merged >= 10                           # the crema case is in the material
    assert found >= 0.25 * merged                 # measured 7 of 20 with the prediction 2.8 px off


@pytest.mark.slow
def test_a_marker_on_a_surface_of_its_own_hue_and_vividness_is_found_by_its_outline(request,
                                                                                     tmp_path_factory):
    """Where contrast does not tell a marker from the crema (the test above: a third of them), its round
    outline does: near its prediction (2.8 px off), within its radius, nearly every such marker of the
    scene is found within 1.5 px of the truth and none elsewhere; with the radius it is looked for at
    1.6 times too large, the outline is not found."""
    from mocap2anim.markers.candidates import find_circle_near

    merged, found, astray, oversized, errors = 0, 0, 0, 0, []
    for image, rng, xy, radius in _crema_markers(request, tmp_path_factory):
        merged += 1
        near = find_circle_near(image, rng, "colour", xy + (2.0, -2.0), radius, max(radius, 4.0))
        if len(near):
            off = float(np.linalg.norm(near.xy_px[0] - xy))
            found += off <= 1.5
            astray += off > 3.0
            errors.append(off)
        oversized += len(find_circle_near(image, rng, "colour", xy + (2.0, -2.0), 1.6 * radius,
                                          max(radius, 4.0)))
    print(f"markers missing from the range's candidates: {merged}; found by their outline: {found} "
          f"(median {np.median(errors):.2f} px off); elsewhere: {astray}; looked for 1.6 times too large: "
          f"{oversized}")
    assert merged >= 10                           # the crema case is in the material
    assert found >= 0.8 * merged and astray == 0  # measured 19 of 20, 0.55 px (grey alone: 20)
    assert oversized <= 0.2 * merged


@pytest.mark.slow
def test_a_take_that_starts_with_a_slate_calibrates_when_the_markers_come(request, tmp_path_factory, tmp_path,
                                                                          capsys):
    """The head rig's range is calibrated from the first frames; a take that opens on a slate has no
    markers there, so the calibration is tried on the frames after, and every frame is still tracked:
    the slate's lost, the rig's posed right. A take with no markers at all says which frames were tried."""
    from mocap2anim.camera import save_camera
    from mocap2anim.cli import main
    from mocap2anim.take import load_take
    from mocap2anim.track import WARMUP_TRIES

    clip, frames = _clip_and_frames(_cache(request, tmp_path_factory), "skin", FRAMES)
    slate = [synth_slate.slate(frames[0], k) for k in range(24)]
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, image in enumerate(slate + frames):
        cv2.imwrite(str(folder / f"f{k:03d}.png"), image)
    cam = save_camera(clip.camera, tmp_path / "cam.json")
    assert main(["track", str(folder), "--head", "markers3", "--camera", str(cam), "-o",
                 str(tmp_path / "t.json")]) == 0
    note = capsys.readouterr().err
    assert "calibrated on frames 21-30 (no markers found in frames 1-20)" in note, note
    head = load_take(tmp_path / "t.json").head
    assert len(head.valid) == len(slate) + len(frames)
    assert not head.valid[:len(slate)].any()
    posed = head.valid[len(slate):]
    eligible = clip.visible.all(axis=1) & clip.apart
    assert posed[eligible].mean() >= MIN_POSED["skin"], posed[eligible].mean()
    angle = np.rad2deg(quat_angle_between(head.quat_wxyz[len(slate):][posed], clip.quat_wxyz[posed]))
    assert angle.max() < 5.0, angle.max()

    only_slate = tmp_path / "slate"
    only_slate.mkdir()
    for k in range(10 * WARMUP_TRIES + 5):
        cv2.imwrite(str(only_slate / f"f{k:03d}.png"), synth_slate.slate(frames[0], k))
    out = tmp_path / "none.json"
    assert main(["track", str(only_slate), "--head", "markers3", "--camera", str(cam), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "tried on frames 1-10, 11-20, 21-30, 31-40 of the take" in err[0], err
    assert not out.exists()
