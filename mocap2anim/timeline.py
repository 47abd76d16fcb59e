"""Resample every channel of a take onto the animation frame rate without losing a frame (numpy only).

The source's own timestamps are the truth: variable frame rates, dropped frames and duplicated
timestamps are taken as they come. The output is a uniform grid ``start_s + k / fps`` (``fps`` a
rational) covering the source.

How a value on the grid is made:

- **Downsampling** (source faster than the output, ``filter="auto"``): the value of output frame ``k``
  is the average of the source curve over the frame's own interval ``[t_k - h/2, t_k + h/2)``
  (``h = 1 / fps``), integrated exactly from the piecewise interpolant. The intervals tile time, so
  every source frame contributes to some output frame, and a change that lasts one source frame still
  shows (filter, then sample: never nearest-pick).
- **Upsampling** or equal rates: the interpolant itself at ``t_k``: linear or monotone cubic (PCHIP,
  Fritsch-Carlson) for scalars, slerp for rotations (with the quaternion sign made continuous first,
  so rotations through +-180 deg do not flip).
- **Flags** (blink): true if any source frame in the output frame's interval is true; the nearest
  source frame when the interval holds none. The first and last frames' intervals reach the take's
  ends (up to one output frame beyond the end keys), so no source frame's flag is lost.
- **Gaps**: a lost stretch up to ``max_gap_s`` (default 0.25 s) is bridged by the interpolant; a
  longer one either holds the last value (``long_gaps="hold"``) or leaves no key (``"none"``: NaN);
  either way it is reported.

Smoothing is optional and off by default; it never touches the take, so the raw data is always kept.
Its parameters are in seconds and hertz, not frames, so they mean the same at every rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Iterable

import numpy as np

from .axes import quat_make_continuous, quat_normalize, quat_slerp
from .errors import InputError

__all__ = [
    "DEFAULT_MAX_GAP_S",
    "OutputGrid",
    "Smoothing",
    "parse_smoothing",
    "ResampleOptions",
    "GapReport",
    "ResampledTake",
    "resample_scalars",
    "resample_quats",
    "resample_flags",
    "resample_take",
    "one_euro",
]

DEFAULT_MAX_GAP_S = 0.25
_EPS = 1e-12
#: A query this close outside the samples' range is at its end (rounding of the output grid's times).
_END_TOL_S = 1e-9


# --------------------------------------------------------------------------------------------------
# Options and results.

@dataclass(frozen=True, slots=True)
class OutputGrid:
    """A uniform grid of output frames.

    Attributes
    ----------
    fps : Fraction
    start_s : float
        Time of output frame 0.
    frame_count : int
    """

    fps: Fraction
    start_s: float
    frame_count: int

    def __post_init__(self):
        if not isinstance(self.fps, Fraction) or self.fps <= 0:
            raise InputError(f"output fps is {self.fps!r}, expected a positive rational")
        if self.frame_count < 1:
            raise InputError(f"output grid has {self.frame_count} frames, expected at least one")

    @property
    def interval_s(self) -> float:
        return float(1 / self.fps)

    @property
    def times_s(self) -> np.ndarray:
        """(F,) times; ``k * den / num`` computed per frame so that no error accumulates."""
        k = np.arange(self.frame_count, dtype=np.float64)
        return self.start_s + k * self.fps.denominator / self.fps.numerator

    @classmethod
    def covering(cls, time_s: np.ndarray, fps: Fraction, start_s: float | None = None) -> "OutputGrid":
        """The grid at ``fps`` from ``start_s`` (default: the first source time) to the last source time.

        Its duration equals the source's to within one output frame.
        """
        t = np.asarray(time_s, dtype=np.float64)
        start = float(t.min()) if start_s is None else float(start_s)
        span = float(t.max()) - start
        if span < 0:
            raise InputError(f"start time {start:.6g} s is after the end of the source "
                             f"({float(t.max()):.6g} s)")
        n = int(math.floor(span * float(fps) + 1e-9)) + 1
        return cls(fps=fps, start_s=start, frame_count=n)


@dataclass(frozen=True, slots=True)
class Smoothing:
    """One-Euro filter (Casiez et al. 2012) on the source timestamps.

    Attributes
    ----------
    min_cutoff_hz : float
        Cut-off at rest; lower is smoother (and laggier when ``zero_phase`` is off).
    beta : float
        Speed coefficient, in 1/(unit of the channel): how fast the cut-off rises with speed.
    d_cutoff_hz : float
        Cut-off of the speed estimate.
    zero_phase : bool
        Run forward and then backward in time, which cancels the lag (for offline use).
    """

    min_cutoff_hz: float = 1.5
    beta: float = 0.0
    d_cutoff_hz: float = 1.0
    zero_phase: bool = False

    def __post_init__(self):
        for name in ("min_cutoff_hz", "d_cutoff_hz"):
            if not getattr(self, name) > 0:
                raise InputError(f"smoothing {name} is {getattr(self, name)!r}, expected a positive "
                                 "frequency")
        if not self.beta >= 0:
            raise InputError(f"smoothing beta is {self.beta!r}, expected >= 0")


def parse_smoothing(text: str | None) -> Smoothing | None:
    """``"MIN_CUTOFF_HZ[,BETA]"`` (``--smooth``, a batch file's ``smooth``) -> a zero-phase One-Euro
    filter for offline export; None stays None.

    Raises
    ------
    InputError
    """
    if text is None:
        return None
    try:
        parts = [float(v) for v in str(text).split(",")]
        if not 1 <= len(parts) <= 2:
            raise ValueError
    except ValueError:
        raise InputError(f"--smooth is {text!r}, expected MIN_CUTOFF_HZ[,BETA], e.g. 1.5 or "
                         "1.5,0.01") from None
    return Smoothing(min_cutoff_hz=parts[0], beta=parts[1] if len(parts) > 1 else 0.0, zero_phase=True)


@dataclass(frozen=True, slots=True)
class ResampleOptions:
    """How channels are resampled.

    Attributes
    ----------
    method : {"linear", "cubic"}
        Interpolant of scalar channels (cubic: monotone PCHIP, no overshoot). Rotations use slerp.
    max_gap_s : float
        Lost stretches up to this long are bridged by interpolation.
    long_gaps : {"hold", "none"}
        Longer gaps hold the last value, or leave no key (NaN).
    filter : {"auto", "box", "none"}
        ``auto``: average over each output frame's interval when downsampling, point samples
        otherwise; ``box``: always average; ``none``: always point samples.
    smoothing : Smoothing or None
    """

    method: str = "linear"
    max_gap_s: float = DEFAULT_MAX_GAP_S
    long_gaps: str = "hold"
    filter: str = "auto"
    smoothing: Smoothing | None = None

    def __post_init__(self):
        if self.method not in ("linear", "cubic"):
            raise InputError(f"interpolation method is {self.method!r}, expected 'linear' or 'cubic'")
        if self.long_gaps not in ("hold", "none"):
            raise InputError(f"long-gap policy is {self.long_gaps!r}, expected 'hold' or 'none'")
        if self.filter not in ("auto", "box", "none"):
            raise InputError(f"filter is {self.filter!r}, expected 'auto', 'box' or 'none'")
        if not self.max_gap_s >= 0:
            raise InputError(f"max gap is {self.max_gap_s!r} s, expected >= 0")


@dataclass(frozen=True, slots=True)
class GapReport:
    """A lost stretch longer than ``max_gap_s`` in one channel.

    Attributes
    ----------
    channel : str
    start_s, end_s : float
        The last sample before and the first after the gap (source times; the take's ends where the
        channel is lost at the start or the end).
    output_frames : int
        Output frames inside it (held or left without a key).
    """

    channel: str
    start_s: float
    end_s: float
    output_frames: int


# --------------------------------------------------------------------------------------------------
# The core: one group of columns sharing one validity mask.

class _Samples:
    """Valid samples of a group of channels: sorted, duplicates averaged, gaps bridged or not.

    Parameters
    ----------
    t : (T,) float array
    x : (T, C) float array
    max_gap_s : float
    """

    def __init__(self, t: np.ndarray, x: np.ndarray, max_gap_s: float):
        if t.size > 1 and np.any(t[1:] < t[:-1]):
            order = np.argsort(t, kind="stable")
            t, x = t[order], x[order]
        if t.size > 1 and np.any(t[1:] == t[:-1]):   # duplicated timestamps: both frames count
            t, inverse, counts = np.unique(t, return_inverse=True, return_counts=True)
            sums = np.zeros((t.size, x.shape[1]))
            np.add.at(sums, inverse, x)
            x = sums / counts[:, None]
        self.t, self.x = t, x
        self.h = np.diff(t)
        self.covered = self.h <= max_gap_s + _EPS
        self.n = t.size

    # -- locating query times ------------------------------------------------------------------
    def _segment(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, self.n - 2)
        s = (np.clip(tq, self.t[0], self.t[-1]) - self.t[i]) / self.h[i]
        return i, s

    def _exact_hits(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        j = np.clip(np.searchsorted(self.t, tq, side="left"), 0, self.n - 1)
        return self.t[j] == tq, j

    # -- slopes for Hermite segments -------------------------------------------------------------
    def slopes(self, method: str) -> tuple[np.ndarray, np.ndarray]:
        """Start and end slope of every segment, (n-1, C) each."""
        d = np.diff(self.x, axis=0) / self.h[:, None]
        if method == "linear" or self.n < 3:
            return d, d
        # Fritsch-Carlson monotone slopes at interior samples whose two segments are both bridged.
        m = np.empty_like(self.x)
        h0, h1 = self.h[:-1, None], self.h[1:, None]
        d0, d1 = d[:-1], d[1:]
        w1, w2 = 2 * h1 + h0, h1 + 2 * h0
        with np.errstate(divide="ignore", invalid="ignore"):
            harmonic = (w1 + w2) / (w1 / d0 + w2 / d1)
        interior = np.where((d0 * d1 > 0), harmonic, 0.0)
        both = (self.covered[:-1] & self.covered[1:])[:, None]
        # Where a sample borders a long gap, the bridged side's secant is its slope.
        m[1:-1] = np.where(both, interior, np.where(self.covered[:-1, None], d0, d1))
        m[0], m[-1] = d[0], d[-1]
        return m[:-1], m[1:]

    # -- evaluation -----------------------------------------------------------------------------
    def point(self, tq: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray]:
        """Interpolant at ``tq``: values (F, C) and measured (F,)."""
        if self.n == 1:
            hit = np.abs(tq - self.t[0]) <= _EPS
            return np.repeat(self.x, tq.size, axis=0), hit
        i, s = self._segment(tq)
        ms, me = self.slopes(method)
        h = self.h[i, None]
        s2 = s[:, None]
        h00, h10 = 2 * s2**3 - 3 * s2**2 + 1, s2**3 - 2 * s2**2 + s2
        h01, h11 = -2 * s2**3 + 3 * s2**2, s2**3 - s2**2
        values = h00 * self.x[i] + h10 * h * ms[i] + h01 * self.x[i + 1] + h11 * h * me[i]
        # OutputGrid.covering keeps a last frame that rounding puts a hair past the last sample (1e-9
        # of a frame): it is the last sample's time, and measured like it.
        inside = (tq >= self.t[0] - _END_TOL_S) & (tq <= self.t[-1] + _END_TOL_S)
        measured = inside & self.covered[i]
        hit, j = self._exact_hits(tq)
        values[hit] = self.x[j[hit]]
        return values, measured | hit

    def _integral(self, tq: np.ndarray, ms: np.ndarray | None, me: np.ndarray | None, cum_g: np.ndarray,
                  cum_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integral of the interpolant over bridged segments, and of the bridged measure, from t[0].

        ``ms is None`` selects the linear interpolant (cheaper closed form).
        """
        i, s = self._segment(tq)
        ch = np.where(self.covered[i], self.h[i], 0.0)
        if ms is None:
            # h * (x_i s + (x_{i+1} - x_i) s^2 / 2)
            g = self.x[i] * (ch * s * (1 - s / 2))[:, None]
            g += self.x[i + 1] * (ch * s * s / 2)[:, None]
        else:
            assert me is not None
            H00, H10 = s - s**3 + s**4 / 2, s**2 / 2 - 2 * s**3 / 3 + s**4 / 4
            H01, H11 = s**3 - s**4 / 2, -(s**3) / 3 + s**4 / 4
            h = self.h[i]
            g = (self.x[i] * (ch * H00)[:, None] + ms[i] * (ch * h * H10)[:, None]
                 + self.x[i + 1] * (ch * H01)[:, None] + me[i] * (ch * h * H11)[:, None])
        g += cum_g[i]
        return g, cum_m[i] + ch * s

    def box(self, tq: np.ndarray, width: float, method: str) -> tuple[np.ndarray, np.ndarray]:
        """Average of the interpolant over a window of ``width`` centred on each ``tq``: (F, C), measured
        (F,).

        A window must stand for its key's own time: where it would reach past the end of the bridged
        run of samples that holds ``tq`` (the first and last keys of a take, the edges of a long gap),
        it is shrunk symmetrically to fit, down to the interpolant at ``tq`` itself. Averaging only
        the half of the window that holds samples would stand for a time a quarter window away.
        """
        if self.n == 1:
            inside = np.abs(tq - self.t[0]) <= width / 2
            return np.repeat(self.x, tq.size, axis=0), inside
        half = self._symmetric_half_width(tq, width / 2)
        bridged_h = np.where(self.covered, self.h, 0.0)
        # Cumulative integral at the samples, built in place: this runs over every source sample.
        seg = self.x[:-1] + self.x[1:]
        seg *= (0.5 * bridged_h)[:, None]
        ms: np.ndarray | None
        me: np.ndarray | None
        if method != "linear":
            ms, me = self.slopes(method)
            seg += (ms - me) * (bridged_h * self.h / 12)[:, None]
        else:
            ms = me = None
        cum_g = np.empty_like(self.x)
        cum_g[0] = 0.0
        np.cumsum(seg, axis=0, out=cum_g[1:])
        del seg
        cum_m = np.concatenate([[0.0], np.cumsum(bridged_h)])
        ga, ma = self._integral(tq - half, ms, me, cum_g, cum_m)
        gb, mb = self._integral(tq + half, ms, me, cum_g, cum_m)
        measure = mb - ma
        measured = measure > 1e-9 * width
        gb -= ga
        with np.errstate(divide="ignore", invalid="ignore"):
            gb /= measure[:, None]
        values = gb
        # A window shrunk to nothing (a key on the first or last sample of a run): the interpolant there.
        at_edge = (half <= 1e-9 * width) & self._in_run(tq)
        if at_edge.any():
            values[at_edge], _ = self.point(tq[at_edge], method)
            measured = measured | at_edge
        # A window that holds a sample but no bridged measure (an isolated sample): that sample.
        hit, j = self._exact_hits_in(tq, half)
        use = hit & ~measured
        values[use] = self.x[j[use]]
        return values, measured | hit

    def _runs(self) -> tuple[np.ndarray, np.ndarray]:
        """First and last time of the bridged run each sample belongs to, (n,) each."""
        run = np.concatenate([[0], np.cumsum(~self.covered)])
        first = np.searchsorted(run, run, side="left")
        last = np.searchsorted(run, run, side="right") - 1
        return self.t[first], self.t[last]

    def _in_run(self, tq: np.ndarray) -> np.ndarray:
        """``tq`` lies on a sample or inside a bridged segment."""
        k = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, self.n - 1)
        on_sample = np.abs(self.t[k] - tq) <= _EPS
        inside = (tq >= self.t[0]) & (k < self.n - 1) & self.covered[np.minimum(k, self.n - 2)]
        return on_sample | inside

    def _symmetric_half_width(self, tq: np.ndarray, half: float) -> np.ndarray:
        """Half-width per key: ``half``, or less so that the window stays inside the key's run."""
        start, end = self._runs()
        k = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, self.n - 1)
        room = np.minimum(tq - start[k], end[k] - tq)
        return np.where(self._in_run(tq), np.clip(room, 0.0, half), half)

    def _exact_hits_in(self, tq: np.ndarray, half: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        a = np.searchsorted(self.t, tq - half, side="left")
        b = np.searchsorted(self.t, tq + half, side="left")
        return b > a, np.clip(a, 0, self.n - 1)

    def hold(self, tq: np.ndarray) -> np.ndarray:
        """Last sample at or before ``tq`` (the first sample before the start)."""
        j = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, self.n - 1)
        return self.x[j]

    def long_gaps(self) -> list[tuple[float, float]]:
        idx = np.flatnonzero(~self.covered)
        return [(float(self.t[k]), float(self.t[k + 1])) for k in idx]


def _window(time_s: np.ndarray, grid: OutputGrid, mode: str) -> float:
    if mode == "none":
        return 0.0
    if mode == "box":
        return grid.interval_s
    dt = np.diff(np.unique(time_s))
    source_interval = float(np.median(dt)) if dt.size else math.inf
    return grid.interval_s if source_interval < 0.999 * grid.interval_s else 0.0


def _groups(valid: np.ndarray) -> Iterable[tuple[np.ndarray, np.ndarray]]:
    """Columns sharing one validity mask, so that each group is resampled in one vectorised pass."""
    seen: dict[bytes, list[int]] = {}
    for c in range(valid.shape[1]):
        seen.setdefault(np.packbits(valid[:, c]).tobytes(), []).append(c)
    for cols in seen.values():
        yield np.array(cols), valid[:, cols[0]]


def _gap_reports(name: str, samples: _Samples | None, time_s: np.ndarray, grid_t: np.ndarray,
                 measured: np.ndarray) -> list[GapReport]:
    spans = []
    t0, t1 = float(time_s.min()), float(time_s.max())
    if samples is None:
        spans.append((t0, t1))
    else:
        if samples.t[0] > t0:
            spans.append((t0, float(samples.t[0])))
        spans.extend(samples.long_gaps())
        if samples.t[-1] < t1:
            spans.append((float(samples.t[-1]), t1))
    reports = []
    for a, b in spans:
        inside = (grid_t > a) & (grid_t < b) & ~measured
        reports.append(GapReport(name, a, b, int(inside.sum())))
    return reports


def resample_scalars(time_s: np.ndarray, values: np.ndarray, grid: OutputGrid,
                     valid: np.ndarray | None = None,
                     options: ResampleOptions | None = None, name: str = "channel"
                     ) -> tuple[np.ndarray, np.ndarray, list[GapReport]]:
    """Resample scalar channels onto ``grid``.

    Parameters
    ----------
    time_s : (T,) float array
        Source timestamps (any order; duplicates are averaged).
    values : (T,) or (T, C) float array
        NaN where lost.
    grid : OutputGrid
    valid : (T,) or (T, C) bool array, optional
        Default: finite values.
    options : ResampleOptions, optional
    name : str
        Channel name for the gap reports.

    Returns
    -------
    out : (F,) or (F, C) float array
        NaN where ``long_gaps == "none"`` leaves no key.
    measured : (F,) or (F, C) bool array
        Interpolated or bridged from real samples (not held).
    gaps : list of GapReport
        One per long gap and per channel group.
    """
    options = options or ResampleOptions()
    t = np.asarray(time_s, dtype=np.float64)
    x = np.asarray(values, dtype=np.float64)
    squeeze = x.ndim == 1
    x = x.reshape(t.size, -1)
    ok = np.isfinite(x) if valid is None else (np.asarray(valid, bool).reshape(t.size, -1) & np.isfinite(x))
    ok = np.broadcast_to(ok, x.shape)
    grid_t = grid.times_s
    width = _window(t, grid, options.filter)
    out = np.full((grid_t.size, x.shape[1]), np.nan)
    measured = np.zeros((grid_t.size, x.shape[1]), bool)
    gaps: list[GapReport] = []
    for cols, mask in _groups(ok):
        label = name if x.shape[1] == 1 else f"{name}[{','.join(map(str, cols))}]"
        if not mask.any():
            gaps += _gap_reports(label, None, t, grid_t, measured[:, cols[0]])
            continue
        every = cols.size == x.shape[1]
        samples = _Samples(t[mask], x[mask] if every else x[np.ix_(mask, cols)], options.max_gap_s)
        if options.smoothing is not None:
            samples.x = one_euro(samples.t, samples.x, options.smoothing, breaks=~samples.covered)
        if width > 0:
            v, m = samples.box(grid_t, width, options.method)
        else:
            v, m = samples.point(grid_t, options.method)
        if not m.all():
            v[~m] = samples.hold(grid_t[~m]) if options.long_gaps == "hold" else np.nan
        if every:
            out, measured[:] = v, m[:, None]
        else:
            out[:, cols] = v
            measured[:, cols] = m[:, None]
        gaps += _gap_reports(label, samples, t, grid_t, m)
    if squeeze:
        return out[:, 0], measured[:, 0], gaps
    return out, measured, gaps


def resample_quats(time_s: np.ndarray, quat_wxyz: np.ndarray, grid: OutputGrid,
                   valid: np.ndarray | None = None,
                   options: ResampleOptions | None = None, name: str = "rotation"
                   ) -> tuple[np.ndarray, np.ndarray, list[GapReport]]:
    """Resample unit quaternions onto ``grid`` on the sphere.

    The signs are made continuous first. Point samples use slerp; averaged windows (downsampling)
    use the normalised mean of the continuous quaternions over the window.

    Parameters
    ----------
    time_s : (T,) float array
    quat_wxyz : (T, 4) float array, NaN rows where lost
    grid : OutputGrid
    valid : (T,) bool array, optional

    Returns
    -------
    out : (F, 4) unit quaternions (NaN rows where no key)
    measured : (F,) bool array
    gaps : list of GapReport
    """
    options = options or ResampleOptions()
    t = np.asarray(time_s, dtype=np.float64)
    q = np.asarray(quat_wxyz, dtype=np.float64)
    ok = np.isfinite(q).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    grid_t = grid.times_s
    out = np.full((grid_t.size, 4), np.nan)
    if not ok.any():
        return out, np.zeros(grid_t.size, bool), _gap_reports(name, None, t, grid_t,
                                                              np.zeros(grid_t.size, bool))
    order = np.argsort(t[ok], kind="stable")
    qc = quat_make_continuous(q[ok][order])
    samples = _Samples(t[ok][order], qc, options.max_gap_s)
    samples.x = quat_normalize(samples.x)   # merged duplicates
    if options.smoothing is not None:
        samples.x = quat_normalize(one_euro(samples.t, samples.x, options.smoothing, breaks=~samples.covered))
    width = _window(t, grid, options.filter)
    if width > 0:
        v, m = samples.box(grid_t, width, "linear")
        v = quat_normalize(v)
    elif samples.n == 1:
        v, m = samples.point(grid_t, "linear")
    else:
        i, s = samples._segment(grid_t)
        v = quat_slerp(samples.x[i], samples.x[i + 1], s)
        inside = (grid_t >= samples.t[0]) & (grid_t <= samples.t[-1])
        hit, j = samples._exact_hits(grid_t)
        v[hit] = samples.x[j[hit]]
        m = (inside & samples.covered[i]) | hit
    held = samples.hold(grid_t) if options.long_gaps == "hold" else np.nan
    out = np.where(m[:, None], v, held)
    return out, m, _gap_reports(name, samples, t, grid_t, m)


def resample_flags(time_s: np.ndarray, flags: np.ndarray, grid: OutputGrid, valid: np.ndarray | None = None,
                   options: ResampleOptions | None = None) -> np.ndarray:
    """Resample booleans (blinks): true if any source frame in the output frame's interval is true.

    Parameters
    ----------
    time_s : (T,) float array
    flags : (T,) bool array
    grid : OutputGrid
    valid : (T,) bool array, optional
        Frames whose flag is unknown; they never set a flag.

    Returns
    -------
    (F,) bool array
    """
    options = options or ResampleOptions()
    t = np.asarray(time_s, dtype=np.float64)
    f = np.asarray(flags, bool)
    if valid is not None:
        f = f & np.asarray(valid, bool)
    order = np.argsort(t, kind="stable")
    t, f = t[order], f[order]
    grid_t = grid.times_s
    half = grid.interval_s / 2
    # The frames' intervals [t_k - h/2, t_k + h/2) from one list of edges, so that they tile time to
    # the last bit: a source frame on an edge belongs to the later frame, never to neither.
    edges = np.searchsorted(t, np.append(grid_t - half, grid_t[-1:] + half), side="left")
    # The take's own ends: a grid covering the take ends at or before its last source frame, up to an
    # output frame early, so the frames after the last key's interval (and any before the first's)
    # belong to the end frames: a blink in a take's last moments is not lost.
    if t.size and t[0] >= grid_t[0] - grid.interval_s:
        edges[0] = 0
    if t.size and t[-1] < grid_t[-1] + grid.interval_s:
        edges[-1] = t.size
    a, b = edges[:-1], edges[1:]
    counts = np.concatenate([[0], np.cumsum(f)])
    out = (counts[b] - counts[a]) > 0
    empty = b == a
    if empty.any():
        # No source frame in the interval (upsampling): the nearest one, if within half a max gap.
        j = np.clip(np.searchsorted(t, grid_t[empty]), 1, t.size - 1) if t.size > 1 else np.zeros(empty.sum(),
                                                                                                  int)
        if t.size > 1:
            j = np.where(np.abs(t[j - 1] - grid_t[empty]) <= np.abs(t[j] - grid_t[empty]), j - 1, j)
        near = np.abs(t[j] - grid_t[empty]) <= max(options.max_gap_s / 2, half)
        out[empty] = f[j] & near
    return out


# --------------------------------------------------------------------------------------------------
# Smoothing.

def one_euro(time_s: np.ndarray, values: np.ndarray, smoothing: Smoothing,
             breaks: np.ndarray | None = None) -> np.ndarray:
    """One-Euro filter over irregular timestamps, optionally zero-phase.

    Parameters
    ----------
    time_s : (T,) strictly increasing float array
    values : (T, C) float array
    smoothing : Smoothing
    breaks : (T-1,) bool array, optional
        Intervals across which the filter restarts (long gaps).

    Returns
    -------
    (T, C) float array
    """
    x = np.asarray(values, dtype=np.float64)
    t = np.asarray(time_s, dtype=np.float64)
    out = _one_euro_pass(t, x, smoothing, breaks)
    if smoothing.zero_phase:
        back = _one_euro_pass(-t[::-1], out[::-1], smoothing, None if breaks is None else breaks[::-1])
        out = back[::-1]
    return out


def _one_euro_pass(t, x, sm: Smoothing, breaks) -> np.ndarray:
    def alpha(cutoff, dt):
        tau = 1.0 / (2 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / dt)

    out = np.empty_like(x)
    if x.shape[0] == 0:
        return out
    prev = x[0].copy()
    dprev = np.zeros(x.shape[1])
    out[0] = prev
    for k in range(1, x.shape[0]):
        dt = t[k] - t[k - 1]
        if breaks is not None and breaks[k - 1]:
            prev, dprev = x[k].copy(), np.zeros(x.shape[1])
            out[k] = prev
            continue
        dx = (x[k] - prev) / dt
        dprev = dprev + alpha(sm.d_cutoff_hz, dt) * (dx - dprev)
        cutoff = sm.min_cutoff_hz + sm.beta * np.abs(dprev)
        prev = prev + alpha(cutoff, dt) * (x[k] - prev)
        out[k] = prev
    return out


# --------------------------------------------------------------------------------------------------
# A whole take.

@dataclass(frozen=True, slots=True)
class ResampledTake:
    """Every channel of a take on one output grid. Arrays have F rows (``grid.frame_count``).

    Attributes
    ----------
    grid : OutputGrid
    head_quat_wxyz : (F, 4) or None
        Head rotation in the camera frame, resampled (absolute; see :func:`relative_rotation`).
    head_measured : (F,) bool or None
    head_translation_m : (F, 3) or None
    head_precision : (F, 3, 3) or None
        Each key's rotation precision (the take's ``head.rotation_precision``, resampled alike).
    markers_xy_px : (F, N, 2) or None
    markers_measured : (F, N) bool or None
    marker_names : tuple of str
    pupil_left_px, pupil_right_px, gaze_left_deg, gaze_right_deg : (F, 2) or None
    blink : (F,) bool or None
    gaps : tuple of GapReport
    """

    grid: OutputGrid
    head_quat_wxyz: np.ndarray | None = None
    head_measured: np.ndarray | None = None
    head_translation_m: np.ndarray | None = None
    head_precision: np.ndarray | None = None
    markers_xy_px: np.ndarray | None = None
    markers_measured: np.ndarray | None = None
    marker_names: tuple[str, ...] = ()
    pupil_left_px: np.ndarray | None = None
    pupil_right_px: np.ndarray | None = None
    gaze_left_deg: np.ndarray | None = None
    gaze_right_deg: np.ndarray | None = None
    blink: np.ndarray | None = None
    gaps: tuple[GapReport, ...] = field(default_factory=tuple)

    @property
    def times_s(self) -> np.ndarray:
        return self.grid.times_s


def resample_take(take, fps: Fraction | int | str, start_s: float | None = None,
                  options: ResampleOptions | None = None) -> ResampledTake:
    """Resample every tracked channel of ``take`` onto ``fps``.

    Parameters
    ----------
    take : mocap2anim.take.Take
    fps : rational frame rate (``Fraction(24000, 1001)``, ``24``, ``"30000/1001"``)
    start_s : float, optional
        Time of output frame 0; default the take's first timestamp.
    options : ResampleOptions, optional

    Returns
    -------
    ResampledTake
    """
    from .take import parse_fps

    try:
        rate = parse_fps(fps)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    options = options or ResampleOptions()
    t = take.time_s
    grid = OutputGrid.covering(t, rate, start_s)
    gaps: list[GapReport] = []
    kw: dict = {}
    if take.head is not None:
        h = take.head
        q, m, g = resample_quats(t, h.quat_wxyz, grid, h.valid, options, name="head.rotation")
        kw.update(head_quat_wxyz=q, head_measured=m)
        gaps += g
        if h.translation_m is not None:
            tr, _, _ = resample_scalars(t, h.translation_m, grid, h.valid[:, None], options,
                                        name="head.translation")
            kw["head_translation_m"] = tr
        if h.rotation_precision is not None:
            # Each key's precision is its window's (the same interpolant, averaged): it only weighs the
            # keys against one another.
            pr, _, _ = resample_scalars(t, h.rotation_precision.reshape(len(t), 9), grid, h.valid[:, None],
                                        options, name="head.rotation_precision")
            kw["head_precision"] = pr.reshape(-1, 3, 3)
    if take.markers is not None:
        mk = take.markers
        T, N = mk.visible.shape
        xy, m, g = resample_scalars(t, mk.xy_px.reshape(T, 2 * N), grid, np.repeat(mk.visible, 2, axis=1),
                                    options, name="markers")
        kw.update(markers_xy_px=xy.reshape(-1, N, 2), markers_measured=m[:, ::2], marker_names=mk.names)
        gaps += [GapReport(_marker_label(r.channel, mk.names), r.start_s, r.end_s, r.output_frames)
                 for r in g]
    if take.pupils is not None:
        p = take.pupils
        for attr, src, label in (("pupil_left_px", p.left_px, "pupils.left"),
                                 ("pupil_right_px", p.right_px, "pupils.right"),
                                 ("gaze_left_deg", p.gaze_left_deg, "gaze.left"),
                                 ("gaze_right_deg", p.gaze_right_deg, "gaze.right")):
            v, _, g = resample_scalars(t, src, grid, None, options, name=label)
            kw[attr] = v
            gaps += g
        kw["blink"] = resample_flags(t, p.blink, grid, None, options)
    return ResampledTake(grid=grid, gaps=tuple(gaps), **kw)


def _marker_label(channel: str, names: tuple[str, ...]) -> str:
    if "[" not in channel:
        return channel
    cols = [int(c) for c in channel[channel.index("[") + 1:-1].split(",")]
    return "markers " + ", ".join(dict.fromkeys(names[c // 2] for c in cols))
