"""MPEG-4 facial animation (ISO/IEC 14496-2, Annex C): FDP and FAP tables, FAPUs, FAP values (numpy only).

Face coordinates of the standard: x towards the face's own left, y up, z out of the face (towards a
viewer in front). In a frontal, non-mirrored image the face's left is the image's right, so
``x_face = x_image`` and ``y_face = -y_image``; depth (z) is not seen by one camera, so FAPs whose
axis is along z (thrusts, pushes) are not measured from markers.

FAP values are displacements of a feature point from its neutral position along the FAP's axis,
in the FAP's unit: a FAPU (a neutral-face distance / 1024) for translations, AU = 1e-5 rad for
rotations. Unidirectional FAPs (e.g. open_jaw) take non-negative values only. A FAP that nothing
tracked supports is absent from the result, not zero.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .axes import euler_seed_from_quat
from .errors import InputError
from .spool import is_spooled, output_like, row_blocks
from .fdp import FDP_GROUPS, FDP_IDS, LANDMARK_RIGID_FDPS, RIGID_FDPS  # noqa: F401  (the FDP names, re-exported here)

__all__ = [
    "Fap", "FAPS", "FAP_BY_NAME", "FAP_BY_NUMBER", "FDP_IDS", "FDP_GROUPS", "AU_RAD", "FAPU_NAMES",
    "Fapus", "fapus_from_neutral", "FapValues", "faps_from_points", "faps_from_head", "faps_from_gaze",
    "faps_from_blink", "merge_faps", "stabilise_points", "stabilise_points_with_rotation",
    "stabilise_points_with_pose", "RIGID_FDPS", "LANDMARK_RIGID_FDPS", "FAP_FILL", "fill_absent_faps",
    "fap_name",
]

#: The angle unit: 1e-5 rad.
AU_RAD = 1e-5
FAPU_NAMES = ("IRISD", "ES", "ENS", "MNS", "MW", "AU")

_AXES = {"down": (0, -1, 0), "up": (0, 1, 0), "left": (1, 0, 0), "right": (-1, 0, 0),
         "forward": (0, 0, 1), "growing": (0, 0, 0), "concave upward": (0, 0, 0), "na": (0, 0, 0)}


@dataclass(frozen=True, slots=True)
class Fap:
    """One facial animation parameter.

    Attributes
    ----------
    number : int
        1..68.
    name : str
    unit : str
        FAPU: "IRISD", "ES", "ENS", "MNS", "MW", "AU", or "NA" (FAPs 1, 2).
    bidirectional : bool
    direction : str
        Direction of a positive value ("down", "up", "left", "right", "forward", ...); "left" is
        the face's own left.
    fdp : str or None
        The feature point it moves (None for eyeball and head rotations, visemes, expressions).
    """

    number: int
    name: str
    unit: str
    bidirectional: bool
    direction: str
    fdp: str | None

    @property
    def axis(self) -> np.ndarray:
        """Unit direction of a positive value in face coordinates, (3,)."""
        return np.array(_AXES[self.direction], dtype=np.float64)


def _table() -> tuple[Fap, ...]:
    B, U = True, False
    rows = [
        (1, "viseme", "NA", B, "na", None), (2, "expression", "NA", B, "na", None),
        (3, "open_jaw", "MNS", U, "down", "2.1"), (4, "lower_t_midlip", "MNS", B, "down", "2.2"),
        (5, "raise_b_midlip", "MNS", B, "up", "2.3"), (6, "stretch_l_cornerlip", "MW", B, "left", "2.4"),
        (7, "stretch_r_cornerlip", "MW", B, "right", "2.5"), (8, "lower_t_lip_lm", "MNS", B, "down", "2.6"),
        (9, "lower_t_lip_rm", "MNS", B, "down", "2.7"), (10, "raise_b_lip_lm", "MNS", B, "up", "2.8"),
        (11, "raise_b_lip_rm", "MNS", B, "up", "2.9"), (12, "raise_l_cornerlip", "MNS", B, "up", "2.4"),
        (13, "raise_r_cornerlip", "MNS", B, "up", "2.5"), (14, "thrust_jaw", "MNS", U, "forward", "2.1"),
        (15, "shift_jaw", "MW", B, "right", "2.1"), (16, "push_b_lip", "MNS", B, "forward", "2.3"),
        (17, "push_t_lip", "MNS", B, "forward", "2.2"), (18, "depress_chin", "MNS", B, "up", "2.10"),
        (19, "close_t_l_eyelid", "IRISD", B, "down", "3.1"),
        (20, "close_t_r_eyelid", "IRISD", B, "down", "3.2"),
        (21, "close_b_l_eyelid", "IRISD", B, "up", "3.3"), (22, "close_b_r_eyelid", "IRISD", B, "up", "3.4"),
        (23, "yaw_l_eyeball", "AU", B, "left", None), (24, "yaw_r_eyeball", "AU", B, "left", None),
        (25, "pitch_l_eyeball", "AU", B, "down", None), (26, "pitch_r_eyeball", "AU", B, "down", None),
        (27, "thrust_l_eyeball", "ES", B, "forward", None),
        (28, "thrust_r_eyeball", "ES", B, "forward", None),
        (29, "dilate_l_pupil", "IRISD", B, "growing", "3.5"),
        (30, "dilate_r_pupil", "IRISD", B, "growing", "3.6"),
        (31, "raise_l_i_eyebrow", "ENS", B, "up", "4.1"), (32, "raise_r_i_eyebrow", "ENS", B, "up", "4.2"),
        (33, "raise_l_m_eyebrow", "ENS", B, "up", "4.3"), (34, "raise_r_m_eyebrow", "ENS", B, "up", "4.4"),
        (35, "raise_l_o_eyebrow", "ENS", B, "up", "4.5"), (36, "raise_r_o_eyebrow", "ENS", B, "up", "4.6"),
        (37, "squeeze_l_eyebrow", "ES", B, "right", "4.1"), (38, "squeeze_r_eyebrow", "ES", B, "left", "4.2"),
        (39, "puff_l_cheek", "ES", B, "left", "5.1"), (40, "puff_r_cheek", "ES", B, "right", "5.2"),
        (41, "lift_l_cheek", "ENS", U, "up", "5.3"), (42, "lift_r_cheek", "ENS", U, "up", "5.4"),
        (43, "shift_tongue_tip", "MW", B, "right", "6.1"), (44, "raise_tongue_tip", "MNS", B, "up", "6.1"),
        (45, "thrust_tongue_tip", "MW", B, "forward", "6.1"), (46, "raise_tongue", "MNS", B, "up", "6.2"),
        (47, "tongue_roll", "AU", U, "concave upward", "6.3"),
        (48, "head_pitch", "AU", B, "down", None), (49, "head_yaw", "AU", B, "left", None),
        (50, "head_roll", "AU", B, "right", None),
        (51, "lower_t_midlip_o", "MNS", B, "down", "8.1"), (52, "raise_b_midlip_o", "MNS", B, "up", "8.2"),
        (53, "stretch_l_cornerlip_o", "MW", B, "left", "8.3"),
        (54, "stretch_r_cornerlip_o", "MW", B, "right", "8.4"),
        (55, "lower_t_lip_lm_o", "MNS", B, "down", "8.5"), (56, "lower_t_lip_rm_o", "MNS", B, "down", "8.6"),
        (57, "raise_b_lip_lm_o", "MNS", B, "up", "8.7"), (58, "raise_b_lip_rm_o", "MNS", B, "up", "8.8"),
        (59, "raise_l_cornerlip_o", "MNS", B, "up", "8.3"),
        (60, "raise_r_cornerlip_o", "MNS", B, "up", "8.4"),
        (61, "stretch_l_nose", "ENS", B, "left", "9.1"), (62, "stretch_r_nose", "ENS", B, "right", "9.2"),
        (63, "raise_nose", "ENS", B, "up", "9.3"), (64, "bend_nose", "ENS", B, "right", "9.3"),
        (65, "raise_l_ear", "ENS", B, "up", "10.1"), (66, "raise_r_ear", "ENS", B, "up", "10.2"),
        (67, "pull_l_ear", "ENS", B, "left", "10.3"), (68, "pull_r_ear", "ENS", B, "right", "10.4"),
    ]
    return tuple(Fap(*r) for r in rows)


FAPS = _table()
FAP_BY_NAME = {f.name: f for f in FAPS}
FAP_BY_NUMBER = {f.number: f for f in FAPS}
def fap_name(key: str | int) -> str:
    """Normalise a FAP given as a name, a number or ``"fapN"`` to its name.

    Raises
    ------
    InputError
    """
    if isinstance(key, int) or (isinstance(key, str) and key.isdigit()):
        number = int(key)
    elif isinstance(key, str) and key.lower().startswith("fap") and key[3:].isdigit():
        number = int(key[3:])
    else:
        if key in FAP_BY_NAME:
            return key
        raise InputError(f"{key!r} is not an MPEG-4 FAP name (e.g. 'open_jaw') or number")
    if number not in FAP_BY_NUMBER:
        raise InputError(f"FAP number {number} does not exist, expected 1..68")
    return FAP_BY_NUMBER[number].name


# --------------------------------------------------------------------------------------------------
# FAPUs.

@dataclass(frozen=True, slots=True)
class Fapus:
    """Facial animation parameter units of one face, in the units of the points (e.g. pixels).

    Each is a neutral-face distance divided by 1024; ``AU`` is 1e-5 rad.

    Attributes
    ----------
    IRISD, ES, ENS, MNS, MW : float
    measured : tuple of str
        Which units were measured from feature points (the others were estimated from them with
        average face proportions).
    """

    IRISD: float
    ES: float
    ENS: float
    MNS: float
    MW: float
    measured: tuple[str, ...] = field(default=())
    AU: float = AU_RAD

    def unit(self, name: str) -> float:
        return getattr(self, name)


#: Average proportions of the FAPU distances relative to the eye separation ES0 (adult faces),
#: used only for a unit whose feature points were not tracked.
_PROPORTION_OF_ES = {"IRISD": 0.17, "ES": 1.0, "ENS": 0.62, "MNS": 0.33, "MW": 0.80}
_FAPU_POINTS = {
    "IRISD": (("3.1", "3.3"), ("3.2", "3.4")),          # eyelid opening, mean of left and right
    "ES": (("3.5", "3.6"),),                             # between the pupils
    "ENS": (("eyes", "9.15"),),                          # eye line centre to nose tip
    "MNS": (("9.15", "2.2"), ("9.15", "8.1")),           # nose tip to mouth
    "MW": (("8.3", "8.4"), ("2.4", "2.5")),              # mouth corners
}


def fapus_from_neutral(points: dict[str, np.ndarray]) -> Fapus:
    """FAPUs from neutral positions of feature points.

    Parameters
    ----------
    points : {FDP id: (2,) or (3,) position}
        Neutral positions (any unit: the FAPUs come out in it). ``"eyes"`` may be given for the
        centre of the eye line; else it is the midpoint of 3.5 and 3.6 when both are known.

    Returns
    -------
    Fapus

    Raises
    ------
    InputError
        No unit can be measured at all (no pair of the needed points is present).
    """
    pts = {k: np.asarray(v, dtype=np.float64) for k, v in points.items() if np.all(np.isfinite(v))}
    if "eyes" not in pts and "3.5" in pts and "3.6" in pts:
        pts["eyes"] = (pts["3.5"] + pts["3.6"]) / 2
    measured: dict[str, float] = {}
    for unit, pairs in _FAPU_POINTS.items():
        dists = [float(np.linalg.norm(pts[a] - pts[b])) for a, b in pairs if a in pts and b in pts]
        if unit == "ENS" and dists:   # vertical eye-nose distance
            a, b = pts["eyes"], pts["9.15"]
            dists = [abs(float(a[1] - b[1]))]
        elif unit != "IRISD":         # the standard's pair first; the second only stands in for it
            dists = dists[:1]
        if dists:
            measured[unit] = float(np.mean(dists)) / 1024
    if not measured:
        raise InputError("cannot measure any FAPU: the neutral frame needs at least one pair of "
                         f"{sorted({p for pairs in _FAPU_POINTS.values() for pair in pairs for p in pair})}")
    # Estimate the missing units from the measured ones through average proportions.
    es = float(np.median([measured[u] / _PROPORTION_OF_ES[u] for u in measured]))
    values = {u: measured.get(u, es * _PROPORTION_OF_ES[u]) for u in _PROPORTION_OF_ES}
    return Fapus(**values, measured=tuple(sorted(measured)))


# --------------------------------------------------------------------------------------------------
# FAP values.

@dataclass(frozen=True, slots=True)
class FapValues:
    """FAP values over time.

    Attributes
    ----------
    names : tuple of str, length K
        FAP names, in FAP-number order.
    values : (F, K) float array
        In each FAP's unit; NaN where its feature point was not seen.
    """

    names: tuple[str, ...]
    values: np.ndarray

    def __post_init__(self):
        v = np.asarray(self.values, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != len(self.names):
            raise InputError(f"FAP values have shape {v.shape}, expected (frames, {len(self.names)})")
        object.__setattr__(self, "values", v)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(fap_name(name))]

    def __contains__(self, name: str) -> bool:
        return fap_name(name) in self.names


def stabilise_points(xy: np.ndarray, names: tuple[str, ...], neutral: np.ndarray,
                     rigid: tuple[str, ...] = RIGID_FDPS, out: np.ndarray | None = None) -> np.ndarray:
    """Remove rigid head motion: per frame, the similarity that maps the visible rigid points onto
    their neutral positions is applied to all points.

    A frame with fewer than two rigid points visible keeps the previous frame's transform (frames
    before the first such transform, and takes without two rigid points at all, as from a
    head-mounted camera, are returned unchanged). The take is worked a block of frames at a time
    (``xy`` and ``out`` may be spooled arrays on disk, :mod:`mocap2anim.spool`).

    Parameters
    ----------
    xy : (F, N, 2) float array, NaN where not visible
    names : N FDP ids
    neutral : (N, 2) float array
    rigid : FDP ids on rigid parts of the face
    out : (F, N, 2) float array, optional
        Where to write the result (default: a new array).

    Returns
    -------
    (F, N, 2) float array
        ``out`` when given.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if out is None:
        out = np.empty(xy.shape)
    idx = [i for i, n in enumerate(names) if n in rigid]
    last_motion = None          # (ca, cb, scale_rot) of the last frame with two rigid points seen
    for _, part, result in row_blocks(xy, out):
        if len(idx) < 2:
            result[:] = part
        else:
            last_motion = _stabilise_block(part, neutral[idx], idx, last_motion, result)
    return out


#: The frames at a take's start whose median is the neutral of :func:`face_points`.
FACE_NEUTRAL_FRAMES = 10


def face_points(xy: np.ndarray, visible: np.ndarray, names: tuple[str, ...],
                rigid: tuple[str, ...] = RIGID_FDPS) -> np.ndarray:
    """A take's marker points with the head's motion taken out (:func:`stabilise_points`) against the
    median of its first :data:`FACE_NEUTRAL_FRAMES` frames, NaN where a marker is not seen: the take's
    ``markers.xy_face_px``. Read-only; on disk when ``xy`` is (:mod:`mocap2anim.spool`).

    Parameters
    ----------
    xy : (F, N, 2) float array
    visible : (F, N) bool array
    names, rigid : the markers' FDP ids, and those on rigid parts of the face

    Returns
    -------
    (F, N, 2) float array
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # a marker not seen at the start
        neutral = np.nanmedian(xy[:FACE_NEUTRAL_FRAMES], axis=0)
    face = stabilise_points(xy, names, neutral, rigid=rigid,
                            out=output_like(len(xy), xy.shape[1:], np.float64, is_spooled(xy)))
    for _, rows, seen in row_blocks(face, visible):
        rows[~seen] = np.nan
    face.setflags(write=False)
    return face


def _stabilise_block(xy: np.ndarray, ref: np.ndarray, idx: list[int], carried, out: np.ndarray):
    """:func:`stabilise_points` on one block of frames, ``carried`` the head motion of the last frame
    before it that had one; returns that of the block's last such frame (or ``carried``)."""
    zr = ref @ np.array([1, 1j])                                          # (R,) neutral, complex
    za = xy[:, idx] @ np.array([1, 1j])                                   # (F, R) this frame
    w = (np.isfinite(za) & np.isfinite(zr)[None]).astype(np.float64)
    n = w.sum(axis=1)
    za0, zr0 = np.where(w > 0, za, 0), np.where(w > 0, zr[None], 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ca = (w * za0).sum(axis=1) / n                                    # centroids
        cb = (w * zr0).sum(axis=1) / n
        da, db = w * (za0 - ca[:, None]), w * (zr0 - cb[:, None])
        scale_rot = (np.conj(da)
                     * db).sum(axis=1) / (np.abs(da) ** 2).sum(axis=1)   # least-squares similarity
    ok = (n >= 2) & np.isfinite(scale_rot)
    if carried is not None:
        # The frame before the block, put in front of it: the block's first frames may keep its motion.
        ok = np.concatenate([[True], ok])
        ca, cb, scale_rot = (np.concatenate([[c], v]) for c, v in zip(carried, (ca, cb, scale_rot)))
    # A frame with fewer than two rigid points seen keeps the last frame's head motion.
    last = np.where(ok, np.arange(len(ok)), -1)
    np.maximum.accumulate(last, out=last)
    has = last >= 0
    ca, cb, scale_rot = (np.where(has, v[np.maximum(last, 0)], 0) for v in (ca, cb, scale_rot))
    if carried is not None:
        ca, cb, scale_rot, has = ca[1:], cb[1:], scale_rot[1:], has[1:]
    z = xy @ np.array([1, 1j])                                            # (F, N)
    moved = (z - ca[:, None]) * scale_rot[:, None] + cb[:, None]
    z = np.where(has[:, None], moved, z)
    out[..., 0], out[..., 1] = z.real, z.imag
    return (ca[-1], cb[-1], scale_rot[-1]) if len(has) and has[-1] else carried


def stabilise_points_with_rotation(xy: np.ndarray, names: tuple[str, ...], neutral: np.ndarray,
                                   rotation: np.ndarray, rigid: tuple[str, ...] = RIGID_FDPS,
                                   iterations: int = 4, depth_prior: float = 0.05) -> np.ndarray:
    """Remove rigid head motion with the measured head rotation: what is left is the face's own motion
    in the face plane, drawn at the neutral view.

    A 2D similarity (:func:`stabilise_points`) cannot undo a head that turns in depth: a brow that sits
    2 cm behind the nose moves 3 mm against it when the head pitches by 8 degrees, which reads as a
    raised brow. Here each point is a 3D point of the head, seen in weak perspective::

        x_ik = s_k * P(R_k (X_i + e_ik)) + c_k

    with R_k the head's rotation from neutral (camera axes), X_i the point at neutral (its image
    position and an unknown depth z_i), e_ik its own motion in the face plane (zero for rigid points),
    s_k and c_k the frame's scale and shift (from the rigid points, else from all points). Each point's
    depth is the one that explains the most of its motion by the head's rotation (least squares over
    the take, pulled towards the neutral plane by ``depth_prior``), so a take whose head turns teaches
    the face's relief; one whose head keeps still needs none.

    Parameters
    ----------
    xy : (F, N, 2) float array
        Image points, NaN where not seen.
    names : N FDP ids
    neutral : (N, 2) float array
    rotation : (F, 3, 3) float array
        Head rotation relative to neutral in camera axes (x right, y down, z forward); NaN where the
        head was lost (those frames fall back to :func:`stabilise_points`).
    rigid : FDP ids on rigid parts of the face
    iterations : int
        Alternations of depths and per-frame scale/shift.
    depth_prior : float
        Weight of the neutral plane (z = 0) against the data, relative to the take's rotation energy.

    Returns
    -------
    (F, N, 2) float array
    """
    xy = np.asarray(xy, dtype=np.float64)
    R = np.asarray(rotation, dtype=np.float64)
    F, N = xy.shape[:2]
    fallback = stabilise_points(xy, names, neutral, rigid)
    have_r = np.isfinite(R).all(axis=(1, 2))
    seen = np.isfinite(xy).all(axis=2) & have_r[:, None]
    if not have_r.any() or not np.isfinite(neutral).all(axis=1).any():
        return fallback
    ridx = np.array([i for i, n in enumerate(names) if n in rigid and np.isfinite(neutral[i]).all()], int)
    centre = np.nanmean(neutral[ridx] if len(ridx) else neutral, axis=0)
    X = np.zeros((N, 3))
    X[:, :2] = neutral - centre
    X[~np.isfinite(X)] = 0.0
    ref = ridx if len(ridx) >= 1 else np.arange(N)
    scale, shift = np.ones(F), np.tile(centre, (F, 1))
    RX = np.zeros((F, N, 2))
    for _ in range(iterations):
        RX = np.einsum("fij,nj->fni", R[:, :2, :], X)          # (F, N, 2) projected rotated points
        # Per frame scale and shift from the reference points: x = s * RX + c, least squares.
        w = seen[:, ref].astype(np.float64)
        n = w.sum(axis=1)
        ok = n >= 1
        with np.errstate(invalid="ignore", divide="ignore"):
            mx = np.einsum("fn,fni->fi", w, np.where(w[..., None] > 0, xy[:, ref], 0)) / n[:, None]
            mr = np.einsum("fn,fni->fi", w, np.where(w[..., None] > 0, RX[:, ref], 0)) / n[:, None]
            dx = np.where(w[..., None] > 0, xy[:, ref] - mx[:, None], 0)
            dr = np.where(w[..., None] > 0, RX[:, ref] - mr[:, None], 0)
            s = np.einsum("fni,fni->f", dx, dr) / np.einsum("fni,fni->f", dr, dr)
        s = np.where(ok & (n >= 2) & np.isfinite(s), s, 1.0)
        scale = np.where(ok, s, 1.0)
        shift = np.where(ok[:, None], mx - scale[:, None] * mr, centre)
        # Each point's own motion in the face plane: solve the 2x2 system A e = v - P(R X) per frame,
        # with A the rotation's top-left block; e is affine in the point's depth z.
        v = (xy - shift[:, None]) / scale[:, None, None]
        A = R[:, :2, :2]
        Ainv = np.linalg.inv(np.where(have_r[:, None, None], A, np.eye(2)))
        base = np.einsum("fij,fnj->fni", Ainv, v - np.einsum("fij,nj->fni", R[:, :2, :2], X[:, :2]))
        slope = -np.einsum("fij,fj->fi", Ainv, R[:, :2, 2])    # de/dz, (F, 2), the same for every point
        m = seen.astype(np.float64)
        b0 = np.where(m[..., None] > 0, base, 0)
        energy = np.einsum("fn,fi,fi->n", m, slope, slope)
        prior = depth_prior * max(float(energy.max()), 1e-9)
        X[:, 2] = -np.einsum("fn,fni,fi->n", m, b0, slope) / (energy + prior)
    e = base + slope[:, None, :] * X[None, :, 2, None]
    rigid_mask = np.isin(np.arange(N), ridx)
    e[:, rigid_mask] = np.where(np.isfinite(e[:, rigid_mask]), e[:, rigid_mask], 0)
    out = neutral[None] + e
    out = np.where(seen[..., None], out, np.nan)
    return np.where(have_r[:, None, None], out, fallback)


#: The share of a take's frames (best explained by the head's motion alone) that fixes a point's depth.
TRIM_KEEP = 0.5
#: At most this many frames fix the depths (spread evenly over the take).
DEPTH_FIT_FRAMES = 300


def stabilise_points_with_pose(xy: np.ndarray, names: tuple[str, ...], neutral: np.ndarray,
                               rotation: np.ndarray, translation_m: np.ndarray, camera_matrix: np.ndarray,
                               neutral_rotation: np.ndarray, neutral_translation_m: np.ndarray,
                               rigid: tuple[str, ...] = RIGID_FDPS, depth_range_m: float = 0.1,
                               depth_prior_m: float = 0.0005) -> np.ndarray:
    """Remove rigid head motion with the measured head pose, in full perspective: each point is a point
    of the head that moves in the face plane, seen through the camera; what is returned is where it
    would appear at the neutral pose.

    A point's neutral 3D position lies on its neutral ray at an unknown depth; per frame its ray meets
    the face plane through that position (the head frame's x-y plane, carried by the measured pose),
    and the offset in that plane is its own motion. The depth is the one that explains the most of the
    point's image motion by the head's (least squares over the take, on a 2 mm grid within
    ``depth_range_m`` of the head origin's depth, then 0.1 mm steps around the best; a depth at the end of the
    range costs as much as
    ``depth_prior_m`` of rms motion, so a take whose head keeps still keeps its points at that depth).
    Last, the rigid points' mean offset from neutral (when there are any) is taken out of all points:
    what is left of the pose's noise (a fiducial's depth is its least certain coordinate).

    Parameters
    ----------
    xy : (F, N, 2) float array
        Image points, NaN where not seen.
    names : N FDP ids
    neutral : (N, 2) float array
        Neutral image positions.
    rotation : (F, 3, 3) float array
        Head rotation in the camera frame (absolute), NaN where lost.
    translation_m : (F, 3) float array
        Head origin in the camera frame, metres, NaN where lost.
    camera_matrix : (3, 3) float array
    neutral_rotation : (3, 3) float array
    neutral_translation_m : (3,) float array
    rigid : FDP ids on rigid parts of the face
    depth_range_m, depth_prior_m : float

    Returns
    -------
    (F, N, 2) float array
        Frames without a pose fall back to :func:`stabilise_points`.
    """
    xy = np.asarray(xy, dtype=np.float64)
    R = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation_m, dtype=np.float64)
    K = np.asarray(camera_matrix, dtype=np.float64)
    R0, t0 = np.asarray(neutral_rotation, float), np.asarray(neutral_translation_m, float)
    F, N = xy.shape[:2]
    fallback = stabilise_points(xy, names, neutral, rigid)
    posed = np.isfinite(R).all(axis=(1, 2)) & np.isfinite(t).all(axis=1)
    if not posed.any() or not (np.isfinite(R0).all() and np.isfinite(t0).all()):
        return fallback
    Kinv = np.linalg.inv(K)

    def rays(p):                                     # (..., 2) pixels -> (..., 3) rays with z = 1
        return np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1) @ Kinv.T

    seen = np.isfinite(xy).all(axis=2) & posed[:, None]
    Rs = np.where(posed[:, None, None], R, np.eye(3))
    ts = np.where(posed[:, None], t, 0.0)
    origin = -np.einsum("fji,fj->fi", Rs, ts)                             # camera centre, head frame (F, 3)
    direction = np.einsum("fji,fnj->fni", Rs, rays(np.where(seen[..., None], xy, 0.0)))   # (F, N, 3)
    r0 = rays(neutral)                                                    # (N, 3)

    def offsets(depths, rows):
        """Per candidate depth (D, N), on frames ``rows``: the neutral 3D points (D, N, 3), their
        in-plane offsets per frame (R, D, N, 3) and the cost (D, N)."""
        X0 = np.einsum("ji,dnj->dni", R0, depths[..., None] * r0[None] - t0)
        o, d, ok = origin[rows], direction[rows], seen[rows]
        with np.errstate(invalid="ignore", divide="ignore"):
            s = (X0[None, :, :, 2] - o[:, None, None, 2]) / d[:, None, :, 2]
            Q = o[:, None, None, :] + s[..., None] * d[:, None]
        e = Q - X0[None]
        # Trimmed least squares: the frames the rigid model explains best (an expression is an
        # outlier to it; left in, it drags the depth towards whatever correlates with the head's turns).
        sq = np.where(ok[:, None], (e[..., :2] ** 2).sum(axis=-1), np.inf)
        sq = np.where(np.isfinite(sq), sq, np.inf)
        keep = np.maximum((TRIM_KEEP * ok.sum(axis=0)).astype(int), 1)                  # (N,)
        ranked = np.sort(sq, axis=0)
        inside = np.arange(len(rows))[:, None, None] < keep[None, None, :]
        cost = np.where(inside, ranked, 0.0).sum(axis=0) / keep
        cost = cost + (depth_prior_m * (depths - t0[2]) / depth_range_m) ** 2
        return X0, e, np.where(np.isfinite(cost), cost, np.inf)

    # The depths from at most DEPTH_FIT_FRAMES posed frames spread over the take (memory stays small
    # on long takes): a 2 mm grid over the range, then 0.1 mm steps around each point's best.
    posed_rows = np.flatnonzero(posed)
    rows = posed_rows[np.linspace(0, len(posed_rows) - 1, min(len(posed_rows), DEPTH_FIT_FRAMES)).astype(int)]
    coarse = np.tile(t0[2] + np.arange(-depth_range_m, depth_range_m + 1e-9, 0.002)[:, None], (1, N))
    _, _, cost = offsets(coarse, rows)
    centre = coarse[np.argmin(cost, axis=0), np.arange(N)]
    fine = centre[None] + np.arange(-0.002, 0.002 + 1e-9, 0.0001)[:, None]
    _, _, cost = offsets(fine, rows)
    depth = fine[np.argmin(cost, axis=0), np.arange(N)]
    X0, e, _ = offsets(depth[None], np.arange(F))
    X_best, e_best = X0[0], e[:, 0]                                                   # (N, 3), (F, N, 3)
    P = np.einsum("ij,fnj->fni", R0, X_best[None] + e_best) + t0                      # neutral view, camera
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = P @ K.T
        out = uv[..., :2] / uv[..., 2:]
    out = np.where(seen[..., None], out, np.nan)
    ridx = [i for i, n in enumerate(names) if n in rigid]
    if ridx:
        # A shift only: a similarity fitted to two nostrils turns their pixel of noise into millimetres
        # at the brows.
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            shift = np.nanmean(out[:, ridx] - neutral[ridx][None], axis=1)
        out = out - np.where(np.isfinite(shift), shift, 0.0)[:, None]
    return np.where(posed[:, None, None], out, fallback)


def faps_from_points(xy: np.ndarray, names: tuple[str, ...], neutral: np.ndarray, fapus: Fapus) -> FapValues:
    """FAPs of every tracked feature point with an in-image axis.

    Parameters
    ----------
    xy : (F, N, 2) float array
        Stabilised image points (x right, y down), NaN where not seen.
    names : N FDP ids
    neutral : (N, 2) float array
    fapus : Fapus, in the points' unit

    Returns
    -------
    FapValues
    """
    xy = np.asarray(xy, dtype=np.float64)
    disp = xy - neutral[None]
    face = np.stack([disp[..., 0], -disp[..., 1]], axis=-1)      # image -> face coordinates (x, y)
    chosen, columns = [], []
    for fap in FAPS:
        if fap.fdp is None or fap.fdp not in names or not np.any(fap.axis[:2]):
            continue
        k = names.index(fap.fdp)
        value = face[:, k] @ fap.axis[:2] / fapus.unit(fap.unit)
        if not fap.bidirectional:
            value = np.maximum(value, 0.0)
        chosen.append(fap.name)
        columns.append(value)
    values = np.column_stack(columns) if columns else np.zeros((xy.shape[0], 0))
    return FapValues(tuple(chosen), values)


def faps_from_head(relative_quat_wxyz: np.ndarray) -> FapValues:
    """FAPs 48-50 from the head rotation relative to neutral, in the head frame (x image-right, y down,
    z away from the camera at neutral; see :mod:`mocap2anim.axes`).

    With the seed's angles R = Rx(alpha) Rz(gamma) Ry(beta): a positive alpha tips the face down
    (head_pitch is positive down); a positive beta turns it to the face's right (head_yaw is positive
    to the left, so it is -beta); a positive gamma tilts the top of the head to the face's left
    (head_roll is positive to the right, so it is -gamma).

    Parameters
    ----------
    relative_quat_wxyz : (F, 4) float array (NaN rows where lost)
    """
    e = np.deg2rad(euler_seed_from_quat(relative_quat_wxyz))
    values = np.column_stack([e[:, 0], -e[:, 1], -e[:, 2]]) / AU_RAD
    return FapValues(("head_pitch", "head_yaw", "head_roll"), values)


def faps_from_gaze(left_deg: np.ndarray, right_deg: np.ndarray) -> FapValues:
    """FAPs 23-26 from per-eye (yaw, pitch) in degrees: yaw positive to the face's left, pitch down.

    Parameters
    ----------
    left_deg, right_deg : (F, 2) float arrays (the subject's own left and right eye)
    """
    l, r = np.deg2rad(np.asarray(left_deg, float)), np.deg2rad(np.asarray(right_deg, float))
    values = np.column_stack([l[:, 0], r[:, 0], l[:, 1], r[:, 1]]) / AU_RAD
    return FapValues(("yaw_l_eyeball", "yaw_r_eyeball", "pitch_l_eyeball", "pitch_r_eyeball"), values)


def faps_from_blink(blink: np.ndarray, open_value: float = 0.0) -> FapValues:
    """FAPs 19-20 from blinks: a closed eye has its top eyelid down by one eyelid opening (IRISD0),
    that is 1024 IRISD units; an open eye gets ``open_value`` (NaN: leave it to other sources)."""
    closed = np.where(np.asarray(blink, bool), 1024.0, open_value)
    return FapValues(("close_t_l_eyelid", "close_t_r_eyelid"), np.column_stack([closed, closed]))


#: How a FAP the take lacks is filled in from those it has, in the spirit of MPEG-4's FAP interpolation
#: table. In this order, for each FAP it lacks, the first alternative that has any of its terms (a FAP
#: the take has, or one filled in above it) gives the sum of its terms (FAP times weight, one unit
#: throughout; a term it lacks counts 0). Inner lips follow the outer lips and the reverse; a lip's side,
#: between its middle and its corner, moves as a parabola through them does (3/4 of the middle and 1/4
#: of the corner, the side lying about half-way out); a lip's middle half of each side where only the
#: sides are tracked; the brow's middle half of each end; a lower lip nothing tracks rides on the jaw.
def _fill_table() -> tuple[tuple[str, tuple[tuple[tuple[str, float], ...], ...]], ...]:
    rows: list[tuple[str, tuple[tuple[tuple[str, float], ...], ...]]] = [
        ("raise_b_midlip_o", ((("raise_b_midlip", 1.0),),
                              (("raise_b_lip_lm_o", 0.5), ("raise_b_lip_rm_o", 0.5)),
                              (("open_jaw", -1.0),))),
        ("lower_t_midlip_o", ((("lower_t_midlip", 1.0),),
                              (("lower_t_lip_lm_o", 0.5), ("lower_t_lip_rm_o", 0.5)))),
        ("raise_b_midlip", ((("raise_b_midlip_o", 1.0),),)),
        ("lower_t_midlip", ((("lower_t_midlip_o", 1.0),),)),
    ]
    for kind in ("raise", "stretch"):
        for side in "lr":
            outer, inner = f"{kind}_{side}_cornerlip_o", f"{kind}_{side}_cornerlip"
            rows += [(outer, (((inner, 1.0),),)), (inner, (((outer, 1.0),),))]
    for side in "lr":
        corner = f"raise_{side}_cornerlip_o"
        rows += [(f"raise_b_lip_{side}m_o", (((f"raise_b_lip_{side}m", 1.0),),
                                             (("raise_b_midlip_o", 0.75), (corner, 0.25)))),
                 (f"lower_t_lip_{side}m_o", (((f"lower_t_lip_{side}m", 1.0),),
                                             (("lower_t_midlip_o", 0.75), (corner, -0.25))))]
    for lip in ("raise_b_lip", "lower_t_lip"):
        rows += [(f"{lip}_{side}m", (((f"{lip}_{side}m_o", 1.0),),)) for side in "lr"]
    rows += [(f"raise_{side}_m_eyebrow",
              (((f"raise_{side}_i_eyebrow", 0.5), (f"raise_{side}_o_eyebrow", 0.5)),))
             for side in "lr"]
    return tuple(rows)


FAP_FILL = _fill_table()


def fill_absent_faps(faps: FapValues, shown_elsewhere: frozenset[tuple[str, int]] = frozenset()) -> FapValues:
    """The FAPs with those it lacks filled in from its neighbours (:data:`FAP_FILL`), as a rig needs them:
    a shape key that moves only its own feature point leaves an untracked point where it was, so the
    points between tracked ones are filled as the face would move them. Tracked FAPs are unchanged; a
    filled value is NaN where a term's FAP is NaN.

    Parameters
    ----------
    faps : FapValues, (F, K)
    shown_elsewhere : set of (FAP name, +1 or -1)
        Directions of FAPs that something else shows: a FAP is not filled in where it would move that way
        (the sample rig's ARKit shapes: each point's motion belongs to one shape).

    Returns
    -------
    FapValues, (F, K + filled)
    """
    known = {n: faps.values[:, k] for k, n in enumerate(faps.names)}
    filled: dict[str, np.ndarray] = {}
    for name, alternatives in FAP_FILL:
        if name in known:
            continue
        for terms in alternatives:
            if any(src in known for src, _ in terms):
                value = sum((w * known[src] for src, w in terms if src in known),
                            np.zeros(faps.values.shape[0]))
                if not shown_elsewhere or not any(
                        (name, int(np.sign(v))) in shown_elsewhere for v in value[np.isfinite(value)]):
                    filled[name] = known[name] = value
                break
    if not filled:
        return faps
    return merge_faps(faps, FapValues(tuple(filled), np.column_stack(list(filled.values()))))


def merge_faps(*parts: FapValues) -> FapValues:
    """Combine FAP sets; a later set's finite values override an earlier one's for the same FAP.

    Returns the FAPs in FAP-number order.
    """
    merged: dict[str, np.ndarray] = {}
    for part in parts:
        for k, name in enumerate(part.names):
            v = part.values[:, k]
            merged[name] = np.where(np.isfinite(v), v, merged[name]) if name in merged else v.copy()
    names = tuple(sorted(merged, key=lambda n: FAP_BY_NAME[n].number))
    if not names:
        return FapValues((), np.zeros((parts[0].values.shape[0] if parts else 0, 0)))
    return FapValues(names, np.column_stack([merged[n] for n in names]))
