"""From a take to animation channels on the output grid: the layer every writer calls (numpy only).

take -> :func:`mocap2anim.timeline.resample_take` -> neutral pose -> FAPs (:mod:`mocap2anim.mpeg4`)
-> shape-key weights (:mod:`mocap2anim.retarget`), plus the head rotation relative to neutral and
the eye rotations from gaze, in the head frame (camera axes at neutral; the writers convert them with
:mod:`mocap2anim.axes`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from collections.abc import Iterable
from fractions import Fraction

import numpy as np

from .axes import (matrix_from_quat, quat_conjugate, quat_from_axis_angle, quat_from_rotvec,
                   quat_make_continuous, quat_multiply, quat_normalize, rotvec_from_quat)
from .errors import InputError
from .gaze import gaze_from_pose, plausible_gaze
from .mpeg4 import (LANDMARK_RIGID_FDPS, RIGID_FDPS, FapValues, fapus_from_neutral, faps_from_blink,
                    faps_from_gaze, faps_from_head, faps_from_points, fill_absent_faps, merge_faps,
                    stabilise_points, stabilise_points_with_pose, stabilise_points_with_rotation)
from .retarget import ShapeKeyMapping, apply_mapping, resolve_mapping
from .timestamps import TimingWarning, analyse_timestamps
from .rotation_spline import normalised_precision, spline_quats
from .timeline import GapReport, OutputGrid, ResampleOptions, parse_smoothing, resample_take

__all__ = ["Animation", "animation_from_take", "animation_for", "warn_out_of_order",
           "DEFAULT_NEUTRAL_WINDOW_S", "eye_rotations", "neutral_quat", "neutral_points", "relative_rotation"]

#: Without a chosen neutral frame, the neutral pose is the median of the take's first half second.
DEFAULT_NEUTRAL_WINDOW_S = 0.5


@dataclass(frozen=True, slots=True)
class Animation:
    """Everything a writer keys, on one grid of F output frames.

    Attributes
    ----------
    grid : OutputGrid
    shape_keys : tuple of str, length S
    weights : (F, S) float array
        NaN where there is no key.
    head_quat_wxyz : (F, 4) float array or None
        Head rotation relative to neutral, in the neutral head frame (camera axes).
    eye_left_quat_wxyz, eye_right_quat_wxyz : (F, 4) float arrays or None
        Eye rotations from gaze, same frame.
    faps : FapValues
    unmapped : tuple of str
        Targets of the mapping that nothing tracked drives.
    gaps : tuple of GapReport
    source_uri : str
    inferred : tuple of str
        Shape keys driven only by FAPs filled in from tracked neighbours
        (:func:`mocap2anim.mpeg4.fill_absent_faps`): a rig without them leaves them out without a word.
    """

    grid: OutputGrid
    shape_keys: tuple[str, ...]
    weights: np.ndarray
    head_quat_wxyz: np.ndarray | None
    eye_left_quat_wxyz: np.ndarray | None
    eye_right_quat_wxyz: np.ndarray | None
    faps: FapValues
    unmapped: tuple[str, ...] = ()
    gaps: tuple[GapReport, ...] = field(default_factory=tuple)
    source_uri: str = ""
    inferred: tuple[str, ...] = ()

    @property
    def frame_count(self) -> int:
        return self.grid.frame_count

    def for_rig(self, shape_keys: Iterable[str]) -> Animation:
        """The animation without the inferred shape keys the rig (its ``shape_keys``) lacks."""
        have = set(shape_keys)
        keep = [c for c, k in enumerate(self.shape_keys) if k in have or k not in self.inferred]
        if len(keep) == len(self.shape_keys):
            return self
        return replace(self, shape_keys=tuple(self.shape_keys[c] for c in keep),
                       weights=self.weights[:, keep],
                       inferred=tuple(k for k in self.inferred if k in have))


def eye_rotations(gaze_deg: np.ndarray) -> np.ndarray:
    """(F, 2) (yaw positive to the face's left, pitch positive down) in degrees -> (F, 4) quaternions
    in the head frame (x image-right, y down, z away from the camera): yaw about -y, then pitch about x."""
    g = np.deg2rad(np.asarray(gaze_deg, dtype=np.float64))
    qy = quat_from_axis_angle(np.array([0.0, -1.0, 0.0]), g[:, 0])
    qx = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), g[:, 1])
    return quat_multiply(qy, qx)


def warn_out_of_order(take) -> bool:
    """Warn (one :class:`TimingWarning` line) when the take's timestamps go backwards or repeat.

    The timeline then orders the samples by time and averages repeated ones, which changes what the
    source recorded in that order; the user must know. Returns True when it warned.
    """
    from .take import order_summary

    findings = analyse_timestamps(take.time_s, take.source.fps_nominal)
    text = order_summary(findings)
    if text:
        warnings.warn(f"take of {take.source.uri}: {text}; exported in time order, repeated times averaged",
                      TimingWarning, stacklevel=3)
    return bool(text)


#: Gaussian sigma (seconds) of the head pose that is taken out of the facial markers.
POSE_SMOOTHING_S = 0.067
#: Smoothing of the keyed head rotation (seconds, zero phase), per head tracker: the reach of the
#: precision-weighted spline (:func:`mocap2anim.rotation_spline.spline_quats`) where the take has
#: precisions, else the Gaussian sigma of :func:`smooth_quats`. A square fiducial's frames jitter by
#: tenths of a degree (its corners' noise, most near frontal): 0.05 s takes the rendered performer's
#: frame-to-frame jitter from 0.19 to 0.04 deg median (0.06 with the local quadratic).
HEAD_SMOOTHING_S = {"fiducial": 0.05}


#: Degree of the local polynomial in :func:`smooth_quats` (2: a turning head's curvature is followed).
SMOOTHING_DEGREE = 2


#: :func:`smooth_quats` with ``robust``: where the bisquare weight falls to 0, in median distances of the
#: frames from what their neighbours predict (LOWESS's 6), and the smallest median distance (degrees)
#: a take is given (one that holds perfectly still would otherwise reject its own noise).
ROBUST_MEDIANS = 6.0
ROBUST_MIN_DEG = 0.03
#: ... the median taken over this many smoothing sigmas about each frame (a head held still has its
#: own, smaller spread than one turning).
ROBUST_WINDOW_SIGMAS = 16.0
#: ... and in its second fit, a frame whose fit would be noisier than this many frames' noise variance
#: (its own frame and the next weigh nothing, at the end of a take) takes a lower degree.
ROBUST_MAX_SPREAD = 2.0


def smooth_quats(q: np.ndarray, sigma_frames: float, degree: int = SMOOTHING_DEGREE,
                 robust: bool = False) -> np.ndarray:
    """Rotations (T, 4) smoothed with zero phase: at each frame a polynomial of ``degree``, weighted by a
    Gaussian of ``sigma_frames``, fitted to its neighbours' rotation vectors about it (local polynomial
    regression on the rotation group), taken at the frame itself. NaN rows are skipped and stay NaN;
    sigma_frames <= 0 returns a copy.

    A polynomial, not a weighted mean: at the ends of a take (and beside a gap) the window holds frames
    on one side only, and their mean would stand for a time inside the take (a quarter of a window's
    width late at the first frame); a mean also flattens the peaks of a sway. Frames with too few
    neighbours for the degree get a lower one.

    ``robust``: each frame is first compared with what its neighbours alone predict for it (the same
    fit without the frame, its distance scaled by how noisy that prediction is), and frames far from
    that, in median distances about the frame (:data:`ROBUST_WINDOW_SIGMAS`; at least
    :data:`ROBUST_MIN_DEG`), weigh less in the second fit: the bisquare weight (1 - u^2)^2, 0 from
    :data:`ROBUST_MEDIANS` medians on, as in LOWESS's robustness step (Cleveland 1979). A
    frame unlike its neighbours (the first frame of an H.264 take is an I-frame, coded unlike the
    frames after it, and a tag facing the camera turns a tenth of a pixel into a degree) then takes
    its neighbours' value instead of pulling the key, and most of all at the ends of a take, where a
    frame has neighbours on one side only.
    """
    q = quat_make_continuous(q)
    if sigma_frames <= 0:
        return q
    finite = np.isfinite(q).all(axis=1)
    base = np.where(finite[:, None], q, [1.0, 0, 0, 0])
    if not robust or finite.sum() <= degree + 2:
        fit, _ = _local_fit(base, finite, sigma_frames, degree, np.ones(len(q)))
    else:
        weights = robust_weights(q, sigma_frames, degree)
        fit, _ = _local_fit(base, finite, sigma_frames, degree, weights, max_spread=ROBUST_MAX_SPREAD)
    out = quat_multiply(base, quat_from_rotvec(np.where(np.isfinite(fit), fit, 0.0)))
    return quat_make_continuous(np.where(finite[:, None], out, np.nan))


def robust_weights(q: np.ndarray, sigma_frames: float, degree: int = SMOOTHING_DEGREE,
                   precision: np.ndarray | None = None) -> np.ndarray:
    """(T,) the robustness weight of each rotation (T, 4) in :func:`smooth_quats` (0 for NaN rows): the
    bisquare of its distance from what its neighbours alone predict for it (the local polynomial
    without the frame), scaled by how noisy that prediction is, in median distances about it.

    With ``precision`` (T, 3, 3), each frame's distance is measured in its own precision's units (the
    Mahalanobis norm, :func:`mocap2anim.rotation_spline.normalised_precision`): a tag facing the
    camera is expected to be tenths of a degree off in tilt, and is not an outlier for it."""
    q = quat_make_continuous(q)
    finite = np.isfinite(q).all(axis=1)
    if finite.sum() <= degree + 2:
        return finite.astype(np.float64)
    base = np.where(finite[:, None], q, [1.0, 0, 0, 0])
    predicted, spread = _local_fit(base, finite, sigma_frames, degree, np.ones(len(q)), leave_out=True)
    # |log(q_i^-1 * prediction)|, radians, over what a frame's own noise and the prediction's
    # give (a prediction at the end of a take extrapolates, and is noisier).
    if precision is None:
        size = np.linalg.norm(predicted, axis=1)
    else:
        P = normalised_precision(precision, finite, len(q))
        p = np.nan_to_num(predicted)
        size = np.where(np.isfinite(predicted).all(axis=1),
                        np.sqrt(np.maximum(np.einsum("ki,kij,kj->k", p, P, p), 0.0)), np.nan)
    distance = size / np.sqrt(1.0 + spread)
    seen = finite & np.isfinite(distance)
    scale = _local_median(distance, seen, ROBUST_WINDOW_SIGMAS * sigma_frames)
    scale = np.maximum(scale, np.deg2rad(ROBUST_MIN_DEG))
    u = np.where(seen, distance / (ROBUST_MEDIANS * scale), 0.0)
    return np.where(u < 1, (1 - u ** 2) ** 2, 0.0)


def _local_median(values: np.ndarray, ok: np.ndarray, width: float) -> np.ndarray:
    """(T,) the median of the ``ok`` values within ``width`` frames about each frame (the take's median
    where none is)."""
    overall = float(np.median(values[ok])) if ok.any() else 0.0
    filled = np.where(ok, values, overall)
    half = max(1, int(round(width)) // 2)
    padded = np.pad(filled, half, mode="reflect")     # the end frame once, its neighbours mirrored
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1), axis=1)


def _local_fit(base: np.ndarray, finite: np.ndarray, sigma_frames: float, degree: int, weights: np.ndarray,
               leave_out: bool = False, max_spread: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) rotation vectors, about each frame, of :func:`smooth_quats`'s local polynomial at that
    frame, and (T,) the variance of each fitted value in units of one frame's noise variance (NaN
    where not fitted, and everywhere unless ``leave_out`` or ``max_spread`` asks for it).

    ``weights`` (T,) scale each neighbour's Gaussian weight; ``leave_out`` fits each frame from its
    neighbours only (NaN rows where they are too few); a fit whose variance exceeds ``max_spread``
    takes a lower degree (a polynomial through a few frames on one side extrapolates their noise)."""
    radius = int(np.ceil(3 * sigma_frames))
    T = len(base)
    moments = np.zeros((T, 2 * degree + 1))          # sum of w * o^k
    spread_wanted = leave_out or np.isfinite(max_spread)
    squares = np.zeros((T, 2 * degree + 1))          # sum of w^2 * o^k: the fit's variance
    targets = np.zeros((T, degree + 1, 3))           # sum of w * o^k * v
    counts = np.zeros(T, dtype=int)
    inverse = quat_conjugate(base)
    for o in range(-radius, radius + 1):
        if leave_out and o == 0:
            continue
        i = np.arange(max(0, -o), min(T, T - o))     # frames i with i + o inside the take
        i = i[finite[i] & finite[i + o] & (weights[i + o] > 0)]
        if i.size == 0:
            continue
        w = np.exp(-0.5 * (o / sigma_frames) ** 2) * weights[i + o]
        v = rotvec_from_quat(quat_multiply(inverse[i], base[i + o]))   # the neighbour about frame i, its axes
        powers = w[:, None] * float(o) ** np.arange(2 * degree + 1)[None, :]
        moments[i] += powers
        if spread_wanted:
            squares[i] += w[:, None] * powers
        targets[i] += powers[:, : degree + 1, None] * v[:, None, :]
        counts[i] += 1
    fit = np.full((T, 3), np.nan)
    spread = np.full(T, np.nan)
    done = ~finite
    for d in range(degree, -1, -1):
        rows = np.flatnonzero(~done & (counts > d))
        if rows.size == 0:
            continue
        A = np.stack([moments[rows, k: k + d + 1] for k in range(d + 1)], axis=1)    # (n, d+1, d+1)
        ok = np.abs(np.linalg.det(A)) > 1e-12 * np.abs(A).max(axis=(1, 2)) ** (d + 1)
        rows, A = rows[ok], A[ok]
        if rows.size and spread_wanted:
            B = np.stack([squares[rows, k: k + d + 1] for k in range(d + 1)], axis=1)
            first = np.linalg.solve(A, np.eye(d + 1)[None, :, :1].repeat(rows.size, axis=0))[..., 0]
            var = np.einsum("na,nab,nb->n", first, B, first)                # e0' A^-1 B A^-1 e0
            calm = (var <= max_spread) | (d == 0)
            rows, A = rows[calm], A[calm]
            spread[rows] = var[calm]
        if rows.size:
            fit[rows] = np.linalg.solve(A, targets[rows, : d + 1])[:, 0]
            done[rows] = True
    if not leave_out:
        fit[finite & ~done] = 0.0                    # no neighbour to fit: the frame as it is
    return fit, spread


def _bridge(values: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(F, C) values with the given rows filled by linear interpolation between the finite rows around
    them (rows beyond the first or last finite row take its value)."""
    out = np.array(values, dtype=np.float64)
    good = np.isfinite(out).all(axis=1)
    if not rows.any() or not good.any():
        return out
    idx = np.arange(len(out))
    for c in range(out.shape[1]):
        out[rows, c] = np.interp(idx[rows], idx[good], out[good, c])
    return out


# The neutral pose: the rest the animation is measured from.

def _neutral_rows(time_s: np.ndarray, ok: np.ndarray, frame: int | None, window_s: tuple[float, float] | None,
                 what: str) -> np.ndarray:
    if (frame is None) == (window_s is None):
        raise InputError(f"neutral {what}: give either a frame or a calibration window")
    if frame is not None:
        if not 0 <= frame < time_s.size:
            raise InputError(f"neutral frame is {frame}, expected 0..{time_s.size - 1}")
        if not ok[frame].all():
            raise InputError(f"neutral frame {frame} has no {what} (lost there); choose another frame")
        return np.array([frame])
    assert window_s is not None
    a, b = window_s
    rows = np.flatnonzero((time_s >= a) & (time_s <= b))
    if rows.size == 0:
        raise InputError(f"neutral window {a:.3f}-{b:.3f} s holds no frame")
    return rows


def neutral_quat(time_s: np.ndarray, quat_wxyz: np.ndarray, valid: np.ndarray, frame: int | None = None,
                 window_s: tuple[float, float] | None = None) -> np.ndarray:
    """Neutral head rotation: one frame's, or the median of a calibration window.

    Parameters
    ----------
    time_s : (T,) float array
    quat_wxyz : (T, 4) float array
    valid : (T,) bool array
    frame : int, optional
    window_s : (start, end) seconds, optional

    Returns
    -------
    (4,) unit quaternion
    """
    rows = _neutral_rows(np.asarray(time_s), np.asarray(valid, bool), frame, window_s, "head rotation")
    q = np.asarray(quat_wxyz, dtype=np.float64)[rows]
    q = q[np.isfinite(q).all(axis=1)]
    if q.shape[0] == 0:
        raise InputError("neutral window holds no valid head rotation")
    q = np.where((q @ q[0])[:, None] < 0, -q, q)   # one hemisphere, then a robust component median
    return quat_normalize(np.median(q, axis=0))


def neutral_points(time_s: np.ndarray, xy: np.ndarray, visible: np.ndarray, frame: int | None = None,
                   window_s: tuple[float, float] | None = None) -> np.ndarray:
    """Neutral marker positions: one frame's, or the per-marker median of a calibration window.

    Parameters
    ----------
    xy : (T, N, 2) float array
    visible : (T, N) bool array

    Returns
    -------
    (N, 2) float array (NaN for a marker never seen in the window)
    """
    rows = _neutral_rows(np.asarray(time_s), np.asarray(visible, bool), frame, window_s, "marker positions")
    with np.errstate(all="ignore"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmedian(np.asarray(xy, dtype=np.float64)[rows], axis=0)


def relative_rotation(quat_wxyz: np.ndarray, neutral_wxyz: np.ndarray) -> np.ndarray:
    """Rotation relative to the neutral pose, in the neutral head frame: ``q_n^-1 * q``; (..., 4)."""
    return quat_multiply(quat_conjugate(neutral_wxyz), quat_wxyz)


def _neutral_pose(take, r, rotations: np.ndarray, neutral_q: np.ndarray, neutral_frame, window):
    """(R, t, K, R0, t0) for :func:`stabilise_points_with_pose`, or None when the take has no
    translation or no camera matrix."""
    h = take.head
    if r.head_translation_m is None or h is None or h.camera_matrix is None:
        return None
    t = r.head_translation_m
    valid = np.isfinite(t).all(axis=1) & np.isfinite(rotations).all(axis=(1, 2))
    try:
        rows = _neutral_rows(r.times_s, valid, neutral_frame, window, "head translation")
    except InputError:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)       # a window with the head lost throughout
        t0 = np.nanmedian(t[rows], axis=0)
    return rotations, t, h.camera_matrix, matrix_from_quat(neutral_q), t0


def animation_from_take(take, fps: Fraction | int | str = 24, mapping: str | ShapeKeyMapping = "fap",
                        start_s: float | None = None, options: ResampleOptions | None = None,
                        neutral_frame: int | None = None,
                        neutral_window_s: tuple[float, float] | None = None,
                        stabilise_with_head: bool = True, head_smoothing_s: float | None = None) -> Animation:
    """Resample, neutralise, compute FAPs and map them to shape keys.

    Parameters
    ----------
    take : mocap2anim.take.Take
    fps : output frame rate (rational)
    mapping : "fap", "arkit", a mapping file path, or a ShapeKeyMapping
    start_s : float, optional
    options : ResampleOptions, optional
    neutral_frame : int, optional
        Output frame whose pose is neutral; default the median of the first
        :data:`DEFAULT_NEUTRAL_WINDOW_S` seconds (or ``neutral_window_s``, in source seconds).
    stabilise_with_head : bool
        When the take has a head rotation and its markers were filmed by a static camera (not
        ``markers.camera == "head-mounted"``), take the head's motion out of the facial markers in 3D
        (:func:`mocap2anim.mpeg4.stabilise_points_with_pose` with a translation and camera matrix,
        else :func:`~mocap2anim.mpeg4.stabilise_points_with_rotation`) and carry the eyeballs with it
        (:func:`mocap2anim.gaze.gaze_from_pose`); else, and where the head is lost, a 2D similarity on
        the rigid markers (:func:`mocap2anim.mpeg4.stabilise_points`).
    head_smoothing_s : float, optional
        Smoothing (seconds, zero phase) of the keyed head rotation: the reach of the precision-weighted
        spline where the take records each frame's rotation precision (a fiducial's), else the sigma of
        :func:`smooth_quats`; default per head tracker (:data:`HEAD_SMOOTHING_S`: a fiducial's
        near-frontal frames jitter by degrees), 0 for none.

    Returns
    -------
    Animation
    """
    mapping = resolve_mapping(mapping) if isinstance(mapping, str) else mapping
    warn_out_of_order(take)
    r = resample_take(take, fps, start_s, options)
    t = r.times_s
    window = None
    if neutral_frame is None:
        window = neutral_window_s or (t[0], t[0] + DEFAULT_NEUTRAL_WINDOW_S)
    parts: list[FapValues] = []
    if r.blink is not None:
        parts.append(faps_from_blink(r.blink))        # open eyes, unless eyelid markers say otherwise
    head_rel = head_abs_rotation = head_pose = None
    if r.head_quat_wxyz is not None:
        valid = np.isfinite(r.head_quat_wxyz).all(axis=1)
        if valid.any():
            try:
                n = neutral_quat(t, r.head_quat_wxyz, valid, neutral_frame, window)
            except InputError:
                n = r.head_quat_wxyz[np.flatnonzero(valid)[0]]
            keyed = r.head_quat_wxyz
            smoothing = (HEAD_SMOOTHING_S.get(take.head.method, 0.0) if head_smoothing_s is None
                         else head_smoothing_s)
            if smoothing > 0 and r.head_precision is not None:
                frames = smoothing * float(r.grid.fps)
                weights = robust_weights(keyed, frames, precision=r.head_precision)
                keyed = spline_quats(keyed, r.head_precision, frames, weights=weights)
            elif smoothing > 0:
                keyed = smooth_quats(keyed, smoothing * float(r.grid.fps), robust=True)
            head_rel = relative_rotation(keyed, n)
            if stabilise_with_head:
                # The head's pose, to take its motion out of the markers and the eyes. Lightly smoothed:
                # its frame-to-frame noise (a fiducial's tenths of a degree) would move points 10 cm from
                # the head's origin by a pixel; robustly: a frame unlike its neighbours (a take's first,
                # an I-frame) would move them all in that frame.
                smooth = smooth_quats(r.head_quat_wxyz, POSE_SMOOTHING_S * float(r.grid.fps),
                                      robust=True)
                Rk = np.array([matrix_from_quat(q) if np.isfinite(q).all() else np.full((3, 3), np.nan)
                               for q in smooth])
                head_abs_rotation = Rk @ matrix_from_quat(n).T          # R_k R_n^T, camera axes
                head_pose = _neutral_pose(take, r, Rk, n, neutral_frame, window)
            parts.append(faps_from_head(head_rel))
    static_markers = take.markers is not None and take.markers.camera != "head-mounted"
    if r.markers_xy_px is not None:
        vis = np.isfinite(r.markers_xy_px).all(axis=2)
        neutral = neutral_points(t, r.markers_xy_px, vis, neutral_frame, window)
        names = r.marker_names
        if head_pose is not None and static_markers:
            rigid = LANDMARK_RIGID_FDPS if take.head.method == "landmarks" else RIGID_FDPS
            R_k, t_k, K, R_n, t_n = head_pose
            stable = stabilise_points_with_pose(r.markers_xy_px, names, neutral, R_k, t_k, K, R_n, t_n,
                                                rigid=rigid)
        elif head_abs_rotation is not None and static_markers:
            stable = stabilise_points_with_rotation(r.markers_xy_px, names, neutral, head_abs_rotation)
        else:
            stable = stabilise_points(r.markers_xy_px, names, neutral)
        fapus = fapus_from_neutral({n: neutral[i] for i, n in enumerate(names)})
        parts.append(faps_from_points(stable, names, neutral, fapus))
    eye_l = eye_r = None
    if r.gaze_left_deg is not None:
        gaze_l, gaze_r = r.gaze_left_deg, r.gaze_right_deg
        assert gaze_r is not None, "both eyes' gaze or neither"
        if head_pose is not None and r.pupil_left_px is not None and r.pupil_right_px is not None:
            # Eyeballs carried by the measured head: the pupils' offsets from a point on the face
            # (the tracker's own gaze) move when the head turns.
            pupils = np.stack([r.pupil_left_px, r.pupil_right_px], axis=1)          # (F, 2, 2)
            seen = np.isfinite(pupils).all(axis=2)
            try:
                neutral_pupils = neutral_points(t, pupils, seen, neutral_frame, window)
            except InputError:
                neutral_pupils = None
            if neutral_pupils is not None and np.isfinite(neutral_pupils).all():
                R, tr, K, R0, t0 = head_pose
                g = gaze_from_pose(pupils, neutral_pupils, R, tr, K, R0, t0)
                gaze_l, gaze_r = g[:, 0], g[:, 1]
        gaze_l, gaze_r, rejected = plausible_gaze(gaze_l, gaze_r)
        # Frames dropped for crossed or impossible eyes are bridged from their neighbours.
        gaze_l, gaze_r = _bridge(gaze_l, rejected), _bridge(gaze_r, rejected)
        parts.append(faps_from_gaze(gaze_l, gaze_r))
        eye_l, eye_r = eye_rotations(gaze_l), eye_rotations(gaze_r)
    if r.blink is not None:
        parts.append(faps_from_blink(r.blink, open_value=np.nan))   # a blink closes the eye, always
    faps = merge_faps(*parts) if parts else FapValues((), np.zeros((r.grid.frame_count, 0)))
    # The rig's keys each move their own feature point; points nothing tracked are filled in from their
    # neighbours for the mapping (the animation's own FAPs stay the tracked ones).
    keys, weights, unmapped = apply_mapping(fill_absent_faps(faps), mapping)
    tracked = {e.target for e in mapping.entries if e.source in faps.names}    # apply_mapping(faps)'s keys
    return Animation(r.grid, keys, weights, head_rel, eye_l, eye_r, faps, tuple(unmapped), r.gaps,
                     take.source.uri, tuple(k for k in keys if k not in tracked))


def animation_for(take, fps, mapping="fap", smooth: str | None = None, head_smoothing_s: float | None = None):
    """The take's animation as every front end makes it (resampled, neutralised, mapped); ``mapping`` is a
    name, a mapping file or a :class:`mocap2anim.retarget.ShapeKeyMapping`."""
    options = ResampleOptions(smoothing=parse_smoothing(smooth))
    return animation_from_take(take, fps, mapping, options=options, head_smoothing_s=head_smoothing_s)
