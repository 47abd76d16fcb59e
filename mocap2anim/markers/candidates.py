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

import cv2
import numpy as np

from .segment import KERNEL, MarkerRange, opened_components, range_mask

__all__ = ["Candidates", "find_candidates", "find_candidate_near"]


@dataclass(frozen=True, slots=True)
class Candidates:
    """K candidate blobs in one image, best score first.

    Attributes
    ----------
    xy_px : (K, 2) float array
        Centroid weighted by in-range saturation (colour, uv) or brightness (intensity) over the blob
        and a one-pixel rim, so that a shaded side counts as much as the lit one.
    area_px : (K,) int array
    radius_px : (K,) float array
        ``sqrt(area / pi)``.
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
    vivid_map, weight = _vivid_maps(img, rng, mode, hsv_roi)
    plain = cv2.morphologyEx(range_mask(img, rng, mode, hsv_roi), cv2.MORPH_OPEN, KERNEL)
    n, labels, stats = opened_components(plain)
    if n <= 1:
        return Candidates.empty()
    if relative > 0:
        labels, n = _cut_cores(labels, n, stats, plain, vivid_map, relative, max_area_px)
    # Per-component sums in one pass over the labelled pixels (no Python loop over components).
    ys, xs = np.nonzero(labels)
    lab = labels[ys, xs]
    xs_f, ys_f = xs.astype(np.float64), ys.astype(np.float64)
    count = np.bincount(lab, minlength=n).astype(np.float64)

    def total(values):
        return np.bincount(lab, weights=values, minlength=n)

    keep = np.flatnonzero((count >= min_area_px) & (count <= max_area_px))
    keep = keep[keep > 0]
    if keep.size == 0:
        return Candidates.empty()
    sx, sy = total(xs_f), total(ys_f)
    mx, my = sx / np.maximum(count, 1), sy / np.maximum(count, 1)
    cxx = total(xs_f * xs_f) / np.maximum(count, 1) - mx ** 2 + 1 / 12.0      # +1/12: a pixel's own spread
    cyy = total(ys_f * ys_f) / np.maximum(count, 1) - my ** 2 + 1 / 12.0
    cxy = total(xs_f * ys_f) / np.maximum(count, 1) - mx * my
    roundness = _roundness(count, cxx, cyy, cxy)
    vivid = total(vivid_map[ys, xs].astype(np.float64)) / np.maximum(count, 1)
    w = weight[ys, xs].astype(np.float64)
    sw = total(w)
    wx, wy = total(w * xs_f), total(w * ys_f)
    cx = np.where(sw > 0, wx / np.maximum(sw, 1e-12), mx)
    cy = np.where(sw > 0, wy / np.maximum(sw, 1e-12), my)
    # The surround only for the likeliest candidates (it costs a patch each).
    first = keep[np.argsort(-(roundness[keep] * vivid[keep]), kind="stable")[:2 * max_count]]
    h_img, w_img = labels.shape
    contrast = np.zeros(n)
    for label in first:
        r = int(np.ceil(np.sqrt(count[label] / np.pi)))
        ring_r = r + max(2, r // 2) + 1
        ax0, ay0 = max(int(mx[label]) - ring_r - r, 0), max(int(my[label]) - ring_r - r, 0)
        ax1, ay1 = min(int(mx[label]) + ring_r + r + 1, w_img), min(int(my[label]) + ring_r + r + 1, h_img)
        own = labels[ay0:ay1, ax0:ax1] == label
        rim = cv2.dilate(own.astype(np.uint8), KERNEL)
        ring = cv2.dilate(rim, KERNEL, iterations=max(2, r // 2)).astype(bool) & ~rim.astype(bool)
        # The surround's median: a vivid neighbour on one side (a red disc, a lamp) does not hide
        # a marker; a vivid surface all around (a cup it sits on, or clutter within one) does.
        contrast[label] = vivid[label] - (float(np.median(vivid_map[ay0:ay1, ax0:ax1][ring])) if ring.any()
                                          else 0.0)
    score = roundness * (vivid + np.clip(contrast, 0.0, None)) / 2.0
    order = first[np.argsort(-score[first], kind="stable")[:max_count]]
    return Candidates(np.stack([cx[order] + x0, cy[order] + y0], axis=1), count[order].astype(np.int64),
                      np.sqrt(count[order] / np.pi), roundness[order], vivid[order], contrast[order],
                      score[order])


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
    weight = np.clip((s - 0.5 * rng.s_min) / max(255.0 - 0.5 * rng.s_min, 1.0), 0.0, 1.0)
    return (s * v) / (255.0 * 255.0), weight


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
    smooth = cv2.GaussianBlur(vivid, (0, 0), max(0.7, r / 4))
    # Centre (a square of about the marker's area) against the brightest of the four strips around it:
    # a blob stands out from every side, the edge of a vivid surface from one side only.
    ha = max(1, int(round(0.55 * r)))               # the centre: well inside the marker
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
    return Candidates(np.array([[mx + x0, my + y0]]), np.array([int(count)]),
                      np.array([np.sqrt(count / np.pi)]), np.array([roundness]), np.array([vividness]),
                      np.array([contrast]), np.array([score]))


def _cut_cores(labels: np.ndarray, n: int, stats: np.ndarray, plain: np.ndarray, vivid_map: np.ndarray,
               relative: float, max_area_px: int) -> tuple[np.ndarray, int]:
    """Replace each large or ragged component by its cores (its locally most vivid parts).

    A disc-like component is an isolated marker (its shaded side belongs to it: it stays whole); the
    cores of a large or ragged one are markers on a same-hue surface (a red cup, skin), cut out of it.
    """
    w_, h_, a_ = (stats[:, k].astype(np.float64)
                  for k in (cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT, cv2.CC_STAT_AREA))
    fill = a_ / np.maximum(np.pi / 4 * w_ * h_, 1.0)
    aspect = np.maximum(w_, 1.0) / np.maximum(h_, 1.0)
    whole = (a_ <= max_area_px) & (fill > 0.7) & (fill < 1.3) & (aspect > 0.6) & (aspect < 1.67)
    whole[0] = True
    if whole.all():
        return labels, n
    vivid_in = np.where(plain > 0, vivid_map, 0).astype(np.float32)
    size = int(2 * np.ceil(np.sqrt(max_area_px / np.pi)) + 1) | 1
    local_max = cv2.dilate(vivid_in, cv2.getStructuringElement(cv2.MORPH_RECT, (size, size)))
    broken = ~whole[labels]
    core = np.where(broken & (vivid_in >= relative * local_max), 255, 0).astype(np.uint8)
    core = cv2.morphologyEx(core, cv2.MORPH_OPEN, KERNEL)
    nc, core_labels = cv2.connectedComponents(core, connectivity=8)
    lut = np.where(whole, np.arange(n), 0)
    out = lut[labels]
    on = core_labels > 0
    out[on] = n + core_labels[on] - 1
    return out, n + nc - 1
