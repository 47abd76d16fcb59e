"""Marker segmentation (Schoo 2006, eq. 3.1-3.3): a range mask, a 3x3 erosion and dilation, components.

One pipeline, three modes (the seed's section 3.2); the mode only decides which image the range is
applied to:

- ``colour``: an ordinary colour image; the range is in HSV (OpenCV's 8-bit scale: H 0-179,
  S and V 0-255). A hue range with ``h_min > h_max`` wraps around red (e.g. 170..8).
- ``uv``: fluorescent markers under UV light on a dark image; colour is kept, so HSV as for
  ``colour``, usually with a low V floor since the background is black.
- ``intensity``: the camera-filtered case, a near-binary grey image in which only retro-reflective
  markers are bright; no colour, so the range is on the grey value only (``v_min..v_max``).

For ``m`` markers of one class the ``m`` largest components whose area is within the class's bounds
are returned, as sub-pixel centres (the centroid weighted by the pixel's brightness) with a
confidence; when only ``n < m`` are found the rest are returned as missing (NaN, area 0).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from ..errors import InputError

__all__ = ["MODES", "MarkerRange", "MarkerClass", "Blobs", "range_mask", "segment", "calibrate_ranges",
           "load_marker_classes", "KERNEL"]

MODES = ("colour", "intensity", "uv")
#: Hues (OpenCV's 0-179 scale) of colour names: a class named after a colour is searched near it.
COLOUR_HUES = {"red": 0, "orange": 12, "yellow": 28, "green": 60, "cyan": 90, "blue": 115, "purple": 135,
               "magenta": 150, "pink": 165}
KERNEL = np.ones((3, 3), np.uint8)


@dataclass(frozen=True, slots=True)
class MarkerRange:
    """An HSV range (eq. 3.1) on OpenCV's 8-bit scale; for ``intensity`` only ``v_min..v_max`` counts."""

    h_min: int = 0
    h_max: int = 179
    s_min: int = 0
    s_max: int = 255
    v_min: int = 0
    v_max: int = 255

    def __post_init__(self):
        for name, hi in (("h_min", 179), ("h_max", 179), ("s_min", 255), ("s_max", 255), ("v_min", 255),
                         ("v_max", 255)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v <= hi:
                raise InputError(f"marker range {name} is {v!r}, expected an integer 0..{hi}")
        if self.s_min > self.s_max or self.v_min > self.v_max:
            raise InputError(f"marker range {self.text()}: a minimum is above its maximum")

    def text(self) -> str:
        return (f"H {self.h_min}..{self.h_max} S {self.s_min}..{self.s_max} V {self.v_min}..{self.v_max}")


@dataclass(frozen=True, slots=True)
class MarkerClass:
    """Markers of one colour (or brightness) class.

    Attributes
    ----------
    name : str
    count : int
        Markers of this class expected in the image (``m``).
    range : MarkerRange
    min_area_px, max_area_px : int
        Component area bounds (after erosion and dilation).
    """

    name: str
    count: int
    range: MarkerRange = MarkerRange()
    min_area_px: int = 4
    max_area_px: int = 5000

    def __post_init__(self):
        if self.count < 1:
            raise InputError(f"marker class {self.name!r}: count is {self.count}, expected at least 1")
        if not 0 < self.min_area_px <= self.max_area_px:
            raise InputError(f"marker class {self.name!r}: area bounds "
                             f"{self.min_area_px}..{self.max_area_px} are not increasing positive numbers")


@dataclass(frozen=True, slots=True)
class Blobs:
    """Markers of one class found in one image (m rows; missing rows are NaN with area 0).

    Attributes
    ----------
    xy_px : (m, 2) float array
    area_px : (m,) int array
    confidence : (m,) float array in [0, 1]
        How marker-like (round) the component is: its fill of the ellipse inscribed in its bounding
        box. 0 for missing.
    """

    xy_px: np.ndarray
    area_px: np.ndarray
    confidence: np.ndarray

    @property
    def found(self) -> np.ndarray:
        return self.area_px > 0


def range_mask(image: np.ndarray, rng: MarkerRange, mode: str, hsv: np.ndarray | None = None) -> np.ndarray:
    """Eq. 3.1: the binary mask (H, W) uint8 {0, 255} of pixels inside the range.

    Parameters
    ----------
    image : (H, W, 3) uint8 BGR, or (H, W) grey for ``intensity``
    rng : MarkerRange
    mode : {"colour", "intensity", "uv"}
    hsv : (H, W, 3) uint8, optional
        The image in HSV, when already converted (several classes share one conversion).
    """
    if mode not in MODES:
        raise InputError(f"--marker-mode is {mode!r}, expected one of {', '.join(MODES)}")
    if mode == "intensity":
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        return cv2.inRange(grey, rng.v_min, rng.v_max)
    if hsv is None:
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    if rng.h_min <= rng.h_max:
        return cv2.inRange(hsv, (rng.h_min, rng.s_min, rng.v_min), (rng.h_max, rng.s_max, rng.v_max))
    # A hue range that wraps around red: two ranges.
    low = cv2.inRange(hsv, (0, rng.s_min, rng.v_min), (rng.h_max, rng.s_max, rng.v_max))
    high = cv2.inRange(hsv, (rng.h_min, rng.s_min, rng.v_min), (179, rng.s_max, rng.v_max))
    return cv2.bitwise_or(low, high)


def opened_components(mask: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """``cv2.connectedComponentsWithStats(mask, connectivity=8)`` of a mask opened with :data:`KERNEL`:
    (n, labels (H, W), stats (n, 5)), the same components and labels, with 16-bit labels where they
    fit (twice as fast on a sparse mask: the labels are most of what it writes). After a 3x3 opening
    every component holds a 3x3 square and is a pixel apart from the next, so at most one per 4x4
    pixels."""
    h, w = mask.shape[:2]
    fits = (h + 1) * (w + 1) // 16 + 1 < 2 ** 16
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        mask, 8, cv2.CV_16U if fits else cv2.CV_32S, cv2.CCL_DEFAULT)
    return n, labels, stats


def segment(image: np.ndarray, cls: MarkerClass, mode: str, hsv: np.ndarray | None = None,
            weight: np.ndarray | None = None) -> Blobs:
    """Find the ``cls.count`` markers of one class: mask, 3x3 erosion then dilation, components.

    Parameters
    ----------
    image : (H, W, 3) uint8 BGR (or (H, W) grey for ``intensity``)
    cls : MarkerClass
    mode : {"colour", "intensity", "uv"}
    hsv, weight : optional precomputed HSV image and (H, W) brightness used to weight the centroids

    Returns
    -------
    Blobs
    """
    mask = range_mask(image, cls.range, mode, hsv)
    # eq. 3.2 then 3.3: an opening removes components thinner than 3 px and restores the others.
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, KERNEL)
    n, labels, stats = opened_components(mask)
    m = cls.count
    xy = np.full((m, 2), np.nan)
    area = np.zeros(m, np.int64)
    conf = np.zeros(m)
    if n <= 1:
        return Blobs(xy, area, conf)
    areas = stats[1:, cv2.CC_STAT_AREA]
    ok = np.flatnonzero((areas >= cls.min_area_px) & (areas <= cls.max_area_px)) + 1
    if ok.size == 0:
        return Blobs(xy, area, conf)
    chosen = ok[np.argsort(-stats[ok, cv2.CC_STAT_AREA], kind="stable")[:m]]
    if weight is None:
        weight = _brightness(image, mode, hsv)
    for k, label in enumerate(chosen):
        x0, y0, w, h, a = stats[label]
        patch = (labels[y0:y0 + h, x0:x0 + w] == label) * weight[y0:y0 + h, x0:x0 + w].astype(np.float64)
        total = patch.sum()
        if total <= 0:
            patch = (labels[y0:y0 + h, x0:x0 + w] == label).astype(np.float64)
            total = patch.sum()
        xy[k] = (x0 + patch.sum(axis=0) @ np.arange(w) / total,
                 y0 + patch.sum(axis=1) @ np.arange(h) / total)
        area[k] = a
        fill = a / (np.pi / 4 * w * h)     # 1 for a disc, lower for ragged or elongated blobs
        conf[k] = float(np.clip(min(fill, 1 / fill), 0, 1))
    return Blobs(xy, area, conf)


def _brightness(image: np.ndarray, mode: str, hsv: np.ndarray | None) -> np.ndarray:
    if image.ndim == 2:
        return image
    if mode == "intensity":
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return hsv[..., 2] if hsv is not None else image.max(axis=2)


# --------------------------------------------------------------------------------------------------
# Calibration: by hand (a JSON file or the command line) or automatic from the first frames.

def load_marker_classes(path: str | os.PathLike) -> list[MarkerClass]:
    """Read marker classes from JSON: ``{"classes": [{"name", "count", "range": {h_min...}, ...}]}``."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"marker range file {str(path)!r} does not exist")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        classes = doc["classes"]
        return [MarkerClass(name=str(c["name"]), count=int(c["count"]),
                            range=MarkerRange(**c.get("range", {})),
                            min_area_px=int(c.get("min_area_px", 4)),
                            max_area_px=int(c.get("max_area_px", 5000)))
                for c in classes]
    except json.JSONDecodeError as exc:
        raise InputError(f"marker range file {str(path)!r} is not valid JSON ({exc})") from None
    except (KeyError, TypeError) as exc:
        raise InputError(f"marker range file {str(path)!r}: missing or bad field {exc}") from None


def calibrate_ranges(frames: Iterable[np.ndarray], counts: dict[str, int], mode: str,
                     max_area_px: int = 5000) -> list[MarkerClass]:
    """Find each class's range from the first frames, given how many markers of each class to expect.

    ``colour`` / ``uv``: narrow hue bands are scanned; each class gets the band that shows the
    class's number of round, saturated blobs in most frames (clutter comes and goes, in other numbers
    and shapes), and its range is those blobs' hue spread plus a margin, with S and V floors below
    their palest, darkest pixels. A class named after a colour (``"orange"``, see
    :data:`COLOUR_HUES`) is only searched near that hue, which keeps static clutter of another colour
    from being taken for markers. ``intensity``: the grey threshold is the middle of the widest band
    of grey levels at which the frames show the expected number of bright blobs.

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 BGR images (e.g. the first 10)
    counts : {class name: markers expected}, e.g. ``{"orange": 3}``
    mode : {"colour", "intensity", "uv"}

    Returns
    -------
    list of MarkerClass, in the order of ``counts``

    Raises
    ------
    InputError
        The frames do not show that many separable marker groups.
    """
    frames = list(frames)
    if not frames:
        raise InputError("marker calibration needs at least one frame")
    names = list(counts)
    if mode == "intensity":
        # The threshold sits in the middle of the widest band of grey levels at which the frames show
        # the expected number of round bright blobs: below it the skin joins in, above it the
        # markers break up.
        want = sum(counts.values())
        greys = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) if f.ndim == 3 else f for f in frames]
        levels = np.arange(250, 10, -4)
        steady: list[bool] = []
        for level in levels:
            counted = []
            for g in greys:
                mask = cv2.morphologyEx(cv2.inRange(g, int(level), 255), cv2.MORPH_OPEN, KERNEL)
                n, _, stats = opened_components(mask)
                area = stats[1:, cv2.CC_STAT_AREA]
                counted.append(int(np.sum((area >= 4) & (area <= max_area_px))))
            steady.append(bool(np.mean(np.array(counted) == want) >= 0.8))
        good = np.array(steady)
        if not good.any():
            raise InputError(f"marker calibration found no grey level with {want} bright blobs in most of "
                             f"{len(frames)} frames; set the range by hand")
        runs: list[tuple[int, int, int]] = []
        start: int | None = None
        for i, g in enumerate(list(good) + [False]):
            if g and start is None:
                start = i
            if not g and start is not None:
                runs.append((i - start, start, i - 1))
                start = None
        _, a, b = max(runs)
        rng = MarkerRange(v_min=int(round((levels[a] + levels[b]) / 2)))
        return [MarkerClass(n, counts[n], rng, max_area_px=max_area_px) for n in names]
    # Markers are round, saturated blobs of one hue band that show, at least the class's number of
    # them, in (nearly) every frame. Bands are scanned one at a time so that a marker touching a
    # saturated object of another hue stays a blob of its own; within a band the most saturated and
    # brightest blobs are the markers (fluorescent paint against dull clutter of the same hue).
    s_floor, v_floor = 90, (60 if mode == "colour" else 40)
    hsvs = [cv2.cvtColor(f, cv2.COLOR_BGR2HSV) for f in frames]
    band_cache: dict[int, list[list[tuple[float, int, np.ndarray]]]] = {}

    def band(centre: int) -> list[list[tuple[float, int, np.ndarray]]]:
        """Per frame: the round blobs of the hue band around ``centre``, (vividness, area, pixels)."""
        if centre not in band_cache:
            rng = MarkerRange(h_min=(centre - 4) % 180, h_max=(centre + 4) % 180, s_min=s_floor,
                              v_min=v_floor)
            per_frame = []
            for f, hsv in zip(frames, hsvs):
                mask = cv2.morphologyEx(range_mask(f, rng, mode, hsv), cv2.MORPH_OPEN, KERNEL)
                n, labels, stats = opened_components(mask)
                x0, y0, w, h, area = (stats[1:, k] for k in range(5))
                fill = area / (np.pi / 4 * w * h)
                round_ = (area >= 4) & (area <= max_area_px) & (np.minimum(fill, 1 / fill) > 0.75)
                blobs = []
                for i in np.flatnonzero(round_):
                    box = (slice(y0[i], y0[i] + h[i]), slice(x0[i], x0[i] + w[i]))
                    px = hsv[box][labels[box] == i + 1]
                    blobs.append((float(np.mean(px[:, 1]) * np.mean(px[:, 2])), int(area[i]), px))
                per_frame.append(blobs)
            band_cache[centre] = per_frame
        return band_cache[centre]

    classes: list[MarkerClass] = []
    taken: list[float] = []
    for name in names:
        want = counts[name]
        prior = COLOUR_HUES.get(name.lower())
        best = None
        # A named colour is looked for near its hue only (the bands are scanned when first needed).
        for centre in range(0, 180, 2):
            if any(abs(_hue_diff(centre, t)) <= 12 for t in taken):
                continue
            if prior is not None and abs(_hue_diff(centre, prior)) > 8:
                continue
            per_frame = band(centre)
            chosen = [sorted(b, key=lambda x: -x[0])[:want] for b in per_frame]
            exact = float(np.mean([len(b) == want for b in per_frame]))
            score = float(np.mean([len(c) == want for c in chosen]))
            vivid = float(np.mean([x[0] for c in chosen for x in c])) if any(chosen) else 0.0
            if best is None or (score, exact, vivid) > best[0]:
                best = ((score, exact, vivid), centre, chosen)
        if best is None or best[0][0] < 0.5:
            raise InputError(f"marker calibration found no colour with {want} round blobs in most of "
                             f"{len(frames)} frames for class {name!r}; set the ranges by hand")
        taken.append(best[1])
        markers = [x for c in best[2] for x in c]
        px = np.concatenate([x[2] for x in markers])
        areas = np.array([x[1] for x in markers])
        hue = _circular_median(px[:, 0])
        half = int(np.ceil(_hue_spread(px[:, 0], hue))) + 5
        rng = MarkerRange(h_min=int((hue - half) % 180), h_max=int((hue + half) % 180),
                          s_min=int(max(40, 0.8 * np.percentile(px[:, 1], 1))),
                          v_min=int(max(30, 0.8 * np.percentile(px[:, 2], 1))))
        classes.append(MarkerClass(name, want, rng, min_area_px=int(max(4, 0.3 * areas.min())),
                                   max_area_px=int(min(max_area_px, 3 * areas.max()))))
    return classes


def _hue_diff(h: np.ndarray | float, centre: float) -> np.ndarray:
    return (np.asarray(h, float) - centre + 90) % 180 - 90


def _circular_median(h: np.ndarray) -> float:
    h = np.asarray(h, float)
    angle = np.angle(np.mean(np.exp(1j * h * np.pi / 90)))
    mean = (angle * 90 / np.pi) % 180
    return float((mean + np.median(_hue_diff(h, mean))) % 180)


def _hue_spread(h: np.ndarray, centre: float) -> float:
    return float(np.percentile(np.abs(_hue_diff(h, centre)), 90))
