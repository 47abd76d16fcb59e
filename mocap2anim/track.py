"""The tracking pipeline: a frame source and the chosen trackers -> one :class:`~mocap2anim.take.Take`.

Every decoded frame goes through every enabled tracker and gets its row in the take; a frame in
which a tracker finds nothing is a lost row (NaN, not valid), never a missing one.
"""

from __future__ import annotations

import os
import warnings
from collections import deque
from dataclasses import asdict, dataclass
from fractions import Fraction
from typing import Any, Callable, Iterator, Protocol, runtime_checkable

import numpy as np

from .errors import InputError, NotAvailableError
from .threads import one_blas_thread
from .frames import DEFAULT_IMAGES_FPS, DEINTERLACE_MODES, open_frames, prefetched
from .media import probe_audio
from .progress import Progress
from .spool import Columns, map_rows, output_like, release, row_blocks
from .axes import euler_seed_from_quat
from .camera import Camera, load_camera
from .take import (HeadTrack, MarkerTracks, PupilTracks, SourceInfo, Take, damage_summary, format_fps,
                   parse_fps)
from .timestamps import TimingWarning, analyse_timestamps

__all__ = ["TrackOptions", "track", "HEAD_METHODS", "MARKER_MODES", "TrackerInfo"]


class TrackerInfo(UserWarning):
    """Something a tracker chose that the user should see (e.g. automatic marker ranges)."""


@runtime_checkable
class HeadTracker(Protocol):
    """What the head trackers offer the recorder: one call per frame, a pose with ``found``,
    ``quat_wxyz``, ``translation_m`` and ``error_px`` (the fiducial's also both IPPE candidates)."""

    def __call__(self, image: np.ndarray) -> Any: ...


@runtime_checkable
class WarmsUp(Protocol):
    """A tracker that calibrates from the first frames (automatic marker ranges) before it tracks them:
    it is shown ``warmup_frames`` frames once, then every frame from the first is tracked."""

    warmup_frames: int

    @property
    def needs_warmup(self) -> bool: ...

    def warm_up(self, frames: list[np.ndarray]) -> Any: ...


def _warm_up_first(tracker: object) -> Warmup | None:
    """The warm-up for the tracker, if it must calibrate from the first frames before it tracks; else
    None."""
    return Warmup(tracker) if isinstance(tracker, WarmsUp) and tracker.needs_warmup else None


#: A calibration that finds no markers in the first frames it is shown (a slate or a hand before the
#: markers, the performer not yet in view, a blurred turn) is tried on the next ones, this many times
#: in all (40 frames of a head rig: 1.3 s at 30 fps).
WARMUP_TRIES = 4


class Warmup:
    """The first frames of a take, held until a tracker that calibrates from them (:class:`WarmsUp`)
    has done so.

    The tracker is shown its first ``warmup_frames`` frames; when it finds no markers there (an
    :class:`~mocap2anim.errors.InputError`), it is shown the next ``warmup_frames``, up to
    :data:`WARMUP_TRIES` times. Every frame held meanwhile is tracked once it has calibrated.
    """

    def __init__(self, tracker: WarmsUp):
        self.tracker = tracker
        self.held: list[Any] = []
        self._tried: list[tuple[int, int]] = []           # frame ranges shown, [start, stop)
        self._error: InputError | None = None

    def add(self, item: Any, image: np.ndarray) -> tuple[Any, list[Any]] | None:
        """Hold ``item`` (its picture ``image`` is what the tracker is shown); once the tracker has
        calibrated, (what ``warm_up`` chose, every item held), else None."""
        self.held.append((item, image))
        n = self.tracker.warmup_frames
        start = self._tried[-1][1] if self._tried else 0
        if len(self.held) - start < n:
            return None
        return self._try(start, len(self.held), last=len(self._tried) + 1 >= WARMUP_TRIES)

    def finish(self) -> tuple[Any, list[Any]] | None:
        """At the end of the take: calibrate on the frames not yet shown (the last ``warmup_frames``
        of them), or raise the last try's error; None when no frame came."""
        if not self.held:
            return None
        start = self._tried[-1][1] if self._tried else 0
        if start == len(self.held):
            assert self._error is not None, "a try that failed keeps its error"
            raise self._error
        return self._try(max(len(self.held) - self.tracker.warmup_frames, 0), len(self.held), last=True)

    def text(self) -> str:
        """Which frames the tracker calibrated on, in words: "from the first 10 frames",
        "on frames 21-30 (no markers found in frames 1-20)"."""
        start, stop = self._tried[-1]
        if start == 0:
            return f"from the first {stop} frames"
        return f"on frames {start + 1}-{stop} (no markers found in frames 1-{start})"

    def _try(self, start: int, stop: int, last: bool) -> tuple[Any, list[Any]] | None:
        self._tried.append((start, stop))
        try:
            chosen = self.tracker.warm_up([image for _, image in self.held[start:stop]])
        except InputError as exc:
            shown = ", ".join(f"{a + 1}-{b}" for a, b in self._tried)
            self._error = InputError(f"{exc} (tried on frames {shown} of the take)")
            if not last:
                return None
            raise self._error from None
        held, self.held = self.held, []
        return chosen, [item for item, _ in held]


HEAD_METHODS = ("none", "markers3", "markers3-approx", "fiducial")
MARKER_MODES = ("colour", "intensity", "uv")
#: Trackers of the vocabulary that this version implements.
_AVAILABLE_HEAD = ("none", "fiducial", "markers3", "markers3-approx")


@dataclass(frozen=True, slots=True)
class TrackOptions:
    """What to track, with the command line's names and meanings (see ``mocap2anim track --help``)."""

    head: str = "none"
    camera: str | None = None
    fiducial_dict: str = "apriltag_36h11"
    marker_id: int | None = None
    marker_size_m: float | None = None
    tag_board: str | None = None
    face_markers: str | None = None
    marker_mode: str | None = None      # None: the layout's mode for face markers, else colour
    pupils: bool = False
    landmarks: bool = False
    images_fps: Fraction = DEFAULT_IMAGES_FPS
    head_rig_m: tuple[float, float] = (0.6, 0.3)
    head_colour: str = "orange"
    head_ranges: str | None = None
    face_labels: str | None = None
    autorotate: bool = True
    deinterlace: str = "auto"
    field_rate: bool = False

    @classmethod
    def from_mapping(cls, doc) -> "TrackOptions":
        """From a batch file's table or a take's recorded ``options.track``, with the command line's
        readings: rates through :func:`mocap2anim.take.parse_fps` (``29.97`` is 30000/1001), the rig's
        two lengths as a pair.

        Raises
        ------
        InputError
            An unknown key or an unreadable rate.
        """
        from dataclasses import fields

        kw = dict(doc)
        unknown = sorted(set(kw) - {f.name for f in fields(cls)})
        if unknown:
            raise InputError(f"unknown tracking option(s) {', '.join(unknown)}")
        if kw.get("images_fps") is not None:
            try:
                kw["images_fps"] = parse_fps(kw["images_fps"])
            except ValueError as exc:
                raise InputError(f"images_fps: {exc}") from None
        elif "images_fps" in kw:
            del kw["images_fps"]
        if kw.get("head_rig_m") is not None:
            kw["head_rig_m"] = tuple(kw["head_rig_m"])
        return cls(**kw)

    def check(self) -> None:
        """Reject bad or not yet available options before any frame is decoded.

        Raises
        ------
        InputError, NotAvailableError
        """
        if self.head not in HEAD_METHODS:
            raise InputError(f"--head is {self.head!r}, expected one of {', '.join(HEAD_METHODS)}")
        if self.marker_mode is not None and self.marker_mode not in MARKER_MODES:
            raise InputError(f"--marker-mode is {self.marker_mode!r}, expected one of "
                             f"{', '.join(MARKER_MODES)}")
        if self.marker_size_m is not None and not self.marker_size_m > 0:
            raise InputError(f"--marker-size-m is {self.marker_size_m}, expected a positive size in metres")
        if self.deinterlace not in DEINTERLACE_MODES:
            raise InputError(f"--deinterlace is {self.deinterlace!r}, expected one of "
                             f"{', '.join(DEINTERLACE_MODES)}")
        if self.field_rate and self.deinterlace == "off":
            raise InputError("--field-rate needs a deinterlacer: drop --deinterlace off")
        if self.images_fps <= 0:
            raise InputError(f"--images-fps is {self.images_fps}, expected a positive rate")
        if self.tag_board is not None:
            if self.head != "fiducial":
                raise InputError("--tag-board is a board of fiducial tags: it needs --head fiducial")
            from .head.tag_board import load_board

            load_board(self.tag_board)
        elif self.head == "fiducial" and self.marker_size_m is None:
            raise InputError("--head fiducial needs --marker-size-m (the side of the marker's black square, "
                             "metres) or --tag-board (a board of tags)")
        if len(self.head_rig_m) != 2 or not all(v > 0 for v in self.head_rig_m):
            raise InputError(f"--head-rig is {self.head_rig_m}, expected two positive lengths A,B in metres")
        if self.landmarks and self.face_markers is not None:
            raise InputError("--landmarks and --face-markers both give the facial feature points: choose one")
        if self.landmarks:
            from .landmarks.facemesh import check_installed

            check_installed()
        if self.head not in _AVAILABLE_HEAD:
            raise NotAvailableError(f"--head {self.head} is not yet available in this version of mocap2anim")

    def to_json(self) -> dict:
        d = asdict(self)
        d["images_fps"] = format_fps(self.images_fps)
        return d


def _open_source(uri: str | os.PathLike, options: TrackOptions):
    """The frames of ``uri`` as the options read them (image rate, rotation, deinterlacing)."""
    return open_frames(uri, options.images_fps, autorotate=options.autorotate,
                       deinterlace=options.deinterlace, field_rate=options.field_rate)


def track(uri: str, options: TrackOptions | None = None, progress: bool | None = None,
          on_frame: Callable[[int], None] | None = None, frames: tuple[int, int] | None = None) -> Take:
    """Track every frame of ``uri`` and return the take.

    Parameters
    ----------
    uri : str
        Video, image, folder of images or glob.
    options : TrackOptions, optional
    progress : bool, optional
        Show a progress bar (default: only on a terminal).
    on_frame : callable, optional
        Called with each frame's index after it is processed.
    frames : (start, stop), optional
        Track only the decoded frames with ``start <= index < stop`` (a chunk of a long take; the
        frames before are decoded and dropped, so indices and timestamps stay the real ones).

    Returns
    -------
    Take

    Raises
    ------
    InputError
        The input cannot be read, or yields no frame.
    """
    options = options or TrackOptions()
    options.check()
    times = Columns()
    with _open_source(uri, options) as source:
        head = _head_recorder(options, source.width_px, source.height_px)
        face = _face_recorder(options)
        pupils = _PupilRecorder() if options.pupils else None
        marks = _landmark_recorder(options, source.width_px, source.height_px)
        to_grey = (_grey_converter() if head is not None and head.method == "fiducial" and pupils is not None
                   else None)
        if frames is not None and frames[0] > 0:
            learners = [r.tracker for r in (pupils, marks) if r is not None]
            if learners:
                _calibrate_on_the_first_frames(uri, options, learners)
            source.skip_to(frames[0])           # a chunk: seek there when the source can
        with Progress("track", source.frame_count_hint, enabled=progress) as bar, one_blas_thread():
            for frame in prefetched(source):      # decoded on a thread of its own, a few frames ahead
                if frames is not None:
                    if frame.index < frames[0]:
                        continue
                    if frame.index >= frames[1]:
                        break
                times.add(t=float(frame.time_s))
                # The fiducial and the pupils both work in grey: one conversion for both.
                grey = to_grey(frame.image) if to_grey is not None and frame.image.ndim == 3 else None
                if head is not None:
                    head.add(frame.image if grey is None else grey)
                if face is not None:
                    face.add(frame.image, frame.time_s)
                if pupils is not None:
                    pupils.add(frame.image, grey)
                if marks is not None:
                    marks.add(frame.image, float(frame.time_s))
                if on_frame is not None:
                    on_frame(frame.index)
                bar.update()
        if not len(times):
            raise InputError(f"{uri!r} holds no decodable frame"
                             + (f" ({source.decode_errors} packet(s) failed to decode)"
                                if source.decode_errors else ""))
        time_s = times.column("t")
        first = frames[0] if frames is not None else 0
        damaged = tuple(i - first for i in source.damaged if first <= i < first + len(times))
        found = dict(
            uri=str(uri), kind=source.kind, width_px=source.width_px, height_px=source.height_px,
            frame_count=len(times), fps_nominal=source.fps_nominal,
            timing=analyse_timestamps(time_s, source.fps_nominal), codec=source.codec,
            timestamps=source.timestamps, rotation_deg=source.rotation_deg,
            display_rotation_deg=source.display_rotation_deg, interlaced=source.interlaced,
            deinterlace=source.deinterlace_filter, decode_errors=source.decode_errors, damaged=damaged,
        )
        run = {"decode_errors": source.decode_errors, "pts_estimated": source.pts_estimated}
    # The sound is probed once the video is closed: a long file's demuxer index is megabytes.
    info = SourceInfo(**found, audio=probe_audio(uri) if found["kind"] == "video" else None)
    damage = damage_summary(info)
    if damage:
        warnings.warn(f"{uri}: {damage}; tracking on those frames may be wrong", TimingWarning, stacklevel=2)
    head_track = head.result() if head is not None else None
    marker_tracks = face.result() if face is not None else None
    pupil_tracks = pupils.result() if pupils is not None else None
    if pupils is not None and pupils.cuts:
        at = ", ".join(str(first + k) for k in pupils.cuts[:10]) + (", ..." if len(pupils.cuts) > 10 else "")
        warnings.warn(f"pupils: {len(pupils.cuts)} cut(s) to another shot (frame {at}): the pupil tracker "
                      "started over at each, the neutral gaze learnt again from the shot's first frames",
                      TrackerInfo, stacklevel=2)
    if marks is not None:
        # The landmarks give the feature points, and the head and eyes where no other tracker does.
        marker_tracks = marks.markers()
        head_track = head_track or marks.head()
        pupil_tracks = pupil_tracks or marks.pupils()
    return Take(source=info, time_s=time_s, head=head_track, markers=marker_tracks, pupils=pupil_tracks,
                options={"track": options.to_json(), "run": run})


def _grey_converter() -> Callable[[np.ndarray], np.ndarray]:
    """BGR (H, W, 3) -> grey (H, W), uint8 (OpenCV is imported where it is needed)."""
    import cv2

    return lambda image: cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def head_rig_search(uri: str | os.PathLike, options: TrackOptions) -> Iterator[tuple[Any, Any, Any]]:
    """Every frame with the head-rig tracker's pose and what its search saw, as :func:`track` runs it
    (the same calibration from the first frames): ``(frame, pose, search)`` with a
    :class:`~mocap2anim.head.three_point.RigSearch`, for a debug overlay (``--head markers3`` only).
    """
    if options.head not in ("markers3", "markers3-approx"):
        raise InputError(f"the debug overlay shows the head rig's search: it needs --head markers3 or "
                         f"markers3-approx, not {options.head!r}")
    options.check()
    with _open_source(uri, options) as source:
        recorder = _head_recorder(options, source.width_px, source.height_px)
        assert recorder is not None
        recorder.report_calibration = False      # track() has said it already
        # The recorder calibrates and tracks as in track(); each pose it records is that of the oldest
        # frame not yet handed on (it holds the first frames back while it calibrates). The last poses
        # are held back: a later frame may confirm an acquisition reported lost, or find lost frames
        # again by following the rig backwards (as the take has them).
        from .head.three_point import BACKFILL_FRAMES

        waiting: deque = deque()
        posed: deque = deque()

        def on_pose(pose) -> None:
            revises = getattr(pose, "revises", ())
            searches = getattr(recorder.tracker, "revised_searches", ())
            start = len(posed) - len(revises)
            for k, (earlier, search) in enumerate(zip(revises, searches), start=start):
                if k >= 0:
                    posed[k] = (earlier, search)
            posed.append((pose, getattr(recorder.tracker, "last_search", None)))

        recorder.on_pose = on_pose
        for frame in source:
            waiting.append(frame)
            recorder.add(frame.image)
            while len(posed) > BACKFILL_FRAMES + 1:
                yield (waiting.popleft(), *posed.popleft())
        recorder.result()                        # a take shorter than the calibration: track it now
        while posed:
            yield (waiting.popleft(), *posed.popleft())


class _PupilRecorder:
    """Runs the pupil tracker on every frame."""

    def __init__(self):
        from .eyes.pupils import PupilTracker

        self.tracker = PupilTracker()
        self.rows = Columns()
        self.cuts: list[int] = []       # the rows that began a shot (the tracker started over there)

    def add(self, image: np.ndarray, grey: np.ndarray | None = None) -> None:
        seen = len(self.tracker.cuts)
        r = self.tracker(image, grey)
        if len(self.tracker.cuts) > seen:
            self.cuts.append(len(self.rows))
        self.rows.add(left=np.asarray(r.left_px, np.float64), right=np.asarray(r.right_px, np.float64),
                      gaze_left=np.asarray(r.gaze_left_deg, np.float64),
                      gaze_right=np.asarray(r.gaze_right_deg, np.float64), blink=bool(r.blink))

    def result(self) -> PupilTracks:
        r = self.rows
        return PupilTracks(left_px=r.column("left", (2,)), right_px=r.column("right", (2,)),
                           gaze_left_deg=r.column("gaze_left", (2,)),
                           gaze_right_deg=r.column("gaze_right", (2,)), blink=r.column("blink", (), bool))


#: A chunk's trackers that learn from a take's first frames learn from them (at most this many), as a
#: run over the whole take does, before they look for the face in the chunk: the pupil tracker the
#: neutral gaze and the performer's open eyes (a chunk that starts on a turned head in a blink would
#: learn them from that), the landmark tracker its head model and its feature points' skin (a chunk
#: that started with the jaw open took that chin as the chin's skin, 25 px off once the jaw closed, on
#: the markerless example; and each chunk had a head frame of its own).
CALIBRATION_FRAMES = 90


def _calibrate_on_the_first_frames(uri: str, options: TrackOptions, trackers: list) -> None:
    """Show the take's first frames, decoded once, to each tracker until it is ``calibrated`` (or
    :data:`CALIBRATION_FRAMES` have passed), then make each ``forget_face`` for the chunk's start."""
    with _open_source(uri, options) as source:
        for k, frame in enumerate(source):
            learning = [t for t in trackers if not t.calibrated]
            for tracker in learning:
                tracker(frame.image)
            if all(t.calibrated for t in learning) or k + 1 >= CALIBRATION_FRAMES:
                break
    for tracker in trackers:
        tracker.forget_face()


class _FaceRecorder:
    """Runs the facial-marker tracker on every frame (after calibrating from the first ones)."""

    def __init__(self, tracker, layout):
        self.tracker, self.layout = tracker, layout
        self.rows = Columns()
        self._warmup = _warm_up_first(tracker)

    def add(self, image: np.ndarray, time_s: float) -> None:
        if self._warmup is not None:
            self._warmed(self._warmup.add((image, time_s), image))
            return
        self._record(self.tracker(image, time_s))

    def _warmed(self, done: tuple[Any, list[tuple[np.ndarray, float]]] | None) -> None:
        if done is None:
            return
        assert self._warmup is not None
        used, self._warmup = self._warmup, None
        for name, cls in self.tracker.classes.items():
            warnings.warn(f"face markers '{name}': {cls.range.text()}, areas "
                          f"{cls.min_area_px}..{cls.max_area_px} px (calibrated {used.text()})",
                          TrackerInfo, stacklevel=2)
        for image, t in done[1]:
            self._record(self.tracker(image, t))

    def _record(self, result) -> None:
        self.rows.add(xy=np.asarray(result.xy_px, np.float64), visible=np.asarray(result.visible, bool))

    def result(self) -> MarkerTracks:
        from .mpeg4 import face_points

        if self._warmup is not None:
            self._warmed(self._warmup.finish())
        N = len(self.layout.markers)
        xy, visible = self.rows.column("xy", (N, 2)), self.rows.column("visible", (N,), bool)
        face = None
        if len(self.layout.rigid) >= 2:
            face = face_points(xy, visible, self.layout.names, rigid=self.layout.rigid)
        return MarkerTracks(self.layout.names, xy, visible, face, camera=self.layout.camera)


def _face_recorder(options: TrackOptions) -> _FaceRecorder | None:
    if options.face_markers is None:
        return None
    from .markers.face_tracker import FaceMarkerTracker
    from .markers.layout import load_layout, load_override

    layout = load_layout(options.face_markers)
    override = load_override(options.face_labels, layout) if options.face_labels else None
    mode = options.marker_mode or layout.mode or "colour"
    return _FaceRecorder(FaceMarkerTracker(layout, mode, override=override), layout)


class _LandmarkRecorder:
    """Runs the face-landmark tracker on every frame: feature points, head pose and eyes."""

    def __init__(self, camera: Camera):
        from .landmarks.tracker import LandmarkTracker

        self.tracker = LandmarkTracker(camera)
        self.camera = camera
        self.rows = Columns()

    def add(self, image: np.ndarray, time_s: float) -> None:
        r = self.tracker(image)
        self.rows.add(t=time_s, xy=r.points_px, visible=r.visible, quat=r.quat_wxyz,
                      translation=r.translation_m, error=r.error_px, pupils=r.pupils_px, openness=r.openness,
                      iris=r.iris_offset)

    def markers(self) -> MarkerTracks:
        names = self.tracker.names
        N = len(names)
        visible = self.rows.column("visible", (N,), bool)
        if not visible.any():
            warnings.warn(f"landmarks: no face found in any of the {len(visible)} frames", TrackerInfo,
                          stacklevel=2)
        return MarkerTracks(names, self.rows.column("xy", (N, 2)), visible, camera="static")

    def head(self) -> HeadTrack:
        quat = self.rows.column("quat", (4,))
        valid = np.isfinite(quat).all(axis=1)
        return HeadTrack(method="landmarks", quat_wxyz=quat, euler_deg=euler_seed_from_quat(quat),
                         valid=valid, translation_m=self.rows.column("translation", (3,)),
                         error_px=self.rows.column("error"), camera_matrix=self.camera.matrix)

    def pupils(self) -> PupilTracks:
        from .landmarks.tracker import blinks_from_openness, gaze_from_iris_offsets

        blink = blinks_from_openness(self.rows.column("openness", (2,)), self.rows.column("t"))
        pupils = self.rows.column("pupils", (2, 2))
        seen = np.isfinite(pupils).all(axis=(1, 2)) & ~blink
        pupils = np.where(seen[:, None, None], pupils, np.nan)
        gaze = gaze_from_iris_offsets(self.rows.column("iris", (2, 2)), seen)
        return PupilTracks(left_px=pupils[:, 0], right_px=pupils[:, 1], gaze_left_deg=gaze[:, 0],
                           gaze_right_deg=gaze[:, 1], blink=blink)


def _landmark_recorder(options: TrackOptions, width_px: int, height_px: int) -> _LandmarkRecorder | None:
    if not options.landmarks:
        return None
    return _LandmarkRecorder(_camera_for(options, width_px, height_px))


class _HeadRecorder:
    """Runs a head tracker on every frame and collects its rows (lost frames included)."""

    def __init__(self, method: str, tracker: HeadTracker, camera: Camera | None = None):
        self.method = method
        self.tracker = tracker
        self.camera = camera
        # valid, quat (4,), translation (3,) (NaN without one), error; for the fiducial also both IPPE
        # candidates: quats (2, 4), translations (2, 3), errors (2,), rotation precisions (2, 3, 3).
        self.rows = Columns()
        self.on_pose: Callable[[Any], None] | None = None    # told of every pose as it is recorded
        self.report_calibration = True
        self._has_translation = False
        self._all_candidates = True

        # Trackers that calibrate from the first frames see them first; every frame is still tracked.
        self._warmup = _warm_up_first(tracker)

    def add(self, image: np.ndarray) -> None:
        if self._warmup is not None:
            self._warmed(self._warmup.add(image, image))
            return
        self._record(self.tracker(image))

    def _warmed(self, done: tuple[Any, list[np.ndarray]] | None) -> None:
        if done is None:
            return
        assert self._warmup is not None
        used, self._warmup = self._warmup, None
        chosen, frames = done
        if self.report_calibration:
            warnings.warn(f"head markers: {chosen.range.text()}, areas "
                          f"{chosen.min_area_px}..{chosen.max_area_px} px "
                          f"(calibrated {used.text()})", TrackerInfo, stacklevel=2)
        for image in frames:
            self._record(self.tracker(image))

    def _record(self, pose) -> None:
        # The three-point rig's revisions of the frames before this one, recorded lost: an acquisition
        # this frame confirms, and frames found again by following the rig backwards.
        revises = getattr(pose, "revises", ())
        for i, earlier in enumerate(revises, start=len(self.rows) - len(revises)):
            self.rows.replace(i, **self._row(earlier))
        self.rows.add(**self._row(pose))
        if self.on_pose is not None:
            self.on_pose(pose)

    def _row(self, pose) -> dict[str, Any]:
        row: dict[str, Any] = {
            "valid": bool(pose.found), "quat": np.asarray(pose.quat_wxyz, np.float64).reshape(4),
            "translation": (np.full(3, np.nan) if pose.translation_m is None
                            else np.asarray(pose.translation_m, np.float64).reshape(3)),
            "error": np.nan if pose.error_px is None else float(pose.error_px)}
        self._has_translation |= pose.translation_m is not None
        if hasattr(pose, "candidates_quat"):
            row.update(cand_quat=np.asarray(pose.candidates_quat, np.float64).reshape(2, 4),
                       cand_translation=np.asarray(pose.candidates_translation_m, np.float64).reshape(2, 3),
                       cand_error=np.asarray(pose.candidates_error_px, np.float64).reshape(2),
                       cand_precision=np.asarray(pose.candidates_precision, np.float64).reshape(2, 3, 3))
        else:
            self._all_candidates = False
            row.update(cand_quat=np.full((2, 4), np.nan), cand_translation=np.full((2, 3), np.nan),
                       cand_error=np.full(2, np.nan), cand_precision=np.full((2, 3, 3), np.nan))
        return row

    def result(self) -> HeadTrack:
        if self._warmup is not None:
            self._warmed(self._warmup.finish())
        r = self.rows
        T, spooled = len(r), r.spooled
        quat, valid, error = r.column("quat", (4,)), r.column("valid", (), bool), r.column("error")
        translation = r.column("translation", (3,)) if self._has_translation else None
        precision = None
        if T and self._all_candidates and self.method == "fiducial":
            # The square's two poses per frame, decided over the whole take.
            from .head.fiducial import choose_branches

            cq, ct = r.column("cand_quat", (2, 4)), r.column("cand_translation", (2, 3))
            ce, cp = r.column("cand_error", (2,)), r.column("cand_precision", (2, 3, 3))
            pick = choose_branches(cq, ce)
            release(cq)                             # read whole by the Viterbi pass
            release(ce)
            quat = output_like(T, (4,), np.float64, spooled)
            translation = output_like(T, (3,), np.float64, spooled)
            error = output_like(T, (), np.float64, spooled)
            precision = output_like(T, (3, 3), np.float64, spooled)
            for out, cand in ((quat, cq), (translation, ct), (error, ce), (precision, cp)):
                for _, rows, part, chosen, ok in row_blocks(out, cand, pick, valid):
                    seen = ok.reshape(-1, *[1] * (rows.ndim - 1))
                    rows[...] = np.where(seen, part[np.arange(len(part)), chosen], np.nan)
                out.setflags(write=False)
        euler = map_rows(euler_seed_from_quat, quat, (3,))
        board = getattr(self.tracker, "board", None)
        return HeadTrack(method=self.method, quat_wxyz=quat, euler_deg=euler, valid=valid,
                         translation_m=translation, error_px=error,
                         camera_matrix=None if self.camera is None else self.camera.matrix,
                         tag_board=None if board is None else board.to_json(), rotation_precision=precision)


def _camera_for(options: TrackOptions, width_px: int, height_px: int) -> Camera:
    if options.camera is None:
        return Camera.from_fov(width_px, height_px)
    return load_camera(options.camera).scaled_to(width_px, height_px)


def _head_recorder(options: TrackOptions, width_px: int, height_px: int) -> _HeadRecorder | None:
    if options.head == "none":
        return None
    if options.head == "fiducial":
        from .head.fiducial import FiducialTracker

        camera = _camera_for(options, width_px, height_px)
        if options.tag_board is not None:
            from .head.tag_board import load_board

            fiducial = FiducialTracker(camera, None, board=load_board(options.tag_board))
            return _HeadRecorder("fiducial", fiducial, camera)
        assert options.marker_size_m is not None, "TrackOptions checks that a fiducial has a size"
        fiducial = FiducialTracker(camera, options.marker_size_m, options.fiducial_dict, options.marker_id)
        return _HeadRecorder("fiducial", fiducial, camera)
    if options.head in ("markers3", "markers3-approx"):
        from .head.three_point import HeadRig, ThreePointTracker
        from .markers.segment import load_marker_classes

        marker = None
        if options.head_ranges is not None:
            classes = load_marker_classes(options.head_ranges)
            if len(classes) != 1 or classes[0].count != 3:
                raise InputError(f"--head-ranges {options.head_ranges!r} must hold one class with count 3 "
                                 f"(the head rig's markers), found {[(c.name, c.count) for c in classes]}")
            marker = classes[0]
        camera = _camera_for(options, width_px, height_px)
        tracker = ThreePointTracker(camera, HeadRig(*options.head_rig_m), marker,
                                    options.marker_mode or "colour", approx=options.head == "markers3-approx",
                                    colour=options.head_colour)
        return _HeadRecorder(options.head, tracker, camera)
    raise NotAvailableError(f"--head {options.head} is not yet available in this version of mocap2anim")
