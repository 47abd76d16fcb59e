"""The hybrid pupil tracker (Schoo 2006, section 3.3), step by step, then made faster and more accurate.

The seed's hierarchy, each step a function of its own:

1. :func:`detect_faces`: OpenCV's Haar cascade (``cv2.data.haarcascades``).
2. :func:`eye_regions`: the eye band by anthropometric proportions, 1:8:1 across the face box and
   3:2:5 down it, split into the image-left half (the subject's right eye) and the image-right half
   (the subject's left eye).
3. :func:`match_eye`: the eye within its half by minimum sum of absolute differences (eq. 3.15;
   ours centres it on the iris found by image gradients, :func:`eye_centre_by_gradients`; the pattern
   match with zero-mean normalised correlation is kept as ``measure="ncc"``) against a generic low-resolution
   grey eye pattern (``data/eye_pattern.png``, made by
   ``scripts/make_eye_pattern.py``), which steers clear of the eyebrow.
4. :func:`locate_pupil_seed`: threshold the eye so the pupil is "on", count "on" pixels per row and
   per column, and take the row and the column with the most (the seed's P).

Beyond the seed: :class:`PupilTracker` tracks the face box and runs Haar only near it (the full frame
only to (re)acquire), follows each eye where it was last seen at the speed it moved, and carries both
through blinks and turns that hide them with the band of face around them (found again by masked
correlation), and finds a head tilted to one side beyond what the cascade sees by searching the frame
turned back (:meth:`PupilTracker.__call__`), following it in the frame turned so; :func:`locate_pupil`
thresholds at a percentile of each eye's own intensities, takes sub-pixel peaks of the projections and
gives a confidence; a closed eye (no dark, compact pupil blob) is a blink and reports no pupil; gaze
(yaw, pitch) per eye comes from the pupil's offset with an eyeball model and a neutral (look-at-camera)
calibration.
"""

from __future__ import annotations

import copy
import functools
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = ["detect_faces", "eye_regions", "match_eye", "eye_centre_by_gradients", "find_eye_pair",
           "locate_pupil_seed", "locate_pupil", "PupilResult",
           "PupilTracker", "EYE_PATTERN", "EYEBALL_RADIUS_OF_FACE"]

_CASCADES: dict[str, cv2.CascadeClassifier] = {}
EYE_PATTERN = cv2.imread(str(Path(__file__).with_name("data") / "eye_pattern.png"), cv2.IMREAD_GRAYSCALE)
#: Eye width relative to the Haar face-box width, and the eyeball radius relative to it (adults).
EYE_WIDTH_OF_FACE = 0.24
EYEBALL_RADIUS_OF_FACE = 0.09
#: Eye boxes narrower than this (pixels) are scaled up to it before the pupil is located in them; in
#: boxes narrower than MIN_SCLERA_BOX_PX the whites are not measured.
MIN_EYE_BOX_PX, MIN_SCLERA_BOX_PX = 40, 24
#: Percentile of an eye's intensities below which a pixel is "on" (pupil and iris).
DARK_PERCENTILE = 12.0
#: Below this normalised correlation the face-fixed anchor patch is not trusted (see _anchor).
ANCHOR_MIN_SCORE = 0.6
#: Frames a face box is kept without a detection before the whole frame is searched again.
MAX_MISSES = 10
#: An eye is closed when its dark blob's contrast falls below this share of the performer's open eye.
BLINK_OPENNESS = 0.6
BLINK_CONFIDENCE = 0.6
#: Below this confidence (or 0.35 of the performer's own open eyes', if that is lower) an eye is reported
#: lost (on the rendered turning performer every eye under it was more than 0.1 eye distances off, and
#: none above 0.2 and below 0.3 was).
LOST_CONFIDENCE = 0.2
#: ...or this, while the eyes are being found, where the eye cascade also sees an eye at the pupil: the
#: 24 hand-marked group-photo faces (eyes 5-15 px wide in the photograph) had three eyes at 0.16-0.20,
#: each within e 0.02 of its mark; on the rendered turned starts, the eyes 0.6-0.9 off at the cheek that
#: a floor of 0.15 for every eye let through are not where the cascade sees one.
CONFIRMED_LOST_CONFIDENCE = 0.15
#: Until the performer's open eyes' whites are known (the median of the first ``neutral_frames`` open
#: frames), the median of those seen so far stands for them once there are PROVISIONAL_WHITES: a take
#: that starts two frames before a blink had its lids followed onto a glasses rim.
PROVISIONAL_WHITES = 2
#: Both eyes together show less than this share of their open whites: a blink (when the open eyes
#: show at least SCLERA_MIN of their boxes as white).
BLINK_SCLERA = 0.35
SCLERA_MIN = 0.05
#: ... or less than this share of the whites over the last RECENT_WHITES frames the eyes were followed.
BLINK_SCLERA_RECENT, RECENT_WHITES = 0.5, 6
#: Both eyes' blobs looking shut make a blink when their whites are under this share of the recent ones.
BLINK_SCLERA_WITH_LIDS = 0.8
#: The window an eye is searched in once seen, in eye widths (across, down), and the confidence an
#: eye needs to move it (or half the performer's own open eyes', if that is lower).
FOLLOW_WINDOW = (1.3, 0.8)
FOLLOW_MIN_CONFIDENCE = 0.3
FOLLOW_MIN_OPENNESS = 0.8
#: ... or, when the irises' blobs look less open than that (a turn foreshortens them), the whites' share
#: of the performer's open whites they need.
FOLLOW_MIN_SCLERA = 0.6
#: How far (eye-box widths) the pupil blob may lie from the box's centre, the iris found by gradients.
MAX_BLOB_SHIFT = 0.15
#: A followed eye's blob that far from its box's centre is looked for again in the middle SUB_BOX of the
#: box's width: a light-blue iris is no darker than the shadow in the eye's corner, which then holds the
#: box's darkest blob, while its pupil (a few pixels, half hidden by the glint) is the middle's.
SUB_BOX = 0.5
#: Frames without a clearly open pair of eyes after which they are searched in the face box again.
REACQUIRE_EYES_AFTER = 8
#: After at least this many frames called a blink, the eyes may be found again as a pair.
REFIND_AFTER_BLINK = 2
#: Second opinions on a small face just found. Where the pupils are fewer than SECOND_OPINION_EYES_PX
#: apart, which face and which dark spots are its eyes turns on a pixel's noise: the first frame of the
#: 24 hand-marked group-photo faces moving a little decides its clip (12 of the 13 that start within
#: e <= 0.05 stay there, 9 of the 11 that start off stay off), while the same tracker started afresh on
#: each later frame is right on 66 % of them. So for SECOND_OPINIONS frames after such a face is found
#: from the whole frame, a tracker started afresh also looks at each frame; when SECOND_OPINION_AGREE of
#: them put the eyes elsewhere than the followed ones, all within SECOND_OPINION_REACH of the eye
#: distance of one another (another face, or the pair shifted by one eye), the latest of them is followed
#: from then on. Each costs a search of the whole frame (30-40 ms on a 240 px picture, mostly the eye
#: cascade), once, when the face is found.
SECOND_OPINIONS, SECOND_OPINION_AGREE, SECOND_OPINION_REACH = 6, 4, 0.1
SECOND_OPINION_EYES_PX = 50.0
#: Followed eyes whose moves from where they were expected differ by more than this (eye widths) in a
#: frame after one they were followed in, the head moving slowly (the quick boxes), are not followed.
#: Grey irises behind glasses: a frame with the lids half down put the eyes on the rim and the lashes,
#: 0.27 eye widths apart in their moves, followed to the clip's end; 0.05-0.2 give the same results
#: on every clip of bench/pupils_rendered.py and bench/pupils_real.py, 0.3 lets that frame through.
APART_REACH = 0.15
#: The farthest an eye's box may move between two frames (eye widths) before it is held where it was.
MAX_JUMP = 0.25
#: ... and in a frame the whites call a blink, eyes found farther than this (eye widths) from where they
#: were expected are not followed: a light iris's dark pupil is no darker than the lashes of a shut lid,
#: taken for it 0.23 eye widths off (an eye reopening in the demo: 0.13).
BLINK_FOLLOW_REACH = 0.18
#: One eye that looks closed alone is a blink when the other eye's darkest blob lies farther than this
#: (eye widths) from where that eye was expected: its lid is down too, and the blob is a shadow or the
#: corner beside it (a small or a dark face's shut lid keeps dark lashes and corners; on the rendered
#: 25 px face and the darkest one, 0.3-0.5 eye widths off in shut frames). 0.25-0.35 find the same
#: blinks on bench/pupils_rendered.py; 0.15 calls three open frames of the small face blinks, 0.5
#: misses the darkest face's.
BLINK_PARTNER_SHIFT = 0.3
#: While the band around the eyes is found again, each eye is first looked for in a box centred where
#: the band puts it, without the gradient search (its time, twice a frame, was a third of the tracker's);
#: the search runs when that box's pupil is less sure than the follow confidence, looks closed, or lies
#: more than QUICK_REACH (eye widths) from where the band put it.
QUICK_REACH = 0.12
#: ... and while the eyes move less than this (eye widths a frame): a fast turn's eyes are searched.
QUICK_MAX_SPEED = 0.08
#: The eyes' speed (pixels a frame) is smoothed with this gain and carried on for at most this many
#: frames while they are not seen.
VELOCITY_GAIN, PREDICT_FRAMES = 0.7, 3
#: The band around both eyes kept while they are seen (eye widths beside, above and below them), how
#: far it is looked for (eye widths, beyond the eyes' own motion) and the correlation it needs.
BAND_SIZE = (0.7, 0.6, 0.4)
BAND_SEARCH, BAND_MIN_SCORE = 0.4, 0.6
#: The part of the band left out around each eye (half width, half height, eye widths).
BAND_EYE_MASK = (0.55, 0.3)
#: While the eyes are followed, Haar looks for the face near its box every this many frames (the eye boxes
#: follow the eyes themselves, the box moves with them between looks; every second frame: the demo 13 %
#: slower, the rendered turn and small face a frame or two fewer), in the box
#: grown by NEAR_PAD of its width on each side, for faces NEAR_SIZE times its width: the same face a few
#: frames on, not any face (a look's cost is the windows that overlap the face, through most of the
#: cascade's stages: 0.8-1.25 took 2.9 ms a look at 320x240 and let the box creep 6 % larger over 8 s of
#: a still face, where it missed two of six blinks; 0.87-1.15 takes 1.8 ms, the box holds its size and
#: one blink is missed).
HAAR_EVERY = 4
NEAR_PAD, NEAR_SIZE = 0.35, (0.87, 1.15)
#: Eyes this much farther apart than at the last look near the box (a share; a turning head brings them
#: closer, and a small face's pupils jitter by a few per cent) are a face that came nearer: the look
#: allows for that much more and the box takes the size found when it is this much larger too. The
#: anchor's patch is matched at the face's size when it differs from the neutral's by this much.
FACE_ZOOM_SEEN = 0.1
#: The face's size (its pupils' separation over the neutral one: the gaze's scale and the eye boxes')
#: changes by at most this share a frame (a face coming twice as near in a second: 2.7 %).
FACE_SCALE_STEP = 0.04
#: ... and only every HAAR_EVERY_STILL frames while each followed eye has moved less than STILL_OF_FACE
#: of the box's width since the last look (a face held still: Haar would find the box it has; every 8th
#: frame, the bench's still portrait: 10 % slower, the same pupils to the last bit).
HAAR_EVERY_STILL, STILL_OF_FACE = 16, 0.02
#: When no face is found in a frame, every ROLLED_SEARCH_EVERY such frames the frame is also searched
#: turned by these angles (degrees, in the picture's plane: a head tilted 16-45 deg to one side), for a
#: face the cascade finds at least ROLLED_MIN_NEIGHBOURS times over.
ROLLED_SEARCH_DEG, ROLLED_SEARCH_EVERY, ROLLED_MIN_NEIGHBOURS = (25.0, -25.0), 5, 16
#: After this many frames in a row without a face, the whole frame is searched only every
#: FACELESS_SEARCH_EVERY frames (a search is 10 ms at 320x240, 40 at 640x480: a performer out of shot
#: for a while had the tracker at a quarter of its speed); a face that comes back is found within as
#: many frames.
FACELESS_FRAMES, FACELESS_SEARCH_EVERY = 15, 3
#: A cut to another shot (an edited video, a stage recording): the frame's thumbnail
#: (:func:`shot_thumbnail`) correlates with the last frame's by less than this. Within a shot, from frame
#: to frame: at least 0.87 on every rendered clip, the examples and the group-photo clips (a head
#: turning 4.5 deg a frame: 0.93); across the 23 cuts between the group-photo clips at most 0.51.
SHOT_CHANGE_CORRELATION = 0.6
#: Every this many frames Haar also looks around the box for a face this many times larger that holds
#: it: the first face found may be part of the real one (a brow and an eye of a turned head, during a
#: blink); the looks near the box only find faces of about its own size.
LARGER_FACE_EVERY, LARGER_FACE_SIZE = 30, (1.5, 4.0)
#: How much a face's width may change between two looks (larger or smaller: something else), and for
#: how many frames after :meth:`PupilTracker.forget_face` a face must be about the neutral one's size.
FACE_SIZE_CHANGE = (0.6, 1.7)
WIDTH_HINT_FRAMES = 60


def _cascade(name: str = "haarcascade_frontalface_default.xml"):
    """One of the Haar cascades that ship with OpenCV, loaded once."""
    if name not in _CASCADES:
        _CASCADES[name] = cv2.CascadeClassifier(cv2.data.haarcascades + name)  # type: ignore[attr-defined]
    return _CASCADES[name]


#: Haar's scale step, and the smallest face looked for in a whole frame (pixels).
HAAR_SCALE_FACTOR, HAAR_MIN_FACE_PX = 1.1, 40
#: A search of the whole frame without a face to follow looks first for faces at least this share of the
#: frame's height, and takes them without looking for smaller ones when one of them has this much
#: :func:`_face_evidence` (two eyes where eyes belong: real faces 0.8-2.3, median 2.1): the windows of
#: small faces are most of a search's cost (at 640x480, 99 ms for faces from 40 px, 37 from 80 px).
LARGE_FACE_OF_HEIGHT, SURE_FACE_EVIDENCE = 1 / 6, 1.5
#: When a search of the whole frame finds no face with SURE_FACE_EVIDENCE, the eye cascade looks for
#: pairs of eyes in the frame scaled to EYE_PAIR_HEIGHT pixels high (never enlarged; 35 ms at 640x480,
#: where the whole frame takes 110: eyes from 5 % of the picture's height, 24 px there), and a
#: face box is put around each pair of about equal eyes (sizes within EYE_PAIR_SIZES), 1.4-4 of their
#: sizes apart (EYE_PAIR_APART) and level within PAIR_LEVEL_SIGMA of the box: Haar's frontal cascade
#: keys on eyes darker than the cheeks, which a dark skin and bright whites turn round (the rendered face
#: at 0.65 of its portrait's colours was found 5-13 times over and lost, at 0.45 never found; the eye
#: cascade finds its eyes 30-200 times over).
EYE_PAIR_HEIGHT, EYE_PAIR_SIZES, EYE_PAIR_APART = 240, 1.5, (1.4, 4.0)
#: ... and where no pair is found there, the picture at its own size, for eyes of this many pixels or more
#: (:func:`faces_from_eye_pairs`; 24, the halved search's 12: from 32 px the rendered face in thick
#: glasses is found again wrong after its second blink, 96 -> 79 % within e <= 0.05).
EYE_PAIR_FULL_MIN_PX = 24
#: ... in the first search of the whole frame without a face and every this many after it (at 640x480 it
#: adds 65-90 % to a search of the whole frame: 103-326 -> 181-537 ms on photographs without a face).
FULL_SIZE_PAIRS_EVERY = 4


def detect_faces(grey: np.ndarray, min_size: int = HAAR_MIN_FACE_PX,
                 max_size: int | None = None) -> np.ndarray:
    """Step 1: face boxes (K, 4) as (x, y, w, h), largest first."""
    kw = {"minSize": (min_size, min_size)}
    if max_size:
        kw["maxSize"] = (max_size, max_size)
    faces = _cascade().detectMultiScale(grey, scaleFactor=HAAR_SCALE_FACTOR, minNeighbors=4, **kw)
    if len(faces) == 0:
        return np.zeros((0, 4), int)
    return np.array(sorted(faces, key=lambda f: -f[2] * f[3]))


#: A head turned 20-45 deg is often missed by the frontal cascade, which then finds only a "face" in the
#: background. OpenCV's profile cascade (trained on faces turned to the image's left; run on the mirrored
#: picture for the other side) finds it, at PROFILE_SCALE of the picture's size, from PROFILE_MIN_OF_HEIGHT
#: of the picture's height (a performer's turned head fills much of the frame; at 640x480 both sides take
#: 100 ms from 80 px, 440 ms from 40 at full size, and cost a faceless frame little from 150). Its box
#: holds the whole side of the head: the eyes' midpoint lies PROFILE_EYES_AT (x, y) of its width in from
#: its front side and down from its top, and a frontal box about the eyes is PROFILE_FRONTAL_WIDTH of its
#: width (measured on the rendered performer turned 19-41 deg: x 0.30-0.37, y 0.34-0.43; frontal boxes
#: of the same head 0.72-0.78 of the profile box).
PROFILE_SCALE, PROFILE_MIN_OF_HEIGHT = 0.5, 0.3
PROFILE_EYES_AT, PROFILE_FRONTAL_WIDTH = (0.35, 0.38), 0.75
#: The :func:`_face_evidence` a profile's box needs.
PROFILE_MIN_EVIDENCE = 1.8


def faces_in_profile(grey: np.ndarray) -> np.ndarray:
    """Frontal-like face boxes (K, 4) float (x, y, w, h), largest first, about the eyes of the faces
    OpenCV's profile cascade finds turned to either side (:data:`PROFILE_EYES_AT`), each placed where the
    frontal cascade's box of that face would be: the eyes' midpoint in the middle of its eye band."""
    small = cv2.resize(grey, None, fx=PROFILE_SCALE, fy=PROFILE_SCALE, interpolation=cv2.INTER_AREA)
    size = max(20, int(round(PROFILE_MIN_OF_HEIGHT * grey.shape[0] * PROFILE_SCALE)))
    cascade = _cascade("haarcascade_profileface.xml")
    boxes = []
    for mirrored in (False, True):
        found = cascade.detectMultiScale(cv2.flip(small, 1) if mirrored else small,
                                         scaleFactor=HAAR_SCALE_FACTOR, minNeighbors=4, minSize=(size, size))
        for x, y, w, h in np.asarray(found, float).reshape(-1, 4) / PROFILE_SCALE:
            ex = x + PROFILE_EYES_AT[0] * w
            if mirrored:
                ex = grey.shape[1] - ex
            ey = y + PROFILE_EYES_AT[1] * w
            fw = PROFILE_FRONTAL_WIDTH * w
            boxes.append((ex - fw / 2, ey - 0.4 * fw, fw, fw))
    return np.array(sorted(boxes, key=lambda b: -b[2])).reshape(-1, 4)


def shot_thumbnail(grey: np.ndarray) -> np.ndarray:
    """The frame (grey (H, W) uint8) as a 32 x 24 thumbnail of zero mean and unit rms, (24, 32) float32:
    the mean of two thumbnails' product is their correlation (:data:`SHOT_CHANGE_CORRELATION`). Sampled
    every H / 48th pixel first (0.03 ms at 640x480, where an area resize of the whole frame is 0.14)."""
    step = max(1, grey.shape[0] // 48)
    t = cv2.resize(grey[::step, ::step], (32, 24), interpolation=cv2.INTER_AREA).astype(np.float32)
    t -= t.mean()
    return t / (float(np.sqrt((t * t).mean())) + 1e-6)


def eye_regions(face: np.ndarray) -> tuple[tuple[int, int, int, int], tuple[int, int, int, int]]:
    """Step 2: the eye band of a face box (x, y, w, h) by 1:8:1 across and 3:2:5 down (figure 3.9),
    split in halves. Returns (image-left half, image-right half) as (x, y, w, h)."""
    x, y, w, h = (float(v) for v in face)
    band_x, band_w = x + w / 10, w * 8 / 10
    band_y, band_h = y + h * 3 / 10 - h * 0.04, h * 2 / 10 + h * 0.08    # a little slack above and below
    half = band_w / 2
    left = (int(round(band_x)), int(round(band_y)), int(round(half)), int(round(band_h)))
    right = (int(round(band_x + half)), int(round(band_y)), int(round(half)), int(round(band_h)))
    return left, right


#: Width (pixels) an eye region is scaled to for :func:`eye_centre_by_gradients`, and the most
#: gradient points it lets vote.
GRADIENT_WIDTH = 48
GRADIENT_POINTS = 160
#: The weight of a place that does not look like an eye at all, against 1 + its pattern correlation.
PATTERN_FLOOR = 0.2
#: Two eyes of one face (in face-box widths): about PAIR_SEPARATION apart, level within PAIR_LEVEL_SIGMA
#: (a head rolled by 25 deg; at 0.05, a rolled head's eye lost to the brow beside its partner's level).
PAIR_SEPARATION, PAIR_SEPARATION_SIGMA, PAIR_LEVEL_SIGMA = 0.38, 0.1, 0.16
#: ... but seldom wider (a turned head's eyes come closer in the picture, never further apart: real
#: pairs in group photos are 0.28-0.40 of Haar's box, 5th-95th percentile), and about centred in the
#: box (their midpoint within PAIR_MIDDLE_SIGMA of its middle; a dark temple, hair or a glasses
#: frame's hinge at the box's side pairs with the true eye only off-centre).
PAIR_WIDER_SIGMA, PAIR_MIDDLE_SIGMA = 0.05, 0.1
#: Followed eyes closer together than this (in face widths: the performer's neutral one once known, not
#: this frame's Haar box, which may be something in the background), or further from level, are found
#: again from the whole eye band (both had come together on one eye or the bridge of the nose, and
#: stayed there).
FOLLOWED_SEPARATION, FOLLOWED_LEVEL = 0.18, 0.3
#: Followed pupils more than this many times the face's own separation apart are not both pupils. The
#: face's size is the larger of two measures: the pupils' own separation (:attr:`PupilTracker._scale`,
#: which a turn shrinks and which lags a head turning back by up to 17 %) and the face box's width (which
#: a turn leaves as it is, but which is held for frames while the face moves: up to 15 % small). The
#: larger is never more than 3.3 % under the true separation on the rendered clips of
#: bench/pupils_rendered.py (a head turning +-42 deg, glasses, a small face); a shadow beside a dark
#: face's eye, taken for its pupil, puts the pair 20-25 % too wide, and the 25 % allowed against
#: the pupils' own measure alone let it through, that measure growing with it by 4 % a frame.
FOLLOWED_WIDER = 1.08
#: ... and so are followed eyes outside the face box grown by this share of its width on each side: the
#: box was found again on another face (a take started on a turned head followed a "face" in the
#: background's wood, then found the performer's, and reported the wood's "eyes" outside it to the end).
FOLLOWED_OUTSIDE_BOX = 0.25
#: An iris candidate inside the middle EYE_CASCADE_REACH (of its width each way) of an eye that
#: OpenCV's Haar eye cascade finds counts 1 + EYE_CASCADE_BONUS times (a second, learnt opinion of
#: what an eye looks like: lids, lashes and both corners, where the gradients see only a dark disc).
EYE_CASCADE_BONUS, EYE_CASCADE_REACH = 4.0, 0.25
#: Two eyes the eye cascade finds, level and CASCADE_PAIR_SEPARATION of the face box apart, choose the
#: pair: of the iris candidates, those within CASCADE_PAIR_REACH of each one's width (both halves of the
#: eye band searched: a turned head's box is not centred on its eyes).
CASCADE_PAIR_SEPARATION, CASCADE_PAIR_REACH = (0.15, 0.45), 0.375
#: Two of its eyes whose centres are within this of the wider one's width are the same eye.
CASCADE_SAME_EYE = 0.6
#: The one eye the eye cascade finds, within OFF_CENTRE_EYE of the face box's width of its middle, is
#: where a centred box has the nose: the box is off a turned head's face, which holds the near eye in
#: its middle and the far one at its edge. The pair is then that eye and its partner PARTNER_REACH of
#: the box's width to either side (:func:`_pair_around_one_eye`), not the halves of the eye band.
OFF_CENTRE_EYE, PARTNER_REACH = 0.1, (0.2, 0.5)
#: Each eye the eye cascade finds in a face box adds this to the box's evidence when several boxes are
#: found at first (:func:`_face_evidence`; the eye band's pattern correlations sum to about 1-1.4).
EYE_CASCADE_FACE_WEIGHT = 0.5
#: Of several boxes found at first, those whose evidence is within this of the best one's are a tie,
#: which the largest wins (less than one eye the cascade finds: a box with an eye more still wins).
FACE_EVIDENCE_TIE = 0.25
#: The eye cascade's window is 20 px: a face box narrower than this is scaled up for it.
EYE_CASCADE_FACE_PX = 170
#: An iris is darker than its surround (a Gaussian of this fraction of the working width), not only
#: dark: dark hair, a shadowed background or a dark skin beside the eye may be darker, but evenly.
DARK_SURROUND = 0.2


def eye_centre_by_gradients(grey: np.ndarray, width: int = GRADIENT_WIDTH,
                            prior: np.ndarray | None = None, candidates: int = 1, surround: bool = False):
    """The centre of the most circular dark thing in ``grey``: the point that most image gradients point
    away from (Timm & Barth 2011, "Accurate eye centre localisation by means of gradients"), weighted
    by darkness.

    An iris is a dark disc in a bright sclera: its edge gradients all point away from its centre, from
    every side. An eyebrow or a glasses frame is a long edge, whose gradients agree on no centre; a
    nose's shadow is one-sided.

    Parameters
    ----------
    grey : (h, w) array
        The region to search (e.g. half the eye band).
    width : int
        Working width (the region is resized to it; the search is O(width^4)).
    prior : (h, w) array, optional
        A non-negative weight per pixel of ``grey`` (e.g. how much an eye centred there looks like an
        eye), multiplied into the objective.

    candidates : int
        With more than 1, the best few separate peaks (a list of the triples below, best first), for a
        choice made with more evidence (the other eye).
    surround : bool
        Candidates darker than their surround (:data:`DARK_SURROUND`) rather than simply dark: for a
        region that may hold dark hair, a shadowed background or a dark skin beside the eye (the halves
        of the eye band); a window around a followed eye does not need it.

    Returns
    -------
    x, y : float
        In ``grey``'s pixels.
    score : float
        The objective at the centre relative to its median over the region (about 1 for no eye).
    """
    h, w = grey.shape[:2]
    scale = width / max(w, 1)
    hh = max(8, int(round(h * scale)))
    g = cv2.resize(grey.astype(np.float32), (width, hh), interpolation=cv2.INTER_AREA)
    g = cv2.GaussianBlur(g, (3, 3), 0)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    strong = mag > mag.mean() + 0.5 * mag.std()
    ys, xs = np.nonzero(strong)
    if len(xs) < 4:
        return (w / 2, h / 2, 0.0) if candidates == 1 else [(w / 2, h / 2, 0.0)]
    if len(xs) > GRADIENT_POINTS:                    # the strongest edges carry the vote
        keep = np.argpartition(-mag[ys, xs], GRADIENT_POINTS)[:GRADIENT_POINTS]
        ys, xs = ys[keep], xs[keep]
    ux, uy = gx[ys, xs] / mag[ys, xs], gy[ys, xs] / mag[ys, xs]
    dark = cv2.GaussianBlur(255.0 - g, (0, 0), 2.0)                  # dark centres: iris and pupil
    # Only the darker part of the region can hold the iris's centre: a third of the candidates.
    local = dark - cv2.GaussianBlur(dark, (0, 0), DARK_SURROUND * width) if surround else dark
    darker = local >= _percentile(np.sort(local, axis=None), 65)
    xs32, ys32 = xs.astype(np.float32), ys.astype(np.float32)

    def vote(cy: np.ndarray, cx: np.ndarray) -> np.ndarray:
        """The objective at candidate centres (cy, cx): the mean squared cosine between each
        displacement to a gradient point and its gradient, where it points away (the normalised dot
        product squared, without a square root)."""
        dx = xs32[None, :] - cx.astype(np.float32)[:, None]
        dy = ys32[None, :] - cy.astype(np.float32)[:, None]
        along = dx * ux + dy * uy
        dot2 = np.where(along > 0, along * along / (dx * dx + dy * dy + 1e-6), 0.0)
        return dot2.mean(axis=1)

    weight = (dark if prior is None
              else dark * cv2.resize(prior.astype(np.float32), (width, hh), interpolation=cv2.INTER_AREA))
    # Coarse to fine: every second candidate row and column first (the objective is smooth over a
    # few pixels), then every candidate around the best coarse places.
    coarse = np.zeros_like(darker)
    coarse[::2, ::2] = darker[::2, ::2]
    cy, cx = np.nonzero(coarse)
    objective = np.zeros((hh, width), np.float32)
    objective[cy, cx] = vote(cy, cx) * weight[cy, cx]
    reference = np.median(objective[cy, cx]) + 1e-9
    radius = max(2, int(round(0.12 * width)))           # between two separate peaks
    near = np.zeros_like(darker)
    for y, x, value in _separate_maxima(objective, max(1, candidates) + 1, radius):
        if value <= 0:
            break
        near[max(y - 2, 0):y + 3, max(x - 2, 0):x + 3] = True
    fy, fx = np.nonzero(near & darker & ~coarse)
    if len(fy):
        objective[fy, fx] = vote(fy, fx) * weight[fy, fx]
    peaks: list[tuple[float, float, float]] = []
    for my, mx, value in _separate_maxima(objective, max(1, candidates), radius):
        if value <= 0 and peaks:
            break
        peaks.append((float((mx + 0.5) / scale - 0.5), float((my + 0.5) / (hh / h) - 0.5),
                      float(value / reference)))
    return peaks[0] if candidates == 1 else peaks


def _separate_maxima(values: np.ndarray, count: int, radius: int):
    """The ``count`` highest places (y, x, value) of a (h, w) array, best first, each at least
    ``radius`` (a square's half side) from those before it."""
    work = values.copy()
    for _ in range(count):
        y, x = np.unravel_index(int(np.argmax(work)), work.shape)
        yield int(y), int(x), float(work[y, x])
        work[max(y - radius, 0):y + radius + 1, max(x - radius, 0):x + radius + 1] = 0


def match_eye(grey: np.ndarray, region: tuple[int, int, int, int], eye_w: float,
              measure: str = "gradients", width: int = GRADIENT_WIDTH) -> tuple[int, int, int, int]:
    """Step 3: the eye box in ``region`` by pattern matching against the eye pattern scaled to ``eye_w``
    pixels wide. Returns (x, y, w, h) in image coordinates.

    ``measure="sad"`` is the seed's eq. 3.15, the minimum sum of absolute differences of grey values;
    ``"ncc"`` is the maximum zero-mean normalised correlation, which does not care how bright the face
    is lit (SAD picks whatever patch has the pattern's mean brightness); ``"gradients"`` (default)
    centres the box on :func:`eye_centre_by_gradients` (the iris), which a nose's shadow, a brow or a
    marker on the brow does not pull away as they pull the pattern.
    """
    x, y, w, h = region
    x0, y0 = max(x, 0), max(y, 0)
    roi = grey[y0:y + h, x0:x + w].astype(np.float32)
    pw = max(8, int(round(eye_w)))
    ph = max(4, int(round(eye_w / 2)))
    if roi.shape[0] < ph or roi.shape[1] < pw:
        return x0, y0, min(w, pw), min(h, ph)
    pattern = cv2.resize(EYE_PATTERN, (pw, ph), interpolation=cv2.INTER_AREA).astype(np.float32)
    if measure == "gradients":
        # The iris that most gradients point away from, among places that look like an eye: the
        # pattern's correlation, per centre, steers the vote away from brows, hair and shadows.
        cx, cy, _ = eye_centre_by_gradients(roi, width, _eye_prior(roi, pattern))
        return x0 + int(round(cx - pw / 2)), y0 + int(round(cy - ph / 2)), pw, ph
    if measure == "sad":
        windows = np.lib.stride_tricks.sliding_window_view(roi, (ph, pw))
        score = np.abs(windows - pattern).sum(axis=(2, 3))
        my, mx = np.unravel_index(np.argmin(score), score.shape)
    else:
        score = cv2.matchTemplate(roi, pattern, cv2.TM_CCOEFF_NORMED)
        _, _, _, (mx, my) = cv2.minMaxLoc(score)
    return x0 + int(mx), y0 + int(my), pw, ph


def _eye_prior(roi: np.ndarray, pattern: np.ndarray) -> np.ndarray:
    """Per pixel of ``roi`` (float32): :data:`PATTERN_FLOOR` + the eye pattern's positive correlation
    with the window centred there."""
    ph, pw = pattern.shape
    ncc = cv2.matchTemplate(roi, pattern, cv2.TM_CCOEFF_NORMED)
    prior = np.full(roi.shape, PATTERN_FLOOR, np.float32)
    prior[ph // 2:ph // 2 + ncc.shape[0], pw // 2:pw // 2 + ncc.shape[1]] += np.maximum(ncc, 0)
    return prior


def find_eye_pair(grey: np.ndarray, face: np.ndarray, eye_w: float, candidates: int = 4,
                  seen: np.ndarray | None = None) -> list[tuple[int, int, int, int]]:
    """Both eye boxes at once (image-left first): the best few iris candidates in each half of the eye
    band (those the eye cascade also sees as eyes weighed up; where the cascade's eye has none of them
    near it, two more looked for about that eye), then the pair that is most like two eyes of one face
    (level, about 0.38 of the box apart and seldom wider, about centred) times their own evidence. One
    eye alone can lose to a brow or a shadow; the two together rarely do. ``seen``: the eyes
    :func:`eyes_by_cascade` finds in ``face``, (K, 3), when already looked for."""
    pw, ph = max(8, int(round(eye_w))), max(4, int(round(eye_w / 2)))
    pattern = cv2.resize(EYE_PATTERN, (pw, ph), interpolation=cv2.INTER_AREA).astype(np.float32)
    found = []
    seen = eyes_by_cascade(grey, face) if seen is None else seen
    for x, y, w, h in eye_regions(face):
        half = _iris_candidates(grey, (x, y, x + w, y + h), pattern, candidates, seen)
        if half is None:
            return [match_eye(grey, r, eye_w) for r in eye_regions(face)]
        found.append(half)
    fx, fw = float(face[0]), float(face[2])
    groups = _cascade_eye_groups(seen)
    if len(groups) == 2:
        # An eye the cascade found with no candidate of its half near it (the band's search took a
        # glasses rim or a brow there): its iris is looked for about the cascade's eye itself.
        for g in groups:
            if not any(_near_cascade_eye(x, y, g) for x, y, _ in found[0] + found[1]):
                cx, cy, cw = (float(v) for v in np.mean(g, axis=0))
                window = (cx - (pw + cw) / 2, cy - ph / 2 - cw / 3, cx + (pw + cw) / 2, cy + ph / 2 + cw / 3)
                side = 0 if cx < fx + fw / 2 else 1
                found[side] = found[side] + (_iris_candidates(grey, window, pattern, 2, seen) or [])
    by_cascade = _pair_at_cascade_eyes(groups, found[0] + found[1], fw)
    if by_cascade is None and len(groups) == 1 and abs(groups[0][0][0] - fx - fw / 2) <= OFF_CENTRE_EYE * fw:
        by_cascade = _pair_around_one_eye(grey, groups[0][0], fw, pattern)
    if by_cascade is not None:
        return [(int(round(cx - pw / 2)), int(round(cy - ph / 2)), pw, ph) for cx, cy in by_cascade]
    best, pair = -1.0, ((0.0, 0.0), (0.0, 0.0))
    for lx, ly, ls in found[0]:
        for rx, ry, rs in found[1]:
            d = rx - lx
            level = np.exp(-0.5 * ((ry - ly) / (PAIR_LEVEL_SIGMA * fw)) ** 2)
            sep = d / fw - PAIR_SEPARATION
            sigma = PAIR_SEPARATION_SIGMA if sep < 0 else PAIR_WIDER_SIGMA
            apart = np.exp(-0.5 * (sep / sigma) ** 2) if d > 0 else 0.0
            middle = np.exp(-0.5 * (((lx + rx) / 2 - fx - fw / 2) / (PAIR_MIDDLE_SIGMA * fw)) ** 2)
            score = ls * rs * level * apart * middle
            if score > best:
                best, pair = score, ((lx, ly), (rx, ry))
    return [(int(round(cx - pw / 2)), int(round(cy - ph / 2)), pw, ph) for cx, cy in pair]


def _pair_at_cascade_eyes(groups: list[list[tuple[float, float, float]]],
                          candidates: list[tuple[float, float, float]], face_w: float
                          ) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The eye pair where the eye cascade found exactly two eyes (``groups``, :func:`_cascade_eye_groups`)
    that could be a pair (level, and
    CASCADE_PAIR_SEPARATION of the face box apart): of the iris candidates ``candidates`` (x, y, score)
    from both halves of the eye band, the best-scoring level pair near those two (each within
    CASCADE_PAIR_REACH of its eye's width); None otherwise.

    The halves of the eye band assume the face box is centred on the face; Haar's box on a turned head
    is not, and both eyes can lie in one half, the other holding the temple, hair or a glasses hinge (on
    two of dlib's group-photo faces the near eye was paired with a glasses hinge, or the far eye lost)."""
    if len(groups) != 2:
        return None
    groups = _left_to_right(groups)
    (ax, ay), (bx, by) = (np.mean([e[:2] for e in g], axis=0) for g in groups)
    lo, hi = CASCADE_PAIR_SEPARATION
    if not lo * face_w <= bx - ax <= hi * face_w or abs(by - ay) > PAIR_LEVEL_SIGMA * face_w:
        return None
    near = [[(x, y, s) for x, y, s in candidates if _near_cascade_eye(x, y, g)] for g in groups]
    best, pair = -1.0, None
    for lx, ly, ls in near[0]:
        for rx, ry, rs in near[1]:
            score = ls * rs * np.exp(-0.5 * ((ry - ly) / (PAIR_LEVEL_SIGMA * face_w)) ** 2)
            if rx > lx and score > best:
                best, pair = score, ((lx, ly), (rx, ry))
    return pair


def _iris_candidates(grey: np.ndarray, window: tuple[float, float, float, float], pattern: np.ndarray,
                     count: int, seen: np.ndarray | None = None) -> list[tuple[float, float, float]] | None:
    """The best ``count`` (>= 2) iris candidates (x, y, score), best first, in ``grey``'s pixels, of the
    window (x0, y0, x1, y1) of ``grey`` (clipped to the picture): :func:`eye_centre_by_gradients` on
    places weighed by the eye pattern (``pattern``, float32, :func:`_eye_prior`) and, within
    :data:`EYE_CASCADE_REACH` of an eye the eye cascade found (``seen``, (K, 3)), 1 +
    :data:`EYE_CASCADE_BONUS` times more; None where the window is smaller than the pattern."""
    H, W = grey.shape[:2]
    ph, pw = pattern.shape
    x0, y0, x1, y1 = window
    xa, ya, xb, yb = int(max(x0, 0)), int(max(y0, 0)), int(min(x1, W)), int(min(y1, H))
    if xb - xa < pw or yb - ya < ph:
        return None
    roi = grey[ya:yb, xa:xb].astype(np.float32)
    prior = _eye_prior(roi, pattern)
    if seen is not None:
        seen_here = np.zeros(roi.shape, bool)
        for cx, cy, cw in seen - [xa, ya, 0]:
            r = EYE_CASCADE_REACH * cw
            r0, r1, c0, c1 = (max(int(v), 0) for v in (cy - r, cy + r + 1, cx - r, cx + r + 1))
            seen_here[r0:r1, c0:c1] = True
        prior[seen_here] *= 1 + EYE_CASCADE_BONUS
    peaks = eye_centre_by_gradients(roi, GRADIENT_WIDTH, prior, candidates=count, surround=True)
    return [(xa + px, ya + py, score) for px, py, score in peaks]


def _near_cascade_eye(x: float, y: float, eyes) -> bool:
    """Whether (x, y) lies within :data:`CASCADE_PAIR_REACH` of its width of one of the eye cascade's
    eyes (x, y, width each: an (K, 3) array or a group of :func:`_cascade_eye_groups`)."""
    return any(np.hypot(x - ex, y - ey) <= CASCADE_PAIR_REACH * ew for ex, ey, ew in eyes)


def _left_to_right(groups: list[list[tuple[float, float, float]]]) -> list[list[tuple[float, float, float]]]:
    """Groups of the eye cascade's detections (:func:`_cascade_eye_groups`) by their mean x."""
    return sorted(groups, key=lambda g: float(np.mean([e[0] for e in g])))


def _cascade_eye_groups(seen: np.ndarray) -> list[list[tuple[float, float, float]]]:
    """The eyes the eye cascade found, (K, 3) (x, y, width), as groups of its detections: it often
    finds one eye twice (with its brow, or its lower lid), and detections each within
    CASCADE_SAME_EYE of another's width are one eye. Widest first."""
    groups: list[list[tuple[float, float, float]]] = []
    for x, y, w in sorted(map(tuple, seen.tolist()), key=lambda e: -e[2]):
        same = [g for g in groups if any(np.hypot(x - gx, y - gy) <= CASCADE_SAME_EYE * max(w, gw)
                                         for gx, gy, gw in g)]
        if same:
            same[0].append((x, y, w))
        else:
            groups.append([(x, y, w)])
    return groups


def _pair_around_one_eye(grey: np.ndarray, eye: tuple[float, float, float], face_w: float,
                         pattern: np.ndarray) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The eye pair (image-left first) around the one eye (x, y, width) the eye cascade found: its iris
    in a window of its width, and the best iris candidate :data:`PARTNER_REACH` of the face box's width
    to either side of it, weighed by how level the two are; None where a window leaves the picture
    too far to hold an eye. Not limited to the face box: on a turned head the box holds the near eye
    in its middle and the far one at its edge."""
    ph, pw = pattern.shape
    cx, cy, cw = eye
    own = _iris_candidates(grey, (cx - cw / 2, cy - cw / 3, cx + cw / 2, cy + cw / 3), pattern, 2)
    if not own:
        return None
    ax, ay, _ = own[0]
    lo, hi = PARTNER_REACH[0] * face_w, PARTNER_REACH[1] * face_w
    level = PAIR_LEVEL_SIGMA * face_w
    best, partner = -1.0, None
    for side in (-1.0, 1.0):
        x0, x1 = sorted((ax + side * lo, ax + side * hi))
        window = (x0 - pw / 2, ay - level - ph / 2, x1 + pw / 2, ay + level + ph / 2)
        for bx, by, score in _iris_candidates(grey, window, pattern, 4) or []:
            score *= float(np.exp(-0.5 * ((by - ay) / level) ** 2))
            if lo <= abs(bx - ax) <= hi and score > best:
                best, partner = score, (bx, by)
    if partner is None:
        return None
    return ((ax, ay), partner) if ax < partner[0] else (partner, (ax, ay))


def eyes_by_cascade(grey: np.ndarray, face: np.ndarray) -> np.ndarray:
    """The eyes OpenCV's Haar eye cascade finds in the upper part of a face box (x, y, w, h).

    Returns
    -------
    (K, 3) float array
        Each eye's centre x, y and its width, in ``grey``'s pixels.
    """
    x, y, w, h = (float(v) for v in face)
    x0, x1 = int(max(x, 0)), int(min(x + w, grey.shape[1]))
    y0, y1 = int(max(y + 0.15 * h, 0)), int(min(y + 0.6 * h, grey.shape[0]))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return np.zeros((0, 3))
    k = max(1.0, EYE_CASCADE_FACE_PX / w)
    band = grey[y0:y1, x0:x1]
    if k > 1:
        band = cv2.resize(band, None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)
    lo, hi = max(int(0.12 * w * k), 20), max(int(0.4 * w * k), 21)
    eyes = _cascade("haarcascade_eye.xml").detectMultiScale(band, 1.05, 3, minSize=(lo, lo), maxSize=(hi, hi))
    if len(eyes) == 0:
        return np.zeros((0, 3))
    e = np.asarray(eyes, float) / k
    return np.column_stack([e[:, 0] + e[:, 2] / 2 + x0, e[:, 1] + e[:, 3] / 2 + y0, e[:, 2]])


def faces_from_eye_pairs(grey: np.ndarray, full_size: bool = True) -> list[tuple[np.ndarray, np.ndarray]]:
    """Face boxes (x, y, w, h), float (4,) each, around the pairs of eyes the eye cascade finds in the
    whole picture at :data:`EYE_PAIR_HEIGHT` (see there), or (``full_size``) at its own size where no
    pair is found there, with the pair (2, 3) (each eye's centre x, y and width, as
    :func:`eyes_by_cascade` gives them): each box is the face a Haar box would be, its pupils
    :data:`PAIR_SEPARATION` of its width apart in the middle of its eye band (:func:`eye_regions`),
    biggest pair first.

    Halved, a thick glasses frame's eye is often lost in its rim (the rendered face in thick
    rectangular glasses: one eye of two at 240 rows, both at 480)."""
    scale = min(1.0, EYE_PAIR_HEIGHT / grey.shape[0])
    small = grey if scale == 1.0 else cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    boxes = _pairs_of_eyes(_cascade("haarcascade_eye.xml").detectMultiScale(small, 1.1, 3, minSize=(12, 12)),
                           scale)
    if not boxes and scale < 1.0 and full_size:
        boxes = _pairs_of_eyes(_cascade("haarcascade_eye.xml").detectMultiScale(
            grey, 1.1, 3, minSize=(EYE_PAIR_FULL_MIN_PX, EYE_PAIR_FULL_MIN_PX)), 1.0)
    return boxes


def _pairs_of_eyes(seen: np.ndarray, scale: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`faces_from_eye_pairs` of the eye cascade's detections ``seen`` (K, 4), found in the picture
    scaled by ``scale``."""
    if len(seen) < 2:
        return []
    e = np.asarray(seen, float) / scale
    eyes = sorted((x + w / 2, y + h / 2, w) for x, y, w, h in e)
    boxes = []
    for i, a in enumerate(eyes):
        for b in eyes[i + 1:]:
            box = _box_about_eyes(a, b)
            if box is not None:
                boxes.append((box, np.array([a, b])))
    return sorted(boxes, key=lambda f: -float(f[0][2]))


def _box_about_eyes(a: tuple[float, float, float], b: tuple[float, float, float]) -> np.ndarray | None:
    """The face box (4,) float (x, y, w, h) a Haar box would be around two eyes (x, y, width each; ``a``
    on the image's left), its pupils :data:`PAIR_SEPARATION` of its width apart in the middle of its eye
    band (:func:`eye_regions`: 0.26-0.54 of its height); None when the two are not a pair (sizes within
    :data:`EYE_PAIR_SIZES`, :data:`EYE_PAIR_APART` of their size apart, level within
    :data:`PAIR_LEVEL_SIGMA` of the box)."""
    (ax, ay, aw), (bx, by, bw) = a, b
    size, apart = 0.5 * (aw + bw), bx - ax
    face_w = apart / PAIR_SEPARATION
    if not (max(aw, bw) <= EYE_PAIR_SIZES * min(aw, bw)
            and EYE_PAIR_APART[0] * size <= apart <= EYE_PAIR_APART[1] * size
            and abs(by - ay) <= PAIR_LEVEL_SIGMA * face_w):
        return None
    middle = ((ax + bx) / 2, (ay + by) / 2)
    return np.array([middle[0] - face_w / 2, middle[1] - 0.4 * face_w, face_w, face_w])


def locate_pupil_seed(eye: np.ndarray, threshold: float) -> tuple[float, float]:
    """Step 4, the seed's P: the row and the column with the most pixels darker than ``threshold``
    (coordinates within ``eye``)."""
    on = eye <= threshold
    return float(np.argmax(on.sum(axis=0))), float(np.argmax(on.sum(axis=1)))


def _subpixel_peak(profile: np.ndarray) -> tuple[float, float]:
    """Centroid of the profile around its maximum (the peak's mass above half its height)."""
    k = int(np.argmax(profile))
    peak = profile[k]
    if peak <= 0:
        return float(k), 0.0
    values, half = profile.tolist(), peak / 2          # Python floats: the walk below is element-wise
    lo = k
    while lo > 0 and values[lo - 1] >= half:
        lo -= 1
    hi = k
    while hi < len(values) - 1 and values[hi + 1] >= half:
        hi += 1
    idx = np.arange(lo, hi + 1)
    w = profile[lo:hi + 1]
    return float((idx * w).sum() / w.sum()), float(peak)


@functools.lru_cache(maxsize=64)
def _box_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(yy, xx) pixel coordinates of an (h, w) eye box and :func:`locate_pupil`'s weight towards its
    middle, made once per box size (read-only)."""
    yy, xx = np.mgrid[0:h, 0:w]
    centre_weight = np.exp(-(((xx - w / 2) / (0.35 * w)) ** 2 + ((yy - h / 2) / (0.45 * h)) ** 2))
    for a in (yy, xx, centre_weight):
        a.setflags(write=False)
    return yy, xx, centre_weight


def _percentile(ordered: np.ndarray, q: float):
    """``np.percentile(values, q)`` (linear, NumPy's own arithmetic) from the values sorted once
    (``ordered``, 1-D): a few order statistics of one array without sorting it again for each."""
    n = ordered.size
    v = (np.float64(q) / 100) * (n - 1)
    lo = int(np.floor(v))
    t = v - lo
    a, b = ordered[lo], ordered[min(lo + 1, n - 1)]
    diff = b - a
    return b - diff * (1 - t) if t >= 0.5 else a + diff * t


def _median(ordered: np.ndarray):
    """``np.median(values)`` from the values sorted once (``ordered``, 1-D)."""
    n = ordered.size
    return ordered[n // 2] if n % 2 else np.mean(ordered[n // 2 - 1:n // 2 + 1])


def locate_pupil(eye: np.ndarray) -> tuple[float, float, float, bool, float]:
    """Our step 4: adaptive threshold, the pupil's own blob, sub-pixel projection peaks, confidence, blink.

    The threshold is a percentile of this eye's intensities (so lighting and skin tone do not matter);
    of the dark blobs, the one with the most darkness near the middle of the eye box is the pupil and
    iris (eyebrows, lashes and glasses frames lie at the box's edges); its darkness-weighted row and
    column projections give sub-pixel peaks.

    Parameters
    ----------
    eye : (h, w) grey eye box

    Returns
    -------
    x, y : float (within the box; the darkest blob's place even when the eye looks closed, NaN when
    there is none), confidence in [0, 1], closed : bool, and the
    pupil-and-iris blob's contrast against the eye box (high for an iris, low for a shadow or a lid)
    """
    e = cv2.GaussianBlur(eye.astype(np.float32), (3, 3), 0)
    h, w = e.shape
    # A grey closing removes dark structures thinner than the kernel: lashes, lid lines and glasses
    # frames go, the iris and pupil (a dark disc a quarter of the eye wide) stay.
    k = max(3, int(round(0.07 * w)) | 1)
    # A grey opening first removes small bright spots: the light's glint on the cornea, which sits on
    # or beside the pupil and would push a dark blob's centre away from it.
    g = max(3, int(round(0.1 * w)) | 1)
    e = cv2.morphologyEx(e, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (g, g)))
    e = cv2.morphologyEx(e, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    ordered = np.sort(e, axis=None)          # one sort for the three order statistics below
    lo, median, darkest = (_percentile(ordered, DARK_PERCENTILE), _median(ordered),
                           _percentile(ordered, 6.0))
    contrast = (median - lo) / (median + 1e-6)
    on = (e <= lo).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(on, connectivity=8)
    if n <= 1:
        return float("nan"), float("nan"), 0.0, True, 0.0
    darkness = np.maximum(lo - e + 1.0, 0) * on
    yy, xx, centre_weight = _box_grid(h, w)
    mass = np.bincount(labels.ravel(), weights=(darkness * centre_weight).ravel(), minlength=n)
    mass[0] = 0
    k = int(np.argmax(mass))
    weight = darkness * (labels == k)
    x, _ = _subpixel_peak(weight.sum(axis=0))
    y, _ = _subpixel_peak(weight.sum(axis=1))
    # Lashes and the lid's shadow touch the iris from above: re-centre on the darkness within an
    # iris-sized disc (a few mean-shift steps).
    radius = 0.2 * w
    dark = np.maximum(darkest - e, 0)
    for _ in range(4):
        # Only the disc's bounding rows and columns: the rest is outside it.
        r0, r1 = max(int(np.floor(y - radius)), 0), min(int(np.ceil(y + radius)) + 1, h)
        c0, c1 = max(int(np.floor(x - radius)), 0), min(int(np.ceil(x + radius)) + 1, w)
        wx, wy = xx[r0:r1, c0:c1], yy[r0:r1, c0:c1]
        disc = ((wx - x) ** 2 + (wy - y) ** 2 <= radius ** 2) * dark[r0:r1, c0:c1]
        total = disc.sum()
        if total <= 0:
            break
        moved = float((disc * wx).sum() / total), float((disc * wy).sum() / total)
        if moved == (x, y):         # a fixed point: the steps left would change nothing
            break
        x, y = moved
    bw, bh = stats[k, cv2.CC_STAT_WIDTH], stats[k, cv2.CC_STAT_HEIGHT]
    roundness = min(bw, bh) / max(bw, bh, 1)
    # An open eye shows a dark, compact, roundish blob; a closed one a thin line of lashes, or nothing.
    closed = contrast < 0.12 or roundness < 0.3 or bh < 0.2 * h
    confidence = float(np.clip(contrast / 0.6, 0, 1) * np.clip(roundness / 0.7, 0, 1))
    # How dark the blob is against the eye: high for an iris, low for a shadow or a closed lid.
    openness = float((median - e[labels == k].mean()) / max(median, 1.0))
    return x, y, confidence, bool(closed), openness


def _locate_pupil_at_least(eye: np.ndarray, width: int) -> tuple[float, float, float, bool, float]:
    """:func:`locate_pupil` on the eye box scaled up to at least ``width`` pixels across (a small face's
    eye is a dozen pixels wide, where the smallest smoothing and morphology kernels would wipe out the
    iris); the position in the box's own pixels."""
    h, w = eye.shape[:2]
    if w >= width or w == 0 or h == 0:
        return locate_pupil(eye)
    k = width / w
    x, y, c, shut, o = locate_pupil(cv2.resize(eye, (width, max(1, int(round(h * k)))),
                                               interpolation=cv2.INTER_CUBIC))
    return (x + 0.5) / k - 0.5, (y + 0.5) / k - 0.5, c, shut, o


@dataclass(frozen=True, slots=True)
class PupilResult:
    """One frame. Left and right are the subject's own (the left eye is on the image's right).

    Attributes
    ----------
    left_px, right_px : (2,) float arrays, NaN when lost or closed
    gaze_left_deg, gaze_right_deg : (2,) (yaw positive to the subject's left, pitch positive down)
    blink : bool
    confidence : (2,) left, right
    face : (4,) face box or NaN
    """

    left_px: np.ndarray
    right_px: np.ndarray
    gaze_left_deg: np.ndarray
    gaze_right_deg: np.ndarray
    blink: bool
    confidence: np.ndarray
    face: np.ndarray


#: Template searches (:func:`_best_match`) whose template is at least this wide (pixels) and whose
#: search leaves more than COARSE_MIN_SHIFT_PX of play each way run at half resolution first.
COARSE_MIN_TEMPLATE_PX, COARSE_MIN_SHIFT_PX = 48, 6


def _best_match(window: np.ndarray, template: np.ndarray, mask: np.ndarray | None = None):
    """Where ``template`` best matches ``window`` (``cv2.TM_CCOEFF_NORMED``, optionally masked), coarse
    to fine: a large template over a wide search is matched at half resolution first, then at full
    resolution within a pixel or two of that place.

    Parameters
    ----------
    window, template : (H, W), (h, w) float32 arrays
    mask : (h, w) float32 array, optional

    Returns
    -------
    best : float
        The correlation at the best place (-1 where nothing could be matched).
    mx, my : int
        The best place (the template's top-left corner in ``window``).
    score : (k, l) float32 array
        Full-resolution scores around it, ``score[y - oy, x - ox]`` for place (x, y).
    ox, oy : int
    """
    (H, W), (h, w) = window.shape, template.shape
    ox = oy = 0
    if w >= COARSE_MIN_TEMPLATE_PX and min(W - w, H - h) > 2 * COARSE_MIN_SHIFT_PX:
        half = lambda a: cv2.resize(a, (a.shape[1] // 2, a.shape[0] // 2), interpolation=cv2.INTER_AREA)
        small_mask = None if mask is None else (half(mask) > 0.5).astype(np.float32)
        coarse = cv2.matchTemplate(half(window), half(template), cv2.TM_CCOEFF_NORMED, mask=small_mask)
        coarse[~np.isfinite(coarse)] = -1.0
        _, _, _, (cx, cy) = cv2.minMaxLoc(coarse)
        # A half-resolution place c stands for full-resolution places 2c and 2c + 1, give or take one.
        ox, oy = max(2 * cx - 1, 0), max(2 * cy - 1, 0)
        score = _ncc_near(window[oy:oy + h + 3, ox:ox + w + 3], template, mask)
    else:
        score = cv2.matchTemplate(window, template, cv2.TM_CCOEFF_NORMED, mask=mask)
    score[~np.isfinite(score)] = -1.0
    _, best, _, (mx, my) = cv2.minMaxLoc(score)
    return float(best), mx + ox, my + oy, score, ox, oy


def _ncc_near(window: np.ndarray, template: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """``TM_CCOEFF_NORMED`` (masked: over the mask's pixels) at the few places of a small search,
    directly: OpenCV's masked matching costs the same whatever the search, a millisecond here."""
    h, w = template.shape
    views = np.lib.stride_tricks.sliding_window_view(window, (h, w))        # (k, l, h, w)
    m = np.ones_like(template) if mask is None else (mask > 0).astype(np.float32)
    n = float(m.sum())
    t = (template - (template * m).sum() / n) * m
    num = np.einsum("ijkl,kl->ij", views, t)
    s1 = np.einsum("ijkl,kl->ij", views, m)
    s2 = np.einsum("ijkl,kl->ij", np.lib.stride_tricks.sliding_window_view(window * window, (h, w)), m)
    var = np.maximum(s2 - s1 * s1 / n, 0.0) * float((t * t).sum())
    return (num / np.sqrt(var + 1e-12)).astype(np.float32)


class PupilTracker:
    """Pupils, blinks and gaze through a sequence (temporal state: the face box and the neutral gaze).

    Parameters
    ----------
    neutral_frames : int
        Frames (with open eyes) at the start that define looking at the camera.
    seed_method : bool
        Use the seed's plain threshold and row/column maxima instead of our step 4.
    """

    def __init__(self, neutral_frames: int = 10, seed_method: bool = False):
        self.neutral_frames = neutral_frames
        self.seed_method = seed_method
        self._frame = -1
        self.haar_full = 0            # searches of the whole frame with the frontal cascade
        self.haar_local = 0           # ... near the last face
        self.haar_profile = 0         # ... of the whole frame with the profile cascade
        self._roll = 0.0              # the frame is turned by this (degrees) for the face followed
        self._faceless = 0            # frames in a row without a face
        self._width_hint: float | None = None
        # The eyes the eye cascade found in this frame's face boxes, by box (see _evidence).
        self._eyes_in_boxes: dict[tuple, np.ndarray] = {}
        self._seeks_opinions = not seed_method       # a tracker giving a second opinion asks for none
        # While a small face just found is checked (SECOND_OPINIONS): the frames left, and where each
        # opinion that disagreed put the eyes against the followed ones ((4,) in eye distances).
        self._opinions: tuple[int, list[np.ndarray]] | None = None
        self._shot: np.ndarray | None = None    # the last frame's shot_thumbnail
        self._calls = 0
        self.cuts: list[int] = []     # the frames (counted from the first this tracker saw) that began a shot
        self._start_over()

    @property
    def calibrated(self) -> bool:
        """Whether the neutral gaze and the performer's open eyes are known (learnt from the first frames
        with the eyes seen open, then kept)."""
        return (self._neutral_offset is not None and self._anchor_rel is not None
                and self._white_ref is not None)

    def forget_face(self) -> None:
        """Forget where the face and eyes are, keep what was learnt from them: the next frame finds the
        face afresh, measured against the same neutral (a chunk of a long take, calibrated on the take's
        first frames). For up to :data:`WIDTH_HINT_FRAMES` frames only a face of about the neutral
        face's size is taken (Haar also finds an eye and a brow of a turned head as a face)."""
        self._forget_following()
        self._width_hint = self._neutral_width
        self._hint_frames = 0
        self._scale_measured = False        # the face's size is measured afresh, not followed
        self._shot = None                   # the next frame is no cut from the frames before

    def _forget_following(self) -> None:
        self._box: np.ndarray | None = None            # smoothed face box (x, y, w, h)
        self._last_eyes: np.ndarray | None = None       # (2, 2) image-left, image-right eye last seen open
        self._eyes_age = 0                               # frames since the eyes were last followed
        self._eye_velocity = np.zeros((2, 2))            # pixels a frame, while followed
        self._band: np.ndarray | None = None              # both eyes' surroundings when last followed
        self._band_origin: np.ndarray | None = None
        self._band_mask: np.ndarray | None = None
        self._expected: np.ndarray | None = None          # (2, 2) this frame's predicted eyes, following
        self._band_found = False                          # the band was found again in this frame
        self._carried: np.ndarray | None = None           # (2, 2) the eyes in the last frame, if known
        self._recent_whites: deque[float] = deque(maxlen=RECENT_WHITES)   # the last open frames' whites
        self._acquiring = True                           # this frame's eye boxes come from find_eye_pair
        self._box_eyes: np.ndarray | None = None         # the eyes' mean when the face box was last moved
        self._box_by_eyes = False                        # the box was put around a pair of eyes
        self._seen_before: tuple[int, np.ndarray, np.ndarray] | None = None   # frame, box, cascade eyes
        self._blinked = 0                                # frames in a row called a blink
        self._last_look: tuple[int, np.ndarray | None] | None = None   # frame, eyes (2, 2): last near look
        self._misses = 0

    def _start_over(self) -> None:
        """Forget the face and everything learnt from it (the neutral gaze, the performer's open eyes)."""
        self._forget_following()
        self._width_hint = None                           # the face's expected width, after forget_face
        self._hint_frames = 0
        self._neutral: list[np.ndarray] = []           # pupil offsets in face-box units
        self._neutral_offset: np.ndarray | None = None
        self._openness: list[list[float]] = []
        self._open_ref: list[float] | None = None
        self._confidences: list[list[float]] = []
        self._whites: list[float] = []
        self._white_ref: float | None = None
        self._conf_ref: list[float] | None = None
        self._widths: list[float] = []
        self._neutral_width: float | None = None
        self._neutral_separation: float | None = None    # the pupils' distance apart at neutral
        self._scale = 1.0                                 # the face's size over its neutral size
        self._scale_measured = False                      # whether _scale was measured (then followed)
        self._patch: np.ndarray | None = None           # brows and nose bridge, from the first frame
        self._patch_origin: np.ndarray | None = None
        self._anchor_rels: list[np.ndarray] = []           # the anchor in face-box units, neutral frames
        self._anchor_rel: np.ndarray | None = None

    def _box_follows_eyes(self) -> bool:
        """Move the face box with the eyes while they are followed (or carried by the band around them);
        False when they are not."""
        if (self._box is not None and self._box_by_eyes and self._box_eyes is None
                and self._carried is not None):
            # A box put around a pair of eyes (Haar's face cascade does not find that face): it moves
            # with them from the first frame they are followed, Haar's looks near it failing.
            self._box_eyes = self._carried.mean(axis=0)
        if self._box is None or self._carried is None or self._box_eyes is None:
            return False
        self._box = self._box + np.r_[self._carried.mean(axis=0) - self._box_eyes, 0, 0]
        self._box_eyes = self._carried.mean(axis=0)
        return True

    def _eyes_spread_since(self, look: tuple[int, np.ndarray | None] | None) -> float:
        """How many times farther apart the followed eyes are now than at ``look`` (the frame and eyes of
        a look near the box); 1 when either is unknown."""
        if look is None or look[1] is None or self._carried is None:
            return 1.0
        then = float(np.linalg.norm(look[1][1] - look[1][0]))
        now = float(np.linalg.norm(self._carried[1] - self._carried[0]))
        return now / then if then > 0 and now > 0 else 1.0

    def _held_still(self) -> bool:
        """Whether each followed eye has stayed where it was at the last look near the box, and that look
        was less than :data:`HAAR_EVERY_STILL` frames ago (each eye, not their middle: a face that comes
        nearer or leans keeps its middle and grows, which the next look must see while it is within
        :data:`NEAR_SIZE`)."""
        if self._box is None or self._carried is None or self._last_look is None:
            return False
        frame, eyes = self._last_look
        return (eyes is not None and self._frame - frame < HAAR_EVERY_STILL
                and float(np.abs(self._carried - eyes).max()) < STILL_OF_FACE * self._box[2])

    def _larger_face(self, grey: np.ndarray) -> np.ndarray | None:
        """A face :data:`LARGER_FACE_SIZE` times the box's size around it that holds the box's centre and
        looks more like two eyes than the box does, or None."""
        assert self._box is not None, "called while a face is followed"
        x, y, w, h = self._box
        lo, hi = LARGER_FACE_SIZE
        pad = hi * w
        x0, y0 = int(max(0, x + w / 2 - pad)), int(max(0, y + h / 2 - pad))
        x1, y1 = int(min(grey.shape[1], x + w / 2 + pad)), int(min(grey.shape[0], y + h / 2 + pad))
        if min(x1 - x0, y1 - y0) < lo * w:
            return None
        self.haar_local += 1
        centre = np.array([x + w / 2, y + h / 2])
        own: float | None = None
        for f in detect_faces(grey[y0:y1, x0:x1], min_size=int(lo * w), max_size=int(hi * w)):
            f = f.astype(np.float64) + [x0, y0, 0, 0]
            if not np.all((f[:2] <= centre) & (centre <= f[:2] + f[2:])):
                continue
            own = _eyes_score(grey, self._box) if own is None else own
            if _eyes_score(grey, f) > own:
                return f
        return None

    def _face(self, grey: np.ndarray, profile_only: bool = False) -> np.ndarray | None:
        self._frame += 1
        self._eyes_in_boxes = {}
        if self._box is not None and self._frame % LARGER_FACE_EVERY == 0:
            larger = self._larger_face(grey)
            if larger is not None:
                self._start_over()
                self._box = larger
                return self._box
        if (self._box is not None and (self._frame % HAAR_EVERY or self._held_still())
                and self._box_follows_eyes()):
            return self._box            # between two looks (Haar costs 1-4 ms a look)
        if self._box is not None:
            # The eyes much farther apart than at the last look: the face came nearer, and may have
            # outgrown the sizes a look allows for.
            grown = self._eyes_spread_since(self._last_look)
            nearer = grown if grown > 1.0 + FACE_ZOOM_SEEN else 1.0
            self._last_look = (self._frame, None if self._carried is None else self._carried.copy())
            x, y, w, h = self._box
            pad = NEAR_PAD * w
            x0, y0 = int(max(0, x - pad)), int(max(0, y - pad))
            x1, y1 = int(min(grey.shape[1], x + w + pad)), int(min(grey.shape[0], y + h + pad))
            self.haar_local += 1
            near = detect_faces(grey[y0:y1, x0:x1], min_size=int(NEAR_SIZE[0] * w),
                                max_size=int(NEAR_SIZE[1] * w * nearer) + 1)
            if len(near):
                f = near[0].astype(np.float64) + [x0, y0, 0, 0]
                # The box jitters by a pixel or two, and Haar's size by its scale step: smoothed, unless
                # the face came nearer and was found larger (smoothed, a face coming nearer outgrew the
                # box, which then missed it in the looks that followed).
                outgrown = nearer > 1.0 and f[2] > (1.0 + FACE_ZOOM_SEEN) * w
                self._box = f if outgrown else 0.6 * self._box + 0.4 * f
                self._misses = 0
                self._box_eyes = None if self._carried is None else self._carried.mean(axis=0)
                return self._box
            # A face is not gone because one detection failed (a hand, a marker, a turn, closed eyes):
            # while the eyes are still followed, the box moves with them; else it waits a few frames
            # before the whole frame is searched again.
            if self._box_follows_eyes():
                return self._box
            self._misses += 1
            if self._misses <= MAX_MISSES:
                return self._box
        if self._box is None and self._skips_whole_search(self._faceless):
            return None         # long without a face: the whole frame is searched every few frames
        detected, paired = self._whole_frame_candidates(grey, profile_only)
        self._box_by_eyes = False
        if not len(detected):
            self._box = None
            return None
        faces: list[np.ndarray] = list(detected)
        if self._box is None and self._width_hint is not None:
            hint = self._width_hint
            faces = [f for f in faces if FACE_SIZE_CHANGE[0] * hint <= f[2] <= FACE_SIZE_CHANGE[1] * hint]
            self._hint_frames += 1
            if not faces and self._hint_frames < WIDTH_HINT_FRAMES:
                return None
            faces = faces or list(detected)
            self._width_hint = None
        if self._box is not None:       # of several candidates, the one nearest the last face
            # A face does not shrink or grow by half between two looks: a box that does is something
            # in the background.
            w = self._box[2]
            faces = [f for f in faces if FACE_SIZE_CHANGE[0] * w <= f[2] <= FACE_SIZE_CHANGE[1] * w]
            if not faces:
                self._box = None
                return None
            centre = self._box[:2] + self._box[2:] / 2
            faces.sort(key=lambda f: float(np.linalg.norm(f[:2] + f[2:] / 2 - centre)))
        elif len(faces) > 1:
            # Else the largest of those whose eye bands look about as much like two eyes as the best
            # one's: a patterned background holds eye-like pairs as well as a face does, rarely as large
            # as the performer's.
            # A large face sure to have eyes (as a search of the whole frame takes one alone) is among them.
            evidence = [self._evidence(grey, f) for f in faces]
            large = LARGE_FACE_OF_HEIGHT * grey.shape[0]
            close = [f for f, e in zip(faces, evidence) if e >= max(evidence) - FACE_EVIDENCE_TIE
                     or (f[2] >= large and e >= SURE_FACE_EVIDENCE)]
            faces = [max(close, key=lambda f: float(f[2] * f[3]))]
        self._box = faces[0].astype(np.float64)
        self._box_by_eyes = any(np.array_equal(faces[0], f) for f in paired)
        if self._box_by_eyes:
            self._box_eyes = None
        self._misses = 0
        return self._box

    def _eye_pair(self, grey: np.ndarray, face: np.ndarray, eye_w: float) -> list[tuple[int, int, int, int]]:
        """:func:`find_eye_pair` in a box of this frame, with the eyes the eye cascade finds in it (looked
        for once a frame and kept, :meth:`_cascade_eyes`: they also vouch for a weak pupil in
        :meth:`_track`)."""
        seen = self._eyes_in_boxes.get(tuple(face))
        if seen is None and self._seen_before is not None and self._seen_before[0] == self._frame - 1:
            # The eyes the cascade found in the frame before, where they were seen after a blink (35 ms a
            # look at 640x480), moved with the box: they only choose the pair among this frame's irises.
            _, before, eyes = self._seen_before
            seen = eyes + np.r_[face[:2] - before[:2], 0.0]
            self._eyes_in_boxes[tuple(face)] = seen
        if seen is None:
            seen = self._cascade_eyes(grey, face)
        return find_eye_pair(grey, face, eye_w, seen=seen)

    def _cascade_eyes(self, grey: np.ndarray, face: np.ndarray) -> np.ndarray:
        """:func:`eyes_by_cascade` in a box of this frame, looked for once a frame (the eye cascade is
        40-50 ms on a 255 px face) and kept for the eye search should the box be chosen."""
        key = tuple(face)
        if key not in self._eyes_in_boxes:
            self._eyes_in_boxes[key] = eyes_by_cascade(grey, face)
        return self._eyes_in_boxes[key]

    def _cascade_sees(self, face: np.ndarray, point: np.ndarray) -> bool:
        """Whether the eye cascade, where it was looked for in this box in this frame already (it is not
        looked for here), found an eye at ``point`` (2,) (:func:`_near_cascade_eye`)."""
        seen = self._eyes_in_boxes.get(tuple(face))
        return (seen is not None and bool(np.isfinite(point).all())
                and _near_cascade_eye(float(point[0]), float(point[1]), seen))

    def _whole_frame_candidates(self, grey: np.ndarray, profile_only: bool = False
                                ) -> tuple[np.ndarray, list[np.ndarray]]:
        """The face boxes (K, 4) a search of the whole frame finds, and those of them not found by the
        frontal cascade (put around a pair of eyes, or a profile's), which move with the eyes;
        ``profile_only``: only the profile's (this frame's frontal and eye-pair searches found nothing)."""
        paired: list[np.ndarray] = []
        if profile_only:
            detected = np.zeros((0, 4))
        else:
            self.haar_full += 1
            detected = self._whole_frame_faces(grey)
            if self._box is None and not self.seed_method and not self._large_sure_face(grey, detected):
                full_size = self._faceless % FULL_SIZE_PAIRS_EVERY == 0
                for box, eyes in faces_from_eye_pairs(grey, full_size):
                    # The pair is the eye cascade's eyes in that box: the eye search and the evidence use it.
                    self._eyes_in_boxes[tuple(box)] = eyes
                    if self._evidence(grey, box) >= SURE_FACE_EVIDENCE:
                        paired.append(box)
                if paired:
                    detected = np.array(list(detected) + paired)
        if (self._box is None and not self.seed_method and (len(detected) or profile_only)
                and not self._large_sure_face(grey, detected)):
            # No large face with eyes: the performer's head may be turned and a small "face" in the
            # background found instead (where none is found at all, the frame is first searched for a
            # rolled face: :meth:`__call__`). Not where the frontal cascade found the face (a box of about
            # its size): its box is the better one there.
            self.haar_profile += 1
            turned = [self._about_cascade_pair(grey, b) for b in faces_in_profile(grey)
                      if not any(_overlaps(b, f) and f[2] >= FACE_SIZE_CHANGE[0] * b[2] for f in detected)]
            turned = [b for b in turned if self._evidence(grey, b) >= PROFILE_MIN_EVIDENCE]
            paired += turned
            if turned:
                detected = np.array(list(detected) + turned)
        return detected, paired

    def _large_sure_face(self, grey: np.ndarray, faces: np.ndarray) -> bool:
        """Whether any of the boxes (K, 4) is a large face (:data:`LARGE_FACE_OF_HEIGHT`) with
        :data:`SURE_FACE_EVIDENCE`: a small one may be a "face" in the background."""
        large = LARGE_FACE_OF_HEIGHT * grey.shape[0]
        return any(f[2] >= large and self._evidence(grey, f) >= SURE_FACE_EVIDENCE for f in faces)

    def _about_cascade_pair(self, grey: np.ndarray, face: np.ndarray) -> np.ndarray:
        """A face box (4,) placed about the pair of eyes the eye cascade finds in ``face`` (its two
        groups of detections: :func:`_box_about_eyes`), else ``face``: a box only approximately placed
        (a profile's) is sized by the eyes, whose pair the eye search then takes."""
        seen = self._cascade_eyes(grey, face)
        groups = _left_to_right(_cascade_eye_groups(seen))
        if len(groups) != 2:
            return face
        a, b = (tuple(float(v) for v in np.mean(g, axis=0)) for g in groups)
        box = _box_about_eyes(a, b)    # type: ignore[arg-type]
        if box is None:
            return face
        self._eyes_in_boxes[tuple(box)] = seen
        return box

    def _evidence(self, grey: np.ndarray, face: np.ndarray) -> float:
        """:func:`_face_evidence` of a box of this frame (its cascade eyes: :meth:`_cascade_eyes`)."""
        return _face_evidence(grey, face, self._cascade_eyes(grey, face))

    def _whole_frame_faces(self, grey: np.ndarray) -> np.ndarray:
        """The faces (K, 4) of a search of the whole frame, largest first: about the last face's size
        while one is followed (the only ones :meth:`_face` would keep); else, unless the frames before
        were searched without a face, first those at least :data:`LARGE_FACE_OF_HEIGHT` of the frame's
        height, taken alone when one of them has :data:`SURE_FACE_EVIDENCE` (the cascade's small
        windows are most of a search's cost); else all (a search split by size groups the cascade's
        windows differently where the two meet: a face at the limit is lost)."""
        if self._box is not None:
            w = float(self._box[2])
            return detect_faces(grey, min_size=max(HAAR_MIN_FACE_PX, int(FACE_SIZE_CHANGE[0] * w)),
                                max_size=int(FACE_SIZE_CHANGE[1] * w) + 1)
        large = int(LARGE_FACE_OF_HEIGHT * grey.shape[0])
        if large > HAAR_MIN_FACE_PX and self._faceless == 0:
            faces = detect_faces(grey, min_size=large)
            if any(self._evidence(grey, f) >= SURE_FACE_EVIDENCE for f in faces):
                return faces
        return detect_faces(grey)

    def _eye_boxes(self, grey: np.ndarray, face: np.ndarray) -> tuple[list[tuple[int, int, int, int]], bool]:
        """The two eye boxes (image-left eye first), each centred on the iris that
        :func:`eye_centre_by_gradients` finds: in the halves of the eye band until the eyes are known
        (and again after :data:`REACQUIRE_EYES_AFTER` frames without them), else in a window around
        where each was last seen open. Not moved with the face box: Haar's box on a turning head jumps
        by a sixth of its size between frames, the eyes do not.

        And whether the boxes were placed the short way instead, where the band around the eyes puts
        them without the search (while that band is found again and the eyes move slowly;
        :data:`QUICK_REACH`): the caller searches when their pupils do not hold."""
        eye_w = self._eye_width(face)
        last = self._predicted_eyes(grey, eye_w)
        following = (last is not None and not self.seed_method and self._eyes_age <= REACQUIRE_EYES_AFTER
                     and _within(last, face, FOLLOWED_OUTSIDE_BOX))
        self._acquiring = not following and not self.seed_method
        self._expected = last if following else None
        if self._acquiring:
            return self._eye_pair(grey, face, eye_w), False
        if (following and self._band_found and self._conf_ref is not None
                and float(np.abs(self._eye_velocity).max()) <= QUICK_MAX_SPEED * eye_w):
            assert last is not None
            pw, ph = max(8, int(round(eye_w))), max(4, int(round(eye_w / 2)))
            return [(int(round(cx - pw / 2)), int(round(cy - ph / 2)), pw, ph) for cx, cy in last], True
        return self._searched_boxes(grey, face, last, following), False

    @staticmethod
    def _skips_whole_search(faceless: int) -> bool:
        """Whether a frame after ``faceless`` frames in a row without a face skips the search of the whole
        frame (:data:`FACELESS_FRAMES`, :data:`FACELESS_SEARCH_EVERY`)."""
        return faceless >= FACELESS_FRAMES and bool(faceless % FACELESS_SEARCH_EVERY)

    def _eye_width(self, face: np.ndarray) -> float:
        """An eye's width (pixels): :data:`EYE_WIDTH_OF_FACE` of the performer's neutral face width at the
        face's present size (:attr:`_scale`) once known, else of this face box's."""
        if self._neutral_width:
            return EYE_WIDTH_OF_FACE * self._neutral_width * self._scale
        return EYE_WIDTH_OF_FACE * float(face[2])

    def _searched_boxes(self, grey: np.ndarray, face: np.ndarray, last: np.ndarray | None,
                        following: bool) -> list[tuple[int, int, int, int]]:
        """The eye boxes centred on the irises the gradient search finds around ``last`` (the predicted
        eyes, followed) or in the halves of the eye band."""
        face_w = self._neutral_width or face[2]
        eye_w = self._eye_width(face)
        regions: list[tuple[int, int, int, int]] | tuple[tuple[int, int, int, int], ...]
        if last is not None and following:
            rw, rh = FOLLOW_WINDOW[0] * eye_w, FOLLOW_WINDOW[1] * eye_w
            regions = [(int(round(cx - rw / 2)), int(round(cy - rh / 2)), int(round(rw)), int(round(rh)))
                       for cx, cy in last]
        else:                           # the seed's own steps: each half of the eye band
            regions = eye_regions(face)
        boxes = [match_eye(grey, region, eye_w, "sad" if self.seed_method else "gradients",
                           width=int(round(GRADIENT_WIDTH * FOLLOW_WINDOW[0] / 1.3)) if following
                           else GRADIENT_WIDTH)
                 for region in regions]
        if last is not None and following:
            # An eye moves little between frames; an iris found far from where it was is something else
            # (a brow, a marker) while the lid is down: look where the eye was.
            for i, ((cx, cy), (bx, by, bw, bh)) in enumerate(zip(last, boxes)):
                if np.hypot(bx + bw / 2 - cx, by + bh / 2 - cy) > MAX_JUMP * eye_w:
                    boxes[i] = (int(round(cx - bw / 2)), int(round(cy - bh / 2)), bw, bh)
            if not _a_pair(boxes, face_w):
                # Two followed eyes that have come together (on one eye, the bridge of the nose or of a
                # pair of glasses) are no longer two eyes: they are found again.
                self._acquiring, self._expected = True, None
                return self._eye_pair(grey, face, eye_w)
        return boxes

    def _predicted_eyes(self, grey: np.ndarray, eye_w: float) -> np.ndarray | None:
        """(2, 2) where the eyes should be in this frame, or None: where last seen open, moved with the
        face around them (the band of brows, lids and nose bridge around both eyes as it looked when
        they were last seen, the eyes themselves masked out, found again by correlation; it carries
        them through a blink, a squint or a turn that hides an iris), else moved on at the speed they
        were moving (for at most :data:`PREDICT_FRAMES` frames)."""
        self._band_found = False
        if self._last_eyes is None:
            return None
        if self._band is None or self._band_origin is None:
            return self._last_eyes + self._eye_velocity * min(self._eyes_age + 1, PREDICT_FRAMES)
        ph, pw = self._band.shape
        shift = self._eye_velocity.mean(axis=0) * min(self._eyes_age + 1, PREDICT_FRAMES)
        m = int(round(BAND_SEARCH * eye_w + np.abs(shift).max()))
        x0, y0 = (int(round(v)) for v in self._band_origin + shift)
        win = grey[max(y0 - m, 0):y0 + ph + m, max(x0 - m, 0):x0 + pw + m]
        if win.shape[0] > ph and win.shape[1] > pw:
            best, mx, my, _, _, _ = _best_match(win.astype(np.float32), self._band, self._band_mask)
            if best >= BAND_MIN_SCORE:
                moved = np.array([max(x0 - m, 0) + mx, max(y0 - m, 0) + my]) - self._band_origin
                self._band_found = True
                return self._last_eyes + moved
        return self._last_eyes + shift

    def _keep_band(self, grey: np.ndarray, eyes: np.ndarray, eye_w: float) -> None:
        """Keep the band around both eyes (image-left, image-right (2, 2)) that :meth:`_predicted_eyes`
        finds again while they are not seen."""
        x0 = int(round(eyes[:, 0].min() - BAND_SIZE[0] * eye_w))
        x1 = int(round(eyes[:, 0].max() + BAND_SIZE[0] * eye_w))
        y0 = int(round(eyes[:, 1].min() - BAND_SIZE[1] * eye_w))
        y1 = int(round(eyes[:, 1].max() + BAND_SIZE[2] * eye_w))
        if x0 < 0 or y0 < 0 or x1 > grey.shape[1] or y1 > grey.shape[0]:
            self._band = None
            return
        self._band = grey[y0:y1, x0:x1].astype(np.float32)
        self._band_origin = np.array([x0, y0], float)
        # Not the eyes themselves: a blink or a look aside changes them, the face around them not.
        self._band_mask = np.ones_like(self._band)
        for cx, cy in eyes - self._band_origin:
            ax, ay = BAND_EYE_MASK[0] * eye_w, BAND_EYE_MASK[1] * eye_w
            self._band_mask[max(int(cy - ay), 0):int(cy + ay) + 1, max(int(cx - ax), 0):int(cx + ax) + 1] = 0

    def __call__(self, image: np.ndarray, grey: np.ndarray | None = None) -> PupilResult:
        """Pupils, gaze and blink in one BGR or grey frame, (H, W[, 3]) uint8 (``grey``: the frame already
        converted to grey, (H, W) uint8, when another tracker needed it too)."""
        if grey is None:
            grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        shot = shot_thumbnail(grey)
        if self._shot is not None and float((shot * self._shot).mean()) < SHOT_CHANGE_CORRELATION:
            # A cut: another shot, the face elsewhere and of another size, the light another. The tracker
            # starts over as on a new take (carried on, it lost 59 % of the frames of 24 group-photo
            # clips cut together, where a tracker started on each loses 1 %). Without a face before it,
            # the frames without one go on being counted (their whole-frame searches grow sparse).
            if self._box is not None:
                self._roll, self._faceless = 0.0, 0
            self._start_over()
            self._opinions = None
            self.cuts.append(self._calls)
        self._shot = shot
        self._calls += 1
        found_afresh = self._box is None
        result = self._in_frame(image, grey)
        if not self._seeks_opinions:
            return result
        if self._opinions is not None:
            return self._second_opinion(image, grey, result)
        separation = float(np.hypot(*(result.left_px - result.right_px)))
        if found_afresh and self._box is not None and separation < SECOND_OPINION_EYES_PX:
            self._opinions = (SECOND_OPINIONS, [])
        return result

    def _second_opinion(self, image: np.ndarray, grey: np.ndarray, result: PupilResult) -> PupilResult:
        """``result``, this frame's, checked against a tracker started afresh on the frame while a small
        face just found is checked (:data:`SECOND_OPINIONS`); that tracker's result, which it then goes on
        following, where enough of them agree on other eyes."""
        assert self._opinions is not None, "called while a face is checked"
        left, away = self._opinions
        self._opinions = (left - 1, away) if left > 1 else None
        if not (np.isfinite(result.left_px).all() and np.isfinite(result.right_px).all()):
            return result
        other = copy.deepcopy(self)
        other._seeks_opinions, other._opinions = False, None
        if self.calibrated:
            other._forget_following()     # the neutral gaze and the open eyes were learnt before
        else:
            other._start_over()
        theirs = other._in_frame(image, grey)
        # The copy's Haar counts began as this tracker's: they are now these and the opinion's looks.
        self.haar_full, self.haar_local = other.haar_full, other.haar_local
        self.haar_profile = other.haar_profile
        if not (np.isfinite(theirs.left_px).all() and np.isfinite(theirs.right_px).all()):
            return result
        apart = float(np.hypot(*(result.left_px - result.right_px)))
        offset = np.r_[theirs.left_px - result.left_px, theirs.right_px - result.right_px] / apart

        def reach(d: np.ndarray) -> float:
            """The farther of the two eyes' moves in ``d`` (4,): image-left x, y, image-right x, y."""
            return max(float(np.hypot(*d[:2])), float(np.hypot(*d[2:])))

        if reach(offset) <= SECOND_OPINION_REACH:
            return result
        away.append(offset)
        if sum(reach(d - offset) <= SECOND_OPINION_REACH for d in away) < SECOND_OPINION_AGREE:
            return result
        self.__dict__.update(other.__dict__)
        self._seeks_opinions = True
        return theirs

    def _in_frame(self, image: np.ndarray, grey: np.ndarray) -> PupilResult:
        """:meth:`__call__` without the second opinions."""
        colour = image if image.ndim == 3 else None
        result = self._track(*self._turned(grey, colour))
        if np.isfinite(result.face).all():
            self._faceless = 0
            return self._turned_back(result, grey.shape)
        # No face in the frame as it is turned now. Haar's frontal cascade finds faces rolled up to about
        # 16-20 deg in the picture's plane: every ROLLED_SEARCH_EVERY such frames the frame is also
        # searched turned by the other angles, and a face found so is followed in that turned frame.
        self._faceless += 1
        if self.seed_method or self._skips_whole_search(self._faceless - 1):
            return result
        if (self._faceless - 1) % ROLLED_SEARCH_EVERY:
            return self._in_profile(grey, colour, result)
        best, most = None, ROLLED_MIN_NEIGHBOURS - 1
        for angle in (0.0, *ROLLED_SEARCH_DEG):
            if angle == self._roll:
                continue
            self.haar_full += 1
            # Only a face the cascade is sure of (many overlapping detections): in a turned picture it
            # finds "faces" in clutter (a cat, a cup, text) with 5-11, and real faces with 22-44.
            _, neighbours = _cascade().detectMultiScale2(
                self._turned(grey, None, angle)[0], scaleFactor=HAAR_SCALE_FACTOR,
                minNeighbors=ROLLED_MIN_NEIGHBOURS, minSize=(HAAR_MIN_FACE_PX, HAAR_MIN_FACE_PX))
            if len(neighbours) and int(np.max(neighbours)) > most:
                best, most = angle, int(np.max(neighbours))
        if best is None:
            return self._in_profile(grey, colour, result)
        self._roll, self._faceless = best, 0
        self._frame -= 1                          # this frame, again, in the turned picture
        return self._turned_back(self._track(*self._turned(grey, colour)), grey.shape)

    def _in_profile(self, grey: np.ndarray, colour: np.ndarray | None, result: PupilResult) -> PupilResult:
        """A frame without a face (``result``), upright or rolled, searched again allowing for a head
        turned to one side (the profile cascade: :func:`faces_in_profile`); ``result`` when none is
        found there either."""
        if self._box is not None or self._roll != 0.0:
            return result
        self._frame -= 1                          # this frame, again
        again = self._track(grey, colour, profile_only=True)
        if not np.isfinite(again.face).all():
            return result
        self._faceless = 0
        return again

    def _turned(self, grey: np.ndarray, colour: np.ndarray | None,
                angle: float | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """The frame (grey and colour) turned by ``angle`` (default: the face's, :attr:`_roll`) about its
        centre, counter-clockwise, degrees."""
        angle = self._roll if angle is None else angle
        if angle == 0.0:
            return grey, colour
        h, w = grey.shape[:2]
        M = _turn_matrix(grey.shape, angle)
        turn = lambda im: cv2.warpAffine(im, M, (w, h), flags=cv2.INTER_LINEAR,  # noqa: E731
                                         borderMode=cv2.BORDER_REPLICATE)
        return turn(grey), None if colour is None else turn(colour)

    def _turned_back(self, result: PupilResult, shape: tuple[int, ...]) -> PupilResult:
        """A result found in the turned frame (of ``shape``), in the frame's own pixels (the face box:
        the upright box around the turned one). The gaze stays the head's (measured in the turned,
        upright face)."""
        if self._roll == 0.0:
            return result
        back = cv2.invertAffineTransform(_turn_matrix(shape, self._roll))
        move = lambda p: back[:, :2] @ p + back[:, 2]  # noqa: E731
        face = result.face
        if np.isfinite(face).all():
            x, y, fw, fh = face
            corners = np.array([move(np.array(c))
                                for c in ((x, y), (x + fw, y), (x, y + fh), (x + fw, y + fh))])
            lo, hi = corners.min(axis=0), corners.max(axis=0)
            face = np.array([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])
        return PupilResult(move(result.left_px), move(result.right_px), result.gaze_left_deg,
                           result.gaze_right_deg, result.blink, result.confidence, face)

    def _track(self, grey: np.ndarray, colour: np.ndarray | None, profile_only: bool = False) -> PupilResult:
        """:meth:`__call__` in the frame as turned for the face (grey (H, W), colour (H, W, 3) or None;
        ``profile_only``: a search of the whole frame looks only for a profile, :meth:`_in_profile`)."""
        nan2 = np.full(2, np.nan)
        face = self._face(grey, profile_only)
        if face is None:
            return PupilResult(nan2, nan2, nan2, nan2, False, np.zeros(2), np.full(4, np.nan))
        anchor = self._anchor(grey, face)
        boxes, quick = self._eye_boxes(grey, face)
        found, closed, conf, openness = self._locate(grey, boxes, centred=not quick)
        # Confidences against this performer's own open eyes: a stylised character's pale iris on a
        # white sclera never scores what a human's dark one does.
        cref = self._conf_ref or [1.0, 1.0]
        follow_floor = [min(FOLLOW_MIN_CONFIDENCE, 0.5 * r) for r in cref]
        lost_floor = [min(LOST_CONFIDENCE, 0.35 * r) for r in cref]
        if self._acquiring and self._box_by_eyes and all(np.isfinite(f).all() for f in found):
            # A box put around eyes (a pair, a profile) is only approximately a face's: settle the eyes.
            boxes, found, closed, conf, openness = self._settled(grey, face, boxes, found, closed, conf,
                                                                 openness, follow_floor)
        if quick and self._expected is not None:
            reach = QUICK_REACH * self._eye_width(face)
            if not all(np.isfinite(f).all() and np.hypot(*(f - e)) <= reach and c >= floor and not shut
                       for f, e, c, floor, shut in zip(found, self._expected, conf, follow_floor, closed)):
                boxes = self._searched_boxes(grey, face, self._expected, True)
                found, closed, conf, openness = self._locate(grey, boxes, centred=True)
        # The whites are measured where the eyes are expected while they are followed: on a closed lid
        # the iris search wanders off to whatever is dark and round nearby (a glasses rim).
        white_boxes = boxes if self._expected is None else [
            (int(round(cx - bw / 2)), int(round(cy - bh / 2)), bw, bh)
            for (cx, cy), (_, _, bw, bh) in zip(self._expected, boxes)]
        # On a small face an eye box is a dozen pixels wide: its "white" is a few pixels, noise.
        white = (sum(sclera_fraction(colour, b) for b in white_boxes)
                 if colour is not None and min(b[2] for b in boxes) >= MIN_SCLERA_BOX_PX else float("nan"))
        closed_own = list(closed)
        if self._open_ref is not None and self._conf_ref is not None and not self.seed_method:
            # Relative to this performer's own open eyes: a lid down leaves little of the dark iris.
            # And a lid leaves no round iris: the blob's confidence falls far below the open eye's.
            closed = [cl or o < BLINK_OPENNESS * ref or c < BLINK_CONFIDENCE * cref
                      for cl, o, ref, c, cref in zip(closed, openness, self._open_ref, conf, self._conf_ref)]
        # A blink closes both eyes; one eye that looks closed alone is more likely a shadow or a squint,
        # so its darkest blob still stands for the pupil, unless the other eye's blob has left where that
        # eye was expected (its lid is down, the blob a shadow beside it). A shaded face has dark blobs
        # everywhere; but only open eyes show their whites.
        blink = bool(closed[0] and closed[1]) or self._partner_shut(closed, found, face)
        ref = self._white_ref
        if ref is None and len(self._whites) >= PROVISIONAL_WHITES:
            ref = float(np.median(self._whites))
        white_ref = ref if np.isfinite(white) and (ref or 0.0) >= SCLERA_MIN else None
        if white_ref is not None:
            blink = self._blink_by_whites(white, white_ref, blink)
        if self._white_ref is None and np.isfinite(white) and not blink:
            self._whites.append(white)
            if len(self._whites) >= self.neutral_frames:
                self._white_ref = float(np.median(self._whites))
        # Follow only eyes that are clearly open: a half-closed lid's lashes would lead the window away.
        # The irises' own dark blobs say so (but a turn foreshortens and shades them), or the whites
        # (which also change with where the eyes look).
        wide_open = not any(closed) and (self._open_ref is None or all(
            o >= FOLLOW_MIN_OPENNESS * ref for o, ref in zip(openness, self._open_ref)))
        if not wide_open and white_ref is not None:
            wide_open = white >= FOLLOW_MIN_SCLERA * white_ref and not (closed_own[0] and closed_own[1])
        # In a frame the whites call a blink the blobs are lids and lashes unless the lids are opening,
        # and an eye that reopens is where it was expected: only eyes found near there are followed.
        blink_reach = BLINK_FOLLOW_REACH * self._eye_width(face)
        near = not blink or self._expected is None or all(
            np.hypot(*(f - e)) <= blink_reach for f, e in zip(found, self._expected))
        # The eyes move together: a look aside moves both the same way, and so does a head moving slowly
        # (the band puts the eyes where it moved them). Two eyes that moved apart, against where they
        # were expected one frame after they were followed (not after a blink, whose band lags a
        # turning head, nor while it turns fast), are not two pupils: a lid closing leaves one on a
        # glasses rim, the other on its lashes.
        if (near and quick and self._eyes_age == 0 and not self._blinked and self._expected is not None
                and all(np.isfinite(f).all() for f in found)):
            moved = [f - e for f, e in zip(found, self._expected)]
            near = float(np.hypot(*(moved[0] - moved[1]))) <= APART_REACH * self._eye_width(face)
        # Two pupils much farther apart than the face's own (its neutral separation at its present size)
        # are not both pupils: one is a corner's shadow, a brow or a lash line. The one farther from where
        # it was expected is lost for the frame, and neither is followed.
        wider = self._too_far_apart(found, face)
        if wider is not None:
            found[wider], conf[wider] = nan2, 0.0
        if (wide_open and near and wider is None and all(np.isfinite(f).all() for f in found)
                and all(c >= floor for c, floor in zip(conf, follow_floor))):
            eyes = np.array(found)
            if self._acquiring or self._last_eyes is None:
                self._eye_velocity = np.zeros((2, 2))
            else:                       # a turning head moves the eyes by many pixels a frame
                step = (eyes - self._last_eyes) / (self._eyes_age + 1)
                self._eye_velocity = VELOCITY_GAIN * step + (1 - VELOCITY_GAIN) * self._eye_velocity
            self._last_eyes = eyes
            self._eyes_age = 0
            if np.isfinite(white):
                self._recent_whites.append(white)
            self._keep_band(grey, eyes, self._eye_width(face))
            self._carried = eyes
        else:
            self._eyes_age += 1
            self._carried = self._expected if self._band_found else None
        # An eye whose dark blob is barely an iris is lost for this frame, not guessed.
        if self._acquiring:
            # Where the eye cascade, looked at for this box already, sees an eye at a found pupil, that
            # pupil needs less of the blob's own confidence (a small, soft or narrowed eye's blob).
            lost_floor = [min(floor, CONFIRMED_LOST_CONFIDENCE) if self._cascade_sees(face, f) else floor
                          for f, floor in zip(found, lost_floor)]
        image_left, image_right = (f if c >= floor else nan2 for f, c, floor in zip(found, conf, lost_floor))
        right_px, left_px = image_left, image_right            # the subject's own left and right
        if blink:
            right_px = left_px = nan2
        elif self._blinked >= REFIND_AFTER_BLINK and not self.seed_method:
            # The first open frame after a blink: the band that carried the eyes through it lags a
            # turning head. Where the eye cascade sees both eyes in the face box, they are found again
            # as a pair there in the next frame (:meth:`_eye_pair`, with these eyes).
            seen = self._cascade_eyes(grey, face)
            if len(_cascade_eye_groups(seen)) == 2:
                self._eyes_age = REACQUIRE_EYES_AFTER + 1
                self._seen_before = (self._frame, face.copy(), seen)
        self._blinked = self._blinked + 1 if blink else 0
        gaze_l, gaze_r = self._gaze(anchor, face, left_px, right_px, openness, conf)
        return PupilResult(left_px, right_px, gaze_l, gaze_r, blink, np.array([conf[1], conf[0]]),
                           face.copy())

    def _settled(self, grey: np.ndarray, face: np.ndarray, boxes: list[tuple[int, int, int, int]],
                 found: list[np.ndarray], closed: list[bool], conf: list[float], openness: list[float],
                 floor: list[float]):
        """The eyes just found afresh (``boxes``, ``found``, ``closed``, ``conf``, ``openness`` as
        :meth:`_locate` gives them) looked for once more in this frame as followed eyes are, in a window
        around each: the search of the band's halves chose them, a window places the iris better (in a
        box put around eyes, not a face's, the halves had put an eye on a glasses rim, 0.19 of the eye
        distance off, or a dark face's eye on its corner, 0.18-0.24 off, and it was followed there).
        Kept when both are found there, confident (``floor``) and still a pair."""
        self._acquiring = False
        again = self._searched_boxes(grey, face, np.array(found), True)
        if not self._acquiring:
            f2, c2, conf2, o2 = self._locate(grey, again, centred=True)
            if all(np.isfinite(f).all() for f in f2) and all(c >= fl for c, fl in zip(conf2, floor)):
                boxes, found, closed, conf, openness = again, f2, c2, conf2, o2
        self._acquiring = True
        return boxes, found, closed, conf, openness

    def _partner_shut(self, closed: list[bool], found: list[np.ndarray], face: np.ndarray) -> bool:
        """Whether the eye not ``closed`` (one of the two is) is shut as well: its darkest blob
        (``found``, image pixels) lies more than :data:`BLINK_PARTNER_SHIFT` eye widths from where that
        eye was expected. A wink leaves the open eye where it was; a blink moves its blob to a shadow."""
        if closed[0] == closed[1] or self._expected is None:
            return False
        other = 1 if closed[0] else 0
        return bool(np.isfinite(found[other]).all() and np.hypot(*(found[other] - self._expected[other]))
                    > BLINK_PARTNER_SHIFT * self._eye_width(face))

    def _too_far_apart(self, found: list[np.ndarray], face: np.ndarray) -> int | None:
        """Which of two found pupils (image-left first) is not one, when they are more than
        :data:`FOLLOWED_WIDER` times the face's neutral separation at its present size apart (the larger
        of :attr:`_scale` and the face box ``face``'s width over its neutral width): the one farther from
        where it was expected; None when they are not (or nothing is known to tell)."""
        if (self._expected is None or not self._neutral_separation
                or not all(np.isfinite(f).all() for f in found)):
            return None
        size = max(self._scale, float(face[2]) / self._neutral_width) if self._neutral_width else self._scale
        if np.hypot(*(found[1] - found[0])) <= FOLLOWED_WIDER * self._neutral_separation * size:
            return None
        return int(np.argmax([np.hypot(*(f - e)) for f, e in zip(found, self._expected)]))

    def _locate(self, grey: np.ndarray, boxes: list[tuple[int, int, int, int]], centred: bool = True
                ) -> tuple[list[np.ndarray], list[bool], list[float], list[float]]:
        """Each box's pupil (image pixels, (2,)), whether it looks closed, its confidence and openness
        (:func:`locate_pupil`); ``centred``: the boxes are centred on the gradients' irises (searched,
        not placed where the band puts the eyes)."""
        found: list[np.ndarray] = []
        closed: list[bool] = []
        conf: list[float] = []
        openness: list[float] = []
        nan2 = np.full(2, np.nan)
        for ex, ey, ew, eh in boxes:
            ex, ey = max(ex, 0), max(ey, 0)
            box = grey[ey:ey + eh, ex:ex + ew]
            if box.size == 0:
                found.append(nan2)
                closed.append(False)
                conf.append(0.0)
                openness.append(0.0)
                continue
            if self.seed_method:
                px, py = locate_pupil_seed(box, np.percentile(box, DARK_PERCENTILE))
                c, shut, o = 1.0, False, 1.0
            else:
                px, py, c, shut, o = _locate_pupil_at_least(box, MIN_EYE_BOX_PX)
                # While the eyes are being found the box is centred on the iris the gradients chose
                # with the other eye's help; a dark blob far from it is a shadow, a brow or hair.
                bh_, bw_ = box.shape
                far = np.hypot(px - bw_ / 2, py - bh_ / 2) > MAX_BLOB_SHIFT * bw_
                if far and self._acquiring:
                    px, py = bw_ / 2 - 0.5, bh_ / 2 - 0.5
                elif far and centred:
                    # Followed, the box centred on the gradients' iris: the pupil may be the middle's
                    # darkest blob where the box's is the eye's corner (SUB_BOX); else the blob stands
                    # (a turned head's gradients lose the iris more often than its blob does).
                    sx0 = int(round(bw_ * (1 - SUB_BOX) / 2))
                    middle = box[:, sx0:sx0 + max(int(round(bw_ * SUB_BOX)), 1)]
                    qx, qy, qc, qshut, qo = _locate_pupil_at_least(middle, MIN_EYE_BOX_PX)
                    if np.hypot(qx + sx0 - bw_ / 2, qy - bh_ / 2) <= MAX_BLOB_SHIFT * bw_:
                        px, py, c, shut, o = qx + sx0, qy, qc, qshut, qo
            found.append(np.array([ex + px, ey + py]))
            closed.append(shut)
            conf.append(c)
            openness.append(o)
        return found, closed, conf, openness

    def _blink_by_whites(self, white: float, white_ref: float, irises_shut: bool) -> bool:
        """A blink, from both eyes' whites (``white``, the summed sclera share of the boxes where the eyes
        are expected; ``white_ref``, the performer's open eyes') and whether both irises' blobs look shut.

        The whites are the surer sign: a turned eye's iris is foreshortened and shaded and its blob
        alone reads "shut", so two such irises count only where the whites have dimmed too. The whites
        are compared with the performer's open eyes and with the last open frames' (glasses'
        reflections and the lids' skin keep some "white" in the boxes when the eyes shut, and a turn
        halves it). Boxes that have lost the eyes show no white either: only while the eyes are followed.
        """
        threshold, recent = BLINK_SCLERA * white_ref, white_ref
        if len(self._recent_whites) >= RECENT_WHITES // 2:
            recent = float(np.median(self._recent_whites))
            threshold = max(threshold, BLINK_SCLERA_RECENT * recent)
        by_lids = irises_shut and white < BLINK_SCLERA_WITH_LIDS * recent
        return (by_lids or white < threshold) and not self._acquiring

    def _anchor(self, grey: np.ndarray, face: np.ndarray) -> np.ndarray:
        """A point fixed on the face (not moved by the eyes): the centre of a patch of brows and nose
        bridge between the eyes, found by template matching with a sub-pixel peak. The Haar box alone
        jitters by a pixel or two, which is several degrees of gaze."""
        x, y, w, h = face
        cx, cy = x + w / 2, y + 0.3 * h
        if self._patch is None:
            pw, ph = int(0.34 * w), int(0.22 * w)
            x0, y0 = int(round(cx - pw / 2)), int(round(cy - ph / 2))
            self._patch = grey[y0:y0 + ph, x0:x0 + pw].astype(np.float32).copy()
            self._patch_origin = np.array([x0 + pw / 2, y0 + ph / 2])
            return self._patch_origin.copy()
        patch = self._patch
        if abs(self._scale - 1.0) > FACE_ZOOM_SEEN:
            # The face nearer or farther than when the patch was cut (the pupils' separation says how
            # much): the patch at the face's size, its middle still the same point of the face.
            size = (max(4, round(patch.shape[1] * self._scale)), max(4, round(patch.shape[0] * self._scale)))
            patch = cv2.resize(patch, size, interpolation=cv2.INTER_AREA)
        ph, pw = patch.shape
        m = int(0.12 * w) + 2
        x0, y0 = int(round(cx - pw / 2)) - m, int(round(cy - ph / 2)) - m
        win = grey[max(y0, 0):y0 + ph + 2 * m, max(x0, 0):x0 + pw + 2 * m].astype(np.float32)
        if win.shape[0] <= ph or win.shape[1] <= pw:
            return np.array([cx, cy])
        best, mx, my, score, ox, oy = _best_match(win, patch)
        if best < ANCHOR_MIN_SCORE:
            # The patch no longer looks like itself (a turn, a roll, a hand): place the anchor by the
            # face box instead, where it sat relative to the box while the pose was neutral.
            return (face[:2] + self._anchor_rel * face[2] if self._anchor_rel is not None
                    else np.array([cx, cy]))
        sx, sy = mx - ox, my - oy                     # the peak in the full-resolution scores
        dx = _parabola(score[sy, max(sx - 1, 0):sx + 2]) if 0 < sx < score.shape[1] - 1 else 0.0
        dy = _parabola(score[max(sy - 1, 0):sy + 2, sx]) if 0 < sy < score.shape[0] - 1 else 0.0
        anchor = np.array([max(x0, 0) + mx + dx + pw / 2, max(y0, 0) + my + dy + ph / 2])
        if self._neutral_offset is None:
            self._anchor_rels.append((anchor - face[:2]) / face[2])
        elif self._anchor_rel is None and self._anchor_rels:
            self._anchor_rel = np.median(np.array(self._anchor_rels), axis=0)
        return anchor

    def _gaze(self, anchor: np.ndarray, face: np.ndarray, left_px: np.ndarray, right_px: np.ndarray,
              openness: list[float], confidence: list[float]):
        """Yaw and pitch per eye from the pupils' offsets from a face-fixed anchor, relative to neutral,
        through an eyeball of radius :data:`EYEBALL_RADIUS_OF_FACE` face widths."""
        radius = EYEBALL_RADIUS_OF_FACE * (self._neutral_width or face[2])
        offsets = np.stack([left_px - anchor, right_px - anchor])        # (2, 2) pixels
        if self._neutral_offset is None:
            if np.isfinite(offsets).all():
                self._neutral.append(offsets)
                self._openness.append(openness)
                self._confidences.append(confidence)
                self._widths.append(face[2])
            if len(self._neutral) >= self.neutral_frames:
                neutral = np.array(self._neutral)                           # (n, 2, 2)
                self._neutral_offset = np.median(neutral, axis=0)
                self._open_ref = list(np.median(np.array(self._openness), axis=0))
                self._conf_ref = list(np.median(np.array(self._confidences), axis=0))
                self._neutral_width = float(np.median(self._widths))
                self._neutral_separation = float(np.median(np.linalg.norm(neutral[:, 0] - neutral[:, 1],
                                                                          axis=1)))
            reference = np.median(np.array(self._neutral), axis=0) if self._neutral else offsets
        else:
            reference = self._neutral_offset
            separation = float(np.linalg.norm(offsets[0] - offsets[1]))  # the pupils' distance apart
            if np.isfinite(separation) and self._neutral_separation:
                # The face nearer or farther than at neutral: its offsets in pixels grow or shrink with it
                # (a performer leaning in by a third read as the eyes turning 30-90 deg aside). Measured
                # in the face's own size, by the pupils' separation, which also takes out most of a
                # turned head's foreshortening across (conjugate gaze keeps it; the little vergence
                # there is goes with it). Up and down it overstates a turned head's offsets by a
                # little (1 / cos(yaw)); the face box, which a turn leaves as it is, jitters by more (a
                # still portrait's pitch error 1.5 -> 3.0 deg). An eye lost keeps the last frame's scale.
                # By at most FACE_SCALE_STEP a frame: a face comes nearer by a few per cent a frame; a
                # pupil taken from a glasses frame moves the pair apart by a quarter at once.
                step = FACE_SCALE_STEP if self._scale_measured else np.inf
                self._scale = float(np.clip(separation / self._neutral_separation,
                                            self._scale * (1.0 - step), self._scale * (1.0 + step)))
                self._scale_measured = True
            offsets = offsets / self._scale
        d = (offsets - reference) / radius
        # Image x right is the subject's left: yaw (to the subject's left) follows +x; pitch down, +y.
        angles = np.rad2deg(np.arcsin(np.clip(d, -1, 1)))
        return angles[0], angles[1]


def _within(points: np.ndarray, face: np.ndarray, margin: float) -> bool:
    """Whether the points (K, 2) all lie within the face box (x, y, w, h) grown by ``margin`` of its
    width on each side."""
    x, y, w, h = (float(v) for v in face)
    pad = margin * w
    return bool(np.all((points[:, 0] >= x - pad) & (points[:, 0] <= x + w + pad)
                       & (points[:, 1] >= y - pad) & (points[:, 1] <= y + h + pad)))


def _overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether either box (x, y, w, h) holds the other's centre."""
    return _within((a[:2] + a[2:] / 2)[None], b, 0.0) or _within((b[:2] + b[2:] / 2)[None], a, 0.0)


def _a_pair(boxes: list[tuple[int, int, int, int]], face_w: float) -> bool:
    """Whether two eye boxes (image-left first) could be the two eyes of a face ``face_w`` pixels wide: the
    image-left one on the left by at least :data:`FOLLOWED_SEPARATION` of that width (a head turned by
    60 deg still shows its eyes 0.19 apart), and level within :data:`FOLLOWED_LEVEL`."""
    (lx, ly), (rx, ry) = ((bx + bw / 2, by + bh / 2) for bx, by, bw, bh in boxes)
    return rx - lx >= FOLLOWED_SEPARATION * face_w and abs(ry - ly) <= FOLLOWED_LEVEL * face_w


def _turn_matrix(shape: tuple[int, ...], angle: float) -> np.ndarray:
    """(2, 3) affine turning a frame of ``shape`` by ``angle`` degrees (counter-clockwise) about its
    centre (:meth:`PupilTracker._turned` and back)."""
    h, w = shape[:2]
    return cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), angle, 1.0)


def sclera_fraction(image: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """Share of an eye box's pixels that look like the white of the eye: brighter than the box's
    median and much less saturated (skin is saturated; sclera is not)."""
    x, y, w, h = box
    roi = image[max(y, 0):y + h, max(x, 0):x + w]
    if roi.size == 0:
        return 0.0
    hsv = cv2.cvtColor(roi, cv2.COLOR_BGR2HSV)
    sat, val = hsv[..., 1].astype(np.float32), hsv[..., 2].astype(np.float32)
    return float(((sat < 0.6 * np.median(sat)) & (val > np.median(val))).mean())


def _eyes_score(grey: np.ndarray, face: np.ndarray) -> float:
    """How much the two eye regions of a face box look like eyes (sum of the best pattern correlations):
    Haar's false positives (a collar, a helmet ring) rarely have two eyes where eyes belong."""
    eye_w = EYE_WIDTH_OF_FACE * face[2]
    pw, ph = max(8, int(round(eye_w))), max(4, int(round(eye_w / 2)))
    pattern = cv2.resize(EYE_PATTERN, (pw, ph), interpolation=cv2.INTER_AREA).astype(np.float32)
    total = 0.0
    for x, y, w, h in eye_regions(face):
        roi = grey[max(y, 0):y + h, max(x, 0):x + w].astype(np.float32)
        if roi.shape[0] < ph or roi.shape[1] < pw:
            return -1.0
        total += float(cv2.matchTemplate(roi, pattern, cv2.TM_CCOEFF_NORMED).max())
    return total


def _face_evidence(grey: np.ndarray, face: np.ndarray, seen: np.ndarray) -> float:
    """How much a face box holds a face: :func:`_eyes_score` and, for each of up to two eyes the eye
    cascade finds in it (``seen``, (K, 3), :func:`eyes_by_cascade`), :data:`EYE_CASCADE_FACE_WEIGHT` (a
    chin, a collar or a patterned background that Haar takes for a face has eye-like patches where the
    eyes belong, but rarely eyes)."""
    return _eyes_score(grey, face) + EYE_CASCADE_FACE_WEIGHT * min(len(seen), 2)


def _parabola(v: np.ndarray) -> float:
    """Sub-pixel offset of the peak of three samples."""
    if len(v) != 3:
        return 0.0
    denom = v[0] - 2 * v[1] + v[2]
    return float(0.5 * (v[0] - v[2]) / denom) if denom != 0 else 0.0
