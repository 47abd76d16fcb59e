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

What a player shows is what the trackers see:

- Timestamps are presentation times in display order. Containers that store decode times only
  (AVI: one time per chunk, whatever the B-frames) get them reordered: the k-th picture out of the
  decoder takes the k-th smallest packet timestamp, so pictures are never reordered and none is lost.
- A display rotation (the display matrix of a phone's MP4/MOV) is applied, as ``ffmpeg`` does.
- Interlaced streams are deinterlaced (bwdif or yadif through FFmpeg's filter graph), optionally at
  field rate: each field its own frame and timestamp.
- Frames the decoder flags as corrupt, and frames that follow a packet it could not decode until the
  next key frame, are marked: their pictures are concealed guesses.

A part of a long take (a chunk) starts with :meth:`FrameSource.skip_to`: a video whose packets all
carry presentation times is opened at the key frame before the part and decoded from there, every
frame keeping the index and time it has in a run from the start (the index of a picture is the rank
of its timestamp among all the stream's packets, read without decoding); other sources decode from
the start and drop what comes before.
"""

from __future__ import annotations

import errno
import glob as globlib
import heapq
import os
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from .atomic import atomic_output
from .errors import InputError

__all__ = [
    "prefetched",
    "Frame",
    "FrameSource",
    "VideoSource",
    "ImageSequenceSource",
    "open_frames",
    "write_video",
    "IMAGE_SUFFIXES",
    "VIDEO_SUFFIXES",
    "DEFAULT_IMAGES_FPS",
    "DEINTERLACE_MODES",
]

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"})
VIDEO_SUFFIXES = frozenset({".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".mts", ".ts"})
#: Timestamps of image sequences are ``index / fps`` with this rate unless told otherwise.
DEFAULT_IMAGES_FPS = Fraction(30)
#: ``--deinterlace`` choices: "auto" deinterlaces (bwdif) the streams that say they are interlaced.
DEINTERLACE_MODES = ("auto", "off", "bwdif", "yadif")
#: Container formats that store one decode timestamp per frame and no presentation times.
_DECODE_TIME_FORMATS = frozenset({"avi"})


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
        BGR pixels (OpenCV's order), in display orientation.
    corrupt : bool
        The decoder concealed damage in this picture (see :attr:`VideoSource.damaged`).
    """

    index: int
    time_s: float
    image: np.ndarray
    corrupt: bool = False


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
    timestamps : str
        How timestamps were derived (``"pts"``, ``"dts-reordered"``, ``"index/fps"`` for images).
    rotation_deg, display_rotation_deg : int
        Counter-clockwise rotation applied to the stored pixels, and the one the file asks for.
    interlaced : bool
    deinterlace_filter : str or None
    damaged : list of int
        Indices of frames with concealed decode damage.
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
    timestamps: str = "pts"
    rotation_deg: int = 0
    display_rotation_deg: int = 0
    interlaced: bool = False
    deinterlace_filter: str | None = None
    damaged: list[int]
    _skip: int = 0

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def skip_to(self, index: int) -> bool:
        """Start the iteration at frame ``index`` (call before iterating): the frames before it are not
        yielded, and those after keep their indices. Returns True when the source gets there without
        decoding everything before (a seek), False when it decodes and drops those frames."""
        self._skip = max(int(index), 0)
        return False

    def count_frames(self) -> int:
        """How many frames iterating would yield (call before iterating; this decodes them all unless
        the source can tell without)."""
        return sum(1 for _ in self)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class VideoSource(FrameSource):
    """Every frame of a video file, in display order and orientation, with its presentation time.

    Parameters
    ----------
    path : path-like
    autorotate : bool
        Turn frames to the orientation the container's display matrix asks for (a phone's portrait
        take), as players and ``ffmpeg`` do. False keeps the stored pixels.
    deinterlace : {"auto", "off", "bwdif", "yadif"}
        "auto" deinterlaces (with bwdif) when the stream says it is interlaced.
    field_rate : bool
        With deinterlacing on, give each field its own frame and timestamp (50i becomes 50 frames a
        second) instead of one frame per interlaced frame.

    Attributes
    ----------
    rotation_deg : int
        Counter-clockwise rotation applied to the stored pixels (0, 90, 180, 270), from the display
        matrix; 0 with ``autorotate=False``.
    display_rotation_deg : int
        What the display matrix asks for, applied or not.
    timestamps : str
        How the timestamps were derived: ``"pts"`` (the container's presentation times) or
        ``"dts-reordered"`` (containers that store decode times only, such as AVI: the decode
        timestamps of the packets, given to the pictures in display order).
    interlaced : bool
        The stream says its frames are interlaced.
    deinterlace_filter : str or None
        The filter applied ("bwdif", "yadif"; with "-fields" in field-rate mode), or None.
    damaged : list of int
        Indices of frames the decoder flagged as corrupt, or that follow a packet it could not decode
        until the next key frame (the decoder conceals such damage; the picture is not the recorded one).
    """

    kind = "video"
    _seek: tuple[int, dict[int, int]] | None = None

    def __init__(self, path: str | os.PathLike, autorotate: bool = True, deinterlace: str = "auto",
                 field_rate: bool = False):
        if deinterlace not in DEINTERLACE_MODES:
            raise InputError(f"deinterlace is {deinterlace!r}, expected one of "
                             f"{', '.join(DEINTERLACE_MODES)}")
        self.uri = str(path)
        p = Path(path)
        _check_file(p)
        self._container = self._open(p)
        self._stream = stream = self._container.streams.video[0]
        # Frame threading speeds decoding up; frames still come out in presentation order.
        stream.thread_type = "AUTO"
        ctx = stream.codec_context
        stored_w, stored_h = int(ctx.width), int(ctx.height)
        if stored_w <= 0 or stored_h <= 0:
            self._container.close()
            raise InputError(f"{self.uri!r} has a video stream of size {stored_w}x{stored_h}, "
                             f"expected a positive size")
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        self.fps_nominal = Fraction(rate) if rate else None
        self.frame_count_hint = int(stream.frames) or None
        if self.frame_count_hint is None and stream.duration and self.fps_nominal:
            self.frame_count_hint = int(round(float(stream.duration * stream.time_base * self.fps_nominal)))
        self.codec = ctx.name
        self.decode_errors = 0
        self.pts_estimated = 0
        self.damaged: list[int] = []
        # AVI (and other containers without presentation times) store one decode time per chunk; with
        # B-frames the decoder's pts are then in decode order or one frame late.
        fmt = self._container.format.name or ""
        self.timestamps = "dts-reordered" if _stores_decode_times_only(fmt) else "pts"

        first = _probe_first_frame(p)
        self.display_rotation_deg = _quarter_turns(first.rotation if first is not None else 0) * 90
        self.rotation_deg = self.display_rotation_deg if autorotate else 0
        self.interlaced = bool((first is not None and first.interlaced_frame)
                               or _interlaced_field_order(getattr(ctx, "field_order", None)))
        method = {"auto": "bwdif" if self.interlaced else None, "off": None}.get(deinterlace, deinterlace)
        self.deinterlace_filter = None if method is None else method + ("-fields" if field_rate else "")
        if field_rate and self.fps_nominal and method is not None:
            self.fps_nominal = self.fps_nominal * 2
            if self.frame_count_hint:
                self.frame_count_hint *= 2
        quarter = self.rotation_deg // 90
        self.width_px, self.height_px = (stored_h, stored_w) if quarter % 2 else (stored_w, stored_h)
        self._method = method
        self._field_rate = field_rate

    def _open(self, p: Path):
        import av

        try:
            container = av.open(str(p), mode="r")
        except (av.error.FFmpegError, UnicodeDecodeError) as exc:
            raise InputError(f"{self.uri!r} is not a video that can be decoded ({_av_reason(exc)})") from None
        if not container.streams.video:
            kinds = [s.type for s in container.streams] or "none"
            container.close()
            raise InputError(f"{self.uri!r} has no video stream (streams: {kinds})")
        return container

    def skip_to(self, index: int) -> bool:
        self._skip = max(int(index), 0)
        self._seek = self._seek_plan(self._skip) if self._skip > 0 else None
        return self._seek is not None

    def count_frames(self) -> int:
        """How many frames iterating would yield: the packets' count, read by demuxing without decoding,
        where every packet is one picture with a timestamp of its own (else by decoding them all)."""
        packets = self._packets()
        return super().count_frames() if packets is None else len(packets[0])

    def _seek_plan(self, start: int) -> tuple[int, dict[int, int]] | None:
        """Where to seek for frame ``start`` and each packet timestamp's frame index, or None when the
        stream cannot promise exact indices that way (see :meth:`_packets`)."""
        packets = self._packets()
        if packets is None:
            return None
        order, keys = packets
        if start >= len(order):
            return None
        target = order[start]
        before = [k for k in keys if k[0] <= target]
        if not before:
            return None
        return max(before)[1], {pts: i for i, pts in enumerate(order)}

    def _packets(self) -> tuple[list[int], list[tuple[int, int]]] | None:
        """Every picture packet's presentation timestamp in display order, and each key frame's (pts,
        where to seek for it), by demuxing without decoding; None when the packets cannot promise one
        picture each in that order (decode times only, a deinterlacer's look-ahead, packets without a
        presentation time, drop-frame chunks, repeated timestamps)."""
        import av

        if self.timestamps != "pts" or self._method is not None:
            return None
        stamps: list[int] = []
        keys: list[tuple[int, int]] = []              # (pts, where to seek for it) of key frames
        try:
            with av.open(self.uri, mode="r") as container:
                stream = container.streams.video[0]
                for packet in container.demux(stream):
                    if packet.size == 0:
                        if packet.pts is None and packet.dts is None:
                            continue                  # the demuxer's flush packet
                        return None
                    if packet.pts is None:
                        return None
                    stamps.append(int(packet.pts))
                    if packet.is_keyframe:
                        pts = int(packet.pts)
                        keys.append((pts, pts if packet.dts is None else min(pts, int(packet.dts))))
        except av.error.FFmpegError:
            return None
        order = sorted(stamps)
        if len(set(order)) != len(order):
            return None
        return order, keys

    def __iter__(self) -> Iterator[Frame]:
        seek = self._seek
        if seek is not None:
            frames = self._iter_from(*seek)
            first = next(frames, None)
            if first is not None and first.index <= self._skip:
                if first.index == self._skip:
                    yield first
                yield from frames
                return
            # The demuxer landed after the frame asked for (or on a timestamp it did not list): from
            # the start, then, and drop what comes before.
            self._container.seek(0, stream=self._stream, backward=True)
            self.damaged.clear()
        for frame in self._iter_all():
            if frame.index >= self._skip:
                yield frame

    def _iter_from(self, seek_at: int, index_of: dict[int, int]) -> Iterator[Frame]:
        """Decode from the key frame at ``seek_at``; the first frame yielded is the one at or before
        ``self._skip`` that the seek reached (the caller checks), then every frame from ``self._skip``."""
        import av

        stream = self._stream
        tb = stream.time_base
        quarter = self.rotation_deg // 90
        self._container.seek(seek_at, stream=stream, backward=True, any_frame=False)
        damage, reached = False, False
        for packet in self._container.demux(stream):
            if packet.size == 0 and (packet.dts is not None or packet.pts is not None):
                continue
            try:
                decoded = packet.decode()
            except av.error.InvalidDataError:
                self.decode_errors += 1
                damage = True
                continue
            for frame in decoded:
                index = index_of.get(frame.pts) if frame.pts is not None else None
                if index is None and not reached:
                    return                      # not a listed timestamp: the caller falls back
                if index is None:
                    raise InputError(f"{self.uri!r}: a picture at {frame.pts} ticks is not among the "
                                     f"stream's packet times; track it without chunks")
                if frame.key_frame and not frame.is_corrupt:
                    damage = False
                if index < self._skip:
                    if not reached:
                        reached = True
                        yield Frame(index=index, time_s=float(frame.pts * tb),
                                    image=np.empty((0, 0, 3), np.uint8))      # a mark, never handed on
                    continue
                reached = True
                image = frame.to_ndarray(format="bgr24")
                if quarter:
                    image = np.ascontiguousarray(np.rot90(image, quarter))
                corrupt = bool(frame.is_corrupt) or damage
                if corrupt:
                    self.damaged.append(index)
                yield Frame(index=index, time_s=float(frame.pts * tb), image=image, corrupt=corrupt)

    def _iter_all(self) -> Iterator[Frame]:
        import av

        stream = self._stream
        tb = stream.time_base
        pending: list[int] = []          # packet timestamps not yet given to a picture (a min-heap)
        reorder = self.timestamps == "dts-reordered"
        step = 1 / self.fps_nominal if self.fps_nominal else Fraction(1, 30)
        state: dict[str, Any] = {"index": 0, "previous": None, "damage": False}
        graph = None
        flags: list[bool] = []            # corrupt flags of the frames inside the deinterlacer
        self._pulled = 0
        quarter = self.rotation_deg // 90

        def emit(frame, time_s: float, corrupt: bool) -> Frame:
            image = frame.to_ndarray(format="bgr24")
            if quarter:
                image = np.ascontiguousarray(np.rot90(image, quarter))
            index = state["index"]
            state["index"] += 1
            if corrupt:
                self.damaged.append(index)
            return Frame(index=index, time_s=time_s, image=image, corrupt=corrupt)

        for packet in self._container.demux(stream):
            flushing = packet.size == 0 and packet.dts is None and packet.pts is None
            if packet.size == 0 and not flushing:
                continue                  # an AVI drop-frame chunk: no picture, a gap in time
            stamp = packet.dts if packet.dts is not None else packet.pts
            if reorder and stamp is not None and not flushing:
                heapq.heappush(pending, stamp)
            try:
                decoded = packet.decode()
            except av.error.InvalidDataError:
                self.decode_errors += 1
                state["damage"] = True
                if reorder and stamp is not None and stamp in pending:
                    pending.remove(stamp)       # it gave no picture: its slot is a gap
                    heapq.heapify(pending)
                continue
            for frame in decoded:
                if frame.key_frame and not frame.is_corrupt:
                    state["damage"] = False
                corrupt = bool(frame.is_corrupt) or state["damage"]
                if reorder and pending:
                    ticks = heapq.heappop(pending)
                elif frame.pts is not None and not reorder:
                    ticks = frame.pts
                elif frame.best_effort_timestamp is not None and not reorder:
                    ticks = frame.best_effort_timestamp
                else:
                    ticks = None
                if ticks is None:
                    self.pts_estimated += 1
                    previous = state["previous"]
                    t = Fraction(0) if previous is None else previous + step
                    ticks = int(round(t / tb))
                state["previous"] = ticks * tb
                if self._method is None:
                    yield emit(frame, float(ticks * tb), corrupt)
                    continue
                if graph is None:
                    graph = _deinterlace_graph(frame, tb, self._method, self._field_rate)
                frame.pts = ticks
                frame.time_base = tb
                flags.append(corrupt)
                graph.push(frame)
                yield from self._pull(graph, emit, flags)
        if graph is not None:
            graph.push(None)
            yield from self._pull(graph, emit, flags)

    def _pull(self, graph, emit, flags: list[bool]) -> Iterator[Frame]:
        import av

        per_input = 2 if self._field_rate else 1
        while True:
            try:
                out = graph.pull()
            except (BlockingIOError, av.error.EOFError):
                return
            except av.error.FFmpegError as exc:
                if getattr(exc, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):
                    return
                raise
            self._pulled += 1
            corrupt = flags[0] if flags else False
            if flags and self._pulled % per_input == 0:
                flags.pop(0)
            yield emit(out, float(out.pts * out.time_base), corrupt)

    def close(self) -> None:
        self._container.close()


class ImageSequenceSource(FrameSource):
    """Still images (one file, a folder or a glob) with timestamps ``index / fps``."""

    kind = "images"
    timestamps = "index/fps"

    def __init__(self, uri: str, paths: Sequence[Path], fps: Fraction):
        self.uri = uri
        self.damaged = []
        self._paths = list(paths)
        self.fps_nominal = self._fps = fps
        self.frame_count_hint = len(self._paths)
        first = _read_image(self._paths[0])
        self.height_px, self.width_px = first.shape[:2]
        self._first: np.ndarray | None = first

    def skip_to(self, index: int) -> bool:
        self._skip = max(int(index), 0)
        return True

    def __iter__(self) -> Iterator[Frame]:
        for index, path in enumerate(self._paths):
            if index < self._skip:
                continue
            image = self._first if index == 0 and self._first is not None else _read_image(path)
            if image.shape[:2] != (self.height_px, self.width_px):
                raise InputError(f"image {str(path)!r} is {image.shape[1]}x{image.shape[0]}, expected "
                                 f"{self.width_px}x{self.height_px} like the first image of {self.uri!r}")
            yield Frame(index=index, time_s=float(Fraction(index) / self._fps), image=image)
        self._first = None


class _Raised:
    def __init__(self, exc: BaseException):
        self.exc = exc


def prefetched(frames: Iterable[Frame], depth: int = 4) -> Iterator[Frame]:
    """``frames`` decoded on a thread of their own, up to ``depth`` ahead of the caller.

    PyAV decodes and converts pictures without holding the GIL, as OpenCV works on them, so the next
    frames are decoded while the trackers work on this one. The frames come in the same order; an
    error while decoding is raised to the caller; leaving the loop early stops the thread before the
    caller closes the source.
    """
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()
    done = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def run() -> None:
        try:
            for frame in frames:
                if not put(frame):
                    return
        except BaseException as exc:  # handed to the caller's thread, raised there
            put(_Raised(exc))
            return
        put(done)

    worker = threading.Thread(target=run, name="mocap2anim-decode", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is done:
                return
            if isinstance(item, _Raised):
                raise item.exc
            yield item
    finally:
        stop.set()
        worker.join()


def open_frames(uri: str | os.PathLike, images_fps: Fraction | int | None = None, autorotate: bool = True,
                deinterlace: str = "auto", field_rate: bool = False) -> FrameSource:
    """Open a video, an image, a folder of images or a glob of images.

    Parameters
    ----------
    uri : str or path-like
        A video file (mp4, mov, avi, mkv, ...), an image, a folder holding images, or a glob
        pattern such as ``"shots/take3_*.png"``.
    images_fps : Fraction or int, optional
        Rate of image sequences (default :data:`DEFAULT_IMAGES_FPS`); ignored for videos.
    autorotate, deinterlace, field_rate
        Videos only: see :class:`VideoSource`.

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
                          if Path(m).is_file() and Path(m).suffix.lower() in IMAGE_SUFFIXES),
                         key=_natural_key)
        if not matches:
            raise InputError(f"pattern {text!r} matches no image files")
        return ImageSequenceSource(text, matches, fps)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        _check_file(p)
        return ImageSequenceSource(text, [p], fps)
    return VideoSource(p, autorotate=autorotate, deinterlace=deinterlace, field_rate=field_rate)


#: x264's threads when writing a video: its output depends on how many it uses (by default as many as
#: the cores the process may run on), so the same frames gave another file on a machine of another size
#: or pinned to one core (the rendered dark face's clip, 0.6-0.8 grey levels apart a pixel, was tracked
#: at 95 % and 0 % within e <= 0.05). Fixed, a written video is the same on any machine.
X264_THREADS = 2


def write_video(path: str | os.PathLike, images: Iterable[np.ndarray], time_s: Sequence[float] | None = None,
                fps: Fraction | int = 30, codec: str | None = None, crf: int = 18,
                force: bool = False) -> Path:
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
                        stream.options = {"crf": str(crf), "threads": str(X264_THREADS)}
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


def _stores_decode_times_only(format_name: str) -> bool:
    return any(name in _DECODE_TIME_FORMATS for name in format_name.split(","))


def _probe_first_frame(p: Path):
    """The first decoded frame's display rotation (degrees, counter-clockwise) and interlace flag."""
    import av

    try:
        with av.open(str(p), mode="r") as container:
            for frame in container.decode(video=0):
                return _Probe(rotation=int(frame.rotation or 0),
                              interlaced_frame=bool(frame.interlaced_frame))
    except av.error.FFmpegError:
        return None               # the main pass counts the damage
    return None


@dataclass(frozen=True, slots=True)
class _Probe:
    rotation: int
    interlaced_frame: bool


def _interlaced_field_order(order) -> bool:
    """FFmpeg's field order (an AVFieldOrder number or its name) says top/bottom fields."""
    if isinstance(order, (int, np.integer)):
        return int(order) in (2, 3, 4, 5)      # AV_FIELD_TT, BB, TB, BT
    return str(order or "").lower() in ("tt", "bb", "tb", "bt")


def _quarter_turns(angle_deg: float) -> int:
    """A display rotation as a number of counter-clockwise quarter turns, 0..3."""
    return int(round(float(angle_deg) / 90.0)) % 4


def _deinterlace_graph(frame, time_base, method: str, field_rate: bool):
    import av.filter

    graph = av.filter.Graph()
    src = graph.add_buffer(width=frame.width, height=frame.height, format=frame.format.name,
                           time_base=time_base)
    mode = "send_field" if field_rate else "send_frame"
    deint = graph.add(method, f"mode={mode}:parity=auto:deint=all")
    sink = graph.add("buffersink")
    src.link_to(deint)
    deint.link_to(sink)
    graph.configure()
    return graph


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
