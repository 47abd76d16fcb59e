"""The pupil tracker on real portraits (hand-marked pupils) and on rendered eyes with known gaze and
blinks."""

from __future__ import annotations

import warnings

import cv2
import numpy as np
import pytest

from mocap2anim.cli import main
from mocap2anim.eyes.pupils import SECOND_OPINIONS, PupilTracker, eye_regions, match_eye
from mocap2anim.take import load_take
import group_photos
from synth_eyes import real_faces, render_gaze_clip, warp_frames


def normalised_error(result, left, right):
    d = np.linalg.norm(left - right)
    # np.maximum, not max(): a lost eye (NaN) makes the face a miss whichever eye it is.
    e = np.maximum(np.linalg.norm(result.left_px - left), np.linalg.norm(result.right_px - right)) / d
    return np.inf if not np.isfinite(e) else e


@pytest.fixture(scope="module")
def faces():
    found = real_faces()
    if not found:
        pytest.skip("no portrait package installed (scikit-image, matplotlib)")
    return found


def test_real_faces_normalised_error(faces):
    rng = np.random.default_rng(0)
    ours, seed = [], []
    for image, left, right in faces:
        ours.append(normalised_error(PupilTracker()(image), left, right))
        for frame, l, r in warp_frames(image, left, right, 30, rng):
            ours.append(normalised_error(PupilTracker()(frame), l, r))
            seed.append(normalised_error(PupilTracker(seed_method=True)(frame), l, r))
    ours, seed = np.array(ours), np.array(seed)
    print(f"\nreal faces: e <= 0.05 on {np.mean(ours <= 0.05):.0%} of frames (median e "
          f"{np.median(ours):.3f}); "
          f"the seed's method {np.mean(seed <= 0.05):.0%} (median {np.median(seed):.3f})")
    assert np.all(ours[[0, 31]][: len(faces)] <= 0.05)      # the photos themselves
    assert np.mean(ours <= 0.05) >= 0.9
    assert np.mean(ours <= 0.05) > 5 * np.mean(seed <= 0.05)


def test_a_rolled_head_is_found_and_keeps_its_eyes_not_a_brow_level_with_the_other_eye(faces):
    """The portraits turned in the picture's plane by 12-30 deg either way (a head tilted to one side).
    Haar's frontal cascade finds a face rolled by up to 16-20 deg: beyond, the frame is searched turned
    back (at 24 and 30 deg no face was found before). And the two eyes are no longer level: a brow
    beside the other eye's level must not win over the eye (Grace Hopper at -16 deg: e = 0.27 with the
    last round's level tolerance). Every face is found and every pupil is within e <= 0.1."""
    found, errors = 0, []
    for image, left, right in faces:
        h, w = image.shape[:2]
        for angle in (-30, -24, -16, -12, 12, 16, 24, 30):
            M = cv2.getRotationMatrix2D((w / 2, h / 2), angle, 1.0)
            frame = cv2.warpAffine(image, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            result = PupilTracker()(frame)
            found += bool(np.isfinite(result.face).all())
            errors.append(normalised_error(result, M[:, :2] @ left + M[:, 2], M[:, :2] @ right + M[:, 2]))
    assert found == 8 * len(faces), found
    assert max(errors) <= 0.1, errors


def test_a_face_followed_turned_is_reported_in_the_frames_own_pixels(faces):
    """A take of a portrait tilted 30 deg: found in the frame turned back, followed there, and its
    pupils and face box reported in the frame's own pixels on every frame."""
    image, left, right = faces[0]
    h, w = image.shape[:2]
    M = cv2.getRotationMatrix2D((w / 2, h / 2), 30, 1.0)
    frame = cv2.warpAffine(image, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    l, r = M[:, :2] @ left + M[:, 2], M[:, :2] @ right + M[:, 2]
    tracker = PupilTracker()
    for _ in range(12):
        result = tracker(frame)
        assert normalised_error(result, l, r) <= 0.1
        x, y, fw, fh = result.face
        eyes = np.array([l, r])
        assert (eyes >= [x, y]).all() and (eyes <= [x + fw, y + fh]).all(), (result.face, eyes)


@pytest.mark.skipif(not group_photos.available(), reason="dlib's group photographs are not here "
                    "(../shared/data/real_faces; or set MOCAP2ANIM_REAL_FACES)")
def test_small_faces_in_real_group_photos_keep_their_eyes_not_hair_brows_or_a_glasses_frame():
    """dlib's 43 example faces (11-43 px between the eyes, glasses, turned and tilted heads, dark hair and
    backgrounds beside the eyes), each cut out: the eye pair must be the eyes. Before the eye cascade's
    opinion, the surround-relative darkness and the pair's width and centring, 35 % were within e <= 0.1
    of the landmarks' eye centres and 53 % within 0.25 (a dark temple, a lock of hair or a glasses hinge
    taken for one eye, the pair a face and a half wide; of several face boxes, a neighbour's chin or the
    background chosen by its eye-like patches); now 47 % and 74 % (a face with an eye lost is a miss)."""
    errors = []
    for crop, left, right in group_photos.face_crops():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            errors.append(normalised_error(PupilTracker()(crop), left, right))
    errors = np.array(errors)
    print(f"\ngroup photos: e <= 0.1 on {np.mean(errors <= 0.1):.0%}, "
          f"e <= 0.25 on {np.mean(errors <= 0.25):.0%}")
    assert np.mean(errors <= 0.1) >= 0.44
    assert np.mean(errors <= 0.25) >= 0.7


@pytest.mark.skipif(not group_photos.available(), reason="dlib's group photographs are not here "
                    "(../shared/data/real_faces; or set MOCAP2ANIM_REAL_FACES)")
def test_small_faces_in_real_group_photos_against_pupils_marked_by_hand():
    """The 24 of dlib's faces whose pupils can be seen, against pupils marked by hand
    (``tests/data/group_photo_pupils.json``; MediaPipe's irises, a model that owes the tracker nothing,
    agree with the marks within e <= 0.05 on 20 of them), and the two faces with both eyes shut.
    The landmarks' eye-contour centres, the test above, mark the lids: they agree with the hand marks
    within 0.05 on 5 of the 24. Measured: 75 % within e <= 0.05, 83 % within 0.1, all reported whole
    (62 % and 71 % while three eyes under the blob's confidence floor were lost where the eye cascade
    saw them, each within e 0.02 of its mark); both shut faces blinks."""
    errors, blinks = [], 0
    for crop, left, right, _ in group_photos.marked_faces():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = PupilTracker()(crop)
        errors.append(normalised_error(result, left, right))
        blinks += result.blink
    errors = np.array(errors)
    assert blinks == 0                              # open eyes, however narrowed, are not a blink
    print(f"\ngroup photos, hand-marked pupils: {len(errors)} faces, "
          f"e <= 0.05 on {np.mean(errors <= 0.05):.0%}, e <= 0.1 on {np.mean(errors <= 0.1):.0%}")
    assert len(errors) == 24
    assert np.isfinite(errors).all(), np.round(errors, 3)
    assert np.mean(errors <= 0.05) >= 0.7 and np.mean(errors <= 0.1) >= 0.79, np.round(errors, 3)
    shut = [PupilTracker()(crop) for crop, *_ in group_photos.marked_faces(eyes=("closed",))]
    assert len(shut) == 2 and all(r.blink and np.isnan(r.left_px).all() for r in shut)


@pytest.mark.skipif(not group_photos.available(), reason="dlib's group photographs are not here "
                    "(../shared/data/real_faces; or set MOCAP2ANIM_REAL_FACES)")
def test_small_real_faces_moving_a_little_keep_their_eyes_from_frame_to_frame():
    """The 24 hand-marked faces as 30-frame clips of a face held in view (a slow shift, zoom and roll,
    JPEG; ``group_photos.moving_faces``), one tracker a clip. Before, an eye found with little of its
    blob's confidence but where the eye cascade saw one was believed only in a frame whose whole picture
    had been searched: in the frames after, while the eyes were found again in the face box, the cascade's
    eyes were looked for there but not kept, and the eye was lost in 15 % of the frames (44 % within
    e <= 0.05; 42 % and 17 % at the start of that round). Then 55 %, no eye lost; with second opinions on
    the frames after a small face is found (the first frame decided most clips), 62 %."""
    errors = []
    for clip, lefts, rights, _ in group_photos.moving_faces():
        tracker = PupilTracker()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for frame, left, right in zip(clip, lefts, rights):
                errors.append(normalised_error(tracker(frame), left, right))
    errors = np.array(errors)                               # inf where an eye is lost
    print(f"\nmoving group-photo faces: e <= 0.05 on {np.mean(errors <= 0.05):.0%}, "
          f"an eye lost in {np.mean(np.isinf(errors)):.0%}")
    assert len(errors) == 24 * 30
    assert np.mean(np.isinf(errors)) <= 0.03
    assert np.mean(errors <= 0.05) >= 0.58


@pytest.mark.skipif(not group_photos.available(), reason="dlib's group photographs are not here "
                    "(../shared/data/real_faces; or set MOCAP2ANIM_REAL_FACES)")
@pytest.mark.parametrize("face", [("2007_007763.jpg", 194), ("2007_007763.jpg", 294)])
def test_a_small_face_found_wrong_in_its_first_frame_is_put_right_by_second_opinions(face):
    """Two faces of one group photograph as moving clips (``group_photos.moving_faces``) whose first frame
    is found wrong: the pair shifted by one eye (the face at x = 194, e = 1.0) or the neighbour's face
    (x = 294, e = 2.1). Followed from there, every frame of both clips was as wrong; a tracker started
    afresh on each later frame is right on 87-90 % of them. Trackers started afresh on the frames after
    (:data:`mocap2anim.eyes.pupils.SECOND_OPINIONS`) agree on other eyes, which are then followed."""
    (clip, lefts, rights, _), = group_photos.moving_faces(face=face)
    tracker = PupilTracker()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        errors = np.array([normalised_error(tracker(frame), left, right)
                           for frame, left, right in zip(clip, lefts, rights)])
    print(f"\n{face}: first frame e = {errors[0]:.2f}; from frame {SECOND_OPINIONS} on, e <= 0.05 on "
          f"{np.mean(errors[SECOND_OPINIONS:] <= 0.05):.0%}")
    assert errors[0] > 0.5
    assert np.mean(errors[SECOND_OPINIONS:] <= 0.05) >= 0.9


@pytest.mark.skipif(not group_photos.available(), reason="dlib's group photographs are not here "
                    "(../shared/data/real_faces; or set MOCAP2ANIM_REAL_FACES)")
def test_a_turned_head_whose_face_box_holds_both_eyes_in_one_half_keeps_both():
    """An old man turned to his left, in glasses (dlib's 2007_007763, the face at x = 294): Haar's box
    reaches past his temple, so both eyes lie in its left half and the right half holds the glasses'
    hinge. The halves of the eye band paired the near eye with the hinge (e = 1.06); the two eyes the
    eye cascade finds, level and an eye pair apart, now choose the pair."""
    (crop, left, right, _), = group_photos.marked_faces(face=("2007_007763.jpg", 294))
    assert normalised_error(PupilTracker()(crop), left, right) <= 0.05


@pytest.mark.skipif(not group_photos.available(), reason="dlib's group photographs are not here "
                    "(../shared/data/real_faces; or set MOCAP2ANIM_REAL_FACES)")
def test_a_face_the_frontal_cascade_misses_in_a_small_picture_is_found_by_its_eyes():
    """A grey-haired man with a moustache (dlib's 2008_001322, the face at x = 344), cut out to 240 px:
    Haar's frontal cascade finds no face at any number of neighbours. The eye cascade finds his eyes
    (23 px wide) in the picture at its own size, not at half size (12 px, the cascade's smallest), where
    the whole-frame search for eye pairs used to look in every picture: it now scales a picture to 240
    rows, never up. The face box holds both hand-marked pupils, and the pupils are on them."""
    (crop, left, right, _), = group_photos.marked_faces(face=("2008_001322.jpg", 344))
    result = PupilTracker()(crop)
    x, y, w, h = result.face
    for p in (left, right):
        assert x <= p[0] <= x + w and y + 0.2 * h <= p[1] <= y + 0.6 * h, (result.face, p)
    # Both pupils lie on their marks (his left eye, narrowed by a smile, at the blob's confidence 0.16, is
    # believed where the eye cascade sees an eye).
    assert normalised_error(result, left, right) <= 0.05, result


def test_eyes_followed_on_one_face_are_not_reported_in_another_the_box_moved_to(faces):
    """A small face followed (the astronaut at 0.55 of her size, top left), then its face box moved to
    a larger face beside it (Grace Hopper at 0.7, on the right), as a search of the whole frame moves it
    when the box was lost while the eyes were still followed: the pupils reported are the larger face's,
    in its box. Before, the eyes followed on the small face went on being reported, outside the box (a
    take started on a turned head followed a "face" in the background's wood, then found the
    performer's and reported the wood's "eyes" to the end: the rendered head motion x2.6 from frame 45,
    all 45 frames wrong; now 27 within e <= 0.05, 15 wrong)."""
    from mocap2anim.eyes import pupils

    if len(faces) < 2:
        pytest.skip("needs both portraits (scikit-image and matplotlib)")
    rng = np.random.default_rng(5)
    canvas = np.clip(rng.normal(110, 12, (480, 640, 3)), 0, 255).astype(np.uint8)

    def placed(frame, image, left, right, scale, at):
        small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        h, w = small.shape[:2]
        frame[at[1]:at[1] + h, at[0]:at[0] + w] = small
        return left * scale + at, right * scale + at

    (a, al, ar), (b, bl, br) = faces[0], faces[1]
    frame = canvas.copy()
    small = placed(frame, a, al, ar, 0.55, (10, 10))
    big = placed(frame, b, bl, br, 0.7, (260, 40))
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    larger = [f for f in pupils.detect_faces(grey) if f[0] > 250]
    assert larger, "Haar finds the larger face"
    alone = canvas.copy()
    placed(alone, a, al, ar, 0.55, (10, 10))
    tracker = PupilTracker()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert all(normalised_error(tracker(alone), *small) <= 0.05 for _ in range(12))
        tracker._box = larger[0].astype(np.float64)          # where a search of the whole frame puts it
        r = tracker(frame)
    assert normalised_error(r, *big) <= 0.05, (r.left_px, r.right_px, big)


def _shot(image, left, right, scale, at, background, n):
    """``n`` frames of a shot (640x480): the portrait at ``scale`` with its top-left corner near ``at``,
    moving a little, pasted on ``background``, JPEG-compressed; and its pupils (left, right) per frame."""
    frames, truth = [], []
    for k in range(n):
        s = scale * (1 + 0.02 * np.sin(k / 3))
        M = np.array([[s, 0, at[0] + 3 * np.sin(k / 4)], [0, s, at[1] + 2 * np.cos(k / 5)]])
        f = cv2.warpAffine(image, M, (640, 480), dst=background.copy(), borderMode=cv2.BORDER_TRANSPARENT)
        jpeg = cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 85])[1]
        frames.append(cv2.imdecode(jpeg, cv2.IMREAD_COLOR))
        truth.append((M[:, :2] @ left + M[:, 2], M[:, :2] @ right + M[:, 2]))
    return frames, truth


def test_a_video_that_cuts_between_shots_is_tracked_as_its_shots_are(faces, tmp_path):
    """Four shots of 20 frames, cut together (a stage recording, an edited video): the two portraits at
    other sizes and places, on three photographs. Carried across the cuts, the tracker looked for the
    last shot's face where it had been and at its size: 100, 0, 70 and 5 % of the shots' frames within
    e <= 0.05. A cut (the frame's thumbnail unlike the last one's) starts it over, as a tracker started
    on each shot: 100, 100, 95 and 100 %. Through ``track`` the cuts are reported."""
    import skimage.data

    from mocap2anim.frames import write_video
    from mocap2anim.track import TrackerInfo, TrackOptions, track

    if len(faces) < 2:
        pytest.skip("needs both portraits (scikit-image and matplotlib)")
    photo = {n: cv2.resize(cv2.cvtColor(getattr(skimage.data, n)(), cv2.COLOR_RGB2BGR), (640, 480))
             for n in ("coffee", "rocket", "chelsea")}
    (a, al, ar), (b, bl, br) = faces[0], faces[1]
    shots = [_shot(a, al, ar, 0.5, (60, 40), photo["coffee"], 20),
             _shot(b, bl, br, 0.45, (330, 120), photo["rocket"], 20),
             _shot(a, al, ar, 0.6, (330, 160), photo["chelsea"], 20),
             _shot(b, bl, br, 0.7, (40, 10), photo["rocket"], 20)]
    tracker = PupilTracker()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        shares = [np.mean([normalised_error(tracker(f), *t) <= 0.05 for f, t in zip(*shot)])
                  for shot in shots]
    assert min(shares) >= 0.9, shares
    assert tracker.cuts == [20, 40, 60]
    video = write_video(tmp_path / "cuts.mp4", [f for frames, _ in shots for f in frames], fps=30, crf=18)
    with pytest.warns(TrackerInfo, match=r"3 cut\(s\) to another shot \(frame 20, 40, 60\)"):
        take = track(str(video), TrackOptions(pupils=True), progress=False)
    truth = [t for _, shot_truth in shots for t in shot_truth]
    errors = [max(np.linalg.norm(take.pupils.left_px[k] - l), np.linalg.norm(take.pupils.right_px[k] - r))
              / np.linalg.norm(l - r) for k, (l, r) in enumerate(truth)]
    assert np.mean(np.nan_to_num(errors, nan=1.0) <= 0.05) >= 0.9


@pytest.mark.skipif(not group_photos.available(), reason="dlib's group photographs are not here "
                    "(../shared/data/real_faces; or set MOCAP2ANIM_REAL_FACES)")
def test_the_group_photo_clips_cut_together_are_tracked_as_each_clip_alone():
    """The 24 moving group-photo clips (``group_photos.moving_faces``, each put on a 240 x 240 frame)
    played one after another, one tracker for all: before the cuts were found it lost 59 % of the
    frames (25 % within e <= 0.05), where a tracker started on each clip loses 1 % (63 %)."""
    def framed(image):
        out = np.zeros((240, 240, 3), np.uint8)
        out[:min(image.shape[0], 240), :min(image.shape[1], 240)] = image[:240, :240]
        return out

    clips = list(group_photos.moving_faces())
    tracker, together, alone = PupilTracker(), [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for clip, lefts, rights, _ in clips:
            fresh = PupilTracker()
            for frame, left, right in zip(clip, lefts, rights):
                together.append(normalised_error(tracker(framed(frame)), left, right))
                alone.append(normalised_error(fresh(framed(frame)), left, right))
    together, alone = np.array(together), np.array(alone)
    assert np.mean(np.isinf(together)) <= np.mean(np.isinf(alone)) + 0.01
    assert np.mean(together <= 0.05) >= np.mean(alone <= 0.05) - 0.01, (np.mean(together <= 0.05),
                                                                          np.mean(alone <= 0.05))
    assert len(tracker.cuts) == len(clips) - 1


def test_the_first_search_stops_at_a_large_face_with_eyes_and_looks_further_without_one(monkeypatch):
    """A take's first frame: Haar looks first for faces a sixth of the frame's height or more (its small
    windows are most of a search: 99 ms from 40 px at 640x480, 37 from 80) and, finding the demo's
    performer there with two eyes where eyes belong, not for smaller ones; the face is the one the whole
    search finds. A frame without a large face (the same frame, her face painted over in grey) is
    searched for smaller faces too."""
    from mocap2anim.demo import find_repo_dir
    from mocap2anim.eyes import pupils
    from mocap2anim.frames import open_frames

    with open_frames(find_repo_dir("examples/demo") / "demo.mp4") as src:
        frame = next(iter(src)).image
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    whole = pupils.detect_faces(grey)
    sizes = []
    real = pupils.detect_faces

    def spy(grey, min_size=pupils.HAAR_MIN_FACE_PX, max_size=None):
        sizes.append(min_size)
        return real(grey, min_size, max_size)

    monkeypatch.setattr(pupils, "detect_faces", spy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = PupilTracker()(frame)
    assert sizes == [frame.shape[0] // 6], sizes
    assert np.allclose(r.face, whole[0]), (r.face, whole)
    x, y, w, h = whole[0]
    covered = frame.copy()
    covered[y:y + h, x:x + w] = 128
    sizes.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        PupilTracker()(covered)
    assert sizes[0] == frame.shape[0] // 6 and pupils.HAAR_MIN_FACE_PX in sizes, sizes


def test_a_long_stretch_without_a_face_is_searched_every_few_frames_and_the_face_found_when_back(faces):
    """A performer out of shot: every frame without a face cost a search of the whole frame (40 ms at
    640x480, the tracker at a quarter of its speed), and every fifth two more, turned. After 15 such
    frames (``FACELESS_FRAMES``) the whole frame is searched every third (``FACELESS_SEARCH_EVERY``);
    the face is found within three frames of its return, its pupils where they were. Measured: 39
    whole-frame searches over the 60 frames without a face (69 before)."""
    image, left, right = faces[0]
    rng = np.random.default_rng(3)
    empty = [np.clip(rng.normal(120, 20, image.shape), 0, 255).astype(np.uint8) for _ in range(60)]
    tracker = PupilTracker()
    for _ in range(5):
        assert normalised_error(tracker(image), left, right) <= 0.05
    searches = tracker.haar_full
    for frame in empty:
        r = tracker(frame)
        assert np.isnan(r.left_px).all() and np.isnan(r.right_px).all()
    assert np.isnan(r.face).all()
    assert tracker.haar_full - searches <= 42, tracker.haar_full - searches
    back = [normalised_error(tracker(image), left, right) for _ in range(6)]
    found = next(i for i, e in enumerate(back) if np.isfinite(e))
    assert found < 3 and max(back[found:]) <= 0.05, back


@pytest.mark.parametrize("scale", [1.0, 0.4])
def test_followed_eyes_that_came_together_on_one_eye_or_the_bridge_are_found_again(faces, scale):
    """Followed eyes that have drifted together (both on one eye, or on the bridge of the nose, as reported
    on a CG character with glasses and a stage video's small faces; put there by hand here) are not two
    eyes: the same frame finds the pair again from the whole eye band. Before, the tracker followed both
    on one eye for good (e = 1.0 on every later frame), or on the bridge until they slid onto one eye."""
    for image, left, right in faces:
        im = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        left, right = left * scale, right * scale
        for drifted in ([right - [2, 0], right + [2, 0]],               # image-left first: both on one eye
                        [(left + right) / 2 - [2, 0], (left + right) / 2 + [2, 0]]):    # on the bridge
            tracker = PupilTracker()
            for _ in range(5):
                assert normalised_error(tracker(im), left, right) <= 0.07
            tracker._last_eyes, tracker._band = np.array(drifted, float), None
            errors = [normalised_error(tracker(im), left, right) for _ in range(6)]
            assert max(errors) <= 0.07, errors


@pytest.mark.parametrize("zoom, limits", [((0.75, 1.15), (6, 5)), ((0.6, 1.3), (7, 6)), ((1.3, 0.6), (7, 6))])
def test_a_face_that_comes_nearer_keeps_its_gaze(faces, zoom, limits):
    """The astronaut's portrait, the gaze held, zoomed about her eyes from 0.75 to 1.15 of its size over a
    second (a performer leaning in), or from 0.6 to 1.3, or from 1.3 to 0.6 (leaning back): her pupils
    stay on her pupils, her own gaze (the tracker's, which a take without a head pose keys) stays near
    neutral, and the face box keeps up with her face.

    Measured in pixels, the offsets of the pupils from the face grew with the face and read as the eyes
    turning aside, to 46 deg (and 90 once the box was found again); in the face's own size, 11.4 deg yaw
    and 6.1 pitch at worst; on the faster zoom the box kept its size until Haar's look for a larger face
    started the tracker over (the box 0.57 of the face's size, gaze 17 deg); leaning back, eye boxes of
    the neutral face's size were twice her eyes, whose whites looked gone: 8 frames called blinks, no
    pupils there. Now the box takes the size found when the eyes too say the face came nearer, the
    anchor's patch is matched at the face's size, and so are the eye boxes: gaze within 3.7 / 3.6,
    4.5 / 3.8 and 4.4 / 4.1 deg, the box at least 0.72 of the face's size, the pupils within e <= 0.051
    (0.049 before, on the faster zoom in)."""
    image, left, right = faces[0]
    mid = (left + right) / 2
    tracker, errors, gaze, sizes = PupilTracker(), [], [], []
    scales = np.concatenate([np.full(10, zoom[0]), np.linspace(*zoom, 30)])
    for s in scales:
        M = cv2.getRotationMatrix2D((float(mid[0]), float(mid[1])), 0.0, float(s))
        frame = cv2.warpAffine(image, M, image.shape[1::-1], flags=cv2.INTER_AREA,
                               borderMode=cv2.BORDER_REFLECT)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = tracker(frame)
        errors.append(normalised_error(r, M[:, :2] @ left + M[:, 2], M[:, :2] @ right + M[:, 2]))
        gaze += [r.gaze_left_deg, r.gaze_right_deg]
        sizes.append(r.face[2] / s)
    gaze = np.abs(np.array(gaze))
    assert np.max(errors) <= 0.06, errors             # NaN (no pupils: a blink called) fails too
    assert np.isfinite(gaze).all() and gaze[:, 0].max() <= limits[0] and gaze[:, 1].max() <= limits[1], \
        gaze.max(axis=0)
    sizes = np.array(sizes) / np.mean(sizes[:10])
    assert sizes.min() >= 0.65, sizes


def test_photos_without_a_face_report_no_pupils_not_even_turned():
    """Photographs with no face (a cup of coffee, a cat, text, a micrograph): the cascade finds "faces"
    in them once they are turned by 25 deg (5-11 overlapping detections where a real face has 22-44),
    so a turned search believes only a face found many times over; no pupils are reported over the
    frames in which the turned search runs (the first and the sixth)."""
    skimage_data = pytest.importorskip("skimage.data")
    for name in ("coffee", "chelsea", "text", "immunohistochemistry"):
        image = getattr(skimage_data, name)()
        image = (cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2
                 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        tracker = PupilTracker()
        results = [tracker(image) for _ in range(6)]
        assert not any(np.isfinite(np.r_[r.face, r.left_px, r.right_px]).any() for r in results), name


@pytest.mark.slow
def test_rendered_gaze_and_blinks():
    frames, left, right, gaze, blink, _ = render_gaze_clip()
    tracker = PupilTracker(neutral_frames=15)
    res = [tracker(f) for f in frames]
    found_blink = np.array([r.blink for r in res])
    tp = np.sum(found_blink & blink)
    recall, precision = tp / blink.sum(), tp / max(found_blink.sum(), 1)
    open_ = ~blink
    errs = []
    for attr, truth_px in (("gaze_left_deg", left), ("gaze_right_deg", right)):
        g = np.array([getattr(r, attr) for r in res])
        errs.append(np.abs(g[open_] - gaze[open_]))
    err = np.concatenate(errs)
    measured = np.isfinite(err).all(axis=1).mean()
    err = err[np.isfinite(err).all(axis=1)]
    pl = np.array([r.left_px for r in res])
    print(f"\nrendered: gaze error median {np.median(err, 0).round(2)} p95 "
          f"{np.percentile(err, 95, 0).round(2)} deg "
          f"(yaw, pitch); pupil error median "
          f"{np.nanmedian(np.linalg.norm(pl[open_] - left[open_], axis=1)):.2f} px; "
          f"gaze measured on {measured:.0%} of open-eye frames; blinks recall {recall:.2f} precision "
          f"{precision:.2f}; Haar full frame {tracker.haar_full}, near the last face {tracker.haar_local}")
    assert np.all(np.isnan(pl[found_blink]))                 # no pupil reported during a blink
    assert recall >= 0.95 and precision >= 0.95
    assert measured >= 0.95
    # The eyes here are drawn with the tracker's own 2D eyeball model, so its gaze only checks that
    # the pupils are followed smoothly; gaze accuracy against independent 3D truth is in test_render3d.
    assert np.all(np.median(err, axis=0) <= 3.0)
    assert np.all(np.percentile(err, 95, axis=0) <= 5.0)
    assert np.nanmedian(np.linalg.norm(pl[open_] - left[open_], axis=1)) <= 0.5
    assert tracker.haar_full == 1                            # Haar on the whole frame only to acquire


def test_eye_regions_follow_the_seed_proportions():
    left, right = eye_regions(np.array([100, 50, 200, 200]))
    assert left[0] == 120 and right[0] + right[2] == 280            # 1:8:1 across
    assert left[1] < 50 + 60 < left[1] + left[3] and left[1] + left[3] > 50 + 100 - 10   # 3:2:5 down


def test_pattern_match_finds_the_eye_not_the_brow(faces):
    import cv2

    image, left, right = faces[0]
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    from mocap2anim.eyes.pupils import EYE_WIDTH_OF_FACE, detect_faces

    face = detect_faces(grey)[0]
    for region, truth in zip(eye_regions(face), (right, left)):
        for measure in ("ncc",):
            x, y, w, h = match_eye(grey, region, EYE_WIDTH_OF_FACE * face[2], measure)
            assert x <= truth[0] <= x + w and y <= truth[1] <= y + h


def test_track_command_with_pupils_on_an_image(tmp_path, faces):
    import cv2

    image, left, right = faces[0]
    path = tmp_path / "portrait.png"
    cv2.imwrite(str(path), image)
    out = tmp_path / "take.json"
    assert main(["track", str(path), "--pupils", "-o", str(out)]) == 0
    p = load_take(out).pupils
    assert np.linalg.norm(p.left_px[0] - left) < 0.05 * np.linalg.norm(left - right)
    assert not p.blink[0]


def _demo_pupil_hits(pupils, first, truth, rows):
    """Share of the open-eye frames ``rows`` with both pupils within e <= 0.05 of the shipped demo's
    truth; ``pupils`` tracked from frame ``first``."""
    left, right = np.array(truth["pupils_left_px"])[rows], np.array(truth["pupils_right_px"])[rows]
    d = np.linalg.norm(left - right, axis=1)
    e = np.maximum(np.linalg.norm(pupils.left_px[rows - first] - left, axis=1),
                   np.linalg.norm(pupils.right_px[rows - first] - right, axis=1)) / d
    return float(np.mean(np.nan_to_num(e, nan=np.inf)[np.array(truth["eyes_open"])[rows]] <= 0.05))


def test_a_chunk_that_starts_in_a_blink_on_a_turned_head_tracks_like_the_whole_take(monkeypatch):
    """A batch chunk's pupil tracker learns the neutral gaze and the open eyes on the take's first frames.
    The demo's performer blinks at frames 69-75 with the head turned 16 deg: a chunk starting there had
    learnt them from the blink, or taken a brow and an eye for the face, for the rest of the chunk."""
    import json

    import mocap2anim.track as tracking
    from mocap2anim.demo import find_repo_dir
    from mocap2anim.track import TrackOptions, track

    demo = find_repo_dir("examples/demo")
    truth = json.loads((demo / "truth.json").read_text())
    video, options = str(demo / "demo.mp4"), TrackOptions(pupils=True)
    whole = track(video, options, progress=False).pupils
    for start in (66, 70):
        rows = np.arange(start + 20, 120)                 # after the overlap a chunk tracks before its own
        chunk = track(video, options, progress=False, frames=(start, 120)).pupils
        ours, reference = _demo_pupil_hits(chunk, start, truth, rows), _demo_pupil_hits(whole, 0, truth, rows)
        assert reference >= 0.95 and ours >= reference - 0.02, (start, ours, reference)
        with monkeypatch.context() as m:                   # without the take's calibration: worse
            m.setattr(tracking, "_calibrate_on_the_first_frames", lambda *a: None)
            alone = track(video, options, progress=False, frames=(start, 120)).pupils
        # Measured 0 from frame 70, and with the calibration 1.0. From frame 66 1.0 now too (0.85 while
        # the eye boxes kept the neutral face's size, which the chunk learnt from the face turned 16 deg:
        # the eyes, searched again 8 frames after the blink, were found; 0.81 while Haar's looks near the
        # face took faces 0.8-1.25 times its size).
        if start == 70:
            assert _demo_pupil_hits(alone, start, truth, rows) <= reference - 0.1, start
