"""Markerless tracking: face-mesh landmarks become FDP marker tracks, a head pose and pupils.

Per frame the model (:class:`~mocap2anim.landmarks.facemesh.FaceMesh`) gives 478 landmarks with a
relative depth. From them:

- the feature points of :data:`~mocap2anim.landmarks.table.FDP_FROM_MESH`, in pixels, as virtual
  markers (visible while the face is found and the point's side of the head faces the camera); the
  brows, lips, chin, eye corners and nostrils then followed by their skin's texture from the first
  frame on (:mod:`~mocap2anim.landmarks.skin`);
- the head pose: the first frame with a face fixes this performer's own head model (its landmarks
  lifted into 3D through the camera, :func:`lift_landmarks`, at the distance where the outer eye
  corners are :data:`EYE_SPAN_M` apart, on that frame's camera axes); every frame's landmarks are lifted
  the same way, at the distance where they have the model's size, and its rotation and translation are
  those that align the model's rigid landmarks with them in 3D, in the OpenCV camera frame;
- the pupils (the iris centres), each eye's opening (lid to lid over corner to corner) and the iris
  offset from the middle of the eye, from which :func:`blinks_from_openness` and
  :func:`gaze_from_iris_offsets` make blinks and gaze once the take is whole (both need its neutral).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from ..axes import quat_from_matrix
from ..camera import Camera
from ..gaze import EYEBALL_RADIUS_M
from .skin import SkinFollower
from .table import EYE_CORNERS, EYELIDS, FDP_FROM_MESH, IRIS_CENTRES, ORIGIN_MESH, RIGID_MESH

__all__ = ["LandmarkResult", "LandmarkTracker", "head_model_from_landmarks", "blinks_from_openness",
           "gaze_from_iris_offsets", "EYE_SPAN_M", "EYE_WIDTH_M"]

#: Outer eye corner to outer eye corner (biocular width) of an adult, metres: the head model's scale.
EYE_SPAN_M = 0.090
#: One eye's corner-to-corner width, metres (gaze from the iris offset).
EYE_WIDTH_M = 0.030
#: The head's centre behind the face plane, metres: a point faces the camera when the line from
#: there through it does (within :data:`MAX_VIEW_DEG`).
HEAD_CENTRE_DEPTH_M = 0.08
MAX_VIEW_DEG = 80.0
#: A pose whose rigid landmarks reproject worse than this (rms, in eye spans) is not a head (a face
#: reprojects within 0.06-0.10: the model's depths are its own guess).
MAX_POSE_ERROR_SPAN = 0.2
#: Eyes are shut when their opening falls below this fraction of its median over a second around.
BLINK_FRACTION = 0.72
BLINK_WINDOW_S = 1.0
#: Frames of open eyes whose median iris offset is the neutral gaze (looking at the camera).
GAZE_NEUTRAL_FRAMES = 10

_FDP_NAMES = tuple(FDP_FROM_MESH)
_RIGID = np.array(RIGID_MESH)
_ORIGIN = np.array(ORIGIN_MESH)


@dataclass(frozen=True, slots=True)
class LandmarkResult:
    """One frame's landmark measurements. Left and right are the subject's own.

    Attributes
    ----------
    points_px : (N, 2) float array
        The feature points of :attr:`LandmarkTracker.names`, NaN where not seen.
    visible : (N,) bool array
    quat_wxyz : (4,) float array
        Head rotation in the camera frame, NaN when not posed.
    translation_m : (3,) float array
        Head origin (the centroid of ``ORIGIN_MESH``) in the camera frame, NaN when not posed.
    error_px : float
        Rms reprojection error of the rigid landmarks, NaN when not posed.
    pupils_px : (2, 2) float array
        Left and right iris centres, NaN when no face.
    openness : (2,) float array
        Each eye's lid-to-lid opening over its corner-to-corner width, NaN when no face.
    iris_offset : (2, 2) float array
        Each iris centre's offset from the middle of its eye corners, in eye widths, along the eye line
        (towards the subject's left) and across it (down); NaN when no face.
    """

    points_px: np.ndarray
    visible: np.ndarray
    quat_wxyz: np.ndarray
    translation_m: np.ndarray
    error_px: float
    pupils_px: np.ndarray
    openness: np.ndarray
    iris_offset: np.ndarray

    @property
    def posed(self) -> bool:
        return bool(np.isfinite(self.quat_wxyz).all())


def head_model_from_landmarks(landmarks: np.ndarray, camera_matrix: np.ndarray) -> np.ndarray:
    """A performer's head model from one frame's landmarks.

    Parameters
    ----------
    landmarks : (478, 3) float array
        Pixels and the model's relative depth (:class:`~mocap2anim.landmarks.facemesh.FaceMesh`).
    camera_matrix : (3, 3) float array

    Returns
    -------
    (478, 3) float array
        The landmarks lifted into 3D (:func:`lift_landmarks`) at the distance where the outer eye
        corners are :data:`EYE_SPAN_M` apart, in metres, origin at the centroid of
        :data:`~mocap2anim.landmarks.table.ORIGIN_MESH` (about the eyeballs' depth), on
        the axes of the frame they came from (x right, y down, z away from the camera, as OpenCV's
        camera): the head frame is the camera's frame at that moment, so a take that starts at the
        neutral pose (the performer facing the camera, as every tracker's neutral assumes) has the
        identity there, and the rotation relative to neutral is measured on the axes
        :func:`mocap2anim.mpeg4.faps_from_head` expects. A frame set by the face's own features (the
        eye line, the plane of the forehead) was tried: on the rendered performer it tilted the axes by
        several degrees and so mixed yaw into roll.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    (left_outer, _), (right_outer, _) = EYE_CORNERS
    f = camera_matrix[0, 0]
    corners_m = f * EYE_SPAN_M / np.linalg.norm(lm[left_outer, :2] - lm[right_outer, :2])
    # ... is the corners' distance; the depth channel's zero lies their relief behind them.
    depth = corners_m / (1.0 + 0.5 * (lm[left_outer, 2] + lm[right_outer, 2]) / f)
    X = lift_landmarks(lm, camera_matrix, depth)
    return X - X[_ORIGIN].mean(axis=0)


class LandmarkTracker:
    """Landmarks -> feature points, head pose and eyes, frame after frame (state: the head model, from
    the first frame with a face).

    Parameters
    ----------
    camera : Camera
        The intrinsics the head pose is measured with.
    model : callable, optional
        RGB picture -> (478, 3) landmarks or None; default a video
        :class:`~mocap2anim.landmarks.facemesh.FaceMesh`.
    follow_skin : bool
        Refine the feature points of :data:`~mocap2anim.landmarks.skin.SKIN_PATCHES` by their skin's
        texture (:class:`~mocap2anim.landmarks.skin.SkinFollower`), from the first frame with a face on.

    Raises
    ------
    NotAvailableError
        No model given and ``mediapipe`` is not installed.
    """

    names: tuple[str, ...] = _FDP_NAMES

    def __init__(self, camera: Camera, model=None, follow_skin: bool = True):
        if model is None:
            from .facemesh import FaceMesh

            model = FaceMesh(video=True)
        self.model = model
        self.camera = camera
        self.follow_skin = follow_skin
        self.head_model: np.ndarray | None = None
        self._fdp_model: np.ndarray | None = None       # (N, 3) the feature points on the model
        self._fdp_normals: np.ndarray | None = None
        self._K = camera.matrix
        self._index = [np.array(v) for v in FDP_FROM_MESH.values()]
        self._skin: SkinFollower | None = None
        self._shape: tuple[int, ...] | None = None       # the last frame's, for forget_face

    def __call__(self, image: np.ndarray) -> LandmarkResult:
        """Track one BGR frame, (H, W, 3) uint8."""
        self._shape = image.shape
        lm = self.model(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        if lm is None:
            return self._lost()
        if self.head_model is None:
            self.head_model = head_model_from_landmarks(lm, self._K)
            # Facing: the direction from the head's vertical axis (a cylinder; the chin's point, under
            # the face, is seen as its outline whatever its slope).
            n = self.head_model - np.array([0.0, 0.0, HEAD_CENTRE_DEPTH_M])
            n[:, 1] = 0.0
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            self._fdp_model = np.array([self.head_model[i].mean(axis=0) for i in self._index])
            self._fdp_normals = np.array([n[i].mean(axis=0) for i in self._index])
            self._skin = (SkinFollower(self.names, self._fdp_model, self._K, HEAD_CENTRE_DEPTH_M)
                          if self.follow_skin else None)
        points = np.array([lm[i, :2].mean(axis=0) for i in self._index])
        R, t, err = self._pose(lm)
        if R is None:
            visible = np.ones(len(points), dtype=bool)
            quat, trans, error = np.full(4, np.nan), np.full(3, np.nan), float("nan")
        else:
            visible = self._facing(R, t)
            quat, trans, error = quat_from_matrix(R), t, err
            if self._skin is not None:
                points = self._skin(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), R, t,
                                    np.where(visible[:, None], points, np.nan))
        points = np.where(visible[:, None], points, np.nan)
        return LandmarkResult(points, visible, quat, trans, error, lm[list(IRIS_CENTRES), :2].copy(),
                              _openness(lm), _iris_offsets(lm))

    @property
    def calibrated(self) -> bool:
        """Whether the head model (and with it the skin's reference) is known: from the first frame with
        a face on."""
        return self.head_model is not None

    def forget_face(self) -> None:
        """Start over on a frame that does not follow the last one (a chunk of a take after its first
        frames), keeping the head model and the skin's reference patches: the model, following the face
        from frame to frame, is shown a blank picture of the last frame's size and looks for the face
        afresh on the next."""
        if self._shape is not None:
            self.model(np.zeros(self._shape, np.uint8))

    def _pose(self, lm: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, float]:
        """Rotation, translation and rms reprojection error of the head model seen as ``lm``.

        The frame's landmarks are lifted into 3D through the camera (:func:`lift_landmarks`) at the
        depth where they have the model's size, and the rotation and translation are those that best
        align the model's rigid landmarks with them (least squares in 3D). The model's depths are its
        own reconstruction of the face, consistent from frame to frame; a perspective fit of the 2D
        points alone to a model with the depths of one frame was worse by several degrees on the
        rendered performer.
        """
        assert self.head_model is not None
        obj = self.head_model[_RIGID]
        f = self._K[0, 0]
        _, scale = _similarity_rotation(obj, lm[_RIGID])          # pixels per metre, weak perspective
        depth = f / scale
        for _ in range(2):
            seen = lift_landmarks(lm[_RIGID], self._K, depth)
            R, s = _similarity_rotation(obj, seen)
            depth /= s                                            # where the lifted face has the model's size
        seen = lift_landmarks(lm[_RIGID], self._K, depth)
        R, _ = _similarity_rotation(obj, seen)
        t = seen.mean(axis=0) - R @ obj.mean(axis=0)
        cam = obj @ R.T + t
        if not (cam[:, 2] > 0).all():
            return None, np.full(3, np.nan), float("nan")
        proj = cam[:, :2] / cam[:, 2:] * (self._K[0, 0], self._K[1, 1]) + self._K[:2, 2]
        err = float(np.sqrt(((proj - lm[_RIGID, :2]) ** 2).sum(axis=1).mean()))
        (left_outer, _), (right_outer, _) = EYE_CORNERS
        span = np.linalg.norm(lm[left_outer, :2] - lm[right_outer, :2])
        if not err <= MAX_POSE_ERROR_SPAN * span:
            return None, np.full(3, np.nan), float("nan")
        return R, t, err

    def _facing(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Which feature points' side of the head faces the camera, (N,) bool."""
        assert self._fdp_model is not None and self._fdp_normals is not None
        p = self._fdp_model @ R.T + t
        n = self._fdp_normals @ R.T
        cos = -(n * p).sum(axis=1) / (np.linalg.norm(n, axis=1) * np.linalg.norm(p, axis=1))
        return cos > np.cos(np.deg2rad(MAX_VIEW_DEG))

    def _lost(self) -> LandmarkResult:
        n = len(self._index)
        return LandmarkResult(np.full((n, 2), np.nan), np.zeros(n, dtype=bool), np.full(4, np.nan),
                              np.full(3, np.nan), float("nan"), np.full((2, 2), np.nan), np.full(2, np.nan),
                              np.full((2, 2), np.nan))


def lift_landmarks(landmarks: np.ndarray, camera_matrix: np.ndarray, depth_m: float) -> np.ndarray:
    """Landmarks in 3D, metres in the camera frame, taking their depth channel's zero at ``depth_m``.

    The model's depth is in pixels of the picture's scale at the face (weak perspective: a relief of
    ``z`` pixels is ``z * depth / f`` metres); each landmark then lies on its own pixel's ray.

    Parameters
    ----------
    landmarks : (M, 3) float array
        x, y pixels and the depth channel.
    camera_matrix : (3, 3) float array
    depth_m : float

    Returns
    -------
    (M, 3) float array
    """
    K = camera_matrix
    z = depth_m * (1.0 + landmarks[:, 2] / K[0, 0])
    x = (landmarks[:, 0] - K[0, 2]) * z / K[0, 0]
    y = (landmarks[:, 1] - K[1, 2]) * z / K[1, 1]
    return np.column_stack([x, y, z])


def _similarity_rotation(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """Rotation R and scale s with b ~ s R a + c, least squares (Umeyama), for (M, 3) point sets."""
    ac, bc = a - a.mean(axis=0), b - b.mean(axis=0)
    U, S, Vt = np.linalg.svd(bc.T @ ac)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    scale = float((S * np.diag(D)).sum() / (ac ** 2).sum())
    return R, scale


def _openness(lm: np.ndarray) -> np.ndarray:
    out = np.empty(2)
    for k, ((outer, inner), (upper, lower)) in enumerate(zip(EYE_CORNERS, EYELIDS)):
        out[k] = np.linalg.norm(lm[upper, :2] - lm[lower, :2]) / np.linalg.norm(lm[outer, :2] - lm[inner, :2])
    return out


def _iris_offsets(lm: np.ndarray) -> np.ndarray:
    (left_outer, _), (right_outer, _) = EYE_CORNERS
    along = lm[left_outer, :2] - lm[right_outer, :2]
    along /= np.linalg.norm(along)
    across = np.array([-along[1], along[0]])            # the eye line turned a quarter: down in the image
    out = np.empty((2, 2))
    for k, ((outer, inner), iris) in enumerate(zip(EYE_CORNERS, IRIS_CENTRES)):
        width = np.linalg.norm(lm[outer, :2] - lm[inner, :2])
        d = lm[iris, :2] - (lm[outer, :2] + lm[inner, :2]) / 2
        out[k] = (d @ along / width, d @ across / width)
    return out


def blinks_from_openness(openness: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Shut eyes: both eyes' mean opening below :data:`BLINK_FRACTION` of its median over the
    :data:`BLINK_WINDOW_S` around the frame.

    A blink is a quick dip; the model rarely closes its lids all the way (on the rendered performer a
    shut eye still reads 0.1-0.3 of an opening of 0.4), and a look down narrows the eye for as long as
    it lasts, which the local median follows.

    Parameters
    ----------
    openness : (T, 2) float array
        Per frame, each eye's opening over its width (NaN where no face).
    time_s : (T,) float array

    Returns
    -------
    (T,) bool array
    """
    openness = np.asarray(openness, dtype=np.float64)
    t = np.asarray(time_s, dtype=np.float64)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(openness, axis=1) if openness.size else np.zeros(0)
        lo = np.searchsorted(t, t - BLINK_WINDOW_S / 2)
        hi = np.searchsorted(t, t + BLINK_WINDOW_S / 2, side="right")
        usual = np.array([np.nanmedian(mean[a:b]) if np.isfinite(mean[a:b]).any() else np.nan
                          for a, b in zip(lo, hi)])
        return np.asarray(mean < BLINK_FRACTION * usual)


def gaze_from_iris_offsets(offsets: np.ndarray, open_eyes: np.ndarray) -> np.ndarray:
    """Each eye's (yaw, pitch) in degrees from its iris offset, relative to the neutral gaze (the median
    offset of the first :data:`GAZE_NEUTRAL_FRAMES` open-eyed frames, the performer looking at the
    camera); an eyeball of :data:`~mocap2anim.gaze.EYEBALL_RADIUS_M` in an eye :data:`EYE_WIDTH_M` wide.

    Parameters
    ----------
    offsets : (T, 2, 2) float array
        Per frame and eye (left, right): the offset along the eye line and across it, in eye widths.
    open_eyes : (T,) bool array

    Returns
    -------
    (T, 2, 2) float array
        Yaw (positive to the subject's left) and pitch (positive down), degrees; NaN where shut or lost.
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    ok = np.asarray(open_eyes, bool) & np.isfinite(offsets).all(axis=(1, 2))
    out = np.full(offsets.shape, np.nan)
    rows = np.flatnonzero(ok)
    if not len(rows):
        return out
    neutral = np.median(offsets[rows[:GAZE_NEUTRAL_FRAMES]], axis=0)
    s = np.clip((offsets[rows] - neutral) * (EYE_WIDTH_M / EYEBALL_RADIUS_M), -1, 1)
    out[rows] = np.rad2deg(np.arcsin(s))
    return out
