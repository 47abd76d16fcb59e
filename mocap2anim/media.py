"""The source's sound and picture for the writers: the audio stream as a WAV and the video as a reference
movie at the animation's rate, both on the animation's clock.

A take's timestamps are the container's presentation times (:mod:`mocap2anim.frames`), and so are the
audio stream's: an audio sample at container time ``t`` plays at output frame ``(t - grid.start_s) * fps``
of the animation. Writers place whole frames (a Blender strip starts on a frame, a USD
``SpatialAudio.startTime`` is a time code on the animation's), so the WAV is padded with silence at the
front until it starts on a frame boundary: :class:`SoundTrack` says on which output frame, possibly a
negative one when the audio starts before the video. No sample is dropped and no sample moves by more
than rounding to the audio's own sample period.

The reference movie has one picture per output frame: the source picture on screen at that frame's time
(the latest one shown at or before it), so a variable-rate source plays in step with the keys.
"""

from __future__ import annotations

import math
import os
import warnings
import wave
from contextlib import contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from .atomic import atomic_output, check_output_path
from .errors import InputError
from .take import AudioInfo, find_source

__all__ = ["probe_audio", "SoundTrack", "MediaFiles", "extract_audio", "write_reference_video",
           "media_beside", "MediaWarning", "MediaNote"]


class MediaWarning(UserWarning):
    """The source's sound or picture could not be brought along (said once, the export goes on)."""


class MediaNote(UserWarning):
    """What the export did about sound that the user should know (a silent source): a note, not a warning."""


@contextmanager
def _audio_stream(path: str | os.PathLike):
    """(container, its first audio stream), or None when the file has no audio or is not a media file."""
    import av

    try:
        container = av.open(str(path), mode="r")
    except (av.error.FFmpegError, OSError, UnicodeDecodeError):
        yield None
        return
    with container:
        yield (container, container.streams.audio[0]) if container.streams.audio else None


def _first_audio_time(container, stream) -> float | None:
    """Container time (s) of the stream's first decoded sample."""
    import av

    try:
        for frame in container.decode(stream):
            if frame.pts is not None:
                return float(frame.pts * frame.time_base)
    except av.error.FFmpegError:
        return None
    return None


def probe_audio(uri: str | os.PathLike) -> AudioInfo | None:
    """The first audio stream of a media file, or None when it has none (or is not a media file)."""
    with _audio_stream(uri) as found:
        if found is None:
            return None
        container, stream = found
        ctx = stream.codec_context
        start = _first_audio_time(container, stream)
        if start is None and stream.start_time is not None:
            start = float(stream.start_time * stream.time_base)
        duration = float(stream.duration * stream.time_base) if stream.duration else None
        return AudioInfo(codec=ctx.name, sample_rate=int(ctx.sample_rate), channels=int(ctx.channels),
                         start_s=float(start or 0.0), duration_s=duration)


@dataclass(frozen=True, slots=True)
class SoundTrack:
    """A WAV written for an animation.

    Attributes
    ----------
    path : Path
    frame_offset : int
        Output frame (counted from the animation's first frame, 0) on which the WAV's first sample
        plays; negative when the audio starts before the video.
    sample_rate, channels : int
    duration_s : float
        Length of the WAV, silence padding included.
    """

    path: Path
    frame_offset: int
    sample_rate: int
    channels: int
    duration_s: float


def _decode_audio(path: Path) -> tuple[np.ndarray, int, float] | None:
    """(samples (N, C) int16, rate, container time of sample 0) of the first audio stream, or None."""
    import av

    with _audio_stream(path) as found:
        if found is None:
            return None
        container, stream = found
        rate = int(stream.codec_context.sample_rate)
        channels = int(stream.codec_context.channels)
        resampler = av.AudioResampler(format="s16", layout=stream.codec_context.layout.name, rate=rate)
        chunks, start = [], None
        try:
            for frame in container.decode(stream):
                if start is None and frame.pts is not None:
                    start = float(frame.pts * frame.time_base)
                chunks += [out.to_ndarray().reshape(-1, channels) for out in resampler.resample(frame)]
            chunks += [out.to_ndarray().reshape(-1, channels) for out in resampler.resample(None)]
        except av.error.FFmpegError as exc:
            raise InputError(f"the audio of {str(path)!r} cannot be decoded ({exc})") from None
    if not chunks:
        return None
    return np.concatenate(chunks).astype(np.int16), rate, float(start or 0.0)


def extract_audio(source: str | os.PathLike, path: str | os.PathLike, start_s: float, fps: Fraction,
                  force: bool = False) -> SoundTrack | None:
    """Write the source's audio as a 16-bit WAV that starts on a frame of an animation.

    Parameters
    ----------
    source : path-like
        The video (or any media file) whose first audio stream is taken.
    path : path-like
        The WAV to write (atomically).
    start_s : float
        Source time of the animation's first frame (``grid.start_s``).
    fps : Fraction
        The animation's frame rate.
    force : bool
        Replace an existing file.

    Returns
    -------
    SoundTrack, or None when the source has no audio.
    """
    decoded = _decode_audio(Path(source))
    if decoded is None:
        return None
    samples, rate, first = decoded
    fps = Fraction(fps)
    offset = math.floor((first - start_s) * fps + 1e-9)          # the frame at or before the first sample
    pad = int(round((first - (start_s + offset / fps)) * rate))
    if pad:
        samples = np.concatenate([np.zeros((pad, samples.shape[1]), np.int16), samples])
    with atomic_output(path, force) as tmp:
        with wave.open(str(tmp), "wb") as w:
            w.setnchannels(samples.shape[1])
            w.setsampwidth(2)
            w.setframerate(rate)
            w.writeframes(np.ascontiguousarray(samples).astype("<i2").tobytes())
    return SoundTrack(Path(path), int(offset), rate, int(samples.shape[1]), len(samples) / rate)


def write_reference_video(source: str | os.PathLike, path: str | os.PathLike, times_s: np.ndarray,
                          fps: Fraction,
                          autorotate: bool = True, force: bool = False, max_width: int = 960) -> Path:
    """The source as a constant-rate movie: one picture per output frame, the one on screen at its time.

    Parameters
    ----------
    source : path-like
    path : path-like
        ``.mp4`` to write (atomically).
    times_s : (F,) float array
        Source time of each output frame (``grid.times_s``).
    fps : Fraction
        The animation's rate (the movie's).
    autorotate : bool
        Upright pictures, as the take was tracked.
    max_width : int
        Larger pictures are scaled down (a reference, not the footage).
    """
    import cv2

    from .frames import open_frames, write_video

    times_s = np.asarray(times_s, float)

    def pictures():
        with open_frames(source, autorotate=autorotate) as frames:
            shown = None
            it = iter(frames)
            upcoming = next(it, None)
            for t in times_s:
                while upcoming is not None and upcoming.time_s <= t + 1e-6:
                    shown, upcoming = upcoming.image, next(it, None)
                image = shown if shown is not None else (upcoming.image if upcoming is not None else None)
                if image is None:
                    raise InputError(f"{str(source)!r} has no pictures")
                h, w = image.shape[:2]
                scale = min(1.0, max_width / w)
                size = (int(round(w * scale / 2)) * 2, int(round(h * scale / 2)) * 2)
                yield image if size == (w, h) else cv2.resize(image, size, interpolation=cv2.INTER_AREA)

    return write_video(path, pictures(), fps=fps, crf=23, force=force)


@dataclass(frozen=True, slots=True)
class MediaFiles:
    """What :func:`media_beside` wrote next to an output: the sound and the reference movie, or None."""

    sound: SoundTrack | None = None
    reference: Path | None = None


def media_beside(output: str | os.PathLike, source_info, times_s: np.ndarray, fps: Fraction,
                 take_path: str | os.PathLike | None = None, sound: bool = True, reference: bool = True,
                 force: bool = False) -> MediaFiles:
    """The take's sound (``OUTPUT-STEM.wav``) and reference movie (``OUTPUT-STEM.reference.mp4``) written
    beside ``output`` for an animation on ``times_s`` at ``fps``.

    What cannot be brought along is said once (:class:`MediaWarning`) and left out: a source that is not
    found, or that has no audio. Existing files are replaced only with ``force``.

    Parameters
    ----------
    output : path-like
    source_info : mocap2anim.take.SourceInfo
    times_s : (F,) float array
        Source time of each output frame (``grid.times_s``).
    fps : Fraction
    take_path : path-like, optional
        Where the take was read from (a moved take finds its video beside it).
    sound, reference : bool
        Bring the sound, the reference movie.
    force : bool
    """
    if not (sound or reference) or source_info.kind != "video":
        return MediaFiles()
    src = find_source(source_info.uri, take_path)
    if src is None:
        warnings.warn(f"source video {source_info.uri!r} not found: the export has no sound and no reference "
                      f"video",
                      MediaWarning, stacklevel=2)
        return MediaFiles()
    out = Path(output)
    wav = out.with_name(out.stem + ".wav") if sound else None
    movie = out.with_name(out.stem + ".reference.mp4") if reference else None
    for p in (wav, movie):                  # both checked before either is written
        if p is not None:
            check_output_path(p, force)
    track = None
    if wav is not None:
        track = extract_audio(src, wav, float(times_s[0]), fps, force=force)
        if track is None:
            warnings.warn(f"{src.name} has no audio: the export has no sound", MediaNote, stacklevel=2)
    if movie is not None:
        write_reference_video(src, movie, times_s, fps,
                              autorotate=source_info.rotation_deg == source_info.display_rotation_deg,
                              force=force)
    return MediaFiles(track, movie)
