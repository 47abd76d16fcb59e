"""The trackers and the whole loop against 3D truth: a performer rendered with Blender (tests/render3d.py).

The clip (90 frames, 640x480, 30 fps, H.264) is rendered once per test run into pytest's cache and
tracked once; every assertion compares with what the renderer was told to do, never with the
library's own models. The thresholds are the README's figures with the margin stated beside each.
"""

from __future__ import annotations

import json
import warnings

import cv2
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import render3d  # noqa: E402

from mocap2anim import mpeg4  # noqa: E402
from mocap2anim.animation import animation_from_take  # noqa: E402
from mocap2anim.axes import (matrix_from_quat, quat_angle_between, quat_conjugate,
                             quat_from_matrix,  # noqa: E402
                             quat_multiply, rotation_camera_to_blender)
from mocap2anim.frames import open_frames  # noqa: E402
from mocap2anim.track import TrackOptions, track  # noqa: E402


@pytest.fixture(scope="session")
def performer(request):
    root = request.config.cache.mkdir("render3d")
    clip = render3d.cached_clip(root, "performer")
    folder = clip.video.parent
    layout = render3d.write_layout(folder / "layout.json")
    camera = render3d.write_camera(folder / "camera.json")
    options = TrackOptions(head="fiducial", camera=str(camera), marker_size_m=render3d.TAG_M,
                           face_markers=str(layout), pupils=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        take = track(str(clip.video), options, progress=False)
    return clip, take


def _truth(clip, key):
    return np.array(clip.truth[key], dtype=np.float64)


def test_fiducial_head_rotation_against_3d_truth(performer):
    clip, take = performer
    h = take.head
    assert h.valid.mean() >= 0.98
    err = np.rad2deg(quat_angle_between(h.quat_wxyz[h.valid], _truth(clip, "head_quat_wxyz")[h.valid]))
    # README: 0.2 deg median, 0.5 deg p95 on this clip (30 mm tag, about 50 px); margin +0.1 / +0.3.
    assert np.median(err) <= 0.3, np.median(err)
    assert np.percentile(err, 95) <= 0.8, np.percentile(err, 95)


def test_facial_markers_against_3d_truth(performer):
    clip, take = performer
    m = take.markers
    assert m.names == tuple(clip.truth["marker_fdps"])
    seen = np.array(clip.truth["markers_visible"])
    assert seen.mean() > 0.9                                  # the clip is mostly frontal
    tracked = m.visible & seen
    assert tracked.sum() >= 0.98 * seen.sum()
    assert not (m.visible & ~seen).any(), "a marker the nose hides was reported"
    d = np.linalg.norm(m.xy_px - _truth(clip, "markers_px"), axis=2)[tracked]
    # README: 1.0 px median, under 2 px everywhere (a 3 mm sphere lit from one side: its coloured part's
    # centroid sits 0.7 px towards the light); margin +0.3 / +0.7 px.
    assert np.median(d) <= 1.3, np.median(d)
    assert d.max() <= 2.5, d.max()


def fap_agreement(take, truth) -> dict[str, tuple[float, float]]:
    """{FAP: (correlation, gain)} of the take's FAPs (at the source rate) against the rendered truth,
    for every FAP the truth drives by more than 80 units (3-12 mm on this face)."""
    anim = animation_from_take(take, truth["fps"], "fap")
    assert anim.frame_count == len(truth["time_s"])
    out = {}
    for name, values in truth["faps"].items():
        t = np.array(values)
        if np.ptp(t) < 80 or name not in anim.faps:
            continue
        v = anim.faps[name]
        ok = np.isfinite(v)
        corr = float(np.corrcoef(v[ok], t[ok])[0, 1])
        gain = float(np.polyfit(t[ok], v[ok], 1)[0])
        out[name] = (corr, gain)
    return out


def test_faps_agree_with_the_rendered_face(performer):
    """Axis, sign and size of every driven FAP against the performer's own shapes."""
    clip, take = performer
    agreement = fap_agreement(take, clip.truth)
    assert len(agreement) >= 9, sorted(agreement)
    for name, (corr, gain) in agreement.items():
        # README: correlation 0.98-1.00 with the head turning +-16 deg (0.06-0.78 before the head's
        # pose was taken out in 3D); margin 0.03.
        assert corr >= 0.95, (name, corr)
        # The layout measures MW (its mouth corners); ES, ENS and MNS come from average proportions,
        # which this smiling face does not have, so only MW FAPs must have the right size.
        if mpeg4.FAP_BY_NAME[name].unit == "MW":
            assert 0.8 <= gain <= 1.25, (name, gain)
        else:
            assert gain > 0.3, (name, gain)


def test_head_rotation_is_taken_out_of_the_markers_in_3d(performer):
    """The same take through the 2D similarity alone: the head's turns read as expressions."""
    clip, take = performer
    anim = animation_from_take(take, 30, "fap", stabilise_with_head=False)
    corr = [np.corrcoef(anim.faps[n], clip.truth["faps"][n])[0, 1] for n in fap_agreement(take, clip.truth)]
    assert np.median(corr) < 0.8


def test_a_flipped_fap_axis_fails_the_fap_check(performer, monkeypatch):
    clip, take = performer
    monkeypatch.setitem(mpeg4._AXES, "up", (0, -1, 0))          # "raise" read as "lower"
    agreement = fap_agreement(take, clip.truth)
    flipped = [n for n in agreement if "raise" in n]
    assert flipped and all(agreement[n][0] < -0.8 for n in flipped)


def test_the_performers_jaw_opens_its_mouth_onto_a_dark_cavity(tmp_path):
    """The render's own mouth: with the jaw fully open the middle of the opening (between the slit and
    the lowered lower lip) shows the dark cavity where the closed mouth shows the portrait's teeth;
    the upper teeth above the slit stay where they were."""
    import cv2

    n = 2
    shapes = {s: np.array([0.0, 1.0 if s == "jaw_open" else 0.0]) for s in render3d.SHAPES}
    perf = render3d.Performance(np.arange(n) / render3d.FPS, np.zeros((n, 3)),
                                np.tile([0.0, render3d.HEAD_DISTANCE_M, 0.0], (n, 1)), shapes,
                                np.zeros((n, 2)), np.zeros(n))
    clip = render3d.render_clip(tmp_path, perf, markers=False, tag=False, noise=0.0)
    frames = []
    capture = cv2.VideoCapture(str(clip.video))
    while len(frames) < n:
        ok, image = capture.read()
        assert ok
        frames.append(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(float))
    slit = float(render3d.mouth_slit_z(np.array([0.0]))[0])
    travel = -render3d.shape_offsets(np.array([0.0]), np.array([slit - 0.001]))["jaw_open"][0, 2]

    def brightness(z: float) -> list[float]:
        p = np.array([0.0, render3d.surface_y(0.0, z), z]) + perf.head_pos_m[0]
        x, y = np.round(render3d.project(p)).astype(int)
        return [float(f[y - 1:y + 2, x - 2:x + 3].mean()) for f in frames]

    closed, opened = brightness(slit - 0.5 * travel)
    teeth_closed, teeth_opened = brightness(slit + 0.002)
    assert travel > 0.009
    assert closed > 120 and opened < 50, (closed, opened)
    assert teeth_closed > 150 and abs(teeth_opened - teeth_closed) < 15, (teeth_closed, teeth_opened)


def test_closed_loop_render_track_export_onto_the_rig(performer, tmp_path):
    """Render animation A, track it, key it onto the sample rig, read the keys back: per channel, the
    keyed curves follow A."""
    from pathlib import Path

    from mocap2anim.blender.blend_writer import write_blend
    from mocap2anim.retarget import FAP_FULL_SCALE

    clip, take = performer
    anim = animation_from_take(take, 30, "fap")
    rig = Path(__file__).resolve().parents[1] / "rigs" / "head_rig.blend"
    write_blend(anim, tmp_path / "loop.blend", rig)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "loop.blend"))
    head = bpy.data.objects["Head"]
    keys = head.data.shape_keys
    bag = keys.animation_data.action.layers[0].strips[0].channelbag(keys.animation_data.action_slot)
    report = {}
    for name, values in clip.truth["faps"].items():
        if np.ptp(values) < 80:              # as in fap_agreement: FAPs the face drives by 3 mm or more
            continue
        # What the rig can show: its keys span [-1, 1] for a bidirectional FAP, else [0, 1] (the lower lip
        # opening with the jaw travels 2.7 times raise_b_midlip_o's full scale).
        truth = np.clip(np.array(values) / FAP_FULL_SCALE[name],
                        -1.0 if mpeg4.FAP_BY_NAME[name].bidirectional else 0.0, 1.0)
        fc = bag.fcurves.find(f'key_blocks["{name}"].value')
        assert fc is not None, f"{name} is not keyed"
        keyed = np.array([fc.evaluate(1 + k) for k in range(len(truth))])
        report[name] = (float(np.corrcoef(keyed, truth)[0, 1]), float(np.sqrt(np.mean((keyed - truth) ** 2))))
    # The head bone as a user sees it: its pose against its rest, in Blender's axes, frame by frame.
    arm = bpy.data.objects["FaceRig"]
    rest = np.array(arm.data.bones["head"].matrix_local)[:3, :3]
    scene = bpy.context.scene
    keyed_R = []
    for k in range(len(clip.truth["time_s"])):
        scene.frame_set(1 + k)
        keyed_R.append(np.array(arm.pose.bones["head"].matrix)[:3, :3] @ rest.T)
    truth_R = rotation_camera_to_blender(np.array([matrix_from_quat(q)
                                                   for q in _truth(clip, "head_quat_wxyz")]))
    truth_R = truth_R @ truth_R[0].T                            # from the neutral pose (frame 0)
    head_err = np.rad2deg(quat_angle_between(np.array([quat_from_matrix(m) for m in keyed_R]),
                                             np.array([quat_from_matrix(m) for m in truth_R])))
    print("closed loop per channel (correlation, rms error in weights):",
          json.dumps({k: [round(a, 3), round(b, 3)] for k, v in report.items() for a, b in [v]}),
          f"head median {np.median(head_err):.2f} deg, max {head_err.max():.2f} deg")
    assert len(report) >= 9
    for name, (corr, err) in report.items():
        assert corr >= 0.95, (name, corr)
        # README: rms 0.015-0.05 where the FAPU is measured or the face has average proportions (MW,
        # ENS); up to 0.19 for MNS, which the layout cannot measure and this smile makes small.
        unit = mpeg4.FAP_BY_NAME[name].unit
        assert err <= (0.06 if unit in ("MW", "ENS") else 0.25), (name, err)
    # The keyed head follows the rendered one to 0.4 deg median, 0.93 at worst (the fiducial's 0.2 and
    # the neutral taken as the first half second's median, where the tag faces the camera: 0.4 off).
    assert np.median(head_err) <= 0.55 and head_err.max() <= 1.3, (np.median(head_err), head_err.max())



def _pupil_errors(clip, take):
    """BioID's e per frame (the worse eye's error over the true eye separation) on open-eye frames."""
    left, right = _truth(clip, "pupils_left_px"), _truth(clip, "pupils_right_px")
    es = np.linalg.norm(left - right, axis=1)
    e = np.maximum(np.linalg.norm(take.pupils.left_px - left, axis=1),
                   np.linalg.norm(take.pupils.right_px - right, axis=1)) / es
    return e[np.array(clip.truth["eyes_open"])]


def test_pupils_against_3d_truth(performer):
    clip, take = performer
    e = _pupil_errors(clip, take)
    # README: e <= 0.05 on 93 % of open-eye frames (a glint on the pupil, a turned head's shaded
    # side), median e 0.011; margin 3 points.
    assert np.mean(e <= 0.05) >= 0.9, np.mean(e <= 0.05)
    assert np.nanmedian(e) <= 0.02


def test_swapped_eyes_fail_the_pupil_check(performer):
    """Left and right are the subject's own: swapped, every frame is off by an eye separation."""
    import dataclasses

    clip, take = performer
    swapped = dataclasses.replace(take, pupils=dataclasses.replace(
        take.pupils, left_px=take.pupils.right_px, right_px=take.pupils.left_px))
    assert np.mean(_pupil_errors(clip, swapped) <= 0.05) == 0.0


def test_blinks_against_3d_truth(performer):
    clip, take = performer
    shut, open_ = np.array(clip.truth["blink"]), np.array(clip.truth["eyes_open"])
    found = take.pupils.blink
    scored = shut | open_                              # closing and opening lids count neither way
    tp = np.sum(found & shut)
    recall, precision = tp / shut.sum(), tp / max(np.sum(found & scored), 1)
    assert recall >= 0.95 and precision >= 0.95, (recall, precision)
    assert np.isnan(take.pupils.left_px[found]).all()


def _bare_performer_pupils(request, name: str, **render):
    """A clip of the bare performer (no markers, no tag; ``render``: :func:`render3d.cached_clip`'s other
    arguments) and its take tracked with ``--pupils`` alone."""
    clip = render3d.cached_clip(request.config.cache.mkdir("render3d"), name, markers=False, tag=False,
                                **render)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        take = track(str(clip.video), TrackOptions(pupils=True), progress=False)
    return clip, take


@pytest.fixture(scope="session")
def blue_eyed(request):
    """The bare performer with blue irises (``render3d.IRISES``): only the pupil, half hidden by the glint,
    is darker than the shadows in the eyes' corners."""
    return _bare_performer_pupils(request, "blue-irises", iris="blue")


def test_pupils_and_blinks_of_blue_eyes(blue_eyed):
    """A light iris is not the darkest thing in its box: after the first blink, the eye looking aside, the
    corner's shadow held the box's darkest blob, was followed and never left (49 % of the open-eye frames
    within e <= 0.05, 31 more than 0.1 off, the second blink found on 3 of its 6 shut frames and 8 open
    ones called blinks). Now a followed eye's blob far from the gradients' iris is looked for again in
    the box's middle, a frame called a blink moves no eye far from where it was, and two pupils much
    farther apart than the face's own lose the one farther from where it was expected: 87 %, 1 frame more
    than 0.1 off, 9 lost. Then "farther apart" was measured against the face's size from its box as well
    as from its pupils (which had grown with the shadow's pair; ``pupils.FOLLOWED_WIDER``): 99 %, none
    more than 0.1 off, 1 lost; every blink found and none on open eyes."""
    clip, take = blue_eyed
    e = _pupil_errors(clip, take)
    assert np.mean(e <= 0.05) >= 0.95 and np.sum(e > 0.1) <= 1, (np.mean(e <= 0.05), np.sum(e > 0.1))
    shut, open_ = np.array(clip.truth["blink"]), np.array(clip.truth["eyes_open"])
    assert take.pupils.blink[shut].all() and not take.pupils.blink[open_].any()


@pytest.fixture(scope="session")
def dark_face(request):
    """The bare performer with the portrait's colours scaled by 0.65 (warmer: ``render3d.SKINS``)."""
    return _bare_performer_pupils(request, "dark-skin", skin="dark")


def test_a_dark_face_is_found_by_its_eyes_and_kept(dark_face):
    """Haar's frontal cascade finds the dark rendered face 5-13 times over at best (the eyes' whites are
    brighter than the skin around them, where the cascade looks for eyes darker than the cheeks): found in
    the first frame and lost for good after 22, when its looks near the box had failed ten times, for a
    "face" in the background's wood (29 % of the open-eye frames within e <= 0.05, 23 open-eye frames
    called blinks). The eye cascade finds both eyes many times over: where the whole frame holds no face
    with eyes, a face box is put around a pair of them and moves with them. Measured: 95 %, none wrong,
    every blink found."""
    clip, take = dark_face
    e = _pupil_errors(clip, take)
    assert np.mean(e <= 0.05) >= 0.9 and np.sum(e > 0.1) <= 1, (np.mean(e <= 0.05), np.sum(e > 0.1))
    shut, open_ = np.array(clip.truth["blink"]), np.array(clip.truth["eyes_open"])
    assert take.pupils.blink[shut].all() and not take.pupils.blink[open_].any()


def test_a_shadow_beside_a_darkest_face_s_eye_is_not_taken_for_its_pupil(request):
    """The bare performer with the portrait's colours scaled by 0.45 (``render3d.SKINS``): beside the
    white of the eye looking aside, the skin's shadow is darker than the brown iris and fills more of the
    eye box; after the first blink it was taken for the pupil, the pair a fifth to a quarter wider than
    the face's own, and the face's size measured from the pupils grew with it by 4 % a frame, so the
    25 % allowed against it held nothing back: 66 % of the open-eye frames within e <= 0.05, 16 more than
    0.1 off, the eye followed onto the shadow for 20 frames. Now the pair is held to 8 % over the face's
    separation at the larger of its two sizes (pupils', box's): that eye is lost where the shadow is the
    box's only dark blob. Measured: 89 %, none more than 0.1 off, 8 lost. In the second blink one shut
    eye's darkest blob read as open (its lashes and corner as dark as the open iris), so only 2 of the 6
    shut frames were called blinks; that blob lies 0.3-0.5 eye widths from where the eye was expected,
    and with the other eye closed it is a blink now (``pupils.BLINK_PARTNER_SHIFT``): 5 of 6, none on
    open eyes."""
    clip, take = _bare_performer_pupils(request, "darkest-skin", skin="darkest")
    e = _pupil_errors(clip, take)
    assert np.mean(e <= 0.05) >= 0.85 and np.sum(e > 0.1) <= 1, (np.mean(e <= 0.05), np.sum(e > 0.1))
    shut, open_ = np.array(clip.truth["blink"]), np.array(clip.truth["eyes_open"])
    assert take.pupils.blink[shut].sum() >= 5 and not take.pupils.blink[open_].any(), take.pupils.blink[shut]


def test_a_face_in_thick_glasses_is_found_by_its_eyes_not_a_face_in_the_background(request):
    """The bare performer in thick rectangular glasses (``render3d.THICK_LENS``: a 3.5 mm frame, its top
    bar under the brows): Haar's frontal cascade finds the face in 1 of 9 frames, and the eye cascade,
    on the picture halved as the search for eye pairs looks, finds only one of its eyes; a 56 px "face" in the
    background photograph was taken and its "pupils" reported in every frame (0 % within e <= 0.05). Where
    the halved picture holds no pair, the eyes are looked for at the picture's own size: 96 %, one frame
    more than 0.1 off, 5 of the 6 shut frames called blinks."""
    clip, take = _bare_performer_pupils(request, "thick-glasses", glasses="thick")
    e = _pupil_errors(clip, take)
    assert np.mean(e <= 0.05) >= 0.9 and np.sum(e > 0.1) <= 2, (np.mean(e <= 0.05), np.sum(e > 0.1))
    shut, open_ = np.array(clip.truth["blink"]), np.array(clip.truth["eyes_open"])
    assert take.pupils.blink[shut].sum() >= 4 and not take.pupils.blink[open_].any()


def test_grey_irises_behind_glasses_are_not_followed_onto_the_rim_as_the_lids_close(request):
    """The bare performer with grey irises (``render3d.IRISES``) behind round glasses with reflections: in
    the frame before the second blink, the lids half down and the whites not yet dim enough for a blink,
    one eye's darkest blob was on the glasses' rim and the other's on its lashes; both were followed,
    through the blink and to the end of the clip, 0.2-0.5 of the eye distance off (74 % of the open-eye
    frames within e <= 0.05, 9 more than 0.1 off, 11 lost). The two had moved 0.27 eye widths apart
    against where they were expected, with the head moving slowly: such eyes are no longer followed
    (``pupils.APART_REACH``). Measured: 92 %, none more than 0.1 off, 6 lost; every blink found."""
    clip, take = _bare_performer_pupils(request, "grey-irises-glasses", iris="grey", glasses=True)
    e = _pupil_errors(clip, take)
    assert np.mean(e <= 0.05) >= 0.88 and np.sum(e > 0.1) <= 1, (np.mean(e <= 0.05), np.sum(e > 0.1))
    shut = np.array(clip.truth["blink"])
    assert take.pupils.blink[shut].all()


def test_a_take_that_starts_on_a_turned_head_is_not_taken_for_a_face_in_the_background(request):
    """A fresh tracker on the head turned 34 deg and rolled 15 deg (a take that starts there): Haar's frontal
    cascade misses the head and finds only a "face" in the background's wood, 60 px wide, with eyes where
    eyes belong, whose "pupils" were reported 4 eye distances off. OpenCV's profile cascade (on the picture
    and on its mirror) finds the turned head; a box is put about the eyes in it, and is the largest of
    the faces with as much evidence (``pupils.faces_in_profile``). Over the turned starts of
    ``bench/pupils_rendered.py`` (a fresh tracker every third frame turned 12 deg or more, 12 frames each):
    the head motion x2.6 39 -> 55 % within e <= 0.05 (frames more than 0.1 off 46 -> 30, starts ending on a
    background face 7 -> 4), the glasses' turn to 25 deg 45 -> 80 % (27 frames lost -> 7; 3 wrong, after a
    blink the fresh tracker has not learnt to see)."""
    from mocap2anim.eyes import pupils

    clip = render3d.cached_clip(request.config.cache.mkdir("render3d"), "turned-poses",
                                make=render3d.turned_poses, markers=False, tag=False)
    with open_frames(clip.video) as src:
        frame = [f.image for f in src][5]
    assert render3d.TURNED_POSES[5] == (34, 3, 15)
    left, right = _truth(clip, "pupils_left_px")[5], _truth(clip, "pupils_right_px")[5]
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    frontal = pupils.detect_faces(grey)
    assert len(frontal) and all(f[2] < 100 for f in frontal)          # the case this test is about
    tracker = pupils.PupilTracker()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = tracker(frame)
    assert tracker.haar_profile >= 1 and r.face[2] > 150, r.face
    es = np.linalg.norm(left - right)
    e = max(np.linalg.norm(r.left_px - left), np.linalg.norm(r.right_px - right)) / es
    assert e <= 0.05, e


def glasses_turning_back() -> render3d.Performance:
    """12 frames of :func:`render3d.turn` to 25 deg (the performer to wear the round glasses): from just
    after the blink there, the head turning back through frontal."""
    p = render3d.turn(yaw_deg=25.0)
    k = slice(26, 38)
    return render3d.Performance(p.time_s[k] - p.time_s[k.start], p.head_rot_deg[k], p.head_pos_m[k],
                                {name: v[k] for name, v in p.shapes.items()}, p.gaze_deg[k], p.closure[k])


def test_takes_that_start_on_a_head_turned_in_glasses_find_the_head_and_settle_its_eyes(request):
    """Fresh trackers from each of the first five frames of a head in glasses turning back from 25 deg:
    Haar's frontal cascade finds only the background's "face" (60 px, with eyes where eyes belong), whose
    "pupils" were followed 3.5-4.5 eye distances off in every frame. The profile cascade finds the head
    and a box is put about the two eyes the eye cascade finds in it; but the halves of that box's eye
    band, searched for irises, put one eye on the glasses' rim (0.19 off), and the eye was followed
    there for the rest of the clip (0.19-0.30, then 0.64). The eyes found afresh in a box put around
    eyes (not a face's box) are now looked for once more in the same frame as followed eyes are, in a
    window around each (``PupilTracker._settled``): every frame reported within 0.02."""
    clip = render3d.cached_clip(request.config.cache.mkdir("render3d"), "glasses-turning-back",
                                make=glasses_turning_back, markers=False, tag=False, glasses=True)
    with open_frames(clip.video) as src:
        frames = [f.image for f in src]
    left, right = _truth(clip, "pupils_left_px"), _truth(clip, "pupils_right_px")
    open_ = np.array(clip.truth["eyes_open"])
    from mocap2anim.eyes.pupils import PupilTracker

    errors = []
    for start in range(5):
        tracker = PupilTracker()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for i in range(start, len(frames)):
                r = tracker(frames[i])
                if open_[i]:
                    worse = max(np.linalg.norm(r.left_px - left[i]), np.linalg.norm(r.right_px - right[i]))
                    errors.append(worse / np.linalg.norm(left[i] - right[i]))
    e = np.array(errors)
    reported = e[np.isfinite(e)]
    assert len(reported) >= 0.8 * len(e) and np.all(reported <= 0.05), e


@pytest.fixture(scope="session")
def turning(request):
    """The bare performer turning fast to 40 deg, blinking there, and swinging to 36 deg the other way."""
    return _bare_performer_pupils(request, "turn", make=render3d.turn)


def test_pupils_follow_a_fast_turn_to_40_degrees_and_a_blink_there(turning):
    """Up to 4.5 deg a frame, the irises foreshortened and shaded, a blink with the head turned: the eyes
    are followed (the band around them carries them through the blink), the blink is found, and no eye
    is reported far from its pupil (a foreshortened iris read as a closed eye had made false blinks
    and lost the eyes for good: 60 % within e <= 0.05, 11 false blinks)."""
    clip, take = turning
    e = _pupil_errors(clip, take)
    yaw = np.abs(_truth(clip, "head_rot_deg")[:, 0])[np.array(clip.truth["eyes_open"])]
    assert yaw.max() > 38
    # README: 100 % within e <= 0.05 at every yaw; margins 10 and 20 points.
    assert np.mean(e <= 0.05) >= 0.9, np.mean(e <= 0.05)
    assert np.mean(e[yaw >= 25] <= 0.05) >= 0.8, e[yaw >= 25]
    assert not np.any(e > 0.1), e                   # lost (NaN) is allowed; far off is not
    shut, open_ = np.array(clip.truth["blink"]), np.array(clip.truth["eyes_open"])
    found = take.pupils.blink
    assert np.sum(found & shut) == shut.sum() and not np.any(found & open_), (found, shut)


def test_a_take_that_starts_on_a_turned_head_pairs_the_near_eye_with_its_partner(request):
    """Fresh trackers, each on one frame of the head turned 39-41 deg, rolled 15-16 deg that way (takes
    that start there): Haar's box holds the near eye in its middle, where a centred box has the nose,
    and the eye cascade finds that eye alone. The halves of the eye band paired it with the temple or
    cheek (the near eye 0.32 off, or the far eye 0.65-0.66); the pair is now that eye and its partner
    beside it (:func:`_pair_around_one_eye`). Where it still breaks: the far eye at the head's outline
    is found 0.46-0.5 off on two of the three."""
    from mocap2anim.eyes import pupils

    clip = render3d.cached_clip(request.config.cache.mkdir("render3d"), "turned-poses",
                                make=render3d.turned_poses, markers=False, tag=False)
    with open_frames(clip.video) as src:
        frames = [f.image for f in src]
    left, right = _truth(clip, "pupils_left_px"), _truth(clip, "pupils_right_px")
    paired = []
    real = pupils._pair_around_one_eye

    def spy(*args):
        paired.append(real(*args))
        return paired[-1]

    near, both = [], []
    for i in (2, 3, 4):
        paired.clear()
        with warnings.catch_warnings(), pytest.MonkeyPatch.context() as mp:
            warnings.simplefilter("ignore")
            mp.setattr(pupils, "_pair_around_one_eye", spy)
            r = pupils.PupilTracker()(frames[i])
        assert paired and paired[0] is not None, i          # the case this test is about
        es = np.linalg.norm(left[i] - right[i])
        e_near = np.linalg.norm(r.right_px - right[i]) / es  # the subject's right eye, nearer the camera
        e_far = np.linalg.norm(r.left_px - left[i]) / es
        near.append(e_near <= 0.05)
        both.append(max(e_near, e_far) <= 0.05)
    assert all(near) and any(both), (near, both)


@pytest.mark.parametrize("glasses", [False, True], ids=["bare", "glasses"])
def test_pupils_on_a_stylised_cg_character(request, glasses):
    """The sample rig as a CG character (an egg-shaped head, painted brows, a pale blue iris on a white
    sclera, eyes small for its face), looking about, turning and rolling its head, blinking; truth from
    Blender's own projection of its pupil faces (tests/render_rig.py). The starting tracker: 73 % within
    e <= 0.05 and 9 open-eye frames called blinks (its confidence floors are a human iris's).

    Wearing the performer's round glasses: after the blink the eyes were found again as a pair where the
    eye cascade sees them, but the band's search had no iris candidate near the cascade's right eye (the
    rim and the brow were its best) and the pair fell back to the band's: the right "pupil" on the rim,
    0.24 of the eye distance off, then lost for the rest of the clip (76 %, 7 lost, 5 open frames called
    blinks). An eye the cascade sees with no candidate near it is now looked for about that eye."""
    import render_rig

    video, truth = render_rig.cached_rig_clip(request.config.cache.mkdir("render3d"), glasses)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        take = track(str(video), TrackOptions(pupils=True), progress=False)
    left, right = np.array(truth["pupils_left_px"]), np.array(truth["pupils_right_px"])
    open_, shut = np.array(truth["eyes_open"]), np.array(truth["blink"])
    e = np.maximum(np.linalg.norm(take.pupils.left_px - left, axis=1),
                   np.linalg.norm(take.pupils.right_px - right, axis=1))
    e /= np.linalg.norm(left - right, axis=1)
    # README: 100 % within e <= 0.05; margin 10 points.
    assert np.mean(e[open_] <= 0.05) >= 0.9, e[open_]
    assert not np.any(e[open_] > 0.1)
    found = take.pupils.blink
    assert np.all(found[shut]) and not np.any(found[open_]), (found, shut)


def _exported_gaze(take):
    anim = animation_from_take(take, 30, "fap")
    deg = lambda name: np.rad2deg(anim.faps[name] * mpeg4.AU_RAD)
    return (np.column_stack([deg("yaw_l_eyeball"), deg("pitch_l_eyeball")]),
            np.column_stack([deg("yaw_r_eyeball"), deg("pitch_r_eyeball")]))


def test_exported_gaze_against_3d_truth(performer):
    """Eyes turning +-22 deg yaw, +-12 deg pitch in a head turning +-16 deg: the exported gaze (eyeballs
    carried by the fiducial's pose) against the renderer's eye rotations."""
    clip, take = performer
    truth, open_ = _truth(clip, "gaze_deg"), np.array(clip.truth["eyes_open"])
    for gaze in _exported_gaze(take):
        err = np.abs(gaze - truth)[open_]
        assert np.isfinite(err).all()
        # README: yaw 0.6-0.8, pitch 1.6-2.7 deg median per eye; the bound is the target.
        assert np.all(np.median(err, axis=0) <= 3.0), np.median(err, axis=0)
    # The tracker's own 2D gaze (pupils against a point on the face) is what a take without a head
    # pose gets: a turning head reads as eye motion, twice the error of the pose-carried gaze or more.
    own = np.abs(take.pupils.gaze_left_deg - truth)[open_]
    carried = np.abs(_exported_gaze(take)[0] - truth)[open_]
    assert np.nanmedian(own) > 2 * np.median(carried), (np.nanmedian(own), np.median(carried))


def test_a_wrong_eyeball_radius_fails_the_gaze_check(performer, monkeypatch):
    from mocap2anim import gaze as gaze_module

    clip, take = performer
    truth, open_ = _truth(clip, "gaze_deg"), np.array(clip.truth["eyes_open"])
    for wrong in (gaze_module.EYEBALL_RADIUS_M * 0.6, gaze_module.EYEBALL_RADIUS_M * 1.6):
        monkeypatch.setattr("mocap2anim.animation.gaze_from_pose",
                            lambda *a, _r=wrong, **k: gaze_module.gaze_from_pose(*a, radius_m=_r, **k))
        left, _ = _exported_gaze(take)
        err = np.abs(left - truth)[open_]
        assert np.nanmedian(err[:, 0]) > 2.7, (wrong, np.nanmedian(err, axis=0))


def test_fiducial_head_keys_are_smoothed_without_lag(performer):
    """The default 0.05 s zero-phase smoothing of a fiducial's keyed head (a local quadratic on the
    rotations) takes out the frame-to-frame jitter and neither lags nor flattens the motion."""
    clip, take = performer
    truth = _truth(clip, "head_quat_wxyz")
    rel_truth = quat_multiply(quat_conjugate(truth[:1]), truth)
    errs, jitter = {}, {}
    for label, s in (("raw", 0.0), ("smoothed", None)):
        q = animation_from_take(take, 30, "fap", head_smoothing_s=s).head_quat_wxyz
        errs[label] = np.rad2deg(quat_angle_between(q, rel_truth))
        off = quat_multiply(quat_conjugate(rel_truth), q)              # the error rotation per frame
        jitter[label] = np.rad2deg(quat_angle_between(off[1:], off[:-1]))
    # Measured: jitter median 0.19 -> 0.04 deg, worst frame 1.2 -> 1.0 deg, median error 0.37 -> 0.38 (the
    # local quadratic fit before the precision-weighted spline: 0.05, 0.88, 0.37).
    assert np.median(jitter["smoothed"]) < 0.5 * np.median(jitter["raw"]), (np.median(jitter["raw"]),
                                                                            np.median(jitter["smoothed"]))
    assert errs["smoothed"].max() < errs["raw"].max(), (errs["raw"].max(), errs["smoothed"].max())
    assert np.median(errs["smoothed"]) <= np.median(errs["raw"]) + 0.05


@pytest.fixture(scope="session")
def swaying(request):
    clip = render3d.cached_clip(request.config.cache.mkdir("render3d"), "sway", make=render3d.sway,
                                markers=False)
    camera = render3d.write_camera(clip.video.parent / "camera.json")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        take = track(str(clip.video), TrackOptions(head="fiducial", camera=str(camera),
                                                    marker_size_m=render3d.TAG_M), progress=False)
    return clip, take


@pytest.mark.xfail(strict=True, reason="the first frame faces the camera exactly, where the tag's tilt is "
                                       "least determined (0.8 deg off), and its neighbours are near frontal "
                   "too: keys measured from the first one are 0.35 deg off (median, max 0.53) where the "
                   "aim is 0.3 (max 1.5 is met); on seven renders of the sway 0.20-0.40, met on five "
                   "(README, where it breaks). A head band of three tags meets it (the band test below)")
def test_fiducial_export_of_a_vfr_sway_follows_the_head(swaying):
    """A tag swaying +-35 deg in yaw through frontal, filmed at a variable rate, exported at 24 fps: every
    key against the true rotation at the key's own time, relative to the first key (what an animator
    measures from)."""
    clip, take = swaying
    np.testing.assert_allclose(take.time_s, clip.truth["time_s"], atol=1e-4)        # the source's clock
    err = _sway_export_errors(clip, take)
    print(f"sway export: {len(err)} keys, error median {np.median(err):.2f} deg, max {err.max():.2f} deg")
    # The aim (#20): 0.3 deg median, 1.5 deg at worst. Measured now: 0.35 / 0.53 with the precision-weighted
    # spline and its second pass (0.32 / 0.52 with its first pass alone; 0.71 / 0.95 with the local
    # quadratic before it; the per-frame tracking error is 0.17 deg median, 0.77 at worst, and the first
    # frame's error is in every key).
    assert np.median(err) <= 0.3 and err.max() <= 1.5, (np.median(err), err.max())


def _sway_export_errors(clip, take) -> np.ndarray:
    """Degrees, per 24 fps key: the exported head rotation, relative to the first key, against the
    sway's true rotation at the key's own time relative to the true first key."""
    anim = animation_from_take(take, 24, "fap")
    assert np.isfinite(anim.head_quat_wxyz).all()
    return render3d.sway_key_errors(anim.grid.times_s, anim.head_quat_wxyz)


def _track_band(clip, board_doc: dict, name: str):
    folder = clip.video.parent
    camera = render3d.write_camera(folder / "camera.json")
    board = folder / name
    board.write_text(json.dumps(board_doc))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return track(str(clip.video), TrackOptions(head="fiducial", camera=str(camera), tag_board=str(board)),
                     progress=False)


@pytest.fixture(scope="session")
def swaying_band(request):
    """The sway with a head band of three tags 32 deg apart instead of the single tag; the board file is
    the renderer's own geometry (``render3d.band_board``)."""
    clip = render3d.cached_clip(request.config.cache.mkdir("render3d"), "sway-band", make=render3d.sway,
                                markers=False, tag="band")
    return clip, _track_band(clip, clip.truth["tag_board"], "board.json")


def test_a_head_band_of_tags_keeps_a_sway_through_frontal_steady_per_frame_and_exported(swaying_band):
    """#20's targets on the band: per frame median <= 0.25 deg and p95 <= 2, every frame found; exported
    at 24 fps and measured from the first key, median <= 0.3 deg and max <= 1.5 (one tag: 0.35 / 0.53,
    the strict xfail above). Measured: per frame 0.07 / 0.21 deg, exported 0.07 / 0.15 (0.10 / 0.23 with
    the spline's first pass alone)."""
    clip, take = swaying_band
    h = take.head
    assert h.valid.all()
    err = np.rad2deg(quat_angle_between(h.quat_wxyz, np.array(clip.truth["head_quat_wxyz"])))
    print(f"band sway per frame: median {np.median(err):.3f}, p95 {np.percentile(err, 95):.3f}, "
          f"max {err.max():.3f} deg")
    assert np.median(err) <= 0.2 and np.percentile(err, 95) <= 0.5, err
    keys = _sway_export_errors(clip, take)
    print(f"band sway export: {len(keys)} keys, median {np.median(keys):.3f}, max {keys.max():.3f} deg")
    assert np.median(keys) <= 0.3 and keys.max() <= 1.5, keys


def test_a_board_file_whose_tags_are_a_few_degrees_off_fails_the_band_check(swaying_band):
    """The truth is the renderer's, not the tracker's: the same clip tracked with a board whose side tags
    are 3 deg closer to the middle one than the render put them is clearly worse."""
    from mocap2anim.head.tag_board import TagBoard

    clip, _ = swaying_band
    wrong = TagBoard.head_band(render3d.BAND_IDS, render3d.TAG_M, render3d.BAND_RADIUS_M,
                               render3d.BAND_SPACING_DEG - 3.0)
    take = _track_band(clip, wrong.to_json(), "wrong_board.json")
    err = np.rad2deg(quat_angle_between(take.head.quat_wxyz, np.array(clip.truth["head_quat_wxyz"])))
    print(f"wrong band per frame: median {np.nanmedian(err):.3f} deg")
    assert np.nanmedian(err) > 0.3, np.nanmedian(err)


def test_the_head_band_generator_agrees_with_the_rendered_band():
    """``TagBoard.head_band`` (what ``mocap2anim board`` writes) puts the tags where the renderer put
    its band, to a micrometre."""
    from mocap2anim.head.tag_board import TagBoard

    made = TagBoard.head_band(render3d.BAND_IDS, render3d.TAG_M, render3d.BAND_RADIUS_M,
                              render3d.BAND_SPACING_DEG)
    rendered = np.array([t["corners_m"] for t in render3d.band_board()["tags"]])
    np.testing.assert_allclose(made.corners_m, rendered, atol=1e-6)
