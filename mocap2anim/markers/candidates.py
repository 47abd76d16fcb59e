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

from .segment import KERNEL, MarkerRange, range_mask

__all__ = ["Candidates", "find_candidates"]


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
        Vividness inside minus the vividness of a ring around the blob, in the same unit.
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

    @classmethod
    def empty(cls) -> "Candidates":
        z = np.zeros(0)
        return cls(np.zeros((0, 2)), np.zeros(0, np.int64), z, z, z, z, z)


def _stats(labels: np.ndarray, n: int) -> np.ndarray:
    """connectedComponentsWithStats-style (n, 5) stats of a label image (left, top, width, height, area)."""
    stats = np.zeros((n, 5), np.int64)
    ys, xs = np.nonzero(labels)
    lab = labels[ys, xs]
    stats[:, cv2.CC_STAT_AREA] = np.bincount(lab, minlength=n)[:n]
    big = np.iinfo(np.int64).max
    x0 = np.full(n, big); y0 = np.full(n, big); x1 = np.full(n, -1); y1 = np.full(n, -1)
    np.minimum.at(x0, lab, xs); np.minimum.at(y0, lab, ys); np.maximum.at(x1, lab, xs); np.maximum.at(y1, lab, ys)
    ok = stats[:, cv2.CC_STAT_AREA] > 0
    stats[ok, cv2.CC_STAT_LEFT], stats[ok, cv2.CC_STAT_TOP] = x0[ok], y0[ok]
    stats[ok, cv2.CC_STAT_WIDTH], stats[ok, cv2.CC_STAT_HEIGHT] = x1[ok] - x0[ok] + 1, y1[ok] - y0[ok] + 1
    return stats


def find_candidates(image: np.ndarray, rng: MarkerRange, mode: str, min_area_px: int = 4,
                    max_area_px: int = 5000, hsv: np.ndarray | None = None,
                    roi: tuple[int, int, int, int] | None = None, max_count: int = 24,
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
    if mode == "intensity":
        hsv_roi = None
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        weight = grey.astype(np.float32) / 255.0
        vivid_map = weight
    else:
        hsv_roi = hsv[y0:y1 + 1, x0:x1 + 1] if hsv is not None else cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        s = hsv_roi[..., 1].astype(np.float32)
        v = hsv_roi[..., 2].astype(np.float32)
        vivid_map = (s * v) / (255.0 * 255.0)
        weight = np.clip((s - 0.5 * rng.s_min) / max(255.0 - 0.5 * rng.s_min, 1.0), 0.0, 1.0)
    plain = cv2.morphologyEx(range_mask(img, rng, mode, hsv_roi), cv2.MORPH_OPEN, KERNEL)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(plain, connectivity=8)
    if n <= 1:
        return Candidates.empty()
    if relative > 0:
        # Cores: the locally most vivid part of each component. A disc-like component is an isolated
        # marker (its shaded side belongs to it: keep it whole); the cores of a large or ragged one
        # are markers on a same-hue surface (a red cup, skin) and are cut out of it.
        vivid_in = np.where(plain > 0, vivid_map, 0).astype(np.float32)
        size = int(2 * np.ceil(np.sqrt(max_area_px / np.pi)) + 1) | 1
        local_max = cv2.dilate(vivid_in, cv2.getStructuringElement(cv2.MORPH_RECT, (size, size)))
        core = cv2.morphologyEx(np.where(vivid_in >= relative * local_max, plain, 0).astype(np.uint8),
                                cv2.MORPH_OPEN, KERNEL)
        nc, core_labels, core_stats, _ = cv2.connectedComponentsWithStats(core, connectivity=8)
        owner = np.zeros(nc, np.int64)
        for c in range(1, nc):
            x, y = core_stats[c, cv2.CC_STAT_LEFT], core_stats[c, cv2.CC_STAT_TOP]
            ys_, xs_ = np.nonzero(core_labels[y:y + core_stats[c, cv2.CC_STAT_HEIGHT],
                                              x:x + core_stats[c, cv2.CC_STAT_WIDTH]] == c)
            owner[c] = labels[y + ys_[0], x + xs_[0]]
        w_, h_, a_ = (stats[:, k].astype(np.float64) for k in (cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT,
                                                               cv2.CC_STAT_AREA))
        fill = a_ / np.maximum(np.pi / 4 * w_ * h_, 1.0)
        aspect = np.maximum(w_, 1.0) / np.maximum(h_, 1.0)
        # Disc-like and not too large: an isolated marker, shaded side and all.
        whole = (a_ <= max_area_px) & (fill > 0.7) & (fill < 1.3) & (aspect > 0.6) & (aspect < 1.67)
        whole[0] = False
        split = np.flatnonzero(~whole[owner[1:]]) + 1          # cores of large components
        if split.size:
            merged = labels.copy()
            merged[np.isin(labels, np.flatnonzero(~whole))] = 0
            offset = n
            for c in split:
                merged[core_labels == c] = offset
                offset += 1
            labels = merged
            n = offset
            stats = _stats(labels, n)
    mask = labels > 0
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.flatnonzero((areas >= min_area_px) & (areas <= max_area_px)) + 1
    if keep.size == 0:
        return Candidates.empty()
    if keep.size > 4 * max_count:       # a flood of clutter: judge the most vivid ones
        keep = keep[np.argsort(-areas[keep - 1])[:4 * max_count]]
    rows = []
    h_img, w_img = labels.shape
    for label in keep:
        bx, by, bw, bh, area = (int(v) for v in stats[label])
        r = int(np.ceil(np.sqrt(area / np.pi))) + 2
        ax0, ay0 = max(bx - r, 0), max(by - r, 0)
        ax1, ay1 = min(bx + bw + r, w_img), min(by + bh + r, h_img)
        lab = labels[ay0:ay1, ax0:ax1] == label
        ys, xs = np.nonzero(lab)
        cx, cy = xs.mean(), ys.mean()
        cov = np.cov(np.stack([xs, ys]).astype(np.float64)) if area > 2 else np.eye(2) * 0.25
        ev = np.clip(np.linalg.eigvalsh(cov + np.eye(2) / 12.0), 1e-9, None)   # +1/12: a pixel's own spread
        fill = area / (4.0 * np.pi * np.sqrt(ev[0] * ev[1]))
        roundness = float(np.sqrt(ev[0] / ev[1]) * min(fill, 1.0 / fill))
        rim = cv2.dilate(lab.astype(np.uint8), KERNEL).astype(bool)
        ring = cv2.dilate(rim.astype(np.uint8), KERNEL, iterations=max(2, r // 2)).astype(bool) & ~rim
        vivid_patch = vivid_map[ay0:ay1, ax0:ax1]
        inside = float(vivid_patch[lab].mean())
        around = float(vivid_patch[ring].mean()) if ring.any() else 0.0
        w = weight[ay0:ay1, ax0:ax1] * rim
        total = float(w.sum())
        if total > 0:
            gy, gx = np.mgrid[ay0:ay1, ax0:ax1]
            cx, cy = float((w * gx).sum() / total), float((w * gy).sum() / total)
        else:
            cx, cy = cx + ax0, cy + ay0
        rows.append((cx + x0, cy + y0, area, np.sqrt(area / np.pi), roundness, inside, inside - around))
    a = np.array(rows, dtype=np.float64)
    score = a[:, 4] * (a[:, 5] + np.clip(a[:, 6], 0.0, None)) / 2.0
    order = np.argsort(-score, kind="stable")[:max_count]
    a, score = a[order], score[order]
    return Candidates(a[:, :2].copy(), a[:, 2].astype(np.int64), a[:, 3].copy(), a[:, 4].copy(), a[:, 5].copy(),
                      a[:, 6].copy(), score)
