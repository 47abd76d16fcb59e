"""Head pose from three markers on a head rig (Schoo 2006, section 3.1.1), the seed's way and properly.

The rig: a left and a right marker ``a`` apart and a front marker ``b`` in front of their midpoint,
all on one horizontal plane (the seed: a = 600 mm, b = 300 mm, camera d = 2000 mm away). "Left" and
"right" are as seen in the image with the head facing the camera (the seed's rule assigns the leftmost
centroid to the left marker). In the head frame (x image-right, y down, z away from the camera at the
neutral pose, like the camera's axes; origin at the midpoint of left and right):
``L = (-a/2, 0, 0)``, ``R = (a/2, 0, 0)``, ``F = (0, 0, -b)``.

Two pose methods:

- ``markers3-approx``, the seed's eq. 3.4-3.6: with the front marker's offset from the L-R midpoint
  converted to millimetres by the scale ``a / |R - L|``, ``alpha = asin(vertical / b)``,
  ``beta = asin(horizontal / b)``, ``gamma = atan((Ry - Ly) / (Rx - Lx))``.
- ``markers3``: the exact perspective pose of the known rig from its three image points and the
  camera (P3P), with translation.

Why the seed's y-axis error: under a yaw ``beta`` the L-R baseline is foreshortened in the image to
``a cos(beta)``, but the approximation takes it as ``a`` to set the scale, so it computes
``asin(tan(beta))`` instead of ``beta`` (21.3 deg for 20, 35.3 deg for 30); the front marker,
``b`` nearer the camera, is also magnified by ``d / (d - b)`` in perspective. Pitch does not shorten
the baseline, so only the y axis suffers. ``tests/test_three_point.py`` shows both; ``markers3`` has
neither.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..axes import euler_seed_from_quat, quat_angle_between, quat_from_euler_seed, quat_from_matrix
from ..camera import Camera
from ..errors import InputError
from ..markers.candidates import Candidates, find_candidate_near, find_candidates, find_circle_near
from ..markers.segment import COLOUR_HUES, MarkerClass, MarkerRange, range_mask
from .p3p import p3p_poses

__all__ = ["HeadRig", "ThreePointPose", "order_seed_rule", "Correspondence", "pose_approx",
           "pose_perspective", "p3p_solutions", "RigHypothesis", "RigSearch", "rig_hypotheses",
           "RigCalibration", "calibrate_rig", "ThreePointTracker", "LABELS"]

LABELS = ("left", "right", "front")


@dataclass(frozen=True, slots=True)
class HeadRig:
    """Geometry of the three-marker head rig, metres."""

    a_m: float = 0.6
    b_m: float = 0.3
    #: Marker diameter (the seed's 38 mm spheres): the apparent size gives each marker's depth.
    marker_diameter_m: float = 0.038

    def __post_init__(self):
        if not (self.a_m > 0 and self.b_m > 0):
            raise InputError(f"head rig a = {self.a_m} m, b = {self.b_m} m: both must be positive")
        if not 0 < self.marker_diameter_m < min(self.a_m, self.b_m):
            raise InputError(f"head rig marker diameter {self.marker_diameter_m} m: expected a positive size "
                             f"below the rig's lengths")

    @property
    def points_m(self) -> np.ndarray:
        """(3, 3) left, right, front in the head frame."""
        return np.array([[-self.a_m / 2, 0, 0], [self.a_m / 2, 0, 0], [0, 0, -self.b_m]], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class ThreePointPose:
    """The result for one frame (the fields the take's head block records).

    Attributes
    ----------
    found : bool
    quat_wxyz : (4,) float array
    translation_m : (3,) float array or None
        None for the approximation, which gives no translation.
    error_px : float
        Distance of the labelled points from the previous frame's prediction (a tracking residual; 0
        when no prediction).
    points_px : (3, 2) float array
        Image points labelled left, right, front.
    seed_rule_violated : bool
        The seed's leftmost/rightmost rule would have labelled this frame differently.
    reason : str
    confirms : ThreePointPose or None
        The pose of the frame before, which was reported lost while its acquisition waited for this
        frame to agree (:data:`CONFIRM_ROUNDNESS`); whoever keeps the poses replaces that frame's with
        it (it is the last of ``revises``).
    revises : tuple of ThreePointPose
        Poses for the frames just before this one, the last for the frame before it, in time order:
        found by following the rig backwards from this frame and the one before into frames reported
        lost (:data:`BACKFILL_FRAMES`), ending with ``confirms`` when that is set; whoever keeps the
        poses replaces those frames' with them (:func:`follow` does). Empty when nothing was revised.
    """

    found: bool
    quat_wxyz: np.ndarray
    translation_m: np.ndarray | None
    error_px: float
    points_px: np.ndarray
    seed_rule_violated: bool = False
    reason: str = ""
    confirms: "ThreePointPose | None" = None
    revises: "tuple[ThreePointPose, ...]" = ()

    @property
    def euler_deg(self) -> np.ndarray:
        return euler_seed_from_quat(self.quat_wxyz)


def order_seed_rule(points_px: np.ndarray) -> np.ndarray:
    """The seed's correspondence: leftmost -> left, rightmost -> right, the other -> front.

    Parameters
    ----------
    points_px : (3, 2) float array

    Returns
    -------
    (3,) int array: indices of the left, right and front point.
    """
    by_x = np.argsort(points_px[:, 0], kind="stable")
    return np.array([by_x[0], by_x[2], by_x[1]])


class Correspondence:
    """Labels three points left/right/front using the previous frames, so that the seed's assumption
    (the front marker stays between the other two in x) can be relaxed.

    Each label's position is predicted with constant velocity; the labelling that moves the points
    least from their predictions (of the 6 permutations) wins. The first frame, and any frame after
    a loss, falls back to the seed's rule.
    """

    def __init__(self):
        self._last: np.ndarray | None = None
        self._velocity = np.zeros((3, 2))

    def reset(self) -> None:
        self._last = None
        self._velocity = np.zeros((3, 2))

    def __call__(self, points_px: np.ndarray) -> tuple[np.ndarray, float]:
        """Return (3,) indices of left, right, front and the prediction residual in pixels."""
        if self._last is None:
            order = order_seed_rule(points_px)
            residual = 0.0
        else:
            predicted = self._last + self._velocity
            best, residual = np.arange(3), math.inf
            for perm in itertools.permutations(range(3)):
                cost = float(np.sum((points_px[list(perm)] - predicted) ** 2))
                if cost < residual:
                    best, residual = np.array(perm), cost
            order = best
            residual = math.sqrt(residual / 3)
        labelled = points_px[order]
        if self._last is not None:
            self._velocity = labelled - self._last
        self._last = labelled
        return order, residual


def pose_approx(points_px: np.ndarray, rig: HeadRig) -> np.ndarray:
    """The seed's eq. 3.4-3.6 (orthographic, scale from the L-R baseline).

    Parameters
    ----------
    points_px : (3, 2) float array, labelled left, right, front

    Returns
    -------
    (4,) quaternion of R = Rx(alpha) Rz(gamma) Ry(beta).
    """
    L, R, F = points_px
    baseline = R - L
    gamma = math.atan2(baseline[1], baseline[0])                       # eq. 3.6
    mm_per_px = rig.a_m / max(float(np.linalg.norm(baseline)), 1e-9)
    offset = F - (L + R) / 2
    c, s = math.cos(-gamma), math.sin(-gamma)
    horizontal = (c * offset[0] - s * offset[1]) * mm_per_px            # roll removed
    vertical = (s * offset[0] + c * offset[1]) * mm_per_px
    alpha = math.asin(np.clip(vertical / rig.b_m, -1, 1))               # eq. 3.4
    beta = math.asin(np.clip(-horizontal / rig.b_m, -1, 1))             # eq. 3.5
    return quat_from_euler_seed(np.degrees([alpha, beta, gamma]))


def _faces_camera(cam: np.ndarray) -> np.ndarray:
    """Whether the rig's (..., 3, 3) camera-frame points are in front of the camera, the front marker
    nearer than the left-right midpoint (not necessarily than both: beyond 45 deg of yaw a side marker is
    nearer); (...) bool."""
    z = cam[..., 2]
    return np.all(z > 0, axis=-1) & (z[..., 2] < 0.5 * (z[..., 0] + z[..., 1]))


def _rig_in_camera(rig: HeadRig, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, 3, 3) the rig's points in the camera frame for each pose (R (K, 3, 3), t (K, 3))."""
    return np.einsum("nj,kij->kni", rig.points_m, R) + t[:, None, :]


#: P3P solutions must reproject onto the points they were solved for within this (pixels; an exact
#: solution does to 1e-5).
P3P_REPROJECTION_PX = 0.01


def p3p_solutions(points_px: np.ndarray, rig: HeadRig, camera: Camera) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every exact perspective pose of the rig from its three labelled image points, as (R (3, 3),
    t (3,)) of the rig in the camera frame, the exactest first (:func:`p3p_many` for one triple).

    Parameters
    ----------
    points_px : (3, 2) float array
        Left, right, front, in pixels (distorted, as seen).
    rig : HeadRig
    camera : Camera

    Returns
    -------
    list of (R, t), at most four.
    """
    R, t, _, error = p3p_many(np.asarray(points_px, dtype=np.float64).reshape(1, 3, 2), rig, camera)
    return [(R[k], t[k]) for k in np.argsort(error, kind="stable")]


def p3p_many(points_px: np.ndarray, rig: HeadRig, camera: Camera
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every exact perspective pose of the rig from each of many labelled triples of image points.

    Grunert's solution for all triples at once (:func:`mocap2anim.head.p3p.p3p_poses`: one triple
    takes 15 us, where OpenCV's solvers took 0.3 ms a call in a loop). It finds the true pose of every
    head pose, a level rig (the three points on one image row) included, where OpenCV's Gao P3P alone
    misses it for 1-2 % of head poses (yaw 27-80 deg) and AP3P finds nothing for a level rig
    (``tests/test_three_point.py``). A solution that does not reproject onto its points within
    :data:`P3P_REPROJECTION_PX` (an ill-conditioned quartic) is polished by Levenberg-Marquardt on them
    and dropped if it still does not.

    Parameters
    ----------
    points_px : (M, 3, 2) float array
        Left, right, front of each triple, in pixels (distorted, as seen).
    rig : HeadRig
    camera : Camera

    Returns
    -------
    R : (K, 3, 3) float array
    t : (K, 3) float array
    triple : (K,) int array
        The triple each pose is of, ascending (0-4 poses each).
    error_px : (K,) float array
        Each pose's worst reprojection onto its points.
    """
    pts = np.ascontiguousarray(points_px, dtype=np.float64).reshape(-1, 3, 2)
    if np.any(camera.dist_coeffs):
        seen = cv2.undistortPoints(pts.reshape(-1, 1, 2), camera.matrix, camera.dist_coeffs).reshape(-1, 3, 2)
    else:
        seen = (pts - (camera.cx, camera.cy)) / (camera.fx, camera.fy)
    f = 0.5 * (camera.fx + camera.fy)
    R, t, triple = p3p_poses(np.concatenate([seen, np.ones(seen.shape[:2] + (1,))], axis=2), rig.points_m)

    def reprojection(R: np.ndarray, t: np.ndarray, triple: np.ndarray) -> np.ndarray:
        """(k,) pixels: each pose's worst reprojection of the rig onto its triple; inf behind the camera."""
        cam = _rig_in_camera(rig, R, t)
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.abs(cam[..., :2] / cam[..., 2:] - seen[triple]).max(axis=(1, 2)) * f
        return np.where((cam[..., 2] > 0).all(axis=1), off, np.inf)

    error = reprojection(R, t, triple)
    for k in np.flatnonzero((error > P3P_REPROJECTION_PX) & np.isfinite(error)):
        rvec, tvec = cv2.solvePnPRefineLM(rig.points_m, pts[triple[k]], camera.matrix, camera.dist_coeffs,
                                          cv2.Rodrigues(R[k])[0], t[k].reshape(3, 1).copy())
        R[k], t[k] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        error[k] = reprojection(R[k:k + 1], t[k:k + 1], triple[k:k + 1])[0]
    exact = error <= P3P_REPROJECTION_PX
    return R[exact], t[exact], triple[exact], error[exact]


def pose_perspective(points_px: np.ndarray, rig: HeadRig, camera: Camera,
                     previous_wxyz: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """The exact perspective pose of the rig from its three labelled image points (P3P).

    P3P has up to four solutions; those with every marker in front of the camera and the front marker
    nearer the camera than the midpoint of the other two are kept, and the one closest to the previous
    rotation (or, without one, to facing the camera) wins.

    Returns
    -------
    (quat_wxyz (4,), translation_m (3,)) or None when no solution is plausible.
    """
    reference = previous_wxyz if previous_wxyz is not None else np.array([1.0, 0, 0, 0])
    best, best_angle = None, math.inf
    for R, t in p3p_solutions(points_px, rig, camera):
        cam = rig.points_m @ R.T + t
        if not _faces_camera(cam):
            continue
        q = quat_from_matrix(R)
        angle = float(quat_angle_between(q, reference))
        if angle < best_angle:
            best, best_angle = (q, t), angle
    return best



# --------------------------------------------------------------------------------------------------
# The triple that is a rig: candidates are judged by the rig's own geometry.

#: A solved pose is plausible for a rig worn on a head: at most this far from facing the camera...
MAX_TURN_DEG = 100.0
#: ...and the head's "down" axis at most this far from the camera's (no upside-down heads).
MAX_TILT_DEG = 75.0
#: Each marker's apparent radius against the one its solved depth predicts (blur grows, shading and
#: the opening shrink a blob): log-ratio bounds.
SIZE_RATIO = (0.55, 1.9)
#: The three markers' radius x depth products agree to within this fraction of their mean, max - min
#: (they are equal spheres; a partly hidden or merged marker is smaller or larger).
SIZE_SPREAD = 0.5
#: Largest rotation between consecutive frames a head makes (a fast turn is ~500 deg/s at 30 fps).
MAX_STEP_DEG = 25.0
#: When the two futures of a re-acquisition prefer different labellings, the sizes choose if their
#: log-ratio costs (:attr:`RigHypothesis.size_cost`) differ by at least this (three markers 20 % apart in
#: radius, the front one nearest: 0.03-0.09).
FUTURE_SIZE_MARGIN = 0.02
#: After a loss this many frames long the last pose no longer constrains the next (a new acquisition).
REACQUIRE_FRAMES = 15
#: A followed marker found farther than its radius from its prediction stands out from its surround by
#: at least this fraction of an acquisition's contrast.
TRACK_CONTRAST_SHARE = 0.25
#: ...and, predicted across lost frames (the markers' motion carried on: a head that turned back meanwhile
#: is elsewhere), wherever it is found it is more vivid than its surround: a blob there duller than what
#: is around it is clutter of the markers' hue. (Followed from the frame before, a marker may pass over a
#: surface as vivid as itself.)
TRACK_MIN_CONTRAST = 0.0
#: A marker's size is believed when it stands out from its surround by this fraction of the calibrated
#: markers' median contrast.
SIZE_TRUST_CONTRAST = 0.6
#: Up to this many frames after the last sighting the markers are looked for near their predictions only.
TRACK_FRAMES = 3
#: The frames lost before the rig is followed again (the take's first frames before the first acquisition,
#: a gap) are tracked backwards from the first two posed frames after them, up to this many frames...
BACKFILL_FRAMES = 30
#: ...and this many bytes of kept images (4K frames: 10 of them).
BACKFILL_BYTES = 256 * 2 ** 20
#: While tracking, a marker's radius changes by less than this log-ratio from one sighting to the next...
TRACK_SIZE_LOG = 0.4
#: ...unless its blob is centred within this share of its radius of where it was predicted (a marker
#: touching a surface of its hue grows a little to one side; clutter standing in for it is not centred).
TRACK_CENTRED = 0.35
#: A followed marker missing from the candidates is looked for by contrast at its prediction
#: (:func:`~mocap2anim.markers.candidates.find_candidate_near`) when it moves at most this many of its
#: radii a frame.
FILL_IN_SPEED = 1.0
#: ...and was last seen at most this many frames ago, moving at a speed measured between two consecutive
#: frames (a prediction carried further, or over a re-acquisition's gap, can be a marker radius or more off).
FILL_IN_GAP = 2
#: ...and the blob found there is at least this round (a marker half on a white rim and half on crema
#: measures 0.5-0.75; the ragged blobs of clutter that a looser fill-in drifted onto, 0.35-0.4).
FILL_IN_ROUNDNESS = 0.5
#: An outline that lines up less than ``candidates.CIRCLE_SURE_ALIGNMENT`` (a marker wholly inside a
#: surface of its hue) is the marker only within this many of its radii of its prediction.
WEAK_OUTLINE_REACH = 0.5
#: While tracking, the markers' sizes against their solved depths may spread this much (:data:`SIZE_SPREAD`
#: for acquisitions) when each blob is centred where predicted (:data:`TRACK_CENTRED`, plus a pixel):
#: blur and partial cover change a blob's size, the prediction vouches for its place.
TRACK_SIZE_SPREAD = 0.8
#: A followed marker is expected to keep the median of its last this many sizes (its labels kept).
RADIUS_MEMORY = 5
#: A re-acquisition this many frames after the last sighting or fewer carries the markers' velocity.
VELOCITY_GAP_FRAMES = 4
#: Two markers predicted closer than this many radii, edge to edge, are merging: the frame is lost,
#: unless they are told apart after all (:meth:`ThreePointTracker._told_apart`): each a round blob of
#: its own size (roundness :data:`CONFIRM_ROUNDNESS`) clear of the other, within its radius of its
#: prediction, and nearer its own prediction and its own last place than the other's by at least
#: :data:`APART_MARGIN` of a radius (a head that slows as the front marker passes a side one keeps them
#: apart).
MERGE_GAP = 0.5
APART_MARGIN = 1.0
APART_REASON = "tracked (markers predicted to merge, told apart)"
#: A new acquisition (no recent pose to follow) of markers that are not all round (the least round below
#: :data:`CONFIRM_ROUNDNESS`: motion blur, a marker partly hidden) waits for the next frame: when that
#: one, searched on its own, finds a rig pose within :data:`CONFIRM_DEG` of it, both are posed (the
#: first afterwards, :attr:`ThreePointPose.confirms`); otherwise the first stays lost. The sizes of such
#: blobs say little about their depths, and the sizes decide which marker is the front one: a blurred
#: frame alone now and then swaps the labels (a pose 30-70 deg off), never twice in a row the same way.
CONFIRM_ROUNDNESS = 0.75
CONFIRM_DEG = 12.0
#: A new acquisition within :data:`REACQUIRE_FRAMES` of the last sighting whose pose is farther than this
#: (degrees) from the last pose waits for the next frame too, however round its markers: it may correct a
#: last pose that was wrong, but under heavy blur the sizes that tell the front marker from a side one
#: lie, and a blurred frame then and again takes a front marker for a side one (a pose 60-80 deg off).
CONFIRM_TURN_DEG = 30.0
#: The frame after an acquisition, the markers' speed is not known yet: the search gate grows by this
#: many marker radii (a head turning 15 deg a frame moves its markers 3-4 radii).
UNKNOWN_SPEED_RADII = 3.0


@dataclass(frozen=True, slots=True)
class RigHypothesis:
    """One labelled triple of candidates and its pose.

    Attributes
    ----------
    index : (3,) int array
        Candidate indices of the left, right and front marker.
    points_px : (3, 2) float array
    quat_wxyz : (4,) float array
    translation_m : (3,) float array
    size_cost : float
        Sum of squared log ratios of observed to predicted marker radii.
    size_spread : float
        Their ratios' spread, max - min over the mean (:data:`SIZE_SPREAD`).
    cost : float
        What the chooser minimises (size, candidate quality, continuity).
    """

    index: np.ndarray
    points_px: np.ndarray
    quat_wxyz: np.ndarray
    translation_m: np.ndarray
    size_cost: float
    cost: float
    size_spread: float = 0.0


def rig_hypotheses(cands: Candidates, rig: HeadRig, camera: Camera, previous: np.ndarray | None = None,
                   predicted_px: np.ndarray | None = None, gate_px: float | None = None,
                   max_candidates: int = 10, position_weight: float = 1.0,
                   max_step_deg: float = MAX_STEP_DEG,
                   size_spread: float = SIZE_SPREAD) -> list[RigHypothesis]:
    """Every labelled triple of candidates that is a plausible pose of the rig, best first.

    A triple must have markers of similar size, a front marker no farther from the left-right
    midpoint than the rig allows at the depth the sizes give, and a P3P pose with every marker in
    front of the camera, the front one nearer than the other two's midpoint, a head-like orientation
    (:data:`MAX_TURN_DEG`, :data:`MAX_TILT_DEG`), and marker sizes that agree with the solved depths
    (:data:`SIZE_RATIO`, :data:`SIZE_SPREAD`). With a ``previous`` rotation, a pose more than
    ``max_step_deg`` away is not a hypothesis; with ``predicted_px`` (3, 2) the distance of each
    label's candidate from its prediction adds to the cost (times ``position_weight``), and with
    ``gate_px`` it must lie within that distance.

    Parameters
    ----------
    cands : Candidates
    rig : HeadRig
    camera : Camera
    previous : (4,) quaternion, optional
    predicted_px : (3, 2) float array, optional
    gate_px : float, optional
    max_candidates : int
        Only the best-scored this many candidates are combined.
    size_spread : float
        :data:`SIZE_SPREAD`, or looser when the markers are followed (their positions are evidence).

    Returns
    -------
    list of RigHypothesis, lowest cost first (empty when no triple is a rig).
    """
    k = min(len(cands), max_candidates)
    if k < 3:
        return []
    xy, radius, score = cands.xy_px[:k], cands.radius_px[:k], cands.score[:k]
    f = 0.5 * (camera.fx + camera.fy)
    R_m = rig.marker_diameter_m / 2
    allowed = None
    if predicted_px is not None and gate_px is not None:
        d = np.linalg.norm(xy[None, :, :] - predicted_px[:, None, :], axis=2)     # (3 labels, k)
        allowed = d <= gate_px
        if not allowed.any(axis=1).all():
            return []
    # Every labelling (left, right, front) of every triple, in a fixed order, screened at once by the
    # sizes and the rig's extent at the depth they give; P3P only for the survivors.
    index = _labellings(k)                                          # (M, 3)
    r = radius[index]
    z_est = f * R_m / r.mean(axis=1)
    left, right, front = xy[index[:, 0]], xy[index[:, 1]], xy[index[:, 2]]
    # Two markers' images centred within the larger one's radius are one blob (the nearer sphere hides
    # most of the other): a candidate found twice, by the range and by a near search, is not two markers.
    apart = np.all([np.linalg.norm(xy[index[:, i]] - xy[index[:, j]], axis=1)
                    >= np.maximum(r[:, i], r[:, j]) for i, j in ((0, 1), (0, 2), (1, 2))], axis=0)
    keep = ((r.max(axis=1) <= 2.2 * r.min(axis=1)) & apart
            & (np.linalg.norm(front - 0.5 * (left + right), axis=1)
               <= 1.6 * f * rig.b_m / z_est + 3 * r.max(axis=1))
            & (np.linalg.norm(left - right, axis=1) <= 1.6 * f * rig.a_m / z_est))
    if allowed is not None:
        keep &= allowed[0, index[:, 0]] & allowed[1, index[:, 1]] & allowed[2, index[:, 2]]
    labelled = index[keep]
    R, t, triple, _ = p3p_many(xy[labelled], rig, camera)
    cam = _rig_in_camera(rig, R, t)
    worn, turn = _worn(R, cam)
    # The markers' sizes agree with the depths solved.
    ratio = radius[labelled[triple]] * np.linalg.norm(cam, axis=2) / (f * R_m)     # (K, 3)
    ptp, mean = np.ptp(ratio, axis=1), ratio.mean(axis=1)
    sized = np.all((ratio >= SIZE_RATIO[0]) & (ratio <= SIZE_RATIO[1]), axis=1) & (ptp <= size_spread * mean)
    out: list[RigHypothesis] = []
    for k in np.flatnonzero(worn & sized):
        idx = labelled[triple[k]]
        pts = np.ascontiguousarray(xy[idx], dtype=np.float64)
        q = quat_from_matrix(R[k])
        size_cost = float(np.sum(np.log(ratio[k] / np.mean(ratio[k])) ** 2))
        cost = 10.0 * size_cost - float(np.sum(score[idx]))
        if previous is not None:
            step = math.degrees(float(quat_angle_between(q, previous)))
            if step > max_step_deg:
                continue
            cost += step / 10.0
        else:
            cost += float(turn[k]) / 90.0       # acquisition: of mirror poses, the one nearer frontal
        if predicted_px is not None:
            cost += position_weight * float(np.mean(np.sum((pts - predicted_px) ** 2, axis=1))) / 100.0
        out.append(RigHypothesis(idx, pts, q, t[k].astype(np.float64), size_cost, cost,
                                 float(ptp[k] / mean[k])))
    out.sort(key=lambda h: h.cost)
    return out


@functools.lru_cache(maxsize=None)
def _labellings(k: int) -> np.ndarray:
    """(M, 3) int array: for every triple of k candidates (in combination order), each choice of front
    marker (in the triple's order) and the two ways of labelling the others left and right."""
    rows = []
    for trio in itertools.combinations(range(k), 3):
        for front in trio:
            left_right = [i for i in trio if i != front]
            rows.append((left_right[0], left_right[1], front))
            rows.append((left_right[1], left_right[0], front))
    out = np.array(rows, dtype=np.int64).reshape(-1, 3)
    out.flags.writeable = False                 # shared by every call with this k
    return out


def _worn(R: np.ndarray, cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which of the rig's poses (R (K, 3, 3), its camera-frame points (K, 3, 3)) a worn rig can take, (K,)
    bool, and each one's turn from facing the camera in degrees (K,): facing it (:func:`_faces_camera`),
    turned at most :data:`MAX_TURN_DEG`, "down" within :data:`MAX_TILT_DEG` of the camera's."""
    turn = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    worn = (_faces_camera(cam) & (turn <= MAX_TURN_DEG)
            & (R[:, 1, 1] >= math.cos(math.radians(MAX_TILT_DEG))))
    return worn, turn


def _has_worn_pose(pts: np.ndarray, rig: HeadRig, camera: Camera) -> bool:
    """Whether the rig has a P3P pose from (3, 2) labelled points that a worn rig can take
    (:func:`_worn`)."""
    R, t, _, _ = p3p_many(pts.reshape(1, 3, 2), rig, camera)
    return bool(_worn(R, _rig_in_camera(rig, R, t))[0].any())


@dataclass(frozen=True, slots=True)
class RigCalibration:
    """What :func:`calibrate_rig` found.

    Attributes
    ----------
    marker : MarkerClass
        The rig markers' range (count 3).
    contrast : float
        The chosen markers' median contrast against their surround (see
        :class:`~mocap2anim.markers.candidates.Candidates`).
    least_contrast : float
        Their 10th percentile: a marker that sits against a surface nearly as vivid as itself (skin,
        a red cup) stands out this little from the start.
    radius_px : float
        The chosen markers' median radius.
    strict : bool
        All three markers stood out from their surround; False when one had to be taken against a
        neighbour as vivid as itself (then acquisitions allow that too).
    """

    marker: MarkerClass
    contrast: float
    strict: bool
    least_contrast: float = 0.0
    radius_px: float = 0.0


def calibrate_rig(frames: list[np.ndarray], rig: HeadRig, camera: Camera, mode: str = "colour",
                  colour: str = "orange") -> RigCalibration:
    """Find the rig markers' range from the first frames: the range whose candidates form a rig.

    The band with the most orange pixels is often the background's (brick, skin, a cup); the band
    that matters is the one in which three candidates are the rig, in as many frames as possible
    and among as little clutter as possible. Hue bands (colour, uv) around the histogram peaks of
    vivid pixels near the named ``colour``, or grey levels (intensity), are tried; the winner's range
    is then set from the chosen markers' own pixels, with saturation and value floors well below
    their palest and darkest (so that light can dip by half).

    Parameters
    ----------
    frames : list of (H, W, 3) uint8 BGR
    rig : HeadRig
    camera : Camera
    mode : {"colour", "intensity", "uv"}
    colour : str
        A name of :data:`~mocap2anim.markers.segment.COLOUR_HUES`, the markers' colour.

    Returns
    -------
    RigCalibration

    Raises
    ------
    InputError
        No range shows a rig in most of the frames.
    """
    if not frames:
        raise InputError("head-rig calibration needs at least one frame")
    hsvs = None if mode == "intensity" else [cv2.cvtColor(f, cv2.COLOR_BGR2HSV) for f in frames]
    ranges = _trial_ranges(frames, hsvs, mode, colour)
    prior = COLOUR_HUES.get(colour.lower()) if mode != "intensity" else None
    # First with every marker standing out from its surround; if no range shows a rig so, allow one
    # marker against a vivid neighbour (steadiness over the frames still guards the choice).
    # Bands near the named colour are tried first: static clutter of a neighbouring hue (a red
    # disc beside orange markers) can form a "rig" that stays put just as well.
    near = [r for r in ranges if prior is None or abs((_band_centre(r) - prior + 90) % 180 - 90) <= NEAR_HUE]
    far = [r for r in ranges if r not in near]
    enough = max(1, (len(frames) + 1) // 2)
    best, strict = None, True
    for group, all_three in ((near, True), (near, False), (far, True), (far, False)):
        if group and (best is None or best[3] < enough):
            best, strict = (_best_range(frames, hsvs, mode, group, rig, camera, prior, all_three=all_three),
                            all_three)
    if best is None or best[3] < enough:
        raise InputError(f"head-rig calibration found no {colour if mode != 'intensity' else 'bright'} range "
                         f"in which three markers form the rig in most of {len(frames)} frames; "
                         f"set it by hand (--head-ranges)")
    _, rng, chosen, _ = best
    cls = _refine_range(frames, hsvs, mode, rng, chosen)
    contrasts = np.concatenate([c.contrast for _, c in chosen])
    return RigCalibration(cls, float(np.median(contrasts)), strict, float(np.percentile(contrasts, 10)),
                          float(np.median(np.concatenate([c.radius_px for _, c in chosen]))))


#: Hue bands centred within this of the named colour are tried before the others (OpenCV hue units).
NEAR_HUE = 8


def _blob_sized(cands: Candidates) -> Candidates:
    """``cands`` with each radius its blob's (``sqrt(area / pi)``) rather than its edge's."""
    return dataclasses.replace(cands, radius_px=np.sqrt(cands.area_px / np.pi))


def _best_range(frames, hsvs, mode, ranges, rig, camera, prior, all_three: bool):
    """(score, range, chosen [(frame index, Candidates of the triple)], frames with a rig) or None."""
    best = None
    for rng in ranges:
        chosen, points = [], []
        for k, frame in enumerate(frames):
            # The blobs' sizes as the trial range cuts them, not their edges: a range that takes in
            # a surround of a near hue (a red object beside the markers) makes blobs that are not the
            # markers' size, and is not chosen; the markers' edges would still look like a rig.
            cands = _blob_sized(find_candidates(frame, rng, mode, hsv=None if hsvs is None else hsvs[k]))
            hyps = _unambiguous(rig_hypotheses(cands, rig, camera), cands, DEFAULT_ACQUIRE_CONTRAST,
                                all_three=all_three)
            if hyps:
                chosen.append((k, cands.take(hyps[0].index)))
                points.append((k, hyps[0].points_px))
        # A rig is the same three markers from frame to frame; clutter that happens to fit in one
        # frame does not stay put. Then: the markers that stand out most from their surround, and a
        # band near the named colour (static clutter of a neighbouring hue also "stays put").
        steady = sum(1 for (k0, p0), (k1, p1) in zip(points, points[1:])
                     if np.max(np.linalg.norm(p1 - p0, axis=1)) <= 30.0 * (k1 - k0))
        contrast = float(np.mean([np.mean(c.contrast) for _, c in chosen])) if chosen else 0.0
        off = abs((_band_centre(rng) - prior + 90) % 180 - 90) if prior is not None else 0.0
        key = steady + len(chosen) + 4.0 * contrast - off / 5.0
        if chosen and (best is None or key > best[0]):
            best = (key, rng, chosen, len(chosen))
    return best


def _band_centre(rng: MarkerRange) -> float:
    half = ((rng.h_max - rng.h_min) % 180) / 2
    return (rng.h_min + half) % 180


def _trial_ranges(frames, hsvs, mode: str, colour: str) -> list[MarkerRange]:
    if mode == "intensity":
        return [MarkerRange(v_min=int(v)) for v in range(240, 30, -15)]
    hist = np.zeros(180)
    for hsv in hsvs:
        sub = hsv[::2, ::2].reshape(-1, 3)
        vivid = sub[(sub[:, 1] >= 90) & (sub[:, 2] >= 50)]
        hist += np.bincount(vivid[:, 0], weights=vivid[:, 1].astype(float) * vivid[:, 2], minlength=180)[:180]
    smooth = np.convolve(np.concatenate([hist[-3:], hist, hist[:3]]), np.ones(7) / 7, mode="same")[3:-3]
    prior = COLOUR_HUES.get(colour.lower()) if mode == "colour" else None
    hues = np.arange(180)
    if prior is not None:
        near = np.abs((hues - prior + 90) % 180 - 90) <= 15
        smooth = np.where(near, smooth, 0.0)
    peaks = [h for h in hues if smooth[h] > 0 and smooth[h] >= smooth[(h - 1) % 180]
             and smooth[h] >= smooth[(h + 1) % 180]]
    peaks = sorted(peaks, key=lambda h: -smooth[h])[:4]
    if prior is not None and all(abs((p - prior + 90) % 180 - 90) > 3 for p in peaks):
        peaks.append(prior)
    out = []
    for p in peaks:
        for half in (4, 7, 11):
            for s_min in (80, 140):
                out.append(MarkerRange(h_min=int((p - half) % 180), h_max=int((p + half) % 180), s_min=s_min,
                                       v_min=40 if mode == "uv" else 50))
    return out


def _refine_range(frames, hsvs, mode: str, rng: MarkerRange, chosen) -> MarkerClass:
    """The range from the chosen markers' own pixels (inside 0.8 of their radius)."""
    px: list[np.ndarray] = []
    areas: list[float] = []
    for k, c in chosen:
        img = frames[k] if hsvs is None else hsvs[k]
        H, W = img.shape[:2]
        for (x, y), r, a in zip(c.xy_px, c.radius_px, c.area_px):
            x0, y0, x1, y1 = (max(int(x - r), 0), max(int(y - r), 0), min(int(x + r) + 1, W),
                              min(int(y + r) + 1, H))
            gy, gx = np.mgrid[y0:y1, x0:x1]
            inside = (gx - x) ** 2 + (gy - y) ** 2 <= (0.8 * r) ** 2
            patch = img[y0:y1, x0:x1][inside]
            px.append(patch if patch.ndim == 2
                      else cv2.cvtColor(patch.reshape(-1, 1, 3), cv2.COLOR_BGR2GRAY).ravel())
            areas.append(a)
    min_area, max_area = int(max(4, 0.2 * min(areas))), int(max(16, 5 * max(areas)))
    if mode == "intensity":
        v = np.concatenate(px)
        level = int(max(rng.v_min * 0.6, 0.5 * np.percentile(v, 5), 20))
        return MarkerClass("head", 3, MarkerRange(v_min=min(level, rng.v_min)), min_area, max_area)
    pixels = np.concatenate(px)
    hsv_px = np.ascontiguousarray(pixels.reshape(-1, 1, 3))          # already HSV
    in_band = range_mask(hsv_px, rng, mode, hsv=hsv_px).ravel() > 0
    pixels = pixels[in_band] if in_band.sum() > 10 else pixels
    hue = pixels[:, 0].astype(float)
    centre = float(np.angle(np.mean(np.exp(1j * hue * np.pi / 90))) * 90 / np.pi) % 180
    spread = float(np.percentile(np.abs((hue - centre + 90) % 180 - 90), 98)) + 4
    half = int(np.clip(np.ceil(spread), 4, 15))
    s_min = int(np.clip(0.7 * np.percentile(pixels[:, 1], 2), 50, rng.s_min))
    v_min = int(np.clip(0.45 * np.percentile(pixels[:, 2], 2), 25, rng.v_min))
    out = MarkerRange(h_min=int(round(centre - half)) % 180, h_max=int(round(centre + half)) % 180,
                      s_min=s_min, v_min=v_min)
    return MarkerClass("head", 3, out, min_area, max_area)


#: A new acquisition (nothing recent to follow) takes only round markers...
ACQUIRE_ROUNDNESS = 0.6
#: ...and only a triple that beats every triple of other candidates by this much cost.
ACQUIRE_MARGIN = 0.5
#: ...whose markers stand out from their surround by at least this fraction of the calibrated
#: markers' contrast (vividness against a ring around them)...
ACQUIRE_CONTRAST = 0.4
#: ...for round ones (:data:`CONFIRM_ROUNDNESS`) at the take's first acquisition, never more than this
#: fraction of the least contrast the calibrated markers showed (:attr:`RigCalibration.least_contrast`)...
LEAST_CONTRAST_SHARE = 0.8
#: ...and none smaller than this fraction of the calibrated markers' radius (specks of clutter far
#: apart make a "rig" metres away)...
ACQUIRE_MIN_RADIUS = 0.4
#: ...or, with a range set by hand, by this much.
DEFAULT_ACQUIRE_CONTRAST = 0.08


def _unambiguous(hyps: list[RigHypothesis], cands: Candidates, min_contrast: float,
                 unique: bool = True, all_three: bool = True, round_contrast: float | None = None,
                 min_radius_px: float = 0.0) -> list[RigHypothesis]:
    """The best hypothesis of a search over the whole frame, if it is clearly the rig (else none):
    round markers that stand out from their surround (fluorescent paint, retro-reflectors) by
    ``min_contrast`` (``round_contrast`` for the roundest, :data:`CONFIRM_ROUNDNESS`), none smaller than
    ``min_radius_px``, and, for a new acquisition (``unique``), no rival triple of other candidates
    nearly as good."""
    round_contrast = min_contrast if round_contrast is None else round_contrast

    def stands_out(index: np.ndarray) -> bool:
        c = cands.contrast[index]
        # Relative to what each must show: less for a round blob (a round marker against skin).
        share = c / np.where(cands.roundness[index] >= CONFIRM_ROUNDNESS, round_contrast, min_contrast)
        if all_three:
            return bool(share.min() >= 1.0)
        # Two of the three clearly; the third may sit against something as vivid as itself.
        return bool(np.sort(share)[1] >= 1.0 and c.min() >= -0.1)

    hyps = [h for h in hyps if np.all(cands.roundness[h.index] >= ACQUIRE_ROUNDNESS)
            and cands.radius_px[h.index].min() >= min_radius_px and stands_out(h.index)]
    if not hyps or not unique:
        return hyps[:1]
    best = hyps[0]
    for other in hyps[1:]:
        # A rival: another triple, or the same markers labelled otherwise (a front marker taken for
        # a side one gives a plausible pose too), with a different pose.
        if _different_poses(other, best):
            return [best] if other.cost - best.cost >= ACQUIRE_MARGIN else []
    return [best]


@dataclass(frozen=True)
class RigSearch:
    """What the tracker looked at in one frame, for a debug overlay (``track --debug-overlay``).

    Attributes
    ----------
    candidates : Candidates
        Every blob in the range that was considered.
    roi : tuple of (x0, y0, x1, y1), or None
        The windows searched while tracking (around each marker's prediction, overlapping ones merged);
        None for the whole frame.
    how : {"tracked", "apart", "reacquired", "acquired", "merging", "acquiring"}
    chosen : (3,) int array or None
        Candidate indices of the left, right and front marker, when a triple was chosen.
    hypotheses : int
        Plausible triples left after the geometry, continuity and ambiguity tests.
    range : MarkerRange
        The range used (its value floor follows the light).
    """

    candidates: Candidates
    roi: tuple[tuple[float, float, float, float], ...] | None
    how: str
    chosen: np.ndarray | None
    hypotheses: int
    range: MarkerRange


def _keeps_size(radius_px, off_px, radius, last_radius) -> np.ndarray:
    """Whether blobs of ``radius_px`` found ``off_px`` from a followed marker's prediction keep its size:
    within :data:`TRACK_SIZE_LOG` of its recent median ``radius`` or of its last ``last_radius``, or
    centred within :data:`TRACK_CENTRED` of its radius (arrays broadcast; the tracker's size test)."""
    log_r = np.log(np.maximum(radius_px, 1e-6))
    return ((np.abs(log_r - np.log(radius)) < TRACK_SIZE_LOG)
            | (np.abs(log_r - np.log(last_radius)) < TRACK_SIZE_LOG) | (off_px <= TRACK_CENTRED * radius))


def _around(points: np.ndarray, margin: float) -> tuple[float, float, float, float]:
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _closest_approach(start: np.ndarray, end: np.ndarray) -> float:
    """The least length of ``start + t (end - start)`` for t in [0, 1] ((2,) vectors): how near two points
    moving in straight lines come on the way."""
    step = end - start
    t = float(np.clip(-np.dot(start, step) / max(float(np.dot(step, step)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(start + t * step))


def _merged_boxes(boxes: list[tuple[float, float, float, float]]) -> list[tuple[float, float, float, float]]:
    """The boxes (x0, y0, x1, y1), overlapping ones replaced by the box around both (so that no blob is
    found twice)."""
    out = list(boxes)
    merged = True
    while merged:
        merged = False
        for i, j in itertools.combinations(range(len(out)), 2):
            a, b = out[i], out[j]
            if a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]:
                out[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                del out[j]
                merged = True
                break
    return out


_PERMUTATIONS = np.array(list(itertools.permutations(range(3))))


def _mirror_between(hyp: RigHypothesis, rig: HeadRig, camera: Camera) -> bool:
    """Whether ``hyp`` puts the front marker outside the other two (a head turned beyond 45 deg) while
    the same three blobs labelled the seed's way (the middle one the front) are a plausible rig pose
    as well, whatever their sizes say.

    Only the markers' sizes tell these two apart, and a marker's blob against a surface of its own hue
    grows into it or loses its rim (17-25 % of its radius in the espresso scenes): an acquisition then
    took a front marker for a side one, 70-110 deg off. A head facing the camera is the likelier, so a
    new acquisition of the other waits for a frame that shows it unambiguously.
    """
    seed = order_seed_rule(hyp.points_px)
    if np.array_equal(seed, np.arange(3)):
        return False
    return _has_worn_pose(np.ascontiguousarray(hyp.points_px[seed], dtype=np.float64), rig, camera)


def _different_poses(a: RigHypothesis, b: RigHypothesis) -> bool:
    """Whether two hypotheses are different poses (not one pose found twice), as :func:`_unambiguous`
    tells rivals apart."""
    return math.degrees(float(quat_angle_between(a.quat_wxyz, b.quat_wxyz))) > 5.0


def _cheapest_per_labelling(hyps: list[RigHypothesis]) -> list[RigHypothesis]:
    """``hyps`` with one hypothesis per labelled triple and pose (the cheapest), lowest cost first."""
    best: dict[tuple, RigHypothesis] = {}
    for h in hyps:
        q = h.quat_wxyz if h.quat_wxyz[0] >= 0 else -h.quat_wxyz
        key = (tuple(int(i) for i in h.index), tuple(np.round(q, 6)))
        if key not in best or h.cost < best[key].cost:
            best[key] = h
    return sorted(best.values(), key=lambda h: h.cost)


def _labels_follow(points: np.ndarray, predicted: np.ndarray) -> bool:
    """Whether labelling ``points`` (3, 2) as they are puts them nearest the ``predicted`` (3, 2) points
    of the same labels, of all six ways of labelling them."""
    cost = np.linalg.norm(points[_PERMUTATIONS] - predicted[None], axis=2).sum(axis=1)
    return bool(cost[0] <= cost.min() + 1e-9)


def follow(tracker: "ThreePointTracker", frames) -> list[ThreePointPose]:
    """The tracker's pose for every frame, each acquisition that a later frame confirmed put in place of
    the lost frame it was reported as (:attr:`ThreePointPose.confirms`), and the frames found again by
    following the rig backwards (:attr:`ThreePointPose.revises`) in place of theirs."""
    poses: list[ThreePointPose] = []
    for image in frames:
        pose = tracker(image)
        if pose.revises:
            poses[len(poses) - len(pose.revises):] = pose.revises
        poses.append(pose)
    return poses


def _lost(reason: str, approx: bool) -> ThreePointPose:
    return ThreePointPose(False, np.full(4, np.nan), None if approx else np.full(3, np.nan), float("nan"),
                          np.full((3, 2), np.nan), reason=reason)


class ThreePointTracker:
    """Find the three rig markers among the candidates, label them and solve the head pose, per frame.

    Each frame: candidates in the markers' range (near the predicted positions when tracking, else
    in the whole frame), the labelled triple that is a plausible rig pose (:func:`rig_hypotheses`),
    continuity with the last poses (a search window around each marker's constant-velocity
    prediction, a bounded rotation per frame). When no triple is a rig, the frame is lost: a lost
    frame is data, a wrong pose is a defect. The markers' own brightness sets the value floor as the
    light changes (anchored to the calibrated floor, so it cannot drift into the background).

    Parameters
    ----------
    camera : Camera
    rig : HeadRig
    marker : MarkerClass or None
        The rig markers' range. None: calibrated from the first frames (:meth:`warm_up`).
    mode : {"colour", "intensity", "uv"}
    approx : bool
        Report the seed's approximation (``markers3-approx``, eq. 3.4-3.6) from the chosen triple
        instead of the perspective pose; the choice of the triple is the same.
    colour : str
        The markers' colour name, a hint for the calibration.
    """

    warmup_frames = 10

    def __init__(self, camera: Camera, rig: HeadRig = HeadRig(), marker: MarkerClass | None = None,
                 mode: str = "colour", approx: bool = False, colour: str = "orange"):
        if marker is not None and marker.count != 3:
            raise InputError(f"the head rig has 3 markers, the marker class says {marker.count}")
        self.camera, self.rig, self.marker, self.mode, self.approx = camera, rig, marker, mode, approx
        self.colour = colour
        self._previous: np.ndarray | None = None       # last rotation (perspective), for continuity
        self._points: np.ndarray | None = None          # last labelled points (3, 2)
        self._velocity = np.zeros((3, 2))
        self._velocity_measured = False
        self._radii = np.ones(3)                        # the labelled markers' radii, px (RADIUS_MEMORY)
        self._recent_radii: list[np.ndarray] = []        # their last few measurements, (3,) each
        self._since_seen = 10 ** 6
        self._marker_v: list[float] = []
        self.acquire_contrast = DEFAULT_ACQUIRE_CONTRAST
        self.round_acquire_contrast = DEFAULT_ACQUIRE_CONTRAST
        self.acquire_min_radius = 0.0
        self.acquire_all_three = True
        self._calibrated_contrast: float | None = None  # the calibrated markers' median contrast
        self.rejected = 0                               # candidates seen but not chosen, last frame
        self.last_search: RigSearch | None = None       # what the last frame's search saw
        self._backwards = False         # following the rig back into frames it lost (_track_back)
        self._pending: RigHypothesis | None = None      # this frame's acquisition, waiting for the next
        self._waiting: RigHypothesis | None = None      # the frame before's, waiting for this one
        self._confirming: RigHypothesis | None = None   # this frame confirms that acquisition
        self.confirmed_search: RigSearch | None = None  # the search of the frame the last pose confirms
        self._roi: tuple[tuple[float, float, float, float], ...] | None = None
        self._gap: list[np.ndarray] = []                 # the frames lost since the last posed one
        self._after_gap: tuple[list[np.ndarray], ThreePointPose, RigSearch | None] | None = None
        self.revised_searches: tuple[RigSearch | None, ...] = ()   # the searches of the last revises

    @property
    def needs_warmup(self) -> bool:
        return self.marker is None

    def warm_up(self, frames: list[np.ndarray]) -> MarkerClass:
        """Calibrate the marker range from the first frames; returns the class chosen."""
        found = calibrate_rig(list(frames), self.rig, self.camera, self.mode, self.colour)
        self.marker = found.marker
        self.acquire_contrast = max(DEFAULT_ACQUIRE_CONTRAST, ACQUIRE_CONTRAST * found.contrast)
        # At the first acquisition a round marker needs as much contrast as the calibrated markers showed,
        # not more: one seen against skin in every calibration frame must not be refused for it.
        least = LEAST_CONTRAST_SHARE * found.least_contrast
        self.round_acquire_contrast = max(DEFAULT_ACQUIRE_CONTRAST, min(self.acquire_contrast, least))
        self.acquire_min_radius = ACQUIRE_MIN_RADIUS * found.radius_px
        self.acquire_all_three = found.strict
        self._calibrated_contrast = found.contrast
        return self.marker

    def _marker_class(self) -> MarkerClass:
        if self.marker is None:
            raise InputError("the head-rig marker range is not set: give it or call warm_up() first")
        return self.marker

    def _range(self) -> MarkerRange:
        rng = self._marker_class().range
        if len(self._marker_v) >= 3:
            # Follow the light: the floor sits well below the markers' recent brightness, never above
            # the calibrated floor.
            floor = int(np.clip(0.5 * np.median(self._marker_v[-10:]), 20, rng.v_min))
            if floor != rng.v_min:
                rng = MarkerRange(rng.h_min, rng.h_max, rng.s_min, rng.s_max, floor, rng.v_max)
        return rng

    def __call__(self, image: np.ndarray) -> ThreePointPose:
        return self._filled_back(image, self._track(image))

    def _filled_back(self, image: np.ndarray, pose: ThreePointPose) -> ThreePointPose:
        """``pose``, with the frames of the gap before it found again by following the rig backwards
        (:attr:`ThreePointPose.revises`) once it is followed again: a pose and the one after it, with the
        markers' speed between them."""
        self.revised_searches = ()
        after, self._after_gap = self._after_gap, None
        if not pose.found or pose.reason == APART_REASON:
            # (A frame whose merging markers were told apart is in the gap too: followed back, it may
            # be posed again.)
            self._gap.append(image)
            while len(self._gap) > BACKFILL_FRAMES or sum(g.nbytes for g in self._gap) > BACKFILL_BYTES:
                self._gap.pop(0)
            return pose
        if pose.confirms is not None:
            # The frame before was reported lost while its acquisition waited; the frames before it are
            # the gap.
            first, gap = pose.confirms, self._gap[:-1]
            self._gap = []
            return self._revised(pose, gap, first, self.confirmed_search)
        if self._gap:
            # The first pose after a gap: the next frame, if followed from it, gives the markers' speed.
            self._after_gap = (self._gap, pose, self.last_search)
            self._gap = []
            return pose
        if after is not None and self.last_search is not None and self.last_search.how == "tracked":
            gap, first, first_search = after
            return self._revised(pose, gap, first, first_search)
        return pose

    def _revised(self, pose: ThreePointPose, gap: list[np.ndarray], first: ThreePointPose,
                 first_search: "RigSearch | None") -> ThreePointPose:
        """``pose`` revising the ``gap`` before ``first`` (the pose of the frame before ``pose``), and
        ``first`` itself when it is the acquisition ``pose`` confirms."""
        earlier, searches = self._track_back(gap, first, pose)
        if not earlier and pose.confirms is None:
            return pose
        self.revised_searches = (*searches, first_search)
        return dataclasses.replace(pose, revises=(*earlier, first))

    def _track_back(self, gap: list[np.ndarray], first: ThreePointPose, second: ThreePointPose
                    ) -> tuple[list[ThreePointPose], list["RigSearch | None"]]:
        """The poses of the last frames of the ``gap`` (time order, ending with the frame before
        ``first``) found by following the rig backwards from ``first`` (the frame after the gap) and
        ``second`` (the one after it): as forwards, from the markers' places, speed (reversed), sizes
        and rotation, until it is lost for longer than :data:`TRACK_FRAMES` or would need a new
        acquisition; with the search of each."""
        back = copy.copy(self)              # followed with _track: it keeps no gap of its own
        back._gap, back._after_gap = [], None
        back._previous = first.quat_wxyz.copy()
        back._points = first.points_px.copy()
        back._velocity = first.points_px - second.points_px
        back._velocity_measured, back._since_seen = True, 1
        back._recent_radii, back._radii = list(self._recent_radii), self._radii.copy()
        back._marker_v = list(self._marker_v)
        back._pending = back._waiting = back._confirming = None
        back.last_search = back.confirmed_search = None
        # Followed backwards the reversed speed predicts less well: a marker's size stays its own
        # evidence (a blob of the cup's rim at a prediction of the blurred front marker had stood in for
        # it at the followed size, a pose 3 -> 8 deg off over the two frames before), and markers
        # predicted past each other are merging (_search).
        back._backwards = True
        found: list[ThreePointPose] = []
        searches: list[RigSearch | None] = []
        for image in reversed(gap):
            p = back._track(image)
            search = back.last_search
            assert search is not None, "every frame tracked leaves its search"
            if (p.found and search.how != "tracked") or (not p.found and back._since_seen > TRACK_FRAMES):
                break
            found.append(dataclasses.replace(p, reason="tracked backwards") if p.found and p.reason else p)
            searches.append(dataclasses.replace(search, how="tracked backwards"))
        # Lost frames at the far end of what was followed back stay as they were reported.
        while found and not found[-1].found:
            found.pop()
            searches.pop()
        return found[::-1], searches[::-1]

    def _track(self, image: np.ndarray) -> ThreePointPose:
        self._marker_class()
        self._roi = None
        self._confirming = None
        waiting_search = self.last_search              # the frame before's search
        self._waiting, self._pending = self._pending, None
        hyps, cands, how = self._search(image)
        self.rejected = max(len(cands) - 3, 0)
        self.last_search = RigSearch(cands, self._roi, how, hyps[0].index if hyps else None, len(hyps),
                                     self._range())
        self.confirmed_search = None
        if not hyps:
            self._since_seen += 1
            if how == "acquiring":
                return _lost("a rig found in this frame alone: the next frame must agree", self.approx)
            return _lost(f"no triple of the {len(cands)} candidate(s) is a plausible rig pose", self.approx)
        confirms = None
        if self._confirming is not None:
            # This frame agrees with the acquisition of the one before: that one is posed after all.
            hyp = self._confirming
            confirms = self._posed(hyp, 0.0, "acquired (confirmed by the next frame)")
            assert waiting_search is not None, "a waiting acquisition keeps its search"
            self.confirmed_search = dataclasses.replace(waiting_search, how="acquired", chosen=hyp.index,
                                                        hypotheses=1)
        best = hyps[0]
        points = best.points_px
        residual = 0.0
        if how == "apart":
            # Posed, but followed on as if lost: the markers' places and speed stay those measured before
            # (a speed measured as two markers pass each other, carried over the frames they stay merged,
            # puts them past each other where a head that turned back has not, labels swapped).
            self._since_seen += 1
            return self._posed(best, 0.0, APART_REASON)
        # Whether the velocity was measured between this frame and one at most FILL_IN_GAP frames before,
        # both tracked (a fill-in trusts only such a prediction: carried further, or over a
        # re-acquisition, it can be a marker radius or more off).
        self._velocity_measured = (self._points is not None and self._since_seen <= FILL_IN_GAP
                                   and how == "tracked")
        if self._points is not None and self._since_seen <= TRACK_FRAMES:
            predicted = self._points + self._velocity * self._since_seen
            residual = float(np.sqrt(np.mean(np.sum((points - predicted) ** 2, axis=1))))
            self._velocity = (points - self._points) / self._since_seen
        elif self._points is not None and how == "reacquired" and self._since_seen <= VELOCITY_GAP_FRAMES:
            # Found again soon, near where they were heading: the same markers, so their motion since
            # is the velocity (a head turning fast when the markers merged keeps turning).
            self._velocity = (points - self._points) / self._since_seen
        else:
            self._velocity = np.zeros((3, 2))
        if confirms is not None:
            self._velocity = points - confirms.points_px
            self._velocity_measured = True
        self._points, self._since_seen = points, 1
        # A marker's size is the median of its last few: a blob that merges with it for a frame (an
        # orange ball passing) does not become the size it is expected to keep.
        self._recent_radii = ([] if how == "acquired" else self._recent_radii[-(RADIUS_MEMORY - 1):]) + [
            cands.radius_px[best.index].astype(np.float64)]
        self._radii = np.median(np.array(self._recent_radii), axis=0)
        self._remember_brightness(image, points)
        pose = self._posed(best, residual, how)
        return dataclasses.replace(pose, confirms=confirms) if confirms is not None else pose

    def _posed(self, hyp: RigHypothesis, residual: float, how: str) -> ThreePointPose:
        points = hyp.points_px
        violated = not np.array_equal(np.arange(3), order_seed_rule(points))
        q, t = hyp.quat_wxyz, hyp.translation_m
        if self._previous is not None and np.dot(q, self._previous) < 0:
            q = -q
        self._previous = q
        if self.approx:
            qa = pose_approx(points, self.rig)
            return ThreePointPose(True, qa, None, residual, points, violated)
        return ThreePointPose(True, q, t, residual, points, violated, reason=how)

    def _search(self, image: np.ndarray) -> tuple[list[RigHypothesis], Candidates, str]:
        """The hypotheses for this frame, the candidates they came from, and how they were found.

        - Just seen (up to :data:`TRACK_FRAMES` frames ago; the frame before only, while the markers'
          speed was never measured): only near each marker's prediction, with a bounded rotation.
          Nothing there is a lost frame (merged or hidden markers), not a search of the whole frame,
          where clutter could stand in for a hidden marker.
        - Lost for a while (up to :data:`REACQUIRE_FRAMES`): the whole frame, round, vivid markers
          near where they were heading or where they were (the head turned back), or else a clear new
          acquisition.
        - Otherwise: a new acquisition, only when one triple is clearly the rig.
        """
        cls, rng = self._marker_class(), self._range()
        since = self._since_seen
        # Followed only while the prediction is worth something: not over a gap when the markers'
        # speed was never measured (lost the frame after an acquisition: a fast head is then anywhere).
        if self._points is not None and since <= TRACK_FRAMES and (since == 1 or self._velocity.any()):
            predicted = self._points + self._velocity * since
            # (Followed backwards, the reversed speed predicts less well: two markers predicted past each
            # other since they were last seen are as ambiguous as two predicted to touch. The gap is
            # then the least on the way: a front marker predicted past a side one had swapped labels.)
            gaps = [(_closest_approach(self._points[i] - self._points[j], predicted[i] - predicted[j])
                     if self._backwards else float(np.linalg.norm(predicted[i] - predicted[j])))
                    - self._radii[i] - self._radii[j] for i, j in ((0, 1), (0, 2), (1, 2))]
            close = [pair for pair, gap in zip(((0, 1), (0, 2), (1, 2)), gaps)
                     if gap < MERGE_GAP * float(self._radii.mean())]
            if close and not self._velocity_measured:
                # Two markers about to overlap: one blob, or two whose labels cannot be told apart.
                # Lost until they part (the prediction carries on), never a guess.
                return [], find_candidates(image, rng, self.mode, cls.min_area_px, cls.max_area_px,
                                           roi=_around(predicted, 3 * float(self._radii.mean()))), "merging"
            near = max(2.5 * float(self._radii.mean()), 12.0)
            gate = near + 1.5 * float(np.abs(self._velocity).max()) * since
            if not self._velocity.any():
                # Just acquired, the markers' speed not yet known: a fast head moves several radii a frame.
                gate += UNKNOWN_SPEED_RADII * float(self._radii.mean()) * since
            # Only where a marker may be (within the gate of its prediction, and its blob around that):
            # in clutter, the box around all three holds five times the pixels and most of the blobs.
            reach = gate + 2.0 * float(self._radii.max())
            self._roi = tuple(_merged_boxes([_around(xy[None], reach) for xy in predicted]))
            cands = Candidates.empty()
            for box in self._roi:
                cands = cands.joined(find_candidates(image, rng, self.mode, cls.min_area_px, cls.max_area_px,
                                                     roi=box))
            cands = self._fill_in(image, rng, cands, predicted)
            if len(cands):
                # Nearest a prediction first: the triple is combined from the first few.
                cands = cands.take(np.argsort(np.min(np.linalg.norm(
                    cands.xy_px[:, None, :] - predicted[None], axis=2), axis=1), kind="stable"))
            cands = self._sized_by_prediction(cands, predicted)
            hyps = rig_hypotheses(cands, self.rig, self.camera, self._previous, predicted, gate,
                                  max_step_deg=MAX_STEP_DEG * since, size_spread=TRACK_SIZE_SPREAD)

            def off(h: RigHypothesis) -> np.ndarray:
                """(3,) each marker's distance from its prediction."""
                return np.linalg.norm(h.points_px - predicted, axis=1)

            def centred(h: RigHypothesis) -> np.ndarray:
                """(3,) whether each marker lies within TRACK_CENTRED of its radius, plus a pixel, of its
                prediction."""
                return off(h) <= TRACK_CENTRED * self._radii + 1.0

            # Sizes spread beyond SIZE_SPREAD only in a triple centred on its predictions.
            hyps = [h for h in hyps if h.size_spread <= SIZE_SPREAD or np.all(centred(h))]
            # The gate widens with the markers' speed (a fast head is predicted less well); what is
            # found out there, beyond a marker's own reach, must look like a marker (stand out from its
            # surround as the calibrated ones do), not a dull blob of clutter in the markers' hue.
            # Just acquired, the speed unknown: a blob beyond a marker's own radius must look like one
            # already (a blob of crema 14 px off stood in for a marker, and the pose drifted 2-3 deg a frame).
            # And beyond a marker's own radius, a blob no more vivid than its surround is clutter of the
            # markers' hue (crema 23 px from a hidden marker's place), not the marker.
            own = near if self._velocity.any() else float(self._radii.mean())

            def placed(h: RigHypothesis) -> bool:
                """Whether each marker of ``h`` may be where it is found, looking as it does."""
                d, c, roundness = off(h), cands.contrast[h.index], cands.roundness[h.index]
                like_marker = (c >= self.acquire_contrast) & (roundness >= CONFIRM_ROUNDNESS)
                vivid = c >= TRACK_CONTRAST_SHARE * self.acquire_contrast
                # A ragged blob away from the prediction is the marker merged with something of its hue
                # (an orange ball passing over it), its centroid pulled off the marker.
                return bool(np.all(((d <= own) | like_marker) & ((d <= self._radii) | vivid)
                                   & ((c > TRACK_MIN_CONTRAST) | (since == 1))
                                   & (centred(h) | (roundness >= FILL_IN_ROUNDNESS))))

            hyps = [h for h in hyps if placed(h)]
            # Each marker keeps its size from frame to frame (its recent median's, or its last one's: a
            # highlight or the crema throws single measurements off by a third): an orange ball or a
            # sliver of a half-hidden marker near the prediction is not it. When the triple that fits best
            # fails that, the frame is lost: the next best is then often clutter standing in for it.
            last = self._recent_radii[-1] if self._recent_radii else self._radii
            keeps = [bool(np.all(_keeps_size(cands.radius_px[h.index], off(h), self._radii, last)))
                     for h in hyps]
            kept = [h for h, k in zip(hyps, keeps) if k]
            if hyps and not keeps[0] and kept:
                # The triple that fits best has a marker of the wrong size. A part of the same blob
                # (a marker split by a finger) may stand for it; a blob elsewhere is clutter
                # standing in for it: then the frame is lost.
                best, other = hyps[0], kept[0]
                moved = np.linalg.norm(cands.xy_px[other.index] - cands.xy_px[best.index], axis=1)
                if np.any(moved > self._radii):
                    return [], cands, "tracked"
            if close:
                # Predicted to overlap: only a triple whose two close markers are plainly two.
                if kept and self._told_apart(kept[0], cands, predicted, close):
                    return kept[:1], cands, "apart"
                return [], cands, "merging"
            return kept, cands, "tracked"
        cands = find_candidates(image, rng, self.mode, cls.min_area_px, cls.max_area_px)
        # Only candidates that could pass an acquisition are combined (it keeps the search small).
        cands = cands.take(np.flatnonzero((cands.roundness >= ACQUIRE_ROUNDNESS) & (cands.contrast >= -0.1)))
        if self._points is not None and since <= REACQUIRE_FRAMES:
            predicted = self._points + self._velocity * since
            gate = (max(4.0 * float(self._radii.mean()), 20.0)
                    + float(np.abs(self._velocity).max())) * (1 + since)
            # Two futures: the head kept its motion while the markers were lost (a fast turn through
            # merged markers), or it stopped there and turned back (a turn that ends where the front
            # marker meets a side one). Their labellings are mirror poses that P3P fits equally well.
            # Each future proposes its own, measured from its own expected places and rotation so that
            # the costs compare; the markers' sizes choose, and when they cannot tell the two apart the
            # frame is lost (:func:`_unambiguous`).
            futures = [(predicted, self._previous)]
            if self._velocity.any():
                heading = pose_perspective(predicted, self.rig, self.camera, self._previous)
                futures = [(predicted, self._previous if heading is None else heading[0]),
                           (self._points, self._previous)]
            hyps, preferred = [], []
            for expected, rotation in futures:
                found = rig_hypotheses(cands, self.rig, self.camera, rotation, expected, gate,
                                       position_weight=1.0 / since, max_step_deg=MAX_STEP_DEG * since)
                # Markers found again keep their labels: each lies nearer its own expected place than
                # the others' do (a front marker re-found where a side one was heading is a label swap,
                # a pose 40-90 deg off that the wide gate and turn bound of a re-acquisition let through).
                kept = [h for h in found if _labels_follow(h.points_px, expected)]
                hyps.extend(kept)
                preferred.extend(kept[:1])
            hyps = _cheapest_per_labelling(hyps)
            if len(preferred) == 2 and _different_poses(*preferred):
                # Each future prefers its own labelling of the same blobs: the motion cannot tell which
                # happened (the place and turn each is measured from favour its own), the sizes can (the
                # front marker is the nearest, so the largest), or the frame stays lost. Was: the
                # cheaper in all, and a head that turned back as the front marker met the left one
                # was posed as the turn carried on, 30-110 deg off for 20 frames on a plain background.
                by_size = sorted(preferred, key=lambda h: h.size_cost)
                decisive = by_size[1].size_cost - by_size[0].size_cost >= FUTURE_SIZE_MARGIN
                hyps = [h for h in hyps if not _different_poses(h, by_size[0])] if (
                    decisive and self._sizes_tell(by_size[0], cands)) else []
            hyps = self._unambiguous(hyps, cands)
            # The front marker found outside the other two (the turn carried on past a side marker
            # while they were lost), where the seed's labelling (the head turned back) fits as well:
            # only the sizes tell the two apart, and blobs on a surface of their own hue lie about
            # theirs (a head turned back over the crema was posed as its mirror, 60-75 deg off).
            if (hyps and not self._sizes_tell(hyps[0], cands)
                    and _mirror_between(hyps[0], self.rig, self.camera)):
                hyps = []
            if hyps:
                return (hyps, cands, "reacquired") if self._confirmed(hyps[0], cands) else ([], cands,
                                                                                             "acquiring")
        # A new acquisition; after a loss it may also correct a last pose that was wrong. Markers that
        # are not all round wait for the next frame to agree (:data:`CONFIRM_ROUNDNESS`).
        hyps = self._unambiguous(rig_hypotheses(cands, self.rig, self.camera), cands)
        if hyps and _mirror_between(hyps[0], self.rig, self.camera):
            hyps = []
        if not hyps:
            return hyps, cands, "acquired"
        if self._confirmed(hyps[0], cands, after_loss=self._points is not None and since <= REACQUIRE_FRAMES):
            return hyps, cands, "acquired"
        return [], cands, "acquiring"

    def _told_apart(self, hyp: RigHypothesis, cands: Candidates, predicted: np.ndarray,
                    close: list[tuple[int, int]]) -> bool:
        """Whether the markers of each pair in ``close`` (predicted to overlap) are, in ``hyp``, two round
        blobs of their own sizes, clear of each other, each within its radius of its prediction
        (``predicted``, (3, 2)) and nearer both its own prediction and its own last place than the
        other's by :data:`APART_MARGIN` radii (:data:`MERGE_GAP`)."""
        assert self._points is not None, "called while the markers are followed"
        xy, radius = cands.xy_px[hyp.index], cands.radius_px[hyp.index]
        roundness = cands.roundness[hyp.index]
        last = self._recent_radii[-1] if self._recent_radii else self._radii
        off = np.linalg.norm(xy - predicted, axis=1)
        for i, j in close:
            pair = np.array([i, j])
            if (np.any(roundness[pair] < CONFIRM_ROUNDNESS)
                    or not np.all(_keeps_size(radius[pair], off[pair], self._radii[pair], last[pair]))
                    or np.linalg.norm(xy[i] - xy[j]) <= radius[i] + radius[j]
                    or np.any(off[pair] > self._radii[pair])):
                return False
            # Nearer its own marker than the other's, both where the motion carries them and where they
            # were last seen: a head that turned back as the front marker met a side one puts the
            # carried-on predictions past each other, and the labels by them are the mirror pose's.
            for expected in (predicted, self._points):       # (3, 2) each
                own = np.linalg.norm(xy[i] - expected[i]) + np.linalg.norm(xy[j] - expected[j])
                swapped = np.linalg.norm(xy[i] - expected[j]) + np.linalg.norm(xy[j] - expected[i])
                if swapped - own < APART_MARGIN * float(self._radii[pair].mean()):
                    return False
        return True

    def _sized_by_prediction(self, cands: Candidates, predicted: np.ndarray) -> Candidates:
        """``cands`` with the followed radius of a marker for each blob centred on its prediction
        (:data:`TRACK_CENTRED` of its radius, plus a pixel) whose own size is off the marker's by
        :data:`TRACK_SIZE_LOG` or more, when no blob of the marker's size lies within its radius of the
        prediction: the prediction vouches for the blob, whose size says little under motion blur and
        heavy compression (a streak measures 12 px and the marker beside it, dim and frayed, 5, where
        both are 9), and the triple's size tests would refuse it. The pose's own tests still judge the
        triple."""
        if not len(cands) or self._backwards:
            return cands
        d = np.linalg.norm(cands.xy_px[:, None, :] - predicted[None], axis=2)        # (K, 3)
        sized = np.abs(np.log(cands.radius_px[:, None] / self._radii[None])) < TRACK_SIZE_LOG
        # (Where a blob of the marker's size lies within its radius of the prediction, that one stands.)
        wanted = ~np.any(sized & (d <= self._radii[None]), axis=0)                    # (3,)
        nearest = np.argmin(d, axis=1)
        k = np.arange(len(cands))
        on = (wanted[nearest] & ~sized[k, nearest]
              & (d[k, nearest] <= TRACK_CENTRED * self._radii[nearest] + 1.0))
        if not on.any():
            return cands
        return replace(cands, radius_px=np.where(on, self._radii[nearest], cands.radius_px))

    def _fill_in(self, image: np.ndarray, rng: MarkerRange, cands: Candidates,
                 predicted: np.ndarray) -> Candidates:
        """``cands`` and, for each followed marker with no candidate within its radius of its prediction
        that could be it (none, or only blobs larger than it and ragged, or pieces its size test would
        refuse), the blob that stands out there
        by contrast (:func:`find_candidate_near`: a marker on a surface of its own hue merges with it in
        the range), when the prediction is a good one (:data:`FILL_IN_SPEED`, :data:`FILL_IN_GAP`)."""
        if self._since_seen > FILL_IN_GAP or not self._velocity_measured:
            return cands
        last = self._recent_radii[-1] if self._recent_radii else self._radii
        for xy, r, r_last, v in zip(predicted, self._radii, last, np.linalg.norm(self._velocity, axis=1)):
            if len(cands):
                off = np.linalg.norm(cands.xy_px - xy, axis=1)
                # A blob there stands for the marker unless it is larger than the marker and ragged (the
                # marker merged with a surface of its hue: crema, a red cup), or the marker's size test
                # would refuse it (a piece of a marker split by a highlight). A smaller ragged one that
                # keeps the size is the marker itself, foreshortened or partly hidden.
                merged = (cands.area_px > np.pi * r * r) & (cands.roundness < FILL_IN_ROUNDNESS)
                if np.any((off <= r) & ~merged & _keeps_size(cands.radius_px, off, r, r_last)):
                    continue
            # Within its radius only: farther out, a blob of the same hue (an orange ball touching it) is
            # likelier than the marker, which the prediction places well.
            # By contrast first; on a surface of the marker's own hue and vividness (the crema) by its
            # round outline.
            # A fast marker is predicted too loosely for the first within its radius (the brightest blob
            # there need not be it); the second asks for a circle of its size.
            finders = (lambda: find_candidate_near(image, rng, self.mode, xy, float(r), max(float(r), 4.0)),
                       lambda: find_circle_near(image, rng, self.mode, xy, float(r), max(float(r), 4.0),
                                                weak_within_px=WEAK_OUTLINE_REACH * float(r)))
            for find in finders[int(v > FILL_IN_SPEED * r):]:
                local = find()
                if (len(local) and abs(math.log(float(local.radius_px[0]) / r)) < TRACK_SIZE_LOG
                        and local.roundness[0] >= FILL_IN_ROUNDNESS):
                    cands = cands.joined(local)
                    break
        return cands

    def _unambiguous(self, hyps: list[RigHypothesis], cands: Candidates) -> list[RigHypothesis]:
        # The calibration saw these markers in the take's first frames: until the first acquisition a
        # round one needs only the contrast they showed there. Later, a weak blob is likelier clutter
        # standing in for a marker (a re-acquisition with two labels swapped passes the geometry).
        first = self._points is None
        return _unambiguous(hyps, cands, self.acquire_contrast, all_three=self.acquire_all_three,
                            round_contrast=self.round_acquire_contrast if first else self.acquire_contrast,
                            min_radius_px=self.acquire_min_radius)

    def _sizes_tell(self, hyp: RigHypothesis, cands: Candidates) -> bool:
        """Whether the markers' sizes can be believed: each stands out from its surround nearly as
        the calibrated markers did (:data:`SIZE_TRUST_CONTRAST`); against a surface of its own hue a
        blob grows into it or loses its rim. A range set by hand has no such measure: believed."""
        if self._calibrated_contrast is None:
            return True
        return bool(cands.contrast[hyp.index].min() >= SIZE_TRUST_CONTRAST * self._calibrated_contrast)

    def _confirmed(self, hyp: RigHypothesis, cands: Candidates, after_loss: bool = False) -> bool:
        """Whether a new acquisition may be taken (:data:`CONFIRM_ROUNDNESS`; ``after_loss``:
        :data:`CONFIRM_TURN_DEG`); if not, it waits for the next frame to agree."""
        waiting = self._waiting
        if waiting is not None:
            if math.degrees(float(quat_angle_between(hyp.quat_wxyz, waiting.quat_wxyz))) <= CONFIRM_DEG:
                self._confirming = waiting              # __call__ poses that frame too
                return True
        far = (after_loss and self._previous is not None
               and math.degrees(float(quat_angle_between(hyp.quat_wxyz, self._previous))) > CONFIRM_TURN_DEG)
        if cands.roundness[hyp.index].min() >= CONFIRM_ROUNDNESS and not far:
            return True
        self._pending = hyp
        return False

    def _remember_brightness(self, image: np.ndarray, points: np.ndarray) -> None:
        H, W = image.shape[:2]
        vals = []
        for x, y in points:
            xi, yi = int(round(x)), int(round(y))
            if 0 <= xi < W and 0 <= yi < H:
                vals.append(float(image[max(yi - 1, 0):yi + 2, max(xi - 1, 0):xi + 2].max(axis=2).mean()))
        if vals:
            self._marker_v.append(float(np.median(vals)))
            del self._marker_v[:-30]
