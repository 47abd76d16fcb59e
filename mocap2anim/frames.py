"""Video and image I/O: every decoded frame with its presentation timestamp, and a video writer.

This is the only module that opens video or image files. Videos are read through PyAV (FFmpeg),
which gives each frame's exact presentation timestamp (PTS) from the container. OpenCV's
``CAP_PROP_POS_MSEC`` was checked against files with known variable timestamps
(``tests/test_frames.py::test_opencv_loses_the_real_timestamps``): it follows the intervals but
reports every time relative to the first frame, so a stream that starts at 1.5 s comes back starting
at 0 and no longer lines up with its audio or timecode. So OpenCV is used here only for still images.

Reading is a stream: one frame is decoded, handed over, and dropped when the caller is done with
it, so memory stays flat however long the video is, and no frame is ever skipped or dropped, whatever
the processing speed. A packet the decoder cannot decode is counted and reported, never hidden.
"""

from __future__ import annotations

import glob as globlib
import os
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np

from .atomic import atomic_output
from .errors import InputError

__all__ = [
    "Frame",
    "FrameSource",
    "VideoSource",
    "ImageSequenceSource",
    "open_frames",
    "write_video",
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "DEFAULT_IMAGES_FPS",
]

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"})
VIDEO_SUFFIXES = frozenset({".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".mts", ".ts"})
#: Timestamps of image sequences are ``index / fps`` with this rate unless told otherwise.
DEFAULT_IMAGES_FPS = Fraction(30)


@dataclass(frozen=True, slots=True)
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        Position in decode order, from 0, without holes.
    time_s : float
        Presentation timestamp in seconds.
    image : (H, W, 3) uint8 array
        BGR pixels (OpenCV's order).
    """

    index: int
    time_s: float
    image: np.ndarray


class FrameSource:
    """Base of the frame sources: an iterable of :class:`Frame` with facts known before decoding.

    Attributes
    ----------
    uri : str
    kind : {"video", "images"}
    width_px, height_px : int
    fps_nominal : Fraction or None
    frame_count_hint : int or None
        Expected number of frames (from the container or the file list); the real count is the
        number of frames yielded.
    codec : str or None
    decode_errors : int
        Packets the decoder rejected so far (videos only).
    pts_estimated : int
        Frames that carried no timestamp, so that one was estimated from the previous one and the
        nominal rate.
    """

    uri: str
    kind: str
    width_px: int
    height_px: int
    fps_nominal: Fraction | None
    frame_count_hint: int | None
    codec: str | None = None
    decode_errors: int = 0
    pts_estimated: int = 0

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class VideoSource(FrameSource):
    """Every frame of a video file, in presentation order, with its exact PTS (through PyAV)."""

    kind = "video"

    def __init__(self, path: str | os.PathLike):
        import av  # imported here: the take-to-animation path must not need it

        self.uri = str(path)
        p = Path(path)
        _check_file(p)
        try:
            self._container = av.open(str(p), mode="r")
        except (av.error.FFmpegError, UnicodeDecodeError) as exc:
            raise InputError(f"{self.uri!r} is not a video that can be decoded ({_av_reason(exc)})") from None
        if not self._container.streams.video:
            self._container.close()
            raise InputError(f"{self.uri!r} has no video stream (streams: "
                             f"{[s.type for s in self._container.streams] or 'none'})")
        self._stream = stream = self._container.streams.video[0]
        # Frame threading speeds decoding up; frames still come out in presentation order.
        stream.thread_type = "AUTO"
        ctx = stream.codec_context
        self.width_px, self.height_px = int(ctx.width), int(ctx.height)
        if self.width_px <= 0 or self.height_px <= 0:
            self._container.close()
            raise InputError(f"{self.uri!r} has a video stream of size {self.width_px}x{self.height_px}, "
                             f"expected a positive size")
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        self.fps_nominal = Fraction(rate) if rate else None
        self.frame_count_hint = int(stream.frames) or None
        if self.frame_count_hint is None and stream.duration and self.fps_nominal:
            self.frame_count_hint = int(round(float(stream.duration * stream.time_base * self.fps_nominal)))
        self.codec = ctx.name
        self.decode_errors = 0
        self.pts_estimated = 0

    def __iter__(self) -> Iterator[Frame]:
        import av

        stream = self._stream
        index = 0
        previous: float | None = None
        step = 1.0 / float(self.fps_nominal) if self.fps_nominal else 1.0 / 30.0
        for packet in self._container.demux(stream):
            try:
                decoded = packet.decode()
            except av.error.InvalidDataError:
                self.decode_errors += 1
                continue
            for frame in decoded:
                pts = frame.pts if frame.pts is not None else frame.best_effort_timestamp
                if pts is None or frame.time_base is None:
                    self.pts_estimated += 1
                    time_s = 0.0 if previous is None else previous + step
                else:
                    time_s = float(pts * frame.time_base)
                previous = time_s
                yield Frame(index=index, time_s=time_s, image=frame.to_ndarray(format="bgr24"))
                index += 1

    def close(self) -> None:
        self._container.close()


class ImageSequenceSource(FrameSource):
    """Still images (one file, a folder or a glob) with timestamps ``index / fps``."""

    kind = "images"

    def __init__(self, uri: str, paths: Sequence[Path], fps: Fraction):
        self.uri = uri
        self._paths = list(paths)
        self.fps_nominal = fps
        self.frame_count_hint = len(self._paths)
        first = _read_image(self._paths[0])
        self.height_px, self.width_px = first.shape[:2]
        self._first = first

    def __iter__(self) -> Iterator[Frame]:
        for index, path in enumerate(self._paths):
            image = self._first if index == 0 else _read_image(path)
            if image.shape[:2] != (self.height_px, self.width_px):
                raise InputError(f"image {str(path)!r} is {image.shape[1]}x{image.shape[0]}, expected "
                                 f"{self.width_px}x{self.height_px} like the first image of {self.uri!r}")
            yield Frame(index=index, time_s=float(Fraction(index) / self.fps_nominal), image=image)
        self._first = None


def open_frames(uri: str | os.PathLike, images_fps: Fraction | int | None = None) -> FrameSource:
    """Open a video, an image, a folder of images or a glob of images.

    Parameters
    ----------
    uri : str or path-like
        A video file (mp4, mov, avi, mkv, ...), an image, a folder holding images, or a glob
        pattern such as ``"shots/take3_*.png"``.
    images_fps : Fraction or int, optional
        Rate of image sequences (default :data:`DEFAULT_IMAGES_FPS`); ignored for videos.

    Returns
    -------
    FrameSource
        Iterate it for :class:`Frame` objects; use it as a context manager to close the file.

    Raises
    ------
    InputError
        The input is missing, empty, not decodable, or a folder without images.
    """
    fps = Fraction(images_fps) if images_fps is not None else DEFAULT_IMAGES_FPS
    if fps <= 0:
        raise InputError(f"images fps is {fps}, expected a positive rate")
    text = str(uri)
    p = Path(text).expanduser()
    if p.is_dir():
        images = sorted((c for c in p.iterdir() if c.is_file() and c.suffix.lower() in IMAGE_SUFFIXES),
                        key=_natural_key)
        if not images:
            raise InputError(f"folder {text!r} holds no images (expected files ending in "
                             f"{', '.join(sorted(IMAGE_SUFFIXES))})")
        return ImageSequenceSource(text, images, fps)
    if not p.exists() and globlib.has_magic(text):
        matches = sorted((Path(m) for m in globlib.glob(os.path.expanduser(text))
                          if Path(m).is_file() and Path(m).suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)
        if not matches:
            raise InputError(f"pattern {text!r} matches no image files")
        return ImageSequenceSource(text, matches, fps)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        _check_file(p)
        return ImageSequenceSource(text, [p], fps)
    return VideoSource(p)


def write_video(path: str | os.PathLike, images: Iterable[np.ndarray], time_s: Sequence[float] | None = None,
                fps: Fraction | int = 30, codec: str | None = None, crf: int = 18, force: bool = False) -> Path:
    """Write BGR images as a video with the given presentation timestamps, atomically.

    Parameters
    ----------
    path : path-like
        ``.mp4``, ``.mov``, ``.mkv`` (H.264 by default) or ``.avi`` (MPEG-4 part 2, constant rate).
    images : iterable of (H, W, 3) uint8 arrays
        BGR frames, all of one size (even width and height for H.264). Consumed as a stream.
    time_s : (T,) sequence of float, optional
        Timestamp of each frame, seconds (variable rates welcome). Default ``index / fps``.
        Containers store them on their time base: 1/90000 s for mp4 and mov, 1 ms for mkv.
    fps : Fraction or int
        Nominal rate written in the stream header.
    codec : str, optional
        FFmpeg encoder name.
    crf : int
        H.264 quality (lower is better).
    force : bool
        Replace an existing file.

    Returns
    -------
    Path
    """
    import av

    fps = Fraction(fps)
    suffix = Path(path).suffix.lower()
    if codec is None:
        codec = "mpeg4" if suffix == ".avi" else "libx264"
    time_base = Fraction(1, 90000) if codec != "mpeg4" else 1 / fps
    with atomic_output(path, force) as tmp:
        container = av.open(str(tmp), mode="w", format=_container_format(suffix))
        try:
            stream = None
            for index, image in enumerate(images):
                if stream is None:
                    height, width = image.shape[:2]
                    stream = container.add_stream(codec, rate=fps)
                    stream.width, stream.height = width, height
                    stream.pix_fmt = "yuv420p"
                    stream.codec_context.time_base = time_base
                    if codec == "libx264":
                        stream.options = {"crf": str(crf)}
                    elif codec == "mpeg4":
                        stream.codec_context.bit_rate = 4_000_000
                t = index / fps if time_s is None else Fraction(float(time_s[index]))
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
                frame.pts = int(round(t / time_base))
                frame.time_base = time_base
                for packet in stream.encode(frame):
                    container.mux(packet)
            if stream is None:
                raise InputError("write_video got no images, expected at least one frame")
            for packet in stream.encode():
                container.mux(packet)
        finally:
            container.close()
    return Path(path)


def _container_format(suffix: str) -> str | None:
    return {".mkv": "matroska", ".mov": "mov", ".mp4": "mp4", ".avi": "avi"}.get(suffix)


def _check_file(p: Path) -> None:
    if not p.exists():
        raise InputError(f"input {str(p)!r} does not exist")
    if not p.is_file():
        raise InputError(f"input {str(p)!r} is not a file")
    if p.stat().st_size == 0:
        raise InputError(f"input {str(p)!r} is an empty file, expected a video or an image")


def _read_image(path: Path) -> np.ndarray:
    import cv2

    _check_file(path)
    data = np.fromfile(str(path), dtype=np.uint8)  # np.fromfile + imdecode: non-ASCII paths work
    image = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"image {str(path)!r} cannot be decoded (not an image, or truncated)")
    return image


def _natural_key(p: Path) -> list:
    """'frame2.png' before 'frame10.png'."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", p.name)]


def _av_reason(exc: Exception) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
