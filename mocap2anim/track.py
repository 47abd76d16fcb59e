"""The tracking pipeline: a frame source and the chosen trackers -> one :class:`~mocap2anim.take.Take`.

Every decoded frame goes through every enabled tracker and gets its row in the take; a frame in
which a tracker finds nothing is a lost row (NaN, not valid), never a missing one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from fractions import Fraction
from typing import Callable

import numpy as np

from .errors import InputError, NotAvailableError
from .frames import DEFAULT_IMAGES_FPS, open_frames
from .progress import Progress
from .axes import euler_seed_from_quat
from .camera import Camera, load_camera
from .take import HeadTrack, SourceInfo, Take, format_fps
from .timestamps import analyse_timestamps

__all__ = ["TrackOptions", "track", "HEAD_METHODS", "MARKER_MODES"]

HEAD_METHODS = ("none", "markers3", "markers3-approx", "fiducial")
MARKER_MODES = ("colour", "intensity", "uv")
#: Trackers of the vocabulary that this version implements.
_AVAILABLE_HEAD = ("none", "fiducial")


@dataclass(frozen=True, slots=True)
class TrackOptions:
    """What to track, with the command line's names and meanings (see ``mocap2anim track --help``)."""

    head: str = "none"
    camera: str | None = None
    fiducial_dict: str = "apriltag_36h11"
    marker_id: int | None = None
    marker_size_m: float | None = None
    face_markers: str | None = None
    marker_mode: str = "colour"
    pupils: bool = False
    images_fps: Fraction = DEFAULT_IMAGES_FPS

    def check(self) -> None:
        """Reject bad or not yet available options before any frame is decoded.

        Raises
        ------
        InputError, NotAvailableError
        """
        if self.head not in HEAD_METHODS:
            raise InputError(f"--head is {self.head!r}, expected one of {', '.join(HEAD_METHODS)}")
        if self.marker_mode not in MARKER_MODES:
            raise InputError(f"--marker-mode is {self.marker_mode!r}, expected one of {', '.join(MARKER_MODES)}")
        if self.marker_size_m is not None and not self.marker_size_m > 0:
            raise InputError(f"--marker-size-m is {self.marker_size_m}, expected a positive size in metres")
        if self.images_fps <= 0:
            raise InputError(f"--images-fps is {self.images_fps}, expected a positive rate")
        if self.head == "fiducial" and self.marker_size_m is None:
            raise InputError("--head fiducial needs --marker-size-m (the side of the marker's black square, metres)")
        if self.head not in _AVAILABLE_HEAD:
            raise NotAvailableError(f"--head {self.head} is not yet available in this version of mocap2anim")
        if self.face_markers is not None:
            raise NotAvailableError("--face-markers is not yet available in this version of mocap2anim")
        if self.pupils:
            raise NotAvailableError("--pupils is not yet available in this version of mocap2anim")

    def to_json(self) -> dict:
        d = asdict(self)
        d["images_fps"] = format_fps(self.images_fps)
        return d


def track(uri: str, options: TrackOptions | None = None, progress: bool | None = None,
          on_frame: Callable[[int], None] | None = None) -> Take:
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
    times: list[float] = []
    with open_frames(uri, options.images_fps) as source:
        head = _head_recorder(options, source.width_px, source.height_px)
        with Progress("track", source.frame_count_hint, enabled=progress) as bar:
            for frame in source:
                times.append(frame.time_s)
                if head is not None:
                    head.add(frame.image)
                if on_frame is not None:
                    on_frame(frame.index)
                bar.update()
        if not times:
            raise InputError(f"{uri!r} holds no decodable frame"
                             + (f" ({source.decode_errors} packet(s) failed to decode)" if source.decode_errors else ""))
        time_s = np.asarray(times, dtype=np.float64)
        info = SourceInfo(
            uri=str(uri), kind=source.kind, width_px=source.width_px, height_px=source.height_px,
            frame_count=len(times), fps_nominal=source.fps_nominal,
            timing=analyse_timestamps(time_s, source.fps_nominal), codec=source.codec,
        )
        run = {"decode_errors": source.decode_errors, "pts_estimated": source.pts_estimated}
    return Take(source=info, time_s=time_s, head=None if head is None else head.result(),
                options={"track": options.to_json(), "run": run})


class _HeadRecorder:
    """Runs a head tracker on every frame and collects its rows (lost frames included)."""

    def __init__(self, method: str, tracker):
        self.method = method
        self.tracker = tracker
        self.quat: list[np.ndarray] = []
        self.translation: list[np.ndarray] = []
        self.error: list[float] = []
        self.valid: list[bool] = []

    def add(self, image: np.ndarray) -> None:
        pose = self.tracker(image)
        self.valid.append(bool(pose.found))
        self.quat.append(pose.quat_wxyz)
        self.translation.append(pose.translation_m)
        self.error.append(pose.error_px)

    def result(self) -> HeadTrack:
        quat = np.array(self.quat, dtype=np.float64).reshape(-1, 4)
        valid = np.array(self.valid, dtype=bool)
        return HeadTrack(method=self.method, quat_wxyz=quat, euler_deg=euler_seed_from_quat(quat), valid=valid,
                         translation_m=np.array(self.translation, dtype=np.float64).reshape(-1, 3),
                         error_px=np.array(self.error, dtype=np.float64))


def _camera_for(options: TrackOptions, width_px: int, height_px: int) -> Camera:
    if options.camera is None:
        return Camera.from_fov(width_px, height_px)
    return load_camera(options.camera).scaled_to(width_px, height_px)


def _head_recorder(options: TrackOptions, width_px: int, height_px: int) -> _HeadRecorder | None:
    if options.head == "none":
        return None
    if options.head == "fiducial":
        from .head.fiducial import FiducialTracker

        tracker = FiducialTracker(_camera_for(options, width_px, height_px), options.marker_size_m,
                                  options.fiducial_dict, options.marker_id)
        return _HeadRecorder("fiducial", tracker)
    raise NotAvailableError(f"--head {options.head} is not yet available in this version of mocap2anim")
