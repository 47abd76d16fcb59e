"""The take: everything tracked from one source, on the source's own timestamps.

A take is a set of frozen, slotted dataclasses whose array shapes are checked on construction, and a
versioned JSON file (``docs/take-format.md``) that loads with numpy and the standard library only,
so that Blender's bundled Python can read it.

Conventions: time axis first, ``T`` frames, ``N`` markers. Image points are pixels, (x, y), x right,
y down. A lost value is NaN (``null`` in JSON) with its validity flag false, never an exception.
"""

from __future__ import annotations

import gc
import json
import math
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np

from . import __version__
from .atomic import atomic_output
from .errors import InputError, TakeFormatError
from .rates import format_fps, parse_fps  # noqa: F401  (the take's rates, re-exported)
from .spool import any_rows, is_spooled, row_blocks
from .timestamps import Gap, TimingFindings

__all__ = [
    "FORMAT",
    "VERSION",
    "BINARY_SUFFIX",
    "SourceInfo",
    "AudioInfo",
    "find_source",
    "HeadTrack",
    "MarkerTracks",
    "PupilTracks",
    "Take",
    "take_to_dict",
    "take_from_dict",
    "save_take",
    "load_take",
    "parse_fps",
    "format_fps",
    "describe_take",
    "damage_summary",
    "order_summary",
]

FORMAT = "mocap2anim.take"
VERSION = 1
#: A take written to a path ending in this is the binary form (the same document, arrays as .npy).
BINARY_SUFFIX = ".npz"
_HEADER = "take.json"

#: Largest deviation from unit norm accepted for a stored quaternion.
UNIT_QUAT_TOL = 1e-6


# --------------------------------------------------------------------------------------------------
# Frame rates are rationals: 24000/1001 is not 23.976.

# --------------------------------------------------------------------------------------------------
# Array checks shared by the dataclasses.

def _handed_over(value: Any, dtype: Any) -> bool:
    """``value`` is a read-only spooled array of ``dtype`` (a tracker's long column on disk, handed over
    to the take): kept as it is rather than copied into memory."""
    return is_spooled(value) and value.dtype == dtype and not value.flags.writeable


def _float_array(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """A read-only float64 copy of ``value`` with the given shape (None: any length); a read-only
    spooled array as it is."""
    if _handed_over(value, np.float64):
        a = value
    else:
        try:
            a = np.array(value, dtype=np.float64)
        except (ValueError, TypeError):
            raise TakeFormatError(name, f"is not a regular numeric array (ragged rows or non-numbers), "
                                        f"expected shape {_shape_text(shape)}") from None
    _check_shape(name, a, shape)
    if any_rows(a, np.isinf):
        raise TakeFormatError(name, f"holds an infinite value at {_first(np.isinf(a))}")
    a.setflags(write=False)
    return a


def _bool_array(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    if _handed_over(value, np.bool_):
        _check_shape(name, value, shape)
        return value
    try:
        a = np.array(value)
    except (ValueError, TypeError):
        raise TakeFormatError(name, f"is not a regular array, expected booleans of shape "
                                    f"{_shape_text(shape)}") from None
    if a.dtype != np.bool_:
        if a.size == 0:
            a = a.astype(np.bool_)
        else:
            raise TakeFormatError(name, f"holds {a.dtype} values, expected booleans (true/false)")
    _check_shape(name, a, shape)
    a = a.copy()
    a.setflags(write=False)
    return a


def _check_shape(name: str, a: np.ndarray, shape: tuple[int | None, ...]) -> None:
    ok = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape))
    if not ok:
        raise TakeFormatError(name, f"has shape {_shape_text(a.shape)}, expected {_shape_text(shape)}")


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + ("," if len(shape) == 1
                                                                             else "") + ")"


def _first(mask: np.ndarray, offset: int = 0) -> str:
    idx = np.argwhere(mask)[0]
    idx[0] += offset
    return "[" + "][".join(str(int(i)) for i in idx) + "]"


def _check_lost_rows(name: str, values: np.ndarray, valid: np.ndarray, valid_name: str) -> None:
    """Rows flagged valid must be finite; rows flagged lost must be all NaN (a block of rows at a time:
    a long take's arrays are on disk)."""
    for start, part, ok in row_blocks(values, valid):
        row_nan = np.isnan(part).reshape(part.shape[: ok.ndim] + (-1,))
        bad_valid = ok & row_nan.any(axis=-1)
        if bad_valid.any():
            raise TakeFormatError(name, f"is NaN/null at {_first(bad_valid, start)} where {valid_name} is "
                                        f"true")
        bad_lost = ~ok & ~row_nan.all(axis=-1)
        if bad_lost.any():
            raise TakeFormatError(name, f"has values at {_first(bad_lost, start)} where {valid_name} is "
                                        f"false (lost values must be null)")


# --------------------------------------------------------------------------------------------------
# The data model.

@dataclass(frozen=True, slots=True)
class AudioInfo:
    """The source's first audio stream.

    Attributes
    ----------
    codec : str
    sample_rate : int
        Samples per second.
    channels : int
    start_s : float
        Container time of its first sample, on the clock of the take's ``time_s``.
    duration_s : float or None
    """

    codec: str
    sample_rate: int
    channels: int
    start_s: float
    duration_s: float | None = None

    def __post_init__(self):
        for name in ("sample_rate", "channels"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise TakeFormatError(f"source.audio.{name}", f"is {v!r}, expected a positive integer")
        if not isinstance(self.start_s, (int, float)) or not np.isfinite(self.start_s):
            raise TakeFormatError("source.audio.start_s", f"is {self.start_s!r}, expected seconds")


@dataclass(frozen=True, slots=True)
class SourceInfo:
    """Where a take came from and what its timestamps reveal.

    Attributes
    ----------
    uri : str
        The input as given (video file, image, folder or glob).
    kind : {"video", "images"}
    width_px, height_px : int
        Decoded frame size.
    frame_count : int
        Number of decoded frames (``T``).
    fps_nominal : Fraction or None
        The container's nominal rate (videos) or the rate given for images.
    timing : TimingFindings
        Variable frame rate, gaps and duplicated timestamps.
    codec : str or None
        Video codec name, when a video.
    timestamps : str
        How the timestamps were derived: ``"pts"`` (the container's presentation times),
        ``"dts-reordered"`` (decode times of a container without presentation times, such as AVI,
        given to the pictures in display order), ``"index/fps"`` (image sequences).
    rotation_deg : int
        Counter-clockwise rotation applied to the stored pixels (the display matrix), 0..270.
        ``width_px`` and ``height_px`` are the displayed size.
    display_rotation_deg : int
        The rotation the file asks for (differs from ``rotation_deg`` with ``--no-autorotate``).
    interlaced : bool
        The stream says it is interlaced.
    deinterlace : str or None
        The deinterlacer applied (``"bwdif"``, ``"yadif"``; ``"-fields"`` at field rate), or None.
    decode_errors : int
        Packets the decoder could not decode (each is a picture missing from the take).
    damaged : tuple of int
        Indices of frames whose picture the decoder concealed (damaged data).
    audio : AudioInfo or None
        The container's audio stream, when it has one.
    """

    uri: str
    kind: str
    width_px: int
    height_px: int
    frame_count: int
    fps_nominal: Fraction | None
    timing: TimingFindings = field(default_factory=TimingFindings)
    codec: str | None = None
    timestamps: str = "pts"
    rotation_deg: int = 0
    display_rotation_deg: int = 0
    interlaced: bool = False
    deinterlace: str | None = None
    decode_errors: int = 0
    damaged: tuple[int, ...] = ()
    audio: AudioInfo | None = None

    def __post_init__(self):
        if self.kind not in ("video", "images"):
            raise TakeFormatError("source.kind", f"is {self.kind!r}, expected 'video' or 'images'")
        for name in ("width_px", "height_px", "frame_count"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise TakeFormatError(f"source.{name}", f"is {v!r}, expected a positive integer")
        if self.fps_nominal is not None and (not isinstance(self.fps_nominal, Fraction)
                                             or self.fps_nominal <= 0):
            raise TakeFormatError("source.fps_nominal",
                                  f"is {self.fps_nominal!r}, expected a positive Fraction")
        for name in ("rotation_deg", "display_rotation_deg"):
            if getattr(self, name) not in (0, 90, 180, 270):
                raise TakeFormatError(f"source.{name}",
                                      f"is {getattr(self, name)!r}, expected 0, 90, 180 or 270")
        errors = self.decode_errors
        if isinstance(errors, bool) or not isinstance(errors, int) or errors < 0:
            raise TakeFormatError("source.decode_errors", f"is {self.decode_errors!r}, expected a count >= 0")
        bad = [i for i in self.damaged if not 0 <= i < self.frame_count]
        if bad:
            raise TakeFormatError("source.damaged", f"holds frame index {bad[0]}, expected "
                                                    f"0..{self.frame_count - 1}")


@dataclass(frozen=True, slots=True)
class HeadTrack:
    """Head rotation per frame, as measured in the OpenCV camera frame.

    Attributes
    ----------
    method : str
        Tracker that produced it (``"markers3"``, ``"markers3-approx"``, ``"fiducial"``).
    quat_wxyz : (T, 4) float array
        Unit quaternion (w, x, y, z): rotation of the head (or marker) frame in the camera frame.
        NaN where lost.
    euler_deg : (T, 3) float array
        The seed's (alpha, beta, gamma) in degrees, with R = Rx(alpha) Rz(gamma) Ry(beta). NaN where lost.
    valid : (T,) bool array
    translation_m : (T, 3) float array or None
        Head (marker) origin in the camera frame, metres; None when the method gives no translation.
    error_px : (T,) float array or None
        Reprojection error per frame, pixels, where the method has one.
    camera_matrix : (3, 3) float array or None
        The intrinsics the pose was measured with (OpenCV's K, pixels of the decoded picture); with the
        translation it places the facial markers in 3D (see ``mocap2anim.mpeg4``).
    tag_board : dict or None
        The board of fiducial tags the pose was measured on (the board file's document,
        ``mocap2anim.tag_board``; docs/tag-board.md); None for one tag and the other methods.
    rotation_precision : (T, 3, 3) float array or None
        How well each frame's rotation is determined: its inverse covariance, rad^-2, for one pixel of
        noise in the points it was solved on, in the head's own axes (a rotation R exp(d)); NaN where
        lost. The fiducial records it (a tag facing the camera is measured badly about the axes in its
        plane); the animation path weighs each frame by it (``mocap2anim.rotation_spline``).
    """

    method: str
    quat_wxyz: np.ndarray
    euler_deg: np.ndarray
    valid: np.ndarray
    translation_m: np.ndarray | None = None
    error_px: np.ndarray | None = None
    camera_matrix: np.ndarray | None = None
    tag_board: dict | None = None
    rotation_precision: np.ndarray | None = None

    def __post_init__(self):
        if not isinstance(self.method, str) or not self.method:
            raise TakeFormatError("head.method", f"is {self.method!r}, expected a tracker name")
        valid = _bool_array("head.valid", self.valid, (None,))
        T = valid.shape[0]
        quat = _float_array("head.quat_wxyz", self.quat_wxyz, (T, 4))
        euler = _float_array("head.euler_deg", self.euler_deg, (T, 3))
        _check_lost_rows("head.quat_wxyz", quat, valid, "head.valid")
        _check_lost_rows("head.euler_deg", euler, valid, "head.valid")
        for start, part, ok in row_blocks(quat, valid):
            off = np.where(ok, np.abs(np.linalg.norm(part, axis=1) - 1), 0)
            if off.size and off.max() > UNIT_QUAT_TOL:
                i = start + int(np.argmax(off))
                raise TakeFormatError("head.quat_wxyz", f"row {i} has norm {np.linalg.norm(quat[i]):.9g}, "
                                                        f"expected a unit quaternion")
        object.__setattr__(self, "valid", valid)
        object.__setattr__(self, "quat_wxyz", quat)
        object.__setattr__(self, "euler_deg", euler)
        if self.translation_m is not None:
            tr = _float_array("head.translation_m", self.translation_m, (T, 3))
            _check_lost_rows("head.translation_m", tr, valid, "head.valid")
            object.__setattr__(self, "translation_m", tr)
        if self.error_px is not None:
            err = _float_array("head.error_px", self.error_px, (T,))
            _check_lost_rows("head.error_px", err, valid, "head.valid")
            object.__setattr__(self, "error_px", err)
        if self.rotation_precision is not None:
            prec = _float_array("head.rotation_precision", self.rotation_precision, (T, 3, 3))
            _check_lost_rows("head.rotation_precision", prec, valid, "head.valid")
            object.__setattr__(self, "rotation_precision", prec)
        if self.camera_matrix is not None:
            object.__setattr__(self, "camera_matrix",
                               _float_array("head.camera_matrix", self.camera_matrix, (3, 3)))
        if self.tag_board is not None and (not isinstance(self.tag_board, dict)
                                           or self.tag_board.get("format") != "mocap2anim.tag_board"
                                           or not isinstance(self.tag_board.get("tags"), list)):
            raise TakeFormatError("head.tag_board", "is not a tag board (format 'mocap2anim.tag_board' "
                                                    "with a list of tags)")

    @property
    def frame_count(self) -> int:
        return int(self.valid.shape[0])


@dataclass(frozen=True, slots=True)
class MarkerTracks:
    """Facial marker tracks, one per MPEG-4 feature point.

    Attributes
    ----------
    names : tuple of str, length N
        MPEG-4 FDP ids such as ``"8.4"``, unique.
    xy_px : (T, N, 2) float array
        Image position of each marker, NaN where not visible.
    visible : (T, N) bool array
    xy_face_px : (T, N, 2) float array or None
        The same tracks with the rigid head motion removed (a face frame aligned with the neutral
        pose, in pixels), NaN where not visible; None when not computed.
    camera : {"static", "head-mounted"} or None
        Where the camera was (the layout's ``camera``): a static camera sees the markers move with the
        head, so a measured head rotation is taken out of them; None when not recorded (older takes).
    """

    names: tuple[str, ...]
    xy_px: np.ndarray
    visible: np.ndarray
    xy_face_px: np.ndarray | None = None
    camera: str | None = None

    def __post_init__(self):
        names = self.names
        if isinstance(names, str) or not all(isinstance(n, str) and n for n in names):
            raise TakeFormatError("markers.names", f"is {names!r}, expected a list of FDP ids such as '8.4'")
        names = tuple(names)
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise TakeFormatError("markers.names", f"repeats {dup}, expected unique FDP ids")
        N = len(names)
        visible = _bool_array("markers.visible", self.visible, (None, N))
        T = visible.shape[0]
        xy = _float_array("markers.xy_px", self.xy_px, (T, N, 2))
        _check_lost_rows("markers.xy_px", xy, visible, "markers.visible")
        if self.xy_face_px is not None:
            face = _float_array("markers.xy_face_px", self.xy_face_px, (T, N, 2))
            _check_lost_rows("markers.xy_face_px", face, visible, "markers.visible")
            object.__setattr__(self, "xy_face_px", face)
        if self.camera not in (None, "static", "head-mounted"):
            raise TakeFormatError("markers.camera",
                                  f"is {self.camera!r}, expected 'static', 'head-mounted' or null")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "visible", visible)
        object.__setattr__(self, "xy_px", xy)

    @property
    def frame_count(self) -> int:
        return int(self.visible.shape[0])


@dataclass(frozen=True, slots=True)
class PupilTracks:
    """Pupil positions, gaze and blinks. Left and right are the subject's own.

    Attributes
    ----------
    left_px, right_px : (T, 2) float array
        Pupil centre in image pixels, NaN where lost or closed.
    gaze_left_deg, gaze_right_deg : (T, 2) float array
        (yaw, pitch) of each eye in degrees, NaN where lost or closed.
    blink : (T,) bool array
        Eyes closed.
    """

    left_px: np.ndarray
    right_px: np.ndarray
    gaze_left_deg: np.ndarray
    gaze_right_deg: np.ndarray
    blink: np.ndarray

    def __post_init__(self):
        blink = _bool_array("pupils.blink", self.blink, (None,))
        T = blink.shape[0]
        object.__setattr__(self, "blink", blink)
        for attr, name in (("left_px", "pupils.left_px"), ("right_px", "pupils.right_px"),
                           ("gaze_left_deg", "pupils.gaze_deg.left"),
                           ("gaze_right_deg", "pupils.gaze_deg.right")):
            object.__setattr__(self, attr, _float_array(name, getattr(self, attr), (T, 2)))

    @property
    def frame_count(self) -> int:
        return int(self.blink.shape[0])


@dataclass(frozen=True, slots=True)
class Take:
    """One take: source info, one timestamp per decoded frame, and the tracked channels.

    Attributes
    ----------
    source : SourceInfo
    time_s : (T,) float array
        Presentation timestamp of every decoded frame, seconds, finite.
    head, markers, pupils : optional tracks of length T
    options : dict
        The tracker options used (JSON-serialisable), for reproducibility.
    created_by : str
        The mocap2anim version that wrote the take.
    """

    source: SourceInfo
    time_s: np.ndarray
    head: HeadTrack | None = None
    markers: MarkerTracks | None = None
    pupils: PupilTracks | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    created_by: str = f"mocap2anim {__version__}"

    def __post_init__(self):
        t = _float_array("frames.time_s", self.time_s, (None,))
        if t.shape[0] == 0:
            raise TakeFormatError("frames.time_s", "is empty, expected at least one frame")
        if any_rows(t, np.isnan):
            raise TakeFormatError("frames.time_s", f"is NaN/null at {_first(np.isnan(t))}; "
                                                   f"every frame needs its timestamp")
        object.__setattr__(self, "time_s", t)
        T = t.shape[0]
        if self.source.frame_count != T:
            raise TakeFormatError("source.frame_count", f"is {self.source.frame_count}, "
                                                        f"expected {T} (the length of frames.time_s)")
        for name in ("head", "markers", "pupils"):
            track = getattr(self, name)
            if track is not None and track.frame_count != T:
                raise TakeFormatError(name, f"has {track.frame_count} frames, expected {T} "
                                            f"(the length of frames.time_s)")

    @property
    def frame_count(self) -> int:
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Span from the first to the last timestamp."""
        return float(self.time_s[-1] - self.time_s[0])


# --------------------------------------------------------------------------------------------------
# JSON encoding.

def _json_array(a: np.ndarray) -> list:
    """Nested lists of Python floats (exact under JSON's repr) with NaN as None."""
    if a.dtype == np.bool_:
        return a.tolist()
    nan = np.isnan(a)
    if not nan.any():
        return a.tolist()
    obj = a.astype(object)
    obj[nan] = None
    return obj.tolist()


def take_to_dict(take: Take, arrays: dict[str, np.ndarray] | None = None) -> dict:
    """The JSON document of ``take`` (plain Python types).

    With ``arrays``, the per-frame arrays go there instead (keyed by their field, e.g.
    ``"head.quat_wxyz"``), and the document holds ``{"array": key}`` in their place: the binary form.
    """
    def _encode(a: np.ndarray | None, key: str) -> list | dict | None:
        if a is None:
            return None
        if arrays is None:
            return _json_array(a)
        arrays[key] = np.ascontiguousarray(a)
        return {"array": key}

    src = take.source
    doc: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "created_by": take.created_by,
        "source": {
            "uri": src.uri,
            "kind": src.kind,
            "width_px": int(src.width_px),
            "height_px": int(src.height_px),
            "frame_count": int(src.frame_count),
            "fps_nominal": format_fps(src.fps_nominal),
            "codec": src.codec,
            "vfr": src.timing.vfr,
            "gaps": [g.to_json() for g in src.timing.gaps],
            "duplicates": list(src.timing.duplicates),
            "backwards": list(src.timing.backwards),
            "median_interval_s": None if math.isnan(src.timing.median_interval_s)
            else src.timing.median_interval_s,
            "timestamps": src.timestamps,
            "rotation_deg": src.rotation_deg,
            "display_rotation_deg": src.display_rotation_deg,
            "interlaced": src.interlaced,
            "deinterlace": src.deinterlace,
            "decode_errors": src.decode_errors,
            "damaged": [int(i) for i in src.damaged],
            "audio": None if src.audio is None else {
                "codec": src.audio.codec, "sample_rate": src.audio.sample_rate,
                "channels": src.audio.channels,
                "start_s": src.audio.start_s, "duration_s": src.audio.duration_s},
        },
        "options": dict(take.options),
        "frames": {"time_s": _encode(take.time_s, "frames.time_s")},
        "head": None,
        "markers": None,
        "pupils": None,
    }
    if take.head is not None:
        h = take.head
        doc["head"] = {
            "method": h.method,
            "quat_wxyz": _encode(h.quat_wxyz, "head.quat_wxyz"),
            "euler_deg": _encode(h.euler_deg, "head.euler_deg"),
            "translation_m": _encode(h.translation_m, "head.translation_m"),
            "error_px": _encode(h.error_px, "head.error_px"),
            "valid": _encode(h.valid, "head.valid"),
            "camera_matrix": None if h.camera_matrix is None else _json_array(h.camera_matrix),
            "tag_board": h.tag_board,
            "rotation_precision": _encode(h.rotation_precision, "head.rotation_precision"),
        }
    if take.markers is not None:
        m = take.markers
        doc["markers"] = {"names": list(m.names), "xy_px": _encode(m.xy_px, "markers.xy_px"),
                          "visible": _encode(m.visible, "markers.visible"),
                          "xy_face_px": _encode(m.xy_face_px, "markers.xy_face_px"),
                          "camera": m.camera}
    if take.pupils is not None:
        p = take.pupils
        doc["pupils"] = {
            "left_px": _encode(p.left_px, "pupils.left_px"),
            "right_px": _encode(p.right_px, "pupils.right_px"),
            "gaze_deg": {"left": _encode(p.gaze_left_deg, "pupils.gaze_deg.left"),
                         "right": _encode(p.gaze_right_deg, "pupils.gaze_deg.right")},
            "blink": _encode(p.blink, "pupils.blink"),
        }
    return doc


#: A per-frame array: nested lists in JSON, an ndarray from the binary form.
_ARRAY = (list, np.ndarray)


def _get(doc: Mapping, key: str, where: str, kind: type | tuple[type, ...] | None = None,
         optional: bool = False) -> Any:
    name = f"{where}.{key}" if where else key
    if not isinstance(doc, Mapping):
        raise TakeFormatError(where or "(top level)", f"is {type(doc).__name__}, expected an object")
    if key not in doc:
        if optional:
            return None
        raise TakeFormatError(name, "is missing")
    value = doc[key]
    if value is None and optional:
        return None
    if kind is not None and (not isinstance(value, kind)
                             or (isinstance(value, bool) and bool not in _tuple(kind))):
        expected = " or ".join(k.__name__ for k in _tuple(kind))
        raise TakeFormatError(name, f"is {type(value).__name__} {value!r:.40}, expected {expected}")
    return value


def _tuple(kind) -> tuple:
    return kind if isinstance(kind, tuple) else (kind,)


def _audio_from_dict(a: Mapping | None) -> AudioInfo | None:
    if a is None:
        return None
    where = "source.audio"
    return AudioInfo(codec=_get(a, "codec", where, str), sample_rate=_get(a, "sample_rate", where, int),
                     channels=_get(a, "channels", where, int),
                     start_s=float(_get(a, "start_s", where, (int, float))),
                     duration_s=_get(a, "duration_s", where, (int, float), optional=True))


def take_from_dict(doc: Any) -> Take:
    """Build a :class:`Take` from its JSON document, checking every field.

    Raises
    ------
    TakeFormatError
        Naming the first offending field, with the actual and the expected value.
    """
    if not isinstance(doc, Mapping):
        raise TakeFormatError("(top level)", f"is a JSON {type(doc).__name__}, expected an object")
    fmt = doc.get("format")
    if fmt != FORMAT:
        raise TakeFormatError("format", f"is {fmt!r}, expected {FORMAT!r} (is this a mocap2anim take?)")
    version = _get(doc, "version", "", int)
    if version > VERSION:
        raise TakeFormatError("version", f"is {version}, newer than this mocap2anim reads ({VERSION}); "
                                         f"upgrade mocap2anim")
    if version < 1:
        raise TakeFormatError("version", f"is {version}, expected {VERSION}")

    s = _get(doc, "source", "", dict)
    fps_text = _get(s, "fps_nominal", "source", (str, int, float), optional=True)
    try:
        fps = None if fps_text is None else parse_fps(fps_text)
    except ValueError as exc:
        raise TakeFormatError("source.fps_nominal", str(exc)) from None
    gaps = []
    for i, g in enumerate(_get(s, "gaps", "source", list, optional=True) or []):
        w = f"source.gaps[{i}]"
        gaps.append(Gap(index=_get(g, "index", w, int), start_s=float(_get(g, "start_s", w, (int, float))),
                        end_s=float(_get(g, "end_s", w, (int, float))),
                        missing_frames=_get(g, "missing_frames", w, int)))
    median = _get(s, "median_interval_s", "source", (int, float), optional=True)
    timing = TimingFindings(
        vfr=bool(_get(s, "vfr", "source", bool, optional=True)),
        gaps=tuple(gaps),
        duplicates=tuple(_int_list(s, "duplicates")),
        backwards=tuple(_int_list(s, "backwards")),
        median_interval_s=float("nan") if median is None else float(median),
    )
    source = SourceInfo(
        uri=_get(s, "uri", "source", str),
        kind=_get(s, "kind", "source", str),
        width_px=_get(s, "width_px", "source", int),
        height_px=_get(s, "height_px", "source", int),
        frame_count=_get(s, "frame_count", "source", int),
        fps_nominal=fps,
        timing=timing,
        codec=_get(s, "codec", "source", str, optional=True),
        timestamps=_get(s, "timestamps", "source", str, optional=True) or "pts",
        rotation_deg=_get(s, "rotation_deg", "source", int, optional=True) or 0,
        display_rotation_deg=_get(s, "display_rotation_deg", "source", int, optional=True) or 0,
        interlaced=bool(_get(s, "interlaced", "source", bool, optional=True)),
        deinterlace=_get(s, "deinterlace", "source", str, optional=True),
        decode_errors=_get(s, "decode_errors", "source", int, optional=True) or 0,
        damaged=tuple(_int_list(s, "damaged")),
        audio=_audio_from_dict(_get(s, "audio", "source", dict, optional=True)),
    )
    frames = _get(doc, "frames", "", dict)
    time_s = _get(frames, "time_s", "frames", _ARRAY)

    head = None
    h = _get(doc, "head", "", dict, optional=True)
    if h is not None:
        head = HeadTrack(
            method=_get(h, "method", "head", str),
            quat_wxyz=_get(h, "quat_wxyz", "head", _ARRAY),
            euler_deg=_get(h, "euler_deg", "head", _ARRAY),
            valid=_get(h, "valid", "head", _ARRAY),
            translation_m=_get(h, "translation_m", "head", _ARRAY, optional=True),
            error_px=_get(h, "error_px", "head", _ARRAY, optional=True),
            camera_matrix=_get(h, "camera_matrix", "head", list, optional=True),
            tag_board=_get(h, "tag_board", "head", dict, optional=True),
            rotation_precision=_get(h, "rotation_precision", "head", _ARRAY, optional=True),
        )
    markers = None
    m = _get(doc, "markers", "", dict, optional=True)
    if m is not None:
        markers = MarkerTracks(names=tuple(_get(m, "names", "markers", list)),
                               xy_px=_get(m, "xy_px", "markers", _ARRAY),
                               visible=_get(m, "visible", "markers", _ARRAY),
                               xy_face_px=_get(m, "xy_face_px", "markers", _ARRAY, optional=True),
                               camera=_get(m, "camera", "markers", str, optional=True))
    pupils = None
    p = _get(doc, "pupils", "", dict, optional=True)
    if p is not None:
        gaze = _get(p, "gaze_deg", "pupils", dict)
        pupils = PupilTracks(left_px=_get(p, "left_px", "pupils", _ARRAY),
                             right_px=_get(p, "right_px", "pupils", _ARRAY),
                             gaze_left_deg=_get(gaze, "left", "pupils.gaze_deg", _ARRAY),
                             gaze_right_deg=_get(gaze, "right", "pupils.gaze_deg", _ARRAY),
                             blink=_get(p, "blink", "pupils", _ARRAY))
    return Take(source=source, time_s=time_s, head=head, markers=markers, pupils=pupils,
                options=_get(doc, "options", "", dict, optional=True) or {},
                created_by=_get(doc, "created_by", "", str, optional=True) or "unknown")


def _int_list(s: Mapping, key: str) -> list[int]:
    values = _get(s, key, "source", list, optional=True) or []
    for i, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int):
            raise TakeFormatError(f"source.{key}[{i}]", f"is {v!r}, expected a frame index")
    return values


def save_take(take: Take, path: str | os.PathLike, force: bool = False) -> Path:
    """Write ``take`` atomically (temporary file, then rename): JSON, or the binary form when
    ``path`` ends in ``.npz`` (the same document, its per-frame arrays stored as ``.npy`` entries of
    an uncompressed zip; ``docs/take-format.md``).

    Raises
    ------
    OutputError
        ``path`` exists and ``force`` is false, or its folder is missing or not writable.
    """
    if str(path).lower().endswith(BINARY_SUFFIX):
        arrays: dict[str, np.ndarray] = {}
        doc = take_to_dict(take, arrays)
        header = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
        with atomic_output(path, force) as tmp:
            with open(tmp, "wb") as f:
                _write_npz(f, {_HEADER: np.frombuffer(header, np.uint8), **arrays})
        return Path(path)
    with atomic_output(path, force) as tmp, _collector_paused():
        with open(tmp, "w", encoding="utf-8") as f:
            for piece in _json_pieces(take):
                f.write(piece)
    return Path(path)


def _write_npz(f, arrays: dict[str, np.ndarray]) -> None:
    """What ``np.savez(f, **arrays)`` writes (an uncompressed zip of ``.npy`` entries), each array
    written a block of rows at a time: a long take's spooled arrays never come into memory whole."""
    import zipfile

    with zipfile.ZipFile(f, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, a in arrays.items():
            with zf.open(key + ".npy", "w", force_zip64=True) as entry:
                np.lib.format.write_array_header_1_0(entry, np.lib.format.header_data_from_array_1_0(a))
                for _, part in row_blocks(a):
                    entry.write(part.tobytes())


#: Rows of a per-frame array encoded at a time when a take is written as JSON.
_JSON_ROWS = 2048


def _json_pieces(take: Take) -> Iterator[str]:
    """The take's JSON text (exactly ``json.dumps(take_to_dict(take), separators=(",", ":"))`` and a
    newline) in pieces: the document without its arrays, and each array a few thousand rows at a
    time, so that writing a long take does not hold its whole text or a Python float per value."""
    arrays: dict[str, np.ndarray] = {}
    doc = take_to_dict(take, arrays)
    marks = {key: f"\x00{key}\x00" for key in arrays}
    skeleton = json.dumps(_map_arrays(doc, lambda key, _: marks[key]), separators=(",", ":"),
                          allow_nan=False)
    at = 0
    for where, key in sorted((skeleton.index(json.dumps(ph)), key) for key, ph in marks.items()):
        yield skeleton[at:where]
        at = where + len(json.dumps(marks[key]))
        a = arrays[key]
        yield "["
        for start, part in row_blocks(a, rows=_JSON_ROWS):
            if start:
                yield ","
            yield json.dumps(_json_array(part), separators=(",", ":"), allow_nan=False)[1:-1]
        yield "]"
    yield skeleton[at:] + "\n"


def _map_arrays(doc: dict, replace: Callable[[str, str], Any]) -> dict:
    """``doc`` with every array reference ``{"array": key}`` replaced by ``replace(key, field)``
    (``source`` and ``options`` are free-form and hold none)."""
    def walk(value, where: str):
        if isinstance(value, dict):
            if set(value) == {"array"}:
                return replace(value["array"], where)
            return {k: walk(v, f"{where}.{k}") for k, v in value.items()}
        return value

    return {k: (v if k in ("source", "options") else walk(v, k)) for k, v in doc.items()}


def _is_binary(p: Path) -> bool:
    """The file starts like a zip: the binary form."""
    with open(p, "rb") as f:
        return f.read(4) == b"PK\x03\x04"


def _mapped_entries(f) -> dict[str, np.ndarray]:
    """The ``.npy`` entries of an uncompressed zip (an open file), each a read-only memory map of its
    bytes in the file: nothing is read until it is used. Compressed entries are read."""
    import mmap
    import struct
    import zipfile

    out: dict[str, np.ndarray] = {}
    with zipfile.ZipFile(f) as zf:
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        for info in zf.infolist():
            name = info.filename.removesuffix(".npy")
            if info.compress_type != zipfile.ZIP_STORED:
                with zf.open(info) as entry:
                    out[name] = np.lib.format.read_array(entry, allow_pickle=False)
                continue
            # The local header (30 bytes, then the name and an extra field of their own lengths).
            local = mm[info.header_offset:info.header_offset + 30]
            if len(local) < 30 or local[:4] != b"PK\x03\x04":
                raise ValueError(f"{info.filename}'s header is not where the zip's directory says")
            name_len, extra_len = struct.unpack("<HH", local[26:30])
            f.seek(info.header_offset + 30 + name_len + extra_len)
            version = np.lib.format.read_magic(f)
            shape, fortran, dtype = (np.lib.format.read_array_header_1_0(f) if version == (1, 0)
                                     else np.lib.format.read_array_header_2_0(f))
            if dtype.hasobject:
                raise ValueError(f"{info.filename} holds Python objects")
            count = int(np.prod(shape))
            a = np.frombuffer(mm, dtype, count, f.tell()) if count else np.zeros(0, dtype)
            out[name] = a.reshape(shape, order="F" if fortran else "C")
    return out


def _load_binary(p: Path, mapped: bool = False) -> dict:
    """The document of a binary take, its array references replaced by the arrays (memory maps of the
    file's bytes with ``mapped``)."""
    import zipfile

    try:
        with open(p, "rb") as f:
            if mapped:
                entries = _mapped_entries(f)
            else:
                with np.load(f, allow_pickle=False) as npz:
                    entries = {name: npz[name] for name in npz.files}
        if _HEADER not in entries:
            raise InputError(f"take file {str(p)!r} is a zip without a mocap2anim take in it")
        doc = json.loads(bytes(entries.pop(_HEADER)).decode("utf-8"), parse_constant=_reject_constant)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"take file {str(p)!r} is not a readable binary take (truncated?): {reason}") \
            from None

    def entry(key: str, where: str) -> np.ndarray:
        if key not in entries:
            raise TakeFormatError(where, f"names the array {key!r}, which the file does not hold")
        return entries[key]

    if not isinstance(doc, dict):
        raise TakeFormatError("", "the document is not a JSON object")
    return _map_arrays(doc, entry)


def load_take(path: str | os.PathLike, mapped: bool = False) -> Take:
    """Read and check a take file.

    With ``mapped``, a binary take's arrays are read-only memory maps of the file (spooled arrays,
    :mod:`mocap2anim.spool`): a long take is read as it is used, not into memory. The file must then
    not be changed in place while the take is in use (replacing it, as :func:`save_take` does, is safe).

    Raises
    ------
    InputError
        The file is missing, unreadable or not JSON.
    TakeFormatError
        The JSON breaks the take format (wrong format or version, a missing field, ragged arrays,
        NaN where not allowed, lengths that disagree); the message names the field.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"take file {str(path)!r} does not exist")
    if p.is_dir():
        raise InputError(f"take file {str(path)!r} is a folder, expected a .json or .npz take")
    try:
        if _is_binary(p):
            return take_from_dict(_load_binary(p, mapped))
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"take file {str(path)!r} is not a text (JSON) file") from None
    except OSError as exc:
        raise InputError(f"cannot read take file {str(path)!r}: {exc.strerror}") from None
    if not text.strip():
        raise InputError(f"take file {str(path)!r} is empty, expected a mocap2anim take (JSON)")
    with _collector_paused():
        try:
            doc = json.loads(text, parse_constant=_reject_constant)
        except json.JSONDecodeError as exc:
            raise InputError(f"take file {str(path)!r} is not valid JSON (truncated?): {exc.msg} at line "
                             f"{exc.lineno}, column {exc.colno}") from None
        return take_from_dict(doc)


@contextmanager
def _collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector paused (and restored as it was): a long take's JSON is millions
    of new lists and floats, none of them in a cycle, and the collector ran hundreds of times while they
    were built or encoded (10,000 frames x 11 points, alternated in one process: a load 0.43 -> 0.32 s,
    a save 0.45 -> 0.34 s, median of 8-10)."""
    was_on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_on:
            gc.enable()


def recorded_options(path: str | os.PathLike) -> dict | None:
    """The ``options`` a take file records, read without checking (or, for the binary form, reading)
    its arrays; None when the file cannot be read as a take."""
    import zipfile

    p = Path(path)
    try:
        if _is_binary(p):
            with open(p, "rb") as f, np.load(f, allow_pickle=False) as npz:
                doc = json.loads(bytes(npz[_HEADER]).decode("utf-8"))
        else:
            doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    options = doc.get("options") if isinstance(doc, dict) else None
    return options if isinstance(options, dict) else None


def _reject_constant(name: str):
    raise json.JSONDecodeError(f"{name} is not allowed (use null for a lost value)", name, 0)


_TIMESTAMP_WORDS = {"dts-reordered": "the container stores decode times only; given to the pictures in "
                                     "display order"}


def damage_summary(src: SourceInfo) -> str:
    """One line on decode damage, or "" when the decoder found none."""
    if not (src.decode_errors or src.damaged):
        return ""
    parts = []
    if src.damaged:
        parts.append(f"{len(src.damaged)} frame(s) with concealed decode damage ({_ranges(src.damaged)})")
    if src.decode_errors:
        parts.append(f"{src.decode_errors} packet(s) could not be decoded (pictures missing)")
    return "; ".join(parts)


def order_summary(timing: TimingFindings) -> str:
    """One line naming how many timestamps go backwards or repeat, and where ("" when none)."""
    parts = []
    if timing.backwards:
        parts.append(f"{len(timing.backwards)} timestamp(s) go backwards "
                     f"(frames {_ranges(timing.backwards)})")
    if timing.duplicates:
        parts.append(f"{len(timing.duplicates)} duplicated timestamp(s) "
                     f"(frames {_ranges(timing.duplicates)})")
    return "; ".join(parts)


def _ranges(indices, limit: int = 6) -> str:
    """Frame indices as compact ranges: "3-7, 12, 40-41, ..."."""
    runs: list[list[int]] = []
    for i in sorted(int(v) for v in indices):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    text = [f"{a}" if a == b else f"{a}-{b}" for a, b in runs[:limit]]
    return ", ".join(text) + (f", ... ({len(runs) - limit} more)" if len(runs) > limit else "")


def find_source(uri: str, take_path: str | os.PathLike | None = None) -> Path | None:
    """The take's source file: where the take recorded it, else beside the take (by its name); None if
    neither exists."""
    p = Path(uri)
    if p.is_file():
        return p
    if take_path is not None:
        beside = Path(take_path).parent / p.name
        if beside.is_file():
            return beside
    return None


def describe_take(take: Take, name: str = "take") -> str:
    """A readable multi-line summary of ``take`` (what ``mocap2anim info`` prints)."""
    src = take.source
    T = take.frame_count
    fps = format_fps(src.fps_nominal) or "unknown"
    if src.fps_nominal is not None and src.fps_nominal.denominator > 1001:  # an average, not a label
        fps = f"{float(src.fps_nominal):.3f} (average)"
    codec = f"{src.codec}, " if src.codec else ""
    lines = [
        f"{name}: {FORMAT} version {VERSION} ({take.created_by})",
        f"source   {src.uri} ({src.kind}, {codec}{src.width_px}x{src.height_px}, nominal {fps} fps)",
        f"frames   {T} decoded, {take.time_s[0]:.3f} s to {take.time_s[-1]:.3f} s ({take.duration_s:.3f} s)",
        f"timing   {src.timing.summary()}" + ("" if src.timestamps in ("pts", "index/fps") else
                                                 f" (timestamps: "
                                                 f"{_TIMESTAMP_WORDS.get(src.timestamps, src.timestamps)})"),
    ]
    for gap in src.timing.gaps[:5]:
        lines.append(f"           gap before frame {gap.index}: {gap.start_s:.3f} s -> {gap.end_s:.3f} s, "
                     f"about {gap.missing_frames} frame(s) missing")
    if len(src.timing.gaps) > 5:
        lines.append(f"           ... and {len(src.timing.gaps) - 5} more gap(s)")
    if src.audio is not None:
        a = src.audio
        lead = a.start_s - float(take.time_s[0])
        when = ("with the first frame" if abs(lead) < 5e-4 else
                f"{abs(lead):.3f} s {'after' if lead > 0 else 'before'} the first frame")
        length = f", {a.duration_s:.3f} s" if a.duration_s else ""
        lines.append(f"audio    {a.codec}, {a.sample_rate} Hz, {a.channels} channel(s){length}, "
                     f"starts {when}")
    elif src.kind == "video":
        lines.append("audio    none")
    picture = []
    if src.rotation_deg:
        picture.append(f"rotated {src.rotation_deg} deg counter-clockwise to its display orientation")
    elif src.display_rotation_deg:
        picture.append(f"display rotation of {src.display_rotation_deg} deg NOT applied (--no-autorotate)")
    if src.interlaced or src.deinterlace:
        picture.append(f"interlaced, deinterlaced with {src.deinterlace}" if src.deinterlace
                       else "interlaced, not deinterlaced")
    if picture:
        lines.append(f"picture  {'; '.join(picture)}")
    damage = damage_summary(src)
    if damage:
        lines.append(f"damage   {damage}")
    if src.timing.backwards or src.timing.duplicates:
        lines.append(f"order    {order_summary(src.timing)}")
    if take.head is None:
        lines.append("head     not tracked")
    else:
        n = int(take.head.valid.sum())
        board = take.head.tag_board
        what = (f"{take.head.method} (a board of tags {', '.join(str(t.get('id')) for t in board['tags'])})"
                if board else take.head.method)
        lines.append(f"head     {what}: {n}/{T} frames valid ({100 * n / T:.1f} %)")
    if take.markers is None:
        lines.append("markers  not tracked")
    else:
        m = take.markers
        lines.append(f"markers  {len(m.names)} FDPs ({', '.join(m.names)}): "
                     f"{100 * m.visible.mean():.1f} % of marker-frames visible")
    if take.pupils is None:
        lines.append("pupils   not tracked")
    else:
        p = take.pupils
        both = int((np.isfinite(p.left_px[:, 0]) & np.isfinite(p.right_px[:, 0])).sum())
        lines.append(f"pupils   both found in {both}/{T} frames, {int(p.blink.sum())} frame(s) with a blink")
    return "\n".join(lines)
