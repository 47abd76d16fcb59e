"""Long takes in chunks: frame ranges with an overlap, and stitching the chunk takes back (numpy only).

Each chunk is tracked from ``overlap`` frames before its own start, so that every tracker has
re-acquired (face box, marker labels, Kalman state, calibration) by then; stitching keeps each chunk's
own frames only, so every source frame appears exactly once.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Sequence, TypeVar

import numpy as np

from .errors import InputError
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


def _gaze_on_one_neutral(parts: list[Take], ranges: list[tuple[int, int, int]],
                         side: str) -> list[np.ndarray]:
    """Each chunk's own gaze (T_k, 2), shifted onto the first chunk's neutral.

    The pupil tracker measures gaze against a neutral it takes from its first frames; a chunk learns it
    from the take's first frames too (``track``), but a take whose first frames show no open eyes, or
    chunks tracked apart from their take, have one each. The frames a chunk tracks before its start
    (the overlap) were also tracked by the chunk before, and the median difference there is what moves
    it onto the same neutral (none when the neutral is shared).
    """
    out: list[np.ndarray] = []
    for k, take in enumerate(parts):
        g = np.array(getattr(take.pupils, f"gaze_{side}_deg"), dtype=np.float64)
        if k:
            ours, theirs = _on_overlap(g, out[-1], ranges, k)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)       # an overlap with the eyes lost
                shift = np.nanmedian(ours - theirs, axis=0) if len(ours) else np.zeros(2)
            g = g - np.nan_to_num(shift)
        out.append(g)
    return out


def _head_in_one_frame(parts: list[Take], ranges: list[tuple[int, int, int]]) -> list[np.ndarray]:
    """Each chunk's head rotations (T_k, 4), in the first chunk's head frame.

    The landmark tracker's head frame is the camera's at the first frame it sees a face, so every chunk
    has its own: a constant rotation on the right, ``q_k = q_0 c_k``. On the overlap both chunks saw
    the same frames, and the mean of ``conj(q_k) q_0`` there is ``c_k``'s inverse."""
    from .axes import quat_conjugate, quat_multiply, quat_normalize

    out: list[np.ndarray] = []
    for k, take in enumerate(parts):
        q = np.array(_part(take.head).quat_wxyz, dtype=np.float64)
        if k:
            ours, theirs = _on_overlap(q, out[-1], ranges, k)
            d = quat_multiply(quat_conjugate(ours), theirs)
            d = d[np.isfinite(d).all(axis=1)]
            if len(d):
                d = d * np.where(d[:, :1] < 0, -1.0, 1.0)             # one hemisphere before averaging
                q = quat_multiply(q, quat_normalize(d.mean(axis=0))[None])
        out.append(q)
    return out


def _part(track: T | None) -> T:
    if track is None:
        raise InputError("the chunks of a take do not all track the same things")
    return track


def _cat_all(parts: Sequence[tuple[object, slice]], attr: str) -> np.ndarray:
    return np.concatenate([getattr(p, attr)[k] for p, k in parts])


def stitch_takes(parts: list[Take], ranges: list[tuple[int, int, int]]) -> Take:
    """Stitch chunk takes (tracked over ``track_from..own_stop``) into one take of all own frames."""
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
    time_s = np.concatenate([t.time_s[k] for t, k in pieces])
    head = markers = pupils = None
    if first.head is not None:
        heads = [(_part(t.head), k) for t, k in pieces]
        cat = lambda attr: (None if getattr(first.head, attr) is None else
                            np.concatenate([getattr(h, attr)[k] for h, k in heads]))
        if first.head.method == "landmarks":
            from .axes import euler_seed_from_quat

            quat = np.concatenate([q[k] for q, (_, k) in zip(_head_in_one_frame(parts, ranges), pieces)])
            euler = euler_seed_from_quat(quat)
        else:
            quat, euler = _cat_all(heads, "quat_wxyz"), _cat_all(heads, "euler_deg")
        head = HeadTrack(first.head.method, quat, euler, _cat_all(heads, "valid"), cat("translation_m"),
                         cat("error_px"), first.head.camera_matrix, first.head.tag_board)
    if first.markers is not None:
        marks = [(_part(t.markers), k) for t, k in pieces]
        xy = _cat_all(marks, "xy_px")
        vis = _cat_all(marks, "visible")
        face = None
        if first.markers.xy_face_px is not None:
            # Each chunk stabilised against its own first frames: do it once for the whole take.
            from .mpeg4 import RIGID_FDPS, stabilise_points

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                neutral = np.nanmedian(xy[:10], axis=0)
            rigid = tuple(n for n in first.markers.names if n in RIGID_FDPS)
            face = stabilise_points(xy, first.markers.names, neutral, rigid=rigid)
            face[~vis] = np.nan
        markers = MarkerTracks(first.markers.names, xy, vis, face, camera=first.markers.camera)
    if first.pupils is not None:
        cat = lambda attr: np.concatenate([getattr(t.pupils, attr)[k] for t, k in pieces])
        gaze = {side: np.concatenate([g[k] for g, (_, k) in zip(_gaze_on_one_neutral(parts, ranges, side),
                                                                  pieces)])
                for side in ("left", "right")}
        pupils = PupilTracks(cat("left_px"), cat("right_px"), gaze["left"], gaze["right"], cat("blink"))
    s = first.source
    damaged = tuple(track_from + i for t, (track_from, start, stop) in zip(parts, ranges)
                    for i in t.source.damaged if start <= track_from + i < stop)
    source = replace(s, frame_count=len(time_s), timing=analyse_timestamps(time_s, s.fps_nominal),
                     decode_errors=sum(t.source.decode_errors for t in parts), damaged=damaged)
    options = {**first.options, "chunks": [list(r) for r in ranges]}
    return Take(source, time_s, head, markers, pupils, options, first.created_by)
