"""Head pose from one square fiducial (ArUco / AprilTag), the seed's ARToolKit path rebuilt on ``cv2.aruco``.

Per frame: detect the marker (``cv2.aruco.ArucoDetector``), refine its corners by aligning the
marker's own image to the picture (:func:`align_marker`: every
cell edge of the pattern, not only the four sides, constrains them), solve both poses of the flat
square with ``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)``, and pick one. A flat square
seen near frontally has two poses that reproject almost equally well (mirror images about the line
of sight); picking the lower error alone makes near-frontal markers flip from frame to frame. So the
lower-error pose is taken only when it is clearly better (error ratio above
:data:`AMBIGUITY_RATIO` and difference above :data:`AMBIGUITY_MARGIN_PX`). Otherwise the tracker
follows the branch continuous with the previous frame and switches to the other branch only when
that one has reprojected clearly better over the last frames (:data:`SWITCH_EVIDENCE_PX`). That is
the live choice; a take is decided again as a whole by :func:`choose_branches` (both poses are kept
per frame), which also sees the frames after an ambiguous stretch.

The **head frame** is the marker frame turned so that a marker facing the camera gives the identity:
x along the marker's x (image right when frontal), y down, z away from the camera, like the camera's
own axes. OpenCV's marker frame has y up and z out of the marker, so
``R_head = R_marker @ diag(1, -1, -1)``.

While a marker is followed, the detector is not run on every frame: its corners are aligned to the
new frame from where their motion puts them (the same pattern alignment, which verifies the marker by
its correlation), and the detector runs every :data:`DETECT_EVERY` frames (a board whose tags are all
followed: every :data:`BOARD_DETECT_EVERY`) or when that fails.

A **board** of several tags (:mod:`mocap2anim.head.tag_board`, e.g. a head band) gives one pose from
all the tags seen (:meth:`FiducialTracker._board_pose`): tags at angles to one another remove the flat
square's ambiguity and pin the tilt down where one tag facing the camera cannot.

Every frame is processed. A frame without the marker is a lost frame (NaN, ``valid`` false, with a
reason), never a skipped one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

import cv2
import numpy as np

from ..axes import euler_seed_from_quat, quat_angle_between, quat_from_matrix
from ..aruco import DICTIONARIES, aruco_dictionary
from ..camera import Camera
from ..errors import InputError
from .pattern_ecc import PatternModel, align_pattern
from .tag_board import TagBoard, square_corners

__all__ = ["DICTIONARIES", "aruco_dictionary", "FiducialPose", "FiducialTracker", "choose_branches",
           "TagBoard",
           "AMBIGUITY_RATIO", "MARKER_TO_HEAD", "align_marker", "REFINEMENTS", "rotation_precision"]

#: The lower-error IPPE pose wins outright only when the other's error is this many times larger
#: and at least :data:`AMBIGUITY_MARGIN_PX` larger (corner noise alone can swap two close errors).
AMBIGUITY_RATIO = 4.0
AMBIGUITY_MARGIN_PX = 0.5
#: Between two ambiguous branches: decay per frame of the accumulated error difference, and the
#: accumulated difference (pixels) at which the tracker switches to the other branch.
EVIDENCE_DECAY = 0.95
SWITCH_EVIDENCE_PX = 1.0
#: Two poses closer than this (degrees) are one pose plus noise: the lower error decides.
MIN_SEPARATION_DEG = 16.0
#: A board's refined poses closer than this (degrees) are one solution reached from two seeds.
SAME_POSE_DEG = 1.0
#: A followed marker is looked for by the detector at least every DETECT_EVERY frames, a board whose
#: tags are all followed (none left to come into view) every BOARD_DETECT_EVERY as a check, one whose
#: tags are not all followed every second frame; in between, the corners are aligned from where their
#: motion puts them, and believed if they move at most FOLLOW_MOVE_PX from there (else the detector runs).
DETECT_EVERY = 10
BOARD_DETECT_EVERY = 30
FOLLOW_MOVE_PX = 2.5
#: ... and if they correlate with the marker's pattern at least this well, or within
#: FOLLOW_CORRELATION_DROP of how well they did where the detector last found them, whichever is lower
#: (a finger over a third of a tag still correlates 0.8-0.9 and would be aligned a few degrees off;
#: the detector does not find it).
FOLLOW_MIN_CORRELATION = 0.95
FOLLOW_CORRELATION_DROP = 0.03
#: Board seeds are refined until three distinct poses are found, one reprojecting within this (px).
BOARD_GOOD_FIT_PX = 0.5
#: A board's tag whose face turns further than this (degrees) from the line of sight is left out of the
#: pose when others are seen better (edge-on corners are the noisiest).
BOARD_MAX_VIEW_DEG = 65.0
#: Marker frame (x right, y up, z out of the marker) -> head frame (x right, y down, z away).
MARKER_TO_HEAD = np.diag([1.0, -1.0, -1.0])


#: The corner refinement of the detector (see :class:`FiducialTracker`).
CORNER_REFINEMENT = cv2.aruco.CORNER_REFINE_APRILTAG
#: How the corners are found (:class:`FiducialTracker`'s ``refine``): ``"pattern"`` aligns the whole
#: marker image to the picture, from the detector's quad corners (the default), ``"edges"`` is AprilTag
#: 3's edge fit, ``"subpixel"`` is plain ``cv2.aruco`` (OpenCV's sub-pixel corner search).
REFINEMENTS = ("pattern", "edges", "subpixel")
#: :func:`align_marker`: template pixels per cell (about the picture's own, within these bounds: a
#: template coarser than the picture samples it more coarsely than it was taken, and the warp aliases
#: it; capped at 8, the 80-125 px tags of ``bench/fiducial.py`` had a frame 5.3 deg off, at 16 1.6), the
#: white quiet zone around the marker that takes part (cells), ECC's smoothing kernel (template
#: pixels), iterations, and the largest corner move (px) and lowest correlation that are believed.
ALIGN_CELL_PX = (3, 16)
ALIGN_QUIET_CELLS = 1
ALIGN_GAUSS = 5
ALIGN_ITERATIONS = 20
ALIGN_MAX_MOVE_PX = 2.0
ALIGN_MIN_CORRELATION = 0.6
#: While a marker is followed with ``refine="pattern"`` and its last side was at least this long (px),
#: it is detected in its search box at half resolution: the detector's cost is per pixel, and the
#: pattern alignment refines the corners on the full-resolution picture anyway (80-125 px tags:
#: rotation error unchanged within 0.01 deg, pose 1.2x faster; ``bench/fiducial.py``).
HALF_RES_MIN_SIDE_PX = 64.0


def _mean_side(corners: np.ndarray) -> float:
    """Mean side (pixels) of a quad's (4, 2) corners."""
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = corners.tolist()     # floats: 4 sides, no array overhead
    return (math.hypot(x1 - x0, y1 - y0) + math.hypot(x2 - x1, y2 - y1) + math.hypot(x3 - x2, y3 - y2)
            + math.hypot(x0 - x3, y0 - y3)) / 4


def _marker_template(dictionary: "cv2.aruco.Dictionary", marker_id: int, cell_px: int):
    """(image (S, S) uint8, corners (4, 2) float32): the marker's pattern with a white quiet zone, and
    where the black square's outer corners lie in it (pixel centres at integer coordinates)."""
    cells = dictionary.markerSize + 2
    pattern = cv2.aruco.generateImageMarker(dictionary, marker_id, cells * cell_px)
    quiet = ALIGN_QUIET_CELLS * cell_px
    image = np.pad(pattern, quiet, constant_values=255)
    a, b = quiet - 0.5, quiet + cells * cell_px - 0.5
    return image, np.array([[a, a], [b, a], [b, b], [a, b]], np.float32)


def align_marker(grey: np.ndarray, corners: np.ndarray, dictionary: "cv2.aruco.Dictionary",
                 marker_id: int, cache: dict | None = None, max_move_px: float = ALIGN_MAX_MOVE_PX,
                 min_correlation: float = ALIGN_MIN_CORRELATION) -> tuple[np.ndarray, bool, float]:
    """Corners refined by aligning the marker's own image to the picture.

    The marker's pattern is known, so the homography that maps it onto the picture can be fitted to
    every pixel of it (the enhanced correlation coefficient, ECC, solved inverse-compositionally:
    :mod:`mocap2anim.head.pattern_ecc`): the edges of all its cells take part, not only the four
    sides, and ECC's correlation does not mind contrast, lighting or a symmetric blur. On 40-60 px
    tags the rotation error is about a quarter of that of AprilTag 3's edge fit, and a third of it within
    10 degrees of frontal, where corner noise becomes degrees of rotation (``bench/fiducial.py --small``).
    Lens distortion within the marker is ignored (the marker is small).

    Parameters
    ----------
    grey : (H, W) uint8 array
    corners : (4, 2) float array
        The detector's corners (top-left, top-right, bottom-right, bottom-left of the marker image).
    dictionary, marker_id : the marker's pattern
    cache : dict, optional
        Templates by (id, cell size), kept by the caller between frames.
    max_move_px : float
        The largest corner move believed (corners found at half resolution are twice as far off).
    min_correlation : float
        The lowest correlation believed.

    Returns
    -------
    corners : (4, 2) float array
        Refined, or the given ones when the alignment fails, moves a corner more than
        ``max_move_px`` or correlates less than ``min_correlation``.
    aligned : bool
        Whether the corners are the aligned ones.
    correlation : float
        ECC's correlation of the pattern with the picture (NaN where the alignment did not run through).
    """
    corners = np.asarray(corners, np.float64)
    cells = dictionary.markerSize + 2
    edge = _mean_side(corners)
    cell_px = int(np.clip(round(edge / cells), *ALIGN_CELL_PX))
    cache = {} if cache is None else cache
    key = (marker_id, cell_px)
    if key not in cache:
        template, template_corners = _marker_template(dictionary, marker_id, cell_px)
        cache[key] = PatternModel.of(template, ALIGN_GAUSS), template_corners
    model, template_corners = cache[key]
    # The marker's surroundings only: the aligner reads no more of the picture.
    pad = edge / cells * (ALIGN_QUIET_CELLS + 2) + ALIGN_GAUSS
    h, w = grey.shape[:2]
    x0, y0 = (int(max(0, np.floor(v - pad))) for v in corners.min(axis=0))
    x1, y1 = int(min(w, np.ceil(corners[:, 0].max() + pad)
                     + 1)), int(min(h, np.ceil(corners[:, 1].max() + pad) + 1))
    crop = np.ascontiguousarray(grey[y0:y1, x0:x1])
    local = (corners - [x0, y0]).astype(np.float32)
    H = cv2.getPerspectiveTransform(template_corners, local)
    aligned = align_pattern(model, crop, H, ALIGN_ITERATIONS)
    if aligned is None:            # no convergence, or a degenerate warp
        return corners, False, float("nan")
    correlation, H = aligned
    refined = cv2.perspectiveTransform(template_corners[None].astype(np.float64), H)[0] + [x0, y0]
    if (not np.isfinite(refined).all() or np.abs(refined - corners).max() > max_move_px
            or correlation < min_correlation):
        return corners, False, float(correlation)
    return refined, True, float(correlation)


@dataclass(frozen=True, slots=True)
class FiducialPose:
    """The result for one frame.

    Attributes
    ----------
    found : bool
    quat_wxyz : (4,) float array
        Rotation of the head frame in the camera frame; NaN when not found.
    translation_m : (3,) float array
        Marker centre in the camera frame, metres; NaN when not found.
    error_px : float
        RMS reprojection error of the chosen pose.
    corners_px : (4, 2) float array
        Detected corners (top-left, top-right, bottom-right, bottom-left of the marker image).
    marker_id : int
    ambiguous : bool
        The two poses were close in error; continuity decided.
    reason : str
        Why the frame is lost ("" when found).
    candidates_quat : (2, 4) float array
        Both poses of the square (the chosen one and its mirror), NaN rows where there is only one;
        :func:`choose_branches` picks among them over a whole take.
    candidates_translation_m : (2, 3) float array
    candidates_error_px : (2,) float array
    tags : int
        How many tags the pose rests on (more than one on a board of tags).
    rotation_precision : (3, 3) float array
        How well the rotation is determined (:func:`rotation_precision`: its inverse covariance for one
        pixel of corner noise, in the head's own axes); NaN when not found.
    candidates_precision : (2, 3, 3) float array
        The same for each of ``candidates_quat``.
    """

    found: bool
    quat_wxyz: np.ndarray
    translation_m: np.ndarray
    error_px: float = float("nan")
    corners_px: np.ndarray = field(default_factory=lambda: np.full((4, 2), np.nan))
    marker_id: int = -1
    ambiguous: bool = False
    reason: str = ""
    candidates_quat: np.ndarray = field(default_factory=lambda: np.full((2, 4), np.nan))
    candidates_translation_m: np.ndarray = field(default_factory=lambda: np.full((2, 3), np.nan))
    candidates_error_px: np.ndarray = field(default_factory=lambda: np.full(2, np.nan))
    tags: int = 1
    rotation_precision: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    candidates_precision: np.ndarray = field(default_factory=lambda: np.full((2, 3, 3), np.nan))

    @property
    def euler_deg(self) -> np.ndarray:
        """The seed's (alpha, beta, gamma), degrees."""
        return euler_seed_from_quat(self.quat_wxyz)


def rotation_precision(object_m: np.ndarray, rotation_tag: np.ndarray, translation_m: np.ndarray,
                       camera_matrix: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the precision (inverse covariance) of a pose's rotation for corners measured with one
    pixel of noise in each coordinate, in rad^-2: the Fisher information of the corners' pinhole
    projection, its translation marginalised out (the Schur complement), for the head's rotation
    perturbed in its own axes (R_head exp(d)).

    A square facing the camera has most of it about its normal and little about the axes in its plane
    (there a degree of tilt moves its corners by hundredths of a pixel); the animation path weighs each
    frame's rotation by it (:func:`mocap2anim.rotation_spline.spline_quats`). Lens distortion is left
    out: it changes the precision by a few percent, not its shape.

    Parameters
    ----------
    object_m : (N, 3) float array
        The corners the pose was solved on, in the tag's (or board's) frame, metres.
    rotation_tag : (..., 3, 3) float array
        The tag's (board's) rotation in the camera frame, as OpenCV solves it (R_head is
        ``rotation_tag @ MARKER_TO_HEAD``); several poses at once along the leading axes.
    translation_m : (..., 3) float array
        The tag's (board's) origin in the camera frame.
    camera_matrix : (3, 3) float array
    """
    R = np.asarray(rotation_tag, np.float64)
    P = np.asarray(object_m, np.float64).reshape(-1, 3)
    X = P @ np.swapaxes(R, -1, -2) + np.asarray(translation_m, np.float64)[..., None, :]   # (..., N, 3)
    fx, fy = float(camera_matrix[0, 0]), float(camera_matrix[1, 1])
    iz = 1.0 / X[..., 2]
    # Rows of d(u, v)/dX per point: (fx/z, 0, -fx x/z^2) and (0, fy/z, -fy y/z^2); the rotation's
    # columns are (R' g) x P for each row g (dX/dd = -R [P]x for R exp([d]x), d in the tag's axes).
    G = np.zeros(X.shape[:-1] + (2, 3))                       # (..., N, 2, 3)
    G[..., 0, 0], G[..., 0, 2] = fx * iz, -fx * X[..., 0] * iz * iz
    G[..., 1, 1], G[..., 1, 2] = fy * iz, -fy * X[..., 1] * iz * iz
    g = G @ R[..., None, :, :]                                # (..., N, 2, 3): R' g, as rows
    p = P[:, None, :]
    rot = np.stack([g[..., 1] * p[..., 2] - g[..., 2] * p[..., 1],
                    g[..., 2] * p[..., 0] - g[..., 0] * p[..., 2],
                    g[..., 0] * p[..., 1] - g[..., 1] * p[..., 0]], axis=-1)
    J = np.concatenate([rot, G], axis=-1).reshape(X.shape[:-2] + (-1, 6))        # (..., 2N, 6)
    F = np.swapaxes(J, -1, -2) @ J
    F_rr, F_rt, F_tt = F[..., :3, :3], F[..., :3, 3:], F[..., 3:, 3:]
    tag_axes = F_rr - F_rt @ np.linalg.solve(F_tt, np.swapaxes(F_rt, -1, -2))
    # The head's axes: R_head exp(d_h) = R_tag exp(M d_h) M, so d_tag = M d_h, M = diag(1, -1, -1).
    flip = np.array([1.0, -1.0, -1.0])
    return tag_axes * flip[:, None] * flip[None, :]


#: :func:`choose_branches`: the reprojection noise (px) and the frame-to-frame turn (deg) that cost one unit.
BRANCH_ERROR_PX = 0.12
BRANCH_TURN_DEG = 4.0


def choose_branches(quats: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """The pose of every frame chosen over the whole take: of the square's two poses per frame, the
    sequence that best trades reprojection error against turning between frames (a Viterbi pass).

    Near frontal the two poses reproject within the corners' noise and lie 8-30 degrees apart; a frame's
    own error picks the wrong one about half the time, and following the previous frame carries one
    wrong pick along. Over the take, the true branch is the one that moves smoothly and reprojects
    well where the two differ.

    Parameters
    ----------
    quats : (T, 2, 4) float array
        Both poses per frame (unit quaternions in one hemisphere per frame); NaN rows where absent
        (a lost frame has two NaN rows and breaks the chain).
    errors : (T, 2) float array
        Their RMS reprojection errors, pixels.

    Returns
    -------
    (T,) int array
        0 or 1 per frame (0 for lost frames).
    """
    quats = np.asarray(quats, float)
    errors = np.asarray(errors, float)
    T = len(quats)
    cost = np.where(np.isfinite(errors), (errors / BRANCH_ERROR_PX) ** 2, np.inf)
    present = np.isfinite(quats).all(axis=2)
    cost[~present] = np.inf
    total = np.zeros((T, 2))
    back = np.zeros((T, 2), dtype=int)
    for k in range(T):
        if not present[k].any():
            continue
        if k == 0 or not present[k - 1].any():
            total[k] = cost[k]
            continue
        dots = np.abs(np.clip(quats[k - 1] @ quats[k].T, -1, 1))            # (2 previous, 2 now)
        turn = np.rad2deg(2 * np.arccos(dots))
        step = np.where(np.isfinite(turn), (turn / BRANCH_TURN_DEG) ** 2, np.inf)
        cand = total[k - 1][:, None] + step                                   # (previous, now)
        back[k] = np.argmin(cand, axis=0)
        total[k] = cand[back[k], [0, 1]] + cost[k]
    choice = np.zeros(T, dtype=int)
    k = T - 1
    while k >= 0:
        if not present[k].any():
            k -= 1
            continue
        # The end of a run: its best state, then back along the run.
        choice[k] = int(np.argmin(total[k]))
        while k > 0 and present[k - 1].any():
            choice[k - 1] = back[k, choice[k]]
            k -= 1
        k -= 1
    return choice


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (degrees) between two rotation matrices."""
    return float(np.rad2deg(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1.0, 1.0))))


def _subpixel_corners(grey: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(4, 2) corners moved by OpenCV's sub-pixel corner search; unchanged where it cannot run."""
    try:
        found = cv2.cornerSubPix(grey, corners.astype(np.float32).reshape(-1, 1, 2), (4, 4), (-1, -1),
                                 (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 0.01))
    except cv2.error:              # an image smaller than the search window
        return corners
    return found.reshape(4, 2).astype(np.float64)


def _lost(reason: str) -> FiducialPose:
    nan3 = np.full(3, np.nan)
    return FiducialPose(False, np.full(4, np.nan), nan3, reason=reason)


class FiducialTracker:
    """Track one square marker through a sequence; holds the temporal state (previous pose, search box).

    Parameters
    ----------
    camera : Camera
    marker_size_m : float
        Side of the black square, metres.
    dictionary : str
        See :data:`DICTIONARIES`.
    marker_id : int, optional
        The marker to follow; default: the first one seen, then that one.
    refine : str
        How the corners are found, one of :data:`REFINEMENTS` (``"pattern"``: the most accurate).
    board : TagBoard, optional
        Follow a board of tags instead of one (:mod:`mocap2anim.head.tag_board`): every tag of it that
        is seen takes part in one pose; ``marker_size_m``, ``dictionary`` and ``marker_id`` are then
        the board's.
    """

    def __init__(self, camera: Camera, marker_size_m: float | None, dictionary: str = "apriltag_36h11",
                 marker_id: int | None = None, refine: str = "pattern", board: TagBoard | None = None):
        self.board = board
        if board is not None:
            dictionary, marker_size_m = board.dictionary, board.tag_pose(0)[2]
            marker_id = board.ids[0]
            # Per tag: its frame on the board (R, t, side) and its square in its own frame.
            self._board_frames = [board.tag_pose(k) for k in range(len(board))]
            self._board_squares = [square_corners(side) for _, _, side in self._board_frames]
            self._board_ids = board.ids
        self._followed: dict[int, np.ndarray] = {}      # board index -> corners in the last frame
        self._correlation: dict[int, float] = {}        # ... and its alignment's at the last detection
        self._velocity: dict[int, np.ndarray] = {}      # their move since the frame before
        self._since_detection = 0
        self._board_rt: tuple[np.ndarray, np.ndarray] | None = None    # last board pose (rvec, t)
        if marker_size_m is None or not marker_size_m > 0:
            raise InputError(f"--marker-size-m is {marker_size_m!r}, expected a positive size in metres")
        if refine not in REFINEMENTS:
            raise InputError(f"corner refinement is {refine!r}, expected one of {', '.join(REFINEMENTS)}")
        self.refine = refine
        self.camera = camera
        self.marker_size_m = float(marker_size_m)
        self.marker_id = marker_id
        params = cv2.aruco.DetectorParameters()
        # "pattern" aligns the marker's image starting from the quad's own corners (as accurate as from
        # the edge fit, and twice as fast); "edges" is AprilTag 3's quad refinement (lines fitted to the
        # gradient along each side, intersected), which OpenCV carries for every dictionary; "subpixel"
        # is plain cv2.aruco. On 40-60 px tags each is about half as noisy as the next
        # (bench/fiducial.py --small).
        params.cornerRefinementMethod = {"pattern": cv2.aruco.CORNER_REFINE_NONE, "edges": CORNER_REFINEMENT,
                                         "subpixel": cv2.aruco.CORNER_REFINE_SUBPIX}[refine]
        params.cornerRefinementWinSize = 4
        params.cornerRefinementMaxIterations = 50
        params.cornerRefinementMinAccuracy = 0.01
        self._dictionary = aruco_dictionary(dictionary)
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, params)
        self._templates: dict = {}
        self._object = square_corners(self.marker_size_m)
        self._previous: np.ndarray | None = None   # head quaternion of the last found frame
        self._box: tuple[int, int, int, int] | None = None   # search box (x0, y0, x1, y1)
        self._side_px = 0.0       # mean side of the marker where it was last found
        self._evidence = 0.0      # accumulated error advantage of the other ambiguous branch, px
        self._ambiguous = False

    def reset(self) -> None:
        self._followed, self._velocity, self._since_detection, self._board_rt = {}, {}, 0, None
        self._previous = None
        self._box = None
        self._side_px = 0.0
        self._evidence = 0.0

    def _detect(self, grey: np.ndarray):
        """Corners, id and the scale they were found at (1, or 2 at half resolution), searching near
        the last position first (the whole frame if not found)."""
        if self._box is not None:
            x0, y0, x1, y1 = self._box
            crop = grey[y0:y1, x0:x1]
            if self.refine == "pattern" and self._side_px >= HALF_RES_MIN_SIDE_PX:
                half = cv2.resize(crop, ((x1 - x0) // 2, (y1 - y0) // 2), interpolation=cv2.INTER_AREA)
                corners, ids, _ = self._detector.detectMarkers(half)
                found = self._pick(corners, ids)
                if found is not None:          # a half-resolution pixel centre i is at 2 i + 0.5
                    full = found[0] * 2.0 + np.array([x0 + 0.5, y0 + 0.5])
                    return _subpixel_corners(grey, full), found[1], 2
            corners, ids, _ = self._detector.detectMarkers(crop)
            found = self._pick(corners, ids)
            if found is not None:
                return found[0] + np.array([x0, y0], np.float32), found[1], 1
        corners, ids, _ = self._detector.detectMarkers(grey)
        found = self._pick(corners, ids)
        return (None, None, 1) if found is None else (*found, 1)

    def _pick(self, corners, ids):
        if ids is None or len(ids) == 0:
            return None
        ids = ids.ravel()
        if self.marker_id is None:
            self.marker_id = int(ids[0])
        hits = np.flatnonzero(ids == self.marker_id)
        if hits.size == 0:
            return None
        return corners[hits[0]].reshape(4, 2).astype(np.float64), int(self.marker_id)

    def __call__(self, image: np.ndarray) -> FiducialPose:
        """Estimate the head pose in one BGR or grey image, (H, W[, 3]) uint8."""
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if self.board is not None:
            return self._board_pose(grey)
        followed = self._follow(grey)                   # the marker as a board of one (index 0)
        aligned = followed is not None
        if followed is not None:
            corners, mid = followed[0][1], int(self.marker_id or 0)
        else:
            corners, mid, scale = self._detect(grey)
            if corners is None:
                self._box, self._followed = None, {}
                what = "no marker" if self.marker_id is None else f"marker {self.marker_id} not found"
                return _lost(what)
            if self.refine == "pattern":
                corners, aligned, correlation = align_marker(grey, corners, self._dictionary, mid,
                                                             self._templates,
                                                             max_move_px=ALIGN_MAX_MOVE_PX * scale)
                self._correlation[0] = correlation
                if not aligned:              # the quad's raw corners: at least the sub-pixel corner search
                    corners = _subpixel_corners(grey, corners)
            self._since_detection = 0
        self._update_box(corners, grey.shape)
        self._since_detection += 1
        self._remember([(0, corners)] if aligned else [])      # not followed on from unaligned corners
        n, rvecs, tvecs, errors = cv2.solvePnPGeneric(self._object, corners, self.camera.matrix,
                                                      self.camera.dist_coeffs, flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if n == 0:
            return _lost("pose could not be solved")
        errors = np.ravel(errors) if errors is not None else np.zeros(n)
        rotations = np.array([cv2.Rodrigues(r)[0] for r in rvecs])
        quats = list(quat_from_matrix(rotations @ MARKER_TO_HEAD))
        return self._pose(quats, [np.ravel(t) for t in tvecs], errors, corners, mid, self._object, rotations)

    def _pose(self, quats: list[np.ndarray], translations: list[np.ndarray], errors: np.ndarray,
              corners: np.ndarray, marker_id: int, object_m: np.ndarray, rotations: np.ndarray,
              tags: int = 1) -> FiducialPose:
        """The frame's result from its candidate poses (at most two are kept); ``object_m`` (N, 3) are
        the corners they were solved on, in the tag's (board's) frame, ``rotations`` (K, 3, 3) the
        tag's (board's) rotation of each pose."""
        best = self._choose(quats, errors)
        q = quats[best]
        if self._previous is not None and np.dot(q, self._previous) < 0:
            q = -q   # keep the sign continuous through the sequence
        self._previous = q
        cq, ct, ce = np.full((2, 4), np.nan), np.full((2, 3), np.nan), np.full(2, np.nan)
        cp = np.full((2, 3, 3), np.nan)
        order = [best] + [k for k in range(min(len(quats), 2)) if k != best]
        for slot, k in enumerate(order):
            qk = quats[k] if np.dot(quats[k], q) >= 0 else -quats[k]
            cq[slot], ct[slot], ce[slot] = qk, translations[k], errors[k]
        cp[: len(order)] = rotation_precision(object_m, np.asarray(rotations)[order], ct[: len(order)],
                                              self.camera.matrix)
        return FiducialPose(True, q, ct[0].copy(), float(errors[best]), corners,
                            marker_id, self._ambiguous, candidates_quat=cq, candidates_translation_m=ct,
                            candidates_error_px=ce, tags=tags, rotation_precision=cp[0].copy(),
                            candidates_precision=cp)

    def _board_pose(self, grey: np.ndarray) -> FiducialPose:
        """One pose from every tag of the board that is seen.

        Each seen tag's two square poses (IPPE), carried to the board frame, seed a Levenberg-Marquardt
        refinement on all the seen corners; the distinct results with the lowest reprojection errors
        are the frame's candidates. With tags at angles to one another the mirror pose does not fit
        them all, so the ambiguity of one flat square is gone wherever two tags are seen."""
        board = self.board
        assert board is not None
        corners_by_tag = self._follow(grey)
        followed = corners_by_tag is not None
        if corners_by_tag is None:
            found = self._detect_board(grey)
            if not found:
                self._box = None
                self._followed, self._board_rt = {}, None
                return _lost("no tag of the board found")
            corners_by_tag, unaligned = [], set()
            for k, c in found:
                if self.refine == "pattern":
                    c, aligned, self._correlation[k] = align_marker(grey, c, self._dictionary, board.ids[k],
                                                                    self._templates)
                    if not aligned:
                        c = _subpixel_corners(grey, c)
                        unaligned.add(k)
                corners_by_tag.append((k, c))
            if len(unaligned) < len(corners_by_tag):
                # A tag its own pattern does not fit (partly covered, or seen edge-on) is left out
                # while another one fits: its quad's corners can be pixels off.
                corners_by_tag = [(k, c) for k, c in corners_by_tag if k not in unaligned]
            self._since_detection = 0
        self._since_detection += 1
        self._remember(corners_by_tag)
        sides = {k: _mean_side(c) for k, c in corners_by_tag}      # each seen tag's side, px
        self._update_box(np.concatenate([c for _, c in corners_by_tag]), grey.shape, max(sides.values()))
        K, dist = self.camera.matrix, self.camera.dist_coeffs
        last_pose = self._board_rt if followed else None
        seen: list[tuple[int, np.ndarray]] = corners_by_tag

        def seeds():
            """The last frame's pose, then each seen tag's two square poses carried to the board frame,
            the largest tag first; solved only as far as :meth:`_refine_board` asks for them."""
            if last_pose is not None:
                yield last_pose
            for k, c in sorted(seen, key=lambda kc: -sides[kc[0]]):
                R_bt, t_bt, _ = self._board_frames[k]
                n, rvecs, tvecs, _ = cv2.solvePnPGeneric(self._board_squares[k], c, K, dist,
                                                         flags=cv2.SOLVEPNP_IPPE_SQUARE)
                for r, t in zip(rvecs[:n], tvecs[:n]):
                    R_cb = cv2.Rodrigues(r)[0] @ R_bt.T
                    yield cv2.Rodrigues(R_cb)[0], np.ravel(t) - R_cb @ t_bt

        # Followed on two or more tags, the last pose refined to a good fit is the frame's pose: the
        # mirror poses the square seeds give do not fit tags at angles to one another.
        solutions = self._refine_board(seeds(), corners_by_tag,
                                       first_good_fit=followed and len(corners_by_tag) >= 2)
        if not solutions:
            return _lost("pose could not be solved")
        # A tag seen nearly edge-on has the noisiest corners of all; where two others are seen well, the
        # pose is solved again without it (one alone would bring back a flat square's ambiguity).
        oblique = self._oblique_tags(solutions[0][1], solutions[0][2], corners_by_tag)
        if oblique and len(corners_by_tag) - len(oblique) >= 2:
            kept_tags = [kc for kc in corners_by_tag if kc[0] not in oblique]
            again = self._refine_board([(s[3], s[2]) for s in solutions], kept_tags)
            if again:
                solutions, corners_by_tag = again, kept_tags
        kept = solutions[:1]
        for s in solutions[1:]:
            if all(_angle_deg(s[1], k[1]) > SAME_POSE_DEG for k in kept):
                kept.append(s)
            if len(kept) == 2:
                break
        self._board_rt = (kept[0][3], kept[0][2])
        rotations = np.array([k[1] for k in kept])
        quats = list(quat_from_matrix(rotations @ MARKER_TO_HEAD))
        largest = max(corners_by_tag, key=lambda kc: sides[kc[0]])
        return self._pose(quats, [k[2] for k in kept], np.array([k[0] for k in kept]),
                          largest[1], board.ids[largest[0]],
                          np.concatenate([board.corners_m[k] for k, _ in corners_by_tag]), rotations,
                          tags=len(corners_by_tag))

    def _refine_board(self, seeds: Iterable, corners_by_tag, first_good_fit: bool = False
                      ) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
        """(rms error px, R (3, 3), t (3,), rvec (3,)) of the board pose from each seed (rvec, t), refined
        on the given tags' corners (Levenberg-Marquardt), best first; a seed within :data:`SAME_POSE_DEG`
        of a solution already found is not refined again. The seeds stop at three distinct poses one
        of which fits within :data:`BOARD_GOOD_FIT_PX`, or with ``first_good_fit`` at that one."""
        board = self.board
        assert board is not None
        obj = np.concatenate([board.corners_m[k] for k, _ in corners_by_tag])
        corners = np.concatenate([c for _, c in corners_by_tag])
        K, dist = self.camera.matrix, self.camera.dist_coeffs
        solutions: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        for r, t in seeds:
            R_seed = cv2.Rodrigues(np.asarray(r, np.float64).reshape(3, 1))[0]
            if any(_angle_deg(R_seed, s[1]) < SAME_POSE_DEG for s in solutions):
                continue
            r = np.asarray(r, np.float64).reshape(3, 1).copy()
            t = np.asarray(t, np.float64).reshape(3, 1).copy()
            if len(corners_by_tag) > 1:
                r, t = cv2.solvePnPRefineLM(obj, corners.reshape(-1, 1, 2), K, dist, r, t)
            projected, _ = cv2.projectPoints(obj, r, t, K, dist)
            error = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - corners) ** 2, axis=1))))
            R = cv2.Rodrigues(r)[0]
            if np.isfinite(error) and np.linalg.det(R) > 0.5:
                solutions.append((error, R, np.ravel(t).astype(np.float64), np.ravel(r)))
            if ((len(solutions) >= 3 or first_good_fit) and solutions
                    and min(s[0] for s in solutions) <= BOARD_GOOD_FIT_PX):
                break                    # the other seeds add nothing
        return sorted(solutions, key=lambda s: s[0])

    def _oblique_tags(self, R_cb: np.ndarray, t_cb: np.ndarray, corners_by_tag) -> set[int]:
        """Board indices of the seen tags whose face turns more than :data:`BOARD_MAX_VIEW_DEG` from the
        line of sight in pose (R_cb, t_cb)."""
        out = set()
        for k, _ in corners_by_tag:
            R_bt, t_bt, _ = self._board_frames[k]
            normal = R_cb @ R_bt[:, 2]                      # out of the tag, towards the viewer
            centre = R_cb @ t_bt + t_cb
            if -normal @ centre / np.linalg.norm(centre) < np.cos(np.deg2rad(BOARD_MAX_VIEW_DEG)):
                out.add(k)
        return out

    def _remember(self, corners_by_tag: list[tuple[int, np.ndarray]]) -> None:
        """Keep where each tag is in this frame, and how far it moved since the last, for
        :meth:`_follow`."""
        now = dict(corners_by_tag)
        self._velocity = {k: c - self._followed[k] for k, c in now.items() if k in self._followed}
        self._followed = now

    def _follow(self, grey: np.ndarray) -> list[tuple[int, np.ndarray]] | None:
        """The corners of the tags seen in the last frame, aligned to this one from where their motion
        puts them, without the detector; None (the detector runs) when any of them does not align to
        :data:`FOLLOW_MIN_CORRELATION` (a finger over it, a sharp turn: the detector then finds what
        is really there, and a tag it cannot find is lost, not guessed), and when a tag could have
        come into view: every :data:`DETECT_EVERY` frames, and every second frame while some of a
        board's tags are not followed (a board whose tags are all followed, as a check, every
        :data:`BOARD_DETECT_EVERY`)."""
        every = DETECT_EVERY if self.board is None else BOARD_DETECT_EVERY
        if (self.refine != "pattern" or not self._followed or self._since_detection >= every
                or (self.board is not None and len(self._followed) < len(self.board)
                    and self._since_detection >= 2)):
            return None
        out = []
        for k, last in self._followed.items():
            predicted = last + self._velocity.get(k, 0.0)
            marker_id = self._board_ids[k] if self.board is not None else int(self.marker_id or 0)
            # As well as the marker correlated where the detector last found it: an oblique tag never
            # correlates as well as a frontal one; a covered one drops.
            floor = min(FOLLOW_MIN_CORRELATION, self._correlation.get(k, 1.0) - FOLLOW_CORRELATION_DROP)
            c, aligned, _ = align_marker(grey, predicted, self._dictionary, marker_id, self._templates,
                                         max_move_px=FOLLOW_MOVE_PX,
                                         min_correlation=max(floor, ALIGN_MIN_CORRELATION))
            if not aligned:
                return None
            out.append((k, c))
        return out

    def _detect_board(self, grey: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """(board index, corners (4, 2)) of every board tag found, near the last position first."""
        assert self.board is not None
        for box in ([self._box] if self._box is not None else []) + [None]:
            x0, y0 = (0, 0) if box is None else box[:2]
            crop = grey if box is None else grey[box[1]:box[3], box[0]:box[2]]
            corners, ids, _ = self._detector.detectMarkers(crop)
            if ids is None or len(ids) == 0:
                continue
            found, seen = [], set()
            for c, i in zip(corners, ids.ravel()):
                if int(i) in self.board.ids and int(i) not in seen:
                    seen.add(int(i))
                    found.append((self.board.index(int(i)),
                                  c.reshape(4, 2).astype(np.float64) + np.array([x0, y0], np.float64)))
            if found:
                return sorted(found)
        return []

    def _choose(self, quats: list[np.ndarray], errors: np.ndarray) -> int:
        """Index of the pose to report (see the module docstring)."""
        order = np.argsort(errors)
        best = int(order[0])
        self._ambiguous = len(quats) > 1 and (errors[order[1]] < AMBIGUITY_RATIO * errors[best]
                                              or errors[order[1]] - errors[best] < AMBIGUITY_MARGIN_PX)
        separated = (len(quats) > 1
                     and np.rad2deg(quat_angle_between(quats[0], quats[1])) >= MIN_SEPARATION_DEG)
        if not (self._ambiguous and separated) or self._previous is None:
            # Clear winner, or two poses closer together than the noise (near frontal): no flip is
            # possible beyond the noise itself, and the error is the better judge.
            self._evidence = 0.0
            return best
        # Two plausible, well separated poses (mirror images about the line of sight): follow the one
        # continuous with the previous frame, keep a decaying sum of how much better the other one
        # reprojects, and switch only when that is clear (recovers from a wrong first choice).
        previous = self._previous
        assert previous is not None, "a pose was chosen before"
        near = int(min(range(len(quats)), key=lambda k: quat_angle_between(quats[k], previous)))
        other = 1 - near
        self._evidence = EVIDENCE_DECAY * self._evidence + float(errors[near] - errors[other])
        if self._evidence > SWITCH_EVIDENCE_PX:
            self._evidence = 0.0
            return other
        return near

    def _update_box(self, corners: np.ndarray, shape: tuple[int, ...], side_px: float | None = None) -> None:
        """The search box around the (N, 2) corners seen, and the side of the (largest) marker."""
        self._side_px = _mean_side(corners) if side_px is None else side_px
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        pad = (hi - lo).max() * 0.75 + 8
        h, w = shape[:2]
        self._box = (int(max(0, lo[0] - pad)), int(max(0, lo[1] - pad)),
                     int(min(w, hi[0] + pad + 1)), int(min(h, hi[1] + pad + 1)))
