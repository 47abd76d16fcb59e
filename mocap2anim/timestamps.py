"""Timing findings of a source: variable frame rate, dropped frames (gaps) and duplicated timestamps.

Every decoded frame is kept with its own timestamp; nothing here changes the timestamps. These
findings are recorded in the take's source info so that a user sees, before animating, that a phone
recorded at a variable rate or that the capture dropped frames. numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

__all__ = ["Gap", "TimingFindings", "TimingWarning", "analyse_timestamps", "GAP_FACTOR", "VFR_SPREAD"]

#: An interval longer than this many nominal intervals is a gap (at least one frame missing).
GAP_FACTOR = 1.5
#: Relative spread (5th to 95th percentile over the median) of the regular intervals above which a
#: source is variable-frame-rate. Time-base rounding (33/34 ms at 30 fps in a 1 ms time base) is 3 %.
VFR_SPREAD = 0.10


class TimingWarning(UserWarning):
    """Timestamps a user must know about: out of order, duplicated, or pictures damaged in decoding."""


@dataclass(frozen=True, slots=True)
class Gap:
    """One gap in the timestamps.

    Attributes
    ----------
    index : int
        Index of the first frame after the gap.
    start_s, end_s : float
        Timestamps of the frames before and after the gap.
    missing_frames : int
        Estimated number of frames missing, from the nominal interval.
    """

    index: int
    start_s: float
    end_s: float
    missing_frames: int

    def to_json(self) -> dict:
        return {"index": self.index, "start_s": self.start_s, "end_s": self.end_s,
                "missing_frames": self.missing_frames}


@dataclass(frozen=True, slots=True)
class TimingFindings:
    """What the timestamps of a source reveal.

    Attributes
    ----------
    vfr : bool
        The regular intervals vary by more than :data:`VFR_SPREAD` of their median.
    gaps : tuple of Gap
        Intervals longer than :data:`GAP_FACTOR` nominal intervals.
    duplicates : tuple of int
        Indices of frames whose timestamp equals the previous frame's.
    backwards : tuple of int
        Indices of frames whose timestamp is earlier than the previous frame's.
    median_interval_s : float
        Median positive interval (NaN with fewer than two frames).
    """

    vfr: bool = False
    gaps: tuple[Gap, ...] = field(default_factory=tuple)
    duplicates: tuple[int, ...] = field(default_factory=tuple)
    backwards: tuple[int, ...] = field(default_factory=tuple)
    median_interval_s: float = float("nan")

    @property
    def clean(self) -> bool:
        """True when the source has a constant rate with no gap and no duplicate."""
        return not (self.vfr or self.gaps or self.duplicates or self.backwards)

    def summary(self) -> str:
        """One human-readable line."""
        if self.clean:
            return "constant frame rate, no gaps, no duplicated timestamps"
        parts = []
        if self.vfr:
            parts.append("variable frame rate")
        if self.gaps:
            missing = sum(g.missing_frames for g in self.gaps)
            parts.append(f"{len(self.gaps)} gap(s), about {missing} frame(s) missing in the source")
        if self.duplicates:
            parts.append(f"{len(self.duplicates)} duplicated timestamp(s)")
        if self.backwards:
            parts.append(f"{len(self.backwards)} timestamp(s) going backwards")
        return ", ".join(parts)


def analyse_timestamps(time_s: np.ndarray, fps_nominal: Fraction | float | None = None) -> TimingFindings:
    """Find variable frame rate, gaps and duplicated timestamps.

    Parameters
    ----------
    time_s : (T,) array of float
        Presentation timestamps in decode order.
    fps_nominal : Fraction or float, optional
        The container's nominal rate. Gaps are measured against ``1 / fps_nominal`` when it agrees
        with the median interval (within 10 %), else against the median interval.

    Returns
    -------
    TimingFindings
    """
    t = np.asarray(time_s, dtype=np.float64).reshape(-1)
    if t.size < 2:
        return TimingFindings()
    dt = np.diff(t)
    duplicates = tuple(int(i) + 1 for i in np.flatnonzero(dt == 0))
    backwards = tuple(int(i) + 1 for i in np.flatnonzero(dt < 0))
    positive = dt[dt > 0]
    if positive.size == 0:
        return TimingFindings(duplicates=duplicates, backwards=backwards)
    median = float(np.median(positive))
    nominal = median
    if fps_nominal:
        candidate = 1.0 / float(fps_nominal)
        if abs(candidate - median) <= 0.1 * median:
            nominal = candidate
    gap_idx = np.flatnonzero(dt > GAP_FACTOR * nominal)
    gaps = tuple(
        Gap(index=int(i) + 1, start_s=float(t[i]), end_s=float(t[i + 1]),
            missing_frames=max(1, int(round(dt[i] / nominal)) - 1))
        for i in gap_idx
    )
    regular = dt[(dt > 0) & (dt <= GAP_FACTOR * nominal)]
    vfr = False
    if regular.size >= 2:
        p5, p95 = np.percentile(regular, [5, 95])
        vfr = bool((p95 - p5) > VFR_SPREAD * median)
    return TimingFindings(vfr=vfr, gaps=gaps, duplicates=duplicates, backwards=backwards,
                          median_interval_s=median)
