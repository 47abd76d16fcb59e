"""Long takes in chunks: frame ranges with an overlap, and stitching the chunk takes back (numpy only).

Each chunk is tracked from ``overlap`` frames before its own start, so that every tracker has
re-acquired (face box, marker labels, Kalman state, calibration) by then; stitching keeps each chunk's
own frames only, so every source frame appears exactly once.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Callable, Sequence, TypeVar

import numpy as np

from .errors import InputError
from .spool import is_spooled, map_rows, output_like, release, row_blocks
from .take import HeadTrack, MarkerTracks, PupilTracks, Take
from .timestamps import analyse_timestamps

__all__ = ["chunk_ranges", "stitch_takes"]

T = TypeVar("T")


def chunk_ranges(frame_count: int, chunk_frames: int, overlap: int) -> list[tuple[int, int, int]]:
    """[(track_from, own_start, own_stop)] covering 0..frame_count: each chunk tracks from
    ``own_start - overlap`` (0 for the first) and owns ``own_start..own_stop``."""
    if chunk_frames < 1 or overlap < 0:
        raise InputError(f"chunk of {chunk_frames} frames with {overlap} overlap: expected >= 1 and >= 0")
    out = []
    for start in range(0, frame_count, chunk_frames):
        out.append((max(0, start - overlap), start, min(frame_count, start + chunk_frames)))
    return out


def _on_overlap(values: np.ndarray, previous: np.ndarray, ranges: list[tuple[int, int, int]],
                k: int) -> tuple[np.ndarray, np.ndarray]:
    """Chunk ``k``'s ``values`` and the chunk before's ``previous`` (both per tracked frame) on the
    frames both tracked: chunk ``k``'s overlap, before its own start."""
    track_from, start, _ = ranges[k]
    rows = np.arange(track_from, start)
    return values[rows - track_from], previous[rows - ranges[k - 1][0]]


def _overlap_shifts(series: list[np.ndarray], ranges: list[tuple[int, int, int]]) -> list[np.ndarray]:
    """What moves each chunk's values (per tracked frame, (T_k, ...)) onto the first chunk's: the frames
    a chunk tracks before its start (the overlap) were also tracked by the chunk before, and the median
    difference there, per value, is the shift (0 where the overlap never saw it)."""
    shifts = [np.zeros(np.shape(series[0])[1:])]
    for k in range(1, len(series)):
        ours, theirs = _on_overlap(np.asarray(series[k]), np.asarray(series[k - 1]), ranges, k)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)       # an overlap with the value lost
            shift = np.nanmedian(ours - (theirs - shifts[-1]), axis=0) if len(ours) else shifts[0]
        shifts.append(np.nan_to_num(shift))
    return shifts


def _gaze_shifts(parts: list[Take], ranges: list[tuple[int, int, int]], side: str) -> list[np.ndarray]:
    """What moves each chunk's gaze (degrees, (2,)) onto the first chunk's neutral.

    The pupil tracker measures gaze against a neutral it takes from its first frames; a chunk learns it
    from the take's first frames too (``track``), but a take whose first frames show no open eyes, or
    chunks tracked apart from their take, have one each: :func:`_overlap_shifts` moves them onto the
    same neutral (none when the neutral is shared).
    """
    return _overlap_shifts([getattr(_part(t.pupils), f"gaze_{side}_deg") for t in parts], ranges)


def _point_shifts(parts: list[Take], ranges: list[tuple[int, int, int]]) -> list[np.ndarray] | None:
    """What moves each chunk's feature points ((N, 2) pixels) onto the first chunk's, for a markerless
    take (None for a marker take, whose markers are found where they are in every chunk).

    The landmark tracker follows each point's skin from the first frame it sees a face
    (:mod:`mocap2anim.landmarks.skin`), starting where the landmark model put it then: every chunk
    starts from its own first frame, a few pixels apart (:func:`_overlap_shifts`)."""
    if not parts[0].options.get("track", {}).get("landmarks"):
        return None
    return _overlap_shifts([_part(t.markers).xy_px for t in parts], ranges)


def _head_frames(parts: list[Take], ranges: list[tuple[int, int, int]]) -> list[np.ndarray | None]:
    """What turns each chunk's head rotations into the first chunk's head frame: ``c_k`` (4,) with
    ``q_k c_k`` in that frame (None: already in it).

    The landmark tracker's head frame is the camera's at the first frame it sees a face, so every chunk
    has its own: a constant rotation on the right, ``q_k = q_0 c_k``. On the overlap both chunks saw
    the same frames, and the mean of ``conj(q_k) q_0`` there is ``c_k``'s inverse."""
    from .axes import quat_conjugate, quat_multiply, quat_normalize

    frames: list[np.ndarray | None] = [None]
    for k in range(1, len(parts)):
        q = np.asarray(_part(parts[k].head).quat_wxyz)
        before = np.asarray(_part(parts[k - 1].head).quat_wxyz)
        ours, theirs = _on_overlap(q, before, ranges, k)
        last = frames[-1]
        if last is not None:
            theirs = quat_multiply(theirs, last[None])
        d = quat_multiply(quat_conjugate(ours), theirs)
        d = d[np.isfinite(d).all(axis=1)]
        c = None
        if len(d):
            d = d * np.where(d[:, :1] < 0, -1.0, 1.0)                 # one hemisphere before averaging
            c = quat_normalize(d.mean(axis=0))
        frames.append(c)
    return frames


def _part(track: T | None) -> T:
    if track is None:
        raise InputError("the chunks of a take do not all track the same things")
    return track


def _joined(pieces: Sequence[tuple[np.ndarray, slice]], spooled: bool,
            change: Callable[[int, np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """Each chunk's own rows of an array, one after the other (read-only; on disk when ``spooled``),
    copied a block of rows at a time; ``change(k, rows)`` changes chunk ``k``'s rows on the way."""
    n = sum(len(range(*keep.indices(len(a)))) for a, keep in pieces)
    first = np.asarray(pieces[0][0])
    out = output_like(n, first.shape[1:], first.dtype, spooled)
    at = 0
    for k, (a, keep) in enumerate(pieces):
        for _, part in row_blocks(np.asarray(a)[keep]):
            rows = out[at:at + len(part)]
            rows[...] = part if change is None else change(k, part)
            release(rows)
            at += len(part)
    out.setflags(write=False)
    return out


def stitch_takes(parts: list[Take], ranges: list[tuple[int, int, int]]) -> Take:
    """Stitch chunk takes (tracked over ``track_from..own_stop``) into one take of all own frames.

    The stitched take is written a block of rows at a time, on disk (:mod:`mocap2anim.spool`) when a
    chunk's arrays are (takes loaded with ``load_take(..., mapped=True)``), so that stitching an hour
    costs no more memory than a minute."""
    if not parts or len(parts) != len(ranges):
        raise InputError("stitching needs one take per chunk range")
    pieces = []
    for take, (track_from, start, stop) in zip(parts, ranges):
        keep = slice(start - track_from, stop - track_from)
        if take.frame_count != stop - track_from:
            raise InputError(f"chunk {start}..{stop} has {take.frame_count} frames, expected "
                             f"{stop - track_from}")
        pieces.append((take, keep))
    first = parts[0]
    spooled = any(is_spooled(t.time_s) for t in parts)

    def join(get: Callable[[Take], np.ndarray], change=None) -> np.ndarray:
        return _joined([(get(t), keep) for t, keep in pieces], spooled, change)

    time_s = join(lambda t: t.time_s)
    head = markers = pupils = None
    if first.head is not None:
        def cat(attr: str) -> np.ndarray:
            return join(lambda t: getattr(_part(t.head), attr))

        def cat_optional(attr: str) -> np.ndarray | None:
            return None if getattr(first.head, attr) is None else cat(attr)

        if first.head.method == "landmarks":
            from .axes import euler_seed_from_quat, quat_multiply

            frames = _head_frames(parts, ranges)

            def in_first_frame(k: int, q: np.ndarray) -> np.ndarray:
                c = frames[k]
                return q if c is None else quat_multiply(q, c[None])

            quat = join(lambda t: _part(t.head).quat_wxyz, in_first_frame)
            euler = map_rows(euler_seed_from_quat, quat, (3,))
        else:
            quat, euler = cat("quat_wxyz"), cat("euler_deg")
        head = HeadTrack(first.head.method, quat, euler, cat("valid"), cat_optional("translation_m"),
                         cat_optional("error_px"), first.head.camera_matrix, first.head.tag_board,
                         cat_optional("rotation_precision"))
    if first.markers is not None:
        shifts = _point_shifts(parts, ranges)
        xy = join(lambda t: _part(t.markers).xy_px,
                  None if shifts is None else (lambda k, rows: rows - shifts[k]))
        vis = join(lambda t: _part(t.markers).visible)
        face = None
        if first.markers.xy_face_px is not None:
            # Each chunk stabilised against its own first frames: do it once for the whole take.
            from .mpeg4 import RIGID_FDPS, face_points

            rigid = tuple(n for n in first.markers.names if n in RIGID_FDPS)
            face = face_points(xy, vis, first.markers.names, rigid=rigid)
        markers = MarkerTracks(first.markers.names, xy, vis, face, camera=first.markers.camera)
    if first.pupils is not None:
        def eyes(attr: str, shifts: list[np.ndarray] | None = None) -> np.ndarray:
            change = None if shifts is None else (lambda k, g: g - shifts[k])
            return join(lambda t: getattr(_part(t.pupils), attr), change)

        pupils = PupilTracks(eyes("left_px"), eyes("right_px"),
                             eyes("gaze_left_deg", _gaze_shifts(parts, ranges, "left")),
                             eyes("gaze_right_deg", _gaze_shifts(parts, ranges, "right")), eyes("blink"))
    s = first.source
    damaged = tuple(track_from + i for t, (track_from, start, stop) in zip(parts, ranges)
                    for i in t.source.damaged if start <= track_from + i < stop)
    source = replace(s, frame_count=len(time_s), timing=analyse_timestamps(time_s, s.fps_nominal),
                     decode_errors=sum(t.source.decode_errors for t in parts), damaged=damaged)
    options = {**first.options, "chunks": [list(r) for r in ranges]}
    return Take(source, time_s, head, markers, pupils, options, first.created_by)
