"""Marker candidates: every component in a range, scored by how much it looks like a marker.

Real footage has skin, brick, wood, orange fur and red cups in the markers' hue band. Instead of
"the m largest components" (the seed's rule), every component whose area is plausible becomes a
candidate with the measurements a chooser needs: a sub-pixel centroid, its radius, its roundness
(elongation and fill of the ellipse of its second moments), and how vivid it is against its own
surround (fluorescent paint and retro-reflectors are brighter and more saturated than what is
around them). Which candidates are the markers is then decided by geometry (the rig, the layout),
not here.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .segment import KERNEL, MarkerRange, opened_components, range_mask

__all__ = ["Candidates", "find_candidates", "find_candidate_near", "find_circle_near"]


@dataclass(frozen=True, slots=True)
class Candidates:
    """K candidate blobs in one image, best score first.

    Attributes
    ----------
    xy_px : (K, 2) float array
        Centroid weighted by in-range saturation (colour, uv) or brightness (intensity) over the blob
        and a one-pixel rim, so that a shaded side counts as much as the lit one.
    area_px : (K,) int array
        The blob's pixels in the range.
    radius_px : (K,) float array
        The marker's radius: where the picture's vividness falls most steeply around the centroid
        (:func:`edge_radii`), not the blob's ``sqrt(area / pi)``, which is not the marker's size where
        the range holds only part of it (its shaded side, its core on a surface of its own hue, a
        blurred streak) or more (merged with that surface). On the rendered rig scenes the blob's is
        3-23 % off (median per condition), the edge's 1-6 %.
    roundness : (K,) float array in [0, 1]
        Minor/major axis ratio times the fill of the moment ellipse (1 for a disc, ~0.5 for two
        touching discs, low for ragged clutter).
    vividness : (K,) float array in [0, 1]
        Mean saturation x value inside (colour, uv) or mean value (intensity), over 255**2 or 255.
    contrast : (K,) float array
        Vividness inside minus the median vividness of a ring around the blob, in the same unit.
    score : (K,) float array
        ``roundness * (vividness + contrast) / 2``.
    """

    xy_px: np.ndarray
    area_px: np.ndarray
    radius_px: np.ndarray
    roundness: np.ndarray
    vividness: np.ndarray
    contrast: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return int(self.xy_px.shape[0])

    def take(self, idx) -> "Candidates":
        idx = np.asarray(idx, dtype=np.int64)
        return Candidates(*(getattr(self, f)[idx] for f in self.__slots__))

    def joined(self, other: "Candidates") -> "Candidates":
        """These candidates followed by ``other``'s."""
        return Candidates(*(np.concatenate([getattr(self, f), getattr(other, f)]) for f in self.__slots__))

    @classmethod
    def empty(cls) -> "Candidates":
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), np.zeros(0, np.int64), z, z, z, z, z)


def find_candidates(image: np.ndarray, rng: MarkerRange, mode: str, min_area_px: int = 4,
                    max_area_px: int = 5000, hsv: np.ndarray | None = None,
                    roi: tuple[float, float, float, float] | None = None, max_count: int = 24,
                    relative: float = 0.8) -> Candidates:
    """All plausible blobs of one range in ``image`` (or in ``roi``), scored.

    A pixel belongs to a blob when it is in the range and at least ``relative`` times as vivid as
    the most vivid in-range pixel around it (a window a little larger than the largest marker): a
    glowing marker on a duller surface of the same hue (a red cup, skin, brick) is cut out of it
    instead of merging with it, and the floor follows the light.

    Parameters
    ----------
    image : (H, W, 3) uint8 BGR
    rng : MarkerRange
    mode : {"colour", "intensity", "uv"}
    min_area_px, max_area_px : int
        Area bounds after the 3x3 opening.
    hsv : (H, W, 3) uint8, optional
        Precomputed HSV of the whole image.
    roi : (x0, y0, x1, y1), optional
        Search only this window (inclusive bounds); coordinates stay the image's.
    max_count : int
        Keep the best this many.
    relative : float
        The local vividness floor, a fraction of the local maximum (0 turns it off).

    Returns
    -------
    Candidates
    """
    H, W = image.shape[:2]
    x0, y0, x1, y1 = (0, 0, W - 1, H - 1) if roi is None else roi
    x0, y0, x1, y1 = max(0, int(x0)), max(0, int(y0)), min(W - 1, int(x1)), min(H - 1, int(y1))
    if x1 < x0 or y1 < y0:
        return Candidates.empty()
    img = image[y0:y1 + 1, x0:x1 + 1]
    hsv_roi = None if mode == "intensity" else (hsv[y0:y1 + 1, x0:x1 + 1] if hsv is not None
                                               else cv2.cvtColor(img, cv2.COLOR_BGR2HSV))
    plain = cv2.morphologyEx(range_mask(img, rng, mode, hsv_roi), cv2.MORPH_OPEN, KERNEL)
    n, labels, stats = opened_components(plain)
    if n <= 1:
        return Candidates.empty()
    # Most of a cluttered frame can be in the range (crema, skin, a wall): every measurement below is
    # made only on the blobs of a plausible area and their surrounds, never on the whole window.
    vivid_at = _Vividness(img, rng, mode, hsv_roi)
    whole = np.ones(n, bool) if relative <= 0 else _whole_components(stats, max_area_px)
    cores = None if whole.all() else _cut_cores(labels, stats, plain, whole, vivid_at, relative, max_area_px)
    ys, xs, lab = _blob_pixels(labels, stats, whole, cores, n, min_area_px, max_area_px)
    if lab.size == 0:
        return Candidates.empty()
    total_labels = n if cores is None else n + cores.count - 1
    xs_f, ys_f = xs.astype(np.float64), ys.astype(np.float64)
    count = np.bincount(lab, minlength=total_labels).astype(np.float64)

    def total(values):
        return np.bincount(lab, weights=values, minlength=total_labels)

    keep = np.flatnonzero(count)               # only the blobs of a plausible area have pixels listed
    sx, sy = total(xs_f), total(ys_f)
    mx, my = sx / np.maximum(count, 1), sy / np.maximum(count, 1)
    cxx = total(xs_f * xs_f) / np.maximum(count, 1) - mx ** 2 + 1 / 12.0      # +1/12: a pixel's own spread
    cyy = total(ys_f * ys_f) / np.maximum(count, 1) - my ** 2 + 1 / 12.0
    cxy = total(xs_f * ys_f) / np.maximum(count, 1) - mx * my
    roundness = _roundness(count, cxx, cyy, cxy)
    vivid = total(vivid_at.pixels(ys, xs).astype(np.float64)) / np.maximum(count, 1)
    w = vivid_at.weights(ys, xs).astype(np.float64)
    sw = total(w)
    wx, wy = total(w * xs_f), total(w * ys_f)
    cx = np.where(sw > 0, wx / np.maximum(sw, 1e-12), mx)
    cy = np.where(sw > 0, wy / np.maximum(sw, 1e-12), my)
    # The surround only for the likeliest candidates (it costs a patch each).
    first = keep[np.argsort(-(roundness[keep] * vivid[keep]), kind="stable")[:2 * max_count]]
    h_img, w_img = labels.shape
    contrast = np.zeros(total_labels)
    for label in first:
        r = int(np.ceil(np.sqrt(count[label] / np.pi)))
        ring_r = r + max(2, r // 2) + 1
        ax0, ay0 = max(int(mx[label]) - ring_r - r, 0), max(int(my[label]) - ring_r - r, 0)
        ax1, ay1 = min(int(mx[label]) + ring_r + r + 1, w_img), min(int(my[label]) + ring_r + r + 1, h_img)
        own = _own_pixels(labels, cores, n, int(label), ay0, ay1, ax0, ax1)
        rim = cv2.dilate(own.astype(np.uint8), KERNEL)
        ring = cv2.dilate(rim, KERNEL, iterations=max(2, r // 2)).astype(bool) & ~rim.astype(bool)
        # The surround's median: a vivid neighbour on one side (a red disc, a lamp) does not hide
        # a marker; a vivid surface all around (a cup it sits on, or clutter within one) does.
        contrast[label] = vivid[label] - (vivid_at.median(ay0, ay1, ax0, ax1, ring) if ring.any() else 0.0)
    score = roundness * (vivid + np.clip(contrast, 0.0, None)) / 2.0
    order = first[np.argsort(-score[first], kind="stable")[:max_count]]
    centres = np.stack([cx[order], cy[order]], axis=1)
    return Candidates(centres + [x0, y0], count[order].astype(np.int64),
                      edge_radii(vivid_at, centres, np.sqrt(count[order] / np.pi)), roundness[order],
                      vivid[order], contrast[order], score[order])


def _roundness(count, cxx, cyy, cxy):
    """Minor/major axis ratio of the moment ellipse times its fill (see :class:`Candidates`)."""
    tr, det = cxx + cyy, np.maximum(cxx * cyy - cxy ** 2, 1e-12)
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    lo, hi = np.maximum(tr / 2 - disc, 1e-9), np.maximum(tr / 2 + disc, 1e-9)
    fill = count / (4.0 * np.pi * np.sqrt(det))
    return np.sqrt(lo / hi) * np.minimum(fill, 1.0 / np.maximum(fill, 1e-9))


def _vivid_maps(img: np.ndarray, rng: MarkerRange, mode: str, hsv_roi: np.ndarray | None):
    """(vividness, centroid weight) maps of an image patch, float32 (H, W) each (see
    :func:`find_candidates`)."""
    if mode == "intensity":
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        weight = grey.astype(np.float32) / 255.0
        return weight, weight
    hsv_roi = hsv_roi if hsv_roi is not None else cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    s = hsv_roi[..., 1].astype(np.float32)
    v = hsv_roi[..., 2].astype(np.float32)
    return (s * v) / (255.0 * 255.0), _centroid_weight(s, rng)


def _centroid_weight(saturation: np.ndarray, rng: MarkerRange) -> np.ndarray:
    """float32 centroid weight of in-range pixels from their float32 saturation (colour, uv): 0 at
    half the range's floor, 1 at full saturation."""
    return np.clip((saturation - 0.5 * rng.s_min) / max(255.0 - 0.5 * rng.s_min, 1.0), 0.0, 1.0)


#: :func:`find_candidate_near` takes a blob whose vividness stands this far above its ring's...
NEAR_MIN_CONTRAST = 0.03
#: ...no larger than this many expected radii.
NEAR_MAX_SIZE = 1.5


def find_candidate_near(image: np.ndarray, rng: MarkerRange, mode: str, xy_px: np.ndarray, radius_px: float,
                        search_px: float, hsv: np.ndarray | None = None) -> Candidates:
    """The blob of about ``radius_px`` that stands out most from its surround within ``search_px`` of
    ``xy_px``: at most one candidate, found by contrast rather than by the range's floors.

    A followed marker crossing a surface of its own hue and nearly its vividness (a glowing marker on
    crema, on skin, blurred on a red cup) is in the range together with that surface, and the floor of
    :func:`find_candidates` (a fraction of the local maximum) may not cut it out. Knowing where the
    marker should be and how large it is, a centre-surround filter at its size finds it: the in-hue
    vividness, smoothed, averaged over a square well inside the marker, minus the brightest of four
    strips around it (an edge of a vivid surface stands out from one side only). The blob is then the
    connected part around the peak above the level halfway between its peak and that surround, within
    :data:`NEAR_MAX_SIZE` radii, measured as :func:`find_candidates` measures (roundness, vividness,
    contrast).

    Parameters
    ----------
    image : (H, W, 3) uint8 BGR
    rng : MarkerRange
        Its hue band (colour, uv) limits the search; its saturation and value floors are halved.
    mode : {"colour", "intensity", "uv"}
    xy_px : (2,) float array
        Where the marker is expected.
    radius_px : float
        Its expected radius.
    search_px : float
        How far from ``xy_px`` its centre may be.
    hsv : (H, W, 3) uint8, optional
        Precomputed HSV of the whole image.

    Returns
    -------
    Candidates
        One candidate, or none when nothing there stands out by :data:`NEAR_MIN_CONTRAST`.
    """
    H, W = image.shape[:2]
    r = max(float(radius_px), 1.5)
    margin = search_px + 3.0 * r
    x0, y0 = max(int(xy_px[0] - margin), 0), max(int(xy_px[1] - margin), 0)
    x1, y1 = min(int(xy_px[0] + margin) + 1, W), min(int(xy_px[1] + margin) + 1, H)
    if x1 - x0 < 3 or y1 - y0 < 3:
        return Candidates.empty()
    img = image[y0:y1, x0:x1]
    hsv_roi = None if mode == "intensity" else (hsv[y0:y1, x0:x1] if hsv is not None
                                               else cv2.cvtColor(img, cv2.COLOR_BGR2HSV))
    vivid, weight = _vivid_maps(img, rng, mode, hsv_roi)
    loose = MarkerRange(rng.h_min, rng.h_max, rng.s_min // 2, rng.s_max, rng.v_min // 2, rng.v_max)
    vivid = np.where(range_mask(img, loose, mode, hsv_roi) > 0, vivid, 0.0).astype(np.float32)
    # Lightly smoothed: at a quarter radius the shaded rim and a white surface beside the marker bleed into
    # its centre, which then no longer stands out from a surface of its own hue (crema).
    smooth = cv2.GaussianBlur(vivid, (0, 0), max(0.7, r / 6))
    # Centre (a square inside the marker) against the brightest of the four strips around it:
    # a blob stands out from every side, the edge of a vivid surface from one side only.
    ha = max(1, int(round(0.45 * r)))               # the centre: inside the marker's shaded rim
    hr = max(ha + 1, int(round(1.1 * r)))           # the strips: beyond its edge...
    hb = max(hr + 2, int(round(1.9 * r)))           # ...to about twice its radius
    pad = cv2.copyMakeBorder(smooth, hb, hb, hb, hb, cv2.BORDER_REFLECT)
    S = cv2.integral(pad, sdepth=cv2.CV_64F)
    sh, sw = smooth.shape

    def mean(dx0: int, dx1: int, dy0: int, dy1: int) -> np.ndarray:
        ya, yb, xa, xb = hb + dy0, hb + dy1 + 1, hb + dx0, hb + dx1 + 1
        total = (S[yb:yb + sh, xb:xb + sw] - S[ya:ya + sh, xb:xb + sw] - S[yb:yb + sh, xa:xa + sw]
                 + S[ya:ya + sh, xa:xa + sw])
        return total / float((dx1 - dx0 + 1) * (dy1 - dy0 + 1))

    inner = mean(-ha, ha, -ha, ha)
    ring = np.maximum.reduce([mean(-hb, -hr, -ha, ha), mean(hr, hb, -ha, ha),
                              mean(-ha, ha, -hb, -hr), mean(-ha, ha, hr, hb)])
    response = inner - ring
    gy, gx = np.mgrid[y0:y1, x0:x1]
    reach = (gx - xy_px[0]) ** 2 + (gy - xy_px[1]) ** 2 <= search_px ** 2
    if not reach.any():
        return Candidates.empty()
    response = np.where(reach, response, -np.inf)
    py, px = np.unravel_index(int(np.argmax(response)), response.shape)
    if response[py, px] < NEAR_MIN_CONTRAST:
        return Candidates.empty()
    level = 0.5 * (smooth[py, px] + ring[py, px])
    # No wider than a marker half again its expected size: a blob that leaks into the surface around it
    # is then too large (and is refused for its size) rather than centred elsewhere.
    inside = (gx - (px + x0)) ** 2 + (gy - (py + y0)) ** 2 <= (NEAR_MAX_SIZE * r) ** 2
    _, labels = cv2.connectedComponents(((smooth >= level) & inside).astype(np.uint8), connectivity=8)
    own = labels == labels[py, px]
    ys, xs = np.nonzero(own)
    count = float(ys.size)
    xs_f, ys_f = xs.astype(np.float64), ys.astype(np.float64)
    mx, my = xs_f.mean(), ys_f.mean()
    roundness = float(_roundness(count, np.mean((xs_f - mx) ** 2) + 1 / 12.0,
                                 np.mean((ys_f - my) ** 2) + 1 / 12.0, np.mean((xs_f - mx) * (ys_f - my))))
    w = np.clip(vivid[ys, xs] - ring[py, px], 0.0, None) * weight[ys, xs]
    if w.sum() > 0:
        mx, my = float(np.sum(w * xs_f) / w.sum()), float(np.sum(w * ys_f) / w.sum())
    vividness = float(vivid[ys, xs].mean())
    contrast = vividness - float(ring[py, px])
    score = roundness * (vividness + max(contrast, 0.0)) / 2.0
    edge = _edge_radius(image, rng, mode, hsv, (mx + x0, my + y0), float(np.sqrt(count / np.pi)))
    return Candidates(np.array([[mx + x0, my + y0]]), np.array([int(count)]), np.array([edge]),
                      np.array([roundness]), np.array([vividness]), np.array([contrast]), np.array([score]))


#: :func:`find_circle_near` samples a circle at this many angles, tries these radii (times the expected
#: one), and takes a centre whose circle's gradients line up to at least this share (a sphere's outline
#: on the rendered espresso scenes: 0.98-1.0, a sphere wholly inside the crema 0.955-0.985; the best
#: place elsewhere within its radius: 0.95-0.97). Below CIRCLE_SURE_ALIGNMENT only near the expected place
#: (``weak_within_px``, for a caller that knows it well): at 0.965 everywhere, an orange ball's arc over
#: a marker 11 px off it put one frame 3.7 deg off.
CIRCLE_ANGLES, CIRCLE_RADII, CIRCLE_MIN_ALIGNMENT = 32, (0.85, 1.0, 1.15), 0.965
CIRCLE_SURE_ALIGNMENT = 0.975


def find_circle_near(image: np.ndarray, rng: MarkerRange, mode: str, xy_px: np.ndarray, radius_px: float,
                     search_px: float, weak_within_px: float = 0.0) -> Candidates:
    """The round outline of about ``radius_px`` nearest in shape to a circle within ``search_px`` of
    ``xy_px``: at most one candidate, found by its edge rather than by its colour.

    A marker on a surface of its own hue and vividness (a fluorescent sphere on the espresso crema:
    hue, saturation and value within a few levels of it) is in the range together with that surface,
    and stands out from it by neither colour nor contrast (:func:`find_candidate_near` finds 9 of 20
    such markers on the rendered scene of head path 11). Its outline still shows: the sphere's shaded
    rim against the surface around it, and a marker more saturated than the crema. On the grey picture
    and (colour, UV) on its saturation, lightly smoothed, at each place within ``search_px`` and each
    of :data:`CIRCLE_RADII`, the gradients at :data:`CIRCLE_ANGLES` points of the circle are projected
    on its outward normal: the share of their magnitude that points the same way along the normal (1
    for an outline that is all one edge, either way round) is the place's alignment; the best of both
    pictures, to a fraction of a pixel, must reach :data:`CIRCLE_SURE_ALIGNMENT` (the saturation's
    outline finds 24 of path 5's 35 crema markers where the grey's finds 17, none elsewhere), or
    :data:`CIRCLE_MIN_ALIGNMENT` within ``weak_within_px`` of ``xy_px``.

    Parameters
    ----------
    image : (H, W, 3) uint8 BGR, or (H, W) grey
    rng : MarkerRange
        Only for the candidate's vividness and contrast, measured as :func:`find_candidates` does.
    mode : {"colour", "intensity", "uv"}
    xy_px : (2,) float array
        Where the marker is expected.
    radius_px : float
        Its expected radius.
    search_px : float
        How far from ``xy_px`` its centre may be.
    weak_within_px : float
        How far from ``xy_px`` an outline that lines up less than :data:`CIRCLE_SURE_ALIGNMENT` may be
        taken (default 0: nowhere).

    Returns
    -------
    Candidates
        One candidate (its roundness the alignment, its radius the best of :data:`CIRCLE_RADII`), or
        none.
    """
    H, W = image.shape[:2]
    r = max(float(radius_px), 2.0)
    s = int(np.ceil(search_px))
    m = s + int(np.ceil(max(CIRCLE_RADII) * r)) + 2
    cx, cy = int(round(float(xy_px[0]))), int(round(float(xy_px[1])))
    x0, y0 = cx - m, cy - m
    if x0 < 0 or y0 < 0 or cx + m + 1 > W or cy + m + 1 > H:
        return Candidates.empty()
    win = image[y0:cy + m + 1, x0:cx + m + 1]
    channels = [cv2.cvtColor(win, cv2.COLOR_BGR2GRAY) if win.ndim == 3 else win]
    if win.ndim == 3 and mode != "intensity":
        channels.append(cv2.cvtColor(win, cv2.COLOR_BGR2HSV)[..., 1])
    ky, kx = np.mgrid[-s:s + 1, -s:s + 1]
    within = kx ** 2 + ky ** 2 <= float(search_px) ** 2
    best: tuple[float, np.ndarray] | None = None
    for channel in channels:
        for radius, alignment in _circle_alignments(channel, r, m, s, within):
            if best is None or alignment.max() > best[1].max():
                best = (radius, alignment)
    assert best is not None
    radius, alignment = best
    size = 2 * s + 1
    py, px = np.unravel_index(int(np.argmax(alignment)), alignment.shape)
    peak = float(alignment[py, px])
    if peak < CIRCLE_MIN_ALIGNMENT:
        return Candidates.empty()

    dx = _peak_offset(*alignment[py, px - 1:px + 2]) if 0 < px < size - 1 else 0.0
    dy = _peak_offset(*alignment[py - 1:py + 2, px]) if 0 < py < size - 1 else 0.0
    centre = np.array([x0 + m - s + px + dx, y0 + m - s + py + dy])
    if peak < CIRCLE_SURE_ALIGNMENT and np.linalg.norm(centre - xy_px) > weak_within_px:
        return Candidates.empty()
    vivid, contrast = _disc_contrast(image, rng, mode, centre, radius)
    score = peak * (vivid + max(contrast, 0.0)) / 2.0
    return Candidates(centre[None], np.array([int(round(np.pi * radius * radius))]), np.array([radius]),
                      np.array([peak]), np.array([vivid]), np.array([contrast]), np.array([score]))


def _circle_alignments(channel: np.ndarray, r: float, m: int, s: int, within: np.ndarray):
    """For each radius of :data:`CIRCLE_RADII` times ``r``: (that radius, the (2 s + 1, 2 s + 1) alignment
    of a circle of it centred at each place within ``s`` of the middle of ``channel`` ((2 m + 1) square,
    uint8), 0 outside ``within``; see :func:`find_circle_near`)."""
    picture = cv2.GaussianBlur(channel.astype(np.float32), (0, 0), max(0.7, r / 8))
    gx = cv2.Sobel(picture, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(picture, cv2.CV_32F, 0, 1, ksize=3)
    magnitude = cv2.magnitude(gx, gy)
    size = 2 * s + 1
    angles = np.linspace(0.0, 2 * np.pi, CIRCLE_ANGLES, endpoint=False)
    for k in CIRCLE_RADII:
        along = np.zeros((size, size), np.float32)
        total = np.zeros((size, size), np.float32)
        for nx, ny in zip(np.cos(angles), np.sin(angles)):
            oy, ox = m - s + int(round(k * r * ny)), m - s + int(round(k * r * nx))
            along += (gx[oy:oy + size, ox:ox + size] * np.float32(nx)
                      + gy[oy:oy + size, ox:ox + size] * np.float32(ny))
            total += magnitude[oy:oy + size, ox:ox + size]
        yield k * r, np.where(within, np.abs(along) / np.maximum(total, 1e-3), 0.0)


def _peak_offset(a: float, b: float, c: float) -> float:
    """Where the parabola through three equally spaced samples (``b`` the largest) peaks, off the middle
    one, within half a step (0 where they do not curve down)."""
    den = a - 2 * b + c
    return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if den < 0 else 0.0


def _disc_contrast(image: np.ndarray, rng: MarkerRange, mode: str, centre: np.ndarray,
                   radius: float) -> tuple[float, float]:
    """(vividness, contrast) of a disc of ``radius`` about ``centre`` in the units of
    :class:`Candidates`: the mean vividness inside 0.8 of the radius, minus the median of a ring from
    1.3 to 1.9 radii (0, 0 where the ring leaves the picture)."""
    H, W = image.shape[:2]
    reach = int(np.ceil(1.9 * radius)) + 1
    xi, yi = int(round(float(centre[0]))), int(round(float(centre[1])))
    x0, y0, x1, y1 = xi - reach, yi - reach, xi + reach + 1, yi + reach + 1
    if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
        return 0.0, 0.0
    img = image[y0:y1, x0:x1]
    hsv = None if mode == "intensity" else cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    vivid = _Vividness(img, rng, mode, hsv)
    gy, gx = np.mgrid[y0:y1, x0:x1]
    d = np.hypot(gx - centre[0], gy - centre[1])
    inside = d <= 0.8 * radius
    ring = (d >= 1.3 * radius) & (d <= 1.9 * radius)
    if not inside.any() or not ring.any():
        return 0.0, 0.0
    ys, xs = np.nonzero(inside)
    own = float(vivid.pixels(ys, xs).astype(np.float64).mean())
    return own, own - vivid.median(0, y1 - y0, 0, x1 - x0, ring)


#: :func:`edge_radii` keeps a blob's own radius where the fall is more than this many times farther out
#: or nearer in: a speck of the range beside a marker hidden in a surface of its hue has the marker's
#: edge around it, a marker beside a vivid object of a near hue that object's (on the rendered scenes a
#: marker's blob radius is 0.72-1.27 times its edge's, 1st-99th percentile).
EDGE_REACH = 1.8


def edge_radii(vivid: _Vividness, centres: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(K,) the radius at which the vividness (saturation x value, or grey) falls most steeply around
    each centre (K, 2), pixels: the mean vividness in one-pixel rings about the centre, out to 2.5
    blob radii (``radius`` (K,), at least 4 px), and the boundary between the two neighbouring rings
    whose means differ most, to a fraction of a pixel (a parabola through the differences). Where the
    rings are cut by the picture's border, the vividness never falls, or the fall is more than
    :data:`EDGE_REACH` times farther out or nearer in than the blob's radius, the blob's radius is
    kept.

    ``vivid``: a :class:`_Vividness` in the centres' pixels."""
    out = np.array(radius, dtype=np.float64, copy=True)
    for k, ((x, y), r0) in enumerate(zip(centres, radius)):
        window = _edge_window(x, y, float(r0), vivid.shape)
        if window is None:
            continue
        reach, x0, y0, x1, y1 = window
        patch = vivid.numerators(y0, y1, x0, x1).astype(np.float64).ravel()
        ring = _ring_index(reach, x - (x0 + reach), y - (y0 + reach))
        inside = ring < reach
        profile = (np.bincount(ring[inside], weights=patch[inside], minlength=reach)
                   / np.maximum(np.bincount(ring[inside], minlength=reach), 1))
        fall = profile[1:-1] - profile[2:]            # fall[j]: from ring j + 1 to ring j + 2
        j = int(np.argmax(fall))
        if fall[j] <= 0:
            continue
        offset = _peak_offset(fall[j - 1], fall[j], fall[j + 1]) if 0 < j < len(fall) - 1 else 0.0
        edge = j + 2 + offset
        if float(r0) / EDGE_REACH <= edge <= EDGE_REACH * float(r0):
            out[k] = edge
    return out


def _edge_radius(image: np.ndarray, rng: MarkerRange, mode: str, hsv: np.ndarray | None,
                 xy: tuple[float, float], radius: float) -> float:
    """:func:`edge_radii` of one centre ``xy`` in the whole ``image`` (the vividness of a window
    around it alone)."""
    window = _edge_window(xy[0], xy[1], radius, image.shape[:2])
    if window is None:
        return float(radius)
    _, x0, y0, x1, y1 = window
    img = image[y0:y1, x0:x1]
    hsv_roi = None if mode == "intensity" else (hsv[y0:y1, x0:x1] if hsv is not None
                                               else cv2.cvtColor(img, cv2.COLOR_BGR2HSV))
    return float(edge_radii(_Vividness(img, rng, mode, hsv_roi), np.array([[xy[0] - x0, xy[1] - y0]]),
                            np.array([radius]))[0])


def _edge_window(x: float, y: float, radius: float,
                 shape: tuple[int, ...]) -> tuple[int, int, int, int, int] | None:
    """(reach, x0, y0, x1, y1): the square :func:`edge_radii` looks at around (x, y), 2 reach + 1 wide
    about the nearest pixel (reach 2.5 blob radii, at least 4 px, and 3 more), or None where it leaves
    a picture of ``shape`` (H, W)."""
    reach = int(np.ceil(2.5 * max(radius, 4.0))) + 3
    xi, yi = int(round(x)), int(round(y))
    x0, y0, x1, y1 = xi - reach, yi - reach, xi + reach + 1, yi + reach + 1
    if x0 < 0 or y0 < 0 or x1 > shape[1] or y1 > shape[0]:
        return None
    return reach, x0, y0, x1, y1


def _ring_index(reach: int, dx: float, dy: float) -> np.ndarray:
    """((2 reach + 1) ** 2,) int: each pixel's whole distance from a centre (dx, dy) off the middle of
    a square of side 2 reach + 1."""
    g = np.arange(-reach, reach + 1, dtype=np.float64)
    return np.hypot(g[None, :] - dx, g[:, None] - dy).astype(np.int64).ravel()


@lru_cache(maxsize=4)
def _vividness_lut(scale: int) -> np.ndarray:
    """(scale + 1,) float32: the vividness of each numerator (saturation x value, or grey), exactly as
    the float32 division of the whole map gives it."""
    return np.arange(scale + 1, dtype=np.float32) / float(scale)


@lru_cache(maxsize=8)
def _floor_lut(scale: int, relative: float) -> np.ndarray:
    """(scale + 1,) int: for each local maximum's numerator, the least numerator whose vividness is at
    least ``relative`` times the maximum's (float32, as the vividness maps compare)."""
    lut = _vividness_lut(scale)
    return np.searchsorted(lut, relative * lut, side="left").astype(np.int32)


class _Vividness:
    """In-hue vividness of an image patch (saturation x value over 255**2, or grey over 255) and the
    centroid weight (see :class:`Candidates`), computed only where asked: most of a cluttered frame
    can lie in the range, and only the blobs and their surrounds are looked at."""

    def __init__(self, img: np.ndarray, rng: MarkerRange, mode: str, hsv: np.ndarray | None):
        self.intensity = mode == "intensity"
        if self.intensity:
            self.grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
            self.scale = 255
        else:
            assert hsv is not None
            self.hsv, self.scale, self.rng = hsv, 255 * 255, rng
        self.lut = _vividness_lut(self.scale)
        self.shape = img.shape[:2]
        self._all: np.ndarray | None = None

    def numerators(self, y0: int, y1: int, x0: int, x1: int, mask: np.ndarray | None = None) -> np.ndarray:
        """(h, w) uint16 (or uint8 grey) numerators of the vividness in a box; 0 where ``mask`` (uint8
        {0, 255}, the box's shape) is 0."""
        if self.intensity:
            grey = self.grey[y0:y1, x0:x1]
            return grey if mask is None else cv2.bitwise_and(grey, mask)
        _, s, v = cv2.split(self.hsv[y0:y1, x0:x1])
        return cv2.multiply(s if mask is None else cv2.bitwise_and(s, mask), v, dtype=cv2.CV_16U)

    def median(self, y0: int, y1: int, x0: int, x1: int, where: np.ndarray) -> float:
        """The median vividness of a box's pixels ``where`` (bool, the box's shape, not all False), as
        ``np.median`` of their float32 vividness gives it (the numerators sort as their vividness)."""
        if self._all is None:               # the surrounds of many candidates: one map, cut from
            self._all = self.numerators(0, self.shape[0], 0, self.shape[1])
        values = self._all[y0:y1, x0:x1][where]
        k = values.size // 2
        if values.size % 2:
            return float(self.lut[np.partition(values, k)[k]])
        return float(np.mean(self.lut[np.partition(values, (k - 1, k))[k - 1:k + 1]]))

    def pixels(self, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """(K,) float32 vividness at pixels."""
        if self.intensity:
            return self.lut[self.grey[ys, xs]]
        px = self.hsv[ys, xs]
        return self.lut[px[:, 1].astype(np.int32) * px[:, 2]]

    def weights(self, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """(K,) float32 centroid weights at pixels."""
        if self.intensity:
            return self.pixels(ys, xs)
        return _centroid_weight(self.hsv[ys, xs, 1].astype(np.float32), self.rng)


@dataclass(frozen=True, slots=True)
class _Cores:
    """The cores cut out of the broken components, labelled in a box of the search window."""

    labels: np.ndarray          # (h, w) uint16 or int32, 0 outside the cores
    count: int                  # labels in use, background included
    stats: np.ndarray           # (count, 5) cv2 component stats
    x0: int
    y0: int


def _whole_components(stats: np.ndarray, max_area_px: int) -> np.ndarray:
    """(n,) bool: the disc-like components, kept whole (an isolated marker, its shaded side included);
    the others are large or ragged, and their cores are the markers on a same-hue surface."""
    w_, h_, a_ = (stats[:, k].astype(np.float64)
                  for k in (cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT, cv2.CC_STAT_AREA))
    fill = a_ / np.maximum(np.pi / 4 * w_ * h_, 1.0)
    aspect = np.maximum(w_, 1.0) / np.maximum(h_, 1.0)
    whole = (a_ <= max_area_px) & (fill > 0.7) & (fill < 1.3) & (aspect > 0.6) & (aspect < 1.67)
    whole[0] = True
    return whole


def _cut_cores(labels: np.ndarray, stats: np.ndarray, plain: np.ndarray, whole: np.ndarray,
               vivid_at: _Vividness, relative: float, max_area_px: int) -> _Cores:
    """The cores of the components that are not whole: their pixels at least ``relative`` times as vivid
    as the most vivid in-range pixel within a window a little larger than the largest marker, opened
    with :data:`KERNEL`, in the box around those components (widened by the window's half)."""
    size = int(2 * np.ceil(np.sqrt(max_area_px / np.pi)) + 1) | 1
    half = size // 2
    broken = np.flatnonzero(~whole)
    left, top = stats[broken, cv2.CC_STAT_LEFT], stats[broken, cv2.CC_STAT_TOP]
    right, bottom = left + stats[broken, cv2.CC_STAT_WIDTH], top + stats[broken, cv2.CC_STAT_HEIGHT]
    h_img, w_img = labels.shape
    # Even offsets: the component labelling scans pairs of rows, so a box keeps the window's order.
    bx0, by0 = max(int(left.min()) - half, 0) & ~1, max(int(top.min()) - half, 0) & ~1
    bx1, by1 = min(int(right.max()) + half, w_img), min(int(bottom.max()) + half, h_img)
    in_range = vivid_at.numerators(by0, by1, bx0, bx1, mask=plain[by0:by1, bx0:bx1])
    local_max = cv2.dilate(in_range, cv2.getStructuringElement(cv2.MORPH_RECT, (size, size)))
    floor = _floor_lut(vivid_at.scale, float(relative))
    core = (~whole)[labels[by0:by1, bx0:bx1]] & (in_range >= floor[local_max])
    core = cv2.morphologyEx(core.view(np.uint8) * np.uint8(255), cv2.MORPH_OPEN, KERNEL)
    count, core_labels, core_stats = opened_components(core)
    return _Cores(core_labels, count, core_stats, bx0, by0)


def _fits(area: np.ndarray, min_area_px: int, max_area_px: int) -> np.ndarray:
    fits = (area >= min_area_px) & (area <= max_area_px)
    fits[0] = False
    return fits


def _blob_pixels(labels: np.ndarray, stats: np.ndarray, whole: np.ndarray, cores: _Cores | None, n: int,
                 min_area_px: int, max_area_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ys, xs, label) of every pixel of a whole component or a core of a plausible area; a core's
    label is ``n - 1`` plus its own. Each blob's pixels are in raster order."""
    ys: list[np.ndarray] = []
    xs: list[np.ndarray] = []
    lab: list[np.ndarray] = []

    def add(image: np.ndarray, image_stats: np.ndarray, kept: np.ndarray, x0: int, y0: int, offset: int):
        # Blob by blob within its box (a few dozen small boxes, where a lookup over the window's
        # labels costs as much as all of them).
        for k in np.flatnonzero(kept):
            left, top, width, height = (int(v) for v in image_stats[k, :4])
            by, bx = np.nonzero(image[top:top + height, left:left + width] == k)
            ys.append(by + (top + y0))
            xs.append(bx + (left + x0))
            lab.append(np.full(by.size, k + offset, np.int64))

    add(labels, stats, whole & _fits(stats[:, cv2.CC_STAT_AREA], min_area_px, max_area_px), 0, 0, 0)
    if cores is not None:
        add(cores.labels, cores.stats, _fits(cores.stats[:, cv2.CC_STAT_AREA], min_area_px, max_area_px),
            cores.x0, cores.y0, n - 1)
    if not lab:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    return np.concatenate(ys), np.concatenate(xs), np.concatenate(lab)


def _own_pixels(labels: np.ndarray, cores: _Cores | None, n: int, label: int, y0: int, y1: int, x0: int,
                x1: int) -> np.ndarray:
    """(y1 - y0, x1 - x0) bool: the pixels of blob ``label`` (see :func:`_blob_pixels`) in a box."""
    if label < n:
        return labels[y0:y1, x0:x1] == label
    assert cores is not None
    own = np.zeros((y1 - y0, x1 - x0), bool)
    cy0, cy1 = max(y0 - cores.y0, 0), min(y1 - cores.y0, cores.labels.shape[0])
    cx0, cx1 = max(x0 - cores.x0, 0), min(x1 - cores.x0, cores.labels.shape[1])
    if cy1 > cy0 and cx1 > cx0:
        oy, ox = cy0 + cores.y0 - y0, cx0 + cores.x0 - x0
        own[oy:oy + cy1 - cy0, ox:ox + cx1 - cx0] = cores.labels[cy0:cy1, cx0:cx1] == label - (n - 1)
    return own
