"""Facial marker tracking: every marker labelled with its MPEG-4 feature point for the whole take.

1. Segment each colour class (:mod:`.segment`), keeping a few more candidates than markers.
2. First frame (and after the face was lost): fit the layout to the detections, a similarity
   transform plus an optimal assignment per colour class (``scipy.optimize.linear_sum_assignment``),
   iterated like ICP; a manual override file can pin labels instead.
3. Every frame: a constant-velocity Kalman filter per marker predicts it; predictions and detections
   are matched by an optimal assignment with a Mahalanobis gate, so a marker never takes another's
   detection (no identity swaps) and clutter outside the gate is ignored. A marker without a match is
   occluded in that frame (NaN, not visible: the timeline bridges short occlusions); it is re-acquired
   when a detection comes back inside its (growing) gate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import InputError
from .layout import MarkerLayout
from .segment import MarkerClass, calibrate_ranges, segment

__all__ = ["FaceMarkerTracker", "FaceMarkers", "PointFilters", "fit_similarity", "label_first_frame",
           "layout_residual"]

#: Chi-square gate for a 2D innovation (99.9 %).
GATE_CHI2 = 13.8
#: Process noise: the acceleration a marker may have, px/s^2; measurement noise, px.
ACCEL_PX_S2 = 3000.0
MEASURE_PX = 0.7
#: After this many frames without a match a marker's velocity is dropped (it waits where it was).
COAST_FRAMES = 3
#: Extra candidates kept per class beyond the number of markers (clutter, glints).
EXTRA_CANDIDATES = 4
#: While the markers are followed, each colour is looked for in the box around its own markers' gates
#: (where a detection can be matched to one of them: GATE_CHI2 of its predicted spread), each at least
#: SEARCH_MARGIN_PX in every direction from where the marker is predicted (a face moves less than that
#: between frames).
SEARCH_MARGIN_PX = 48
#: The followed markers are checked against the layout every frame: where the layout fitted to them
#: (a similarity) misses them by more than RELABEL_RESIDUAL (RMS, eye separations) and a labelling
#: afresh fits RELABEL_GAIN times better, labels were lost (a jump of the face: a cut, a gap in the
#: recording; same-coloured markers each caught the other's detection) and the fresh labels are taken.
#: On the synthetic takes' expressions the labels in use miss the layout by 0.02 (0.05 at worst); after
#: a jump by 0.07-0.28, where labelling afresh gives 0.01-0.03.
RELABEL_RESIDUAL, RELABEL_GAIN = 0.06, 0.5


@dataclass(frozen=True, slots=True)
class FaceMarkers:
    """One frame's result: (N, 2) image positions (NaN where not visible) and (N,) visibility."""

    xy_px: np.ndarray
    visible: np.ndarray


_AS_COMPLEX = np.array([1.0, 1.0j])


def _similarity_z(src: np.ndarray, dst: np.ndarray) -> tuple[complex, complex]:
    """The least-squares similarity ``dst ~ z src + t`` of (K, 2) point pairs as points of the complex
    plane: (z, t), z = 0 where ``src``'s points all coincide."""
    zs, zd = src @ _AS_COMPLEX, dst @ _AS_COMPLEX
    ms, md = zs.mean(), zd.mean()
    a = zs - ms
    var = float(np.vdot(a, a).real)
    z = complex(np.vdot(a, zd - md)) / var if var > 0 else 0j
    return z, complex(md - z * ms)


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ~ s R src + t`` (a proper rotation) for (K, 2) point pairs, K >= 2.

    Solved in the complex plane (:func:`_similarity_z`: with ``a``, ``b`` the centred points,
    ``z = sum(conj(a) b) / sum(|a|^2)``), which in two dimensions is Umeyama's SVD solution without the
    SVD (the check against the layout runs every frame).

    Returns
    -------
    scale, R (2, 2), t (2,)
        scale 0 and R the identity where ``src``'s points all coincide.
    """
    z, t = _similarity_z(src, dst)
    scale = abs(z)
    c, s = (z.real / scale, z.imag / scale) if scale > 0 else (1.0, 0.0)
    return scale, np.array([[c, -s], [s, c]]), np.array([t.real, t.imag])


def label_first_frame(layout_xy: np.ndarray, colours: list[str], detections: dict[str, np.ndarray],
                      iterations: int = 20, return_projection: bool = False):
    """Label detections with layout markers: similarity fit + per-class optimal assignment, iterated.

    Parameters
    ----------
    layout_xy : (N, 2) normalised neutral positions
    colours : N colour classes
    detections : {colour: (M, 2) candidate positions}

    Returns
    -------
    (N, 2) image positions (NaN for a marker left without a detection); with ``return_projection``
    also the (N, 2) positions the fitted layout predicts for every marker.
    """
    found = [d for d in detections.values() if len(d)]
    all_det = np.concatenate(found) if found else np.zeros((0, 2))      # a frame with no marker in view
    if len(all_det) < 2:
        nan = np.full_like(layout_xy, np.nan)
        return (nan, nan) if return_projection else nan
    # Start: centroids and spreads matched, face upright.
    spread_l = np.sqrt(((layout_xy - layout_xy.mean(0)) ** 2).sum(1).mean())
    spread_d = np.sqrt(((all_det - np.median(all_det, 0)) ** 2).sum(1).mean())
    scale, R, t = (spread_d / spread_l, np.eye(2),
                   np.median(all_det, 0) - spread_d / spread_l * layout_xy.mean(0))
    assigned = np.full_like(layout_xy, np.nan)
    previous = None
    for _ in range(iterations):
        projected = layout_xy @ (scale * R).T + t
        assigned = np.full_like(layout_xy, np.nan)
        for colour, det in detections.items():
            idx = [i for i, c in enumerate(colours) if c == colour]
            if not idx or not len(det):
                continue
            cost = np.linalg.norm(projected[idx][:, None] - det[None], axis=2)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                assigned[idx[r]] = det[c]
        ok = np.isfinite(assigned[:, 0])
        if ok.sum() < 2:
            break
        key = assigned[ok].round(3).tobytes()
        if key == previous:
            break
        previous = key
        scale, R, t = fit_similarity(layout_xy[ok], assigned[ok])
    if return_projection:
        return assigned, layout_xy @ (scale * R).T + t
    return assigned


def layout_residual(layout_xy: np.ndarray, xy: np.ndarray) -> float:
    """RMS distance (layout units: eye separations) between image points ``xy`` (N, 2; NaN rows left
    out) and the layout ``layout_xy`` (N, 2) fitted to them by a similarity; inf under 3 points."""
    ok = np.isfinite(xy).all(axis=1)
    if ok.sum() < 3:
        return float("inf")
    src, dst = layout_xy[ok], xy[ok]
    z, t = _similarity_z(src, dst)
    if not abs(z) > 0:
        return float("inf")
    miss = z * (src @ _AS_COMPLEX) + t - dst @ _AS_COMPLEX
    return float(np.sqrt(np.mean(miss.real ** 2 + miss.imag ** 2)) / abs(z))


class PointFilters:
    """N constant-velocity Kalman filters for image points, advanced together.

    State per point: (x, y, vx, vy) in pixels and pixels a second; measurements are positions with
    :data:`MEASURE_PX` noise; the motion model's noise is an acceleration of :data:`ACCEL_PX_S2`.

    Attributes
    ----------
    x : (N, 4) float array
    P : (N, 4, 4) float array
    """

    _H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])

    def __init__(self, n: int):
        self.x = np.zeros((n, 4))
        self.P = np.tile(np.eye(4), (n, 1, 1))

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) predicted or updated positions."""
        return self.x[:, :2]

    def start(self, rows: np.ndarray, xy: np.ndarray, sigma: tuple[float, float]) -> None:
        """Points ``rows`` start still at ``xy`` with position and velocity standard deviations ``sigma``."""
        self.x[rows] = 0
        self.x[rows, :2] = xy
        self.P[rows] = np.diag([sigma[0] ** 2, sigma[0] ** 2, sigma[1] ** 2, sigma[1] ** 2])

    def predict(self, dt: float, stop: np.ndarray) -> np.ndarray:
        """Advance by ``dt`` seconds (points in ``stop`` lose their velocity first); returns the inverse
        innovation covariances (N, 2, 2) for gating."""
        F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
        q = ACCEL_PX_S2 ** 2
        Q = q * np.array([[dt ** 4 / 4, 0, dt ** 3 / 2, 0], [0, dt ** 4 / 4, 0, dt ** 3 / 2],
                          [dt ** 3 / 2, 0, dt ** 2, 0], [0, dt ** 3 / 2, 0, dt ** 2]])
        self.x[stop, 2:] = 0
        self.x = self.x @ F.T
        self.P = F @ self.P @ F.T + Q
        return np.linalg.inv(self.innovation_covariances())

    def innovation_covariances(self) -> np.ndarray:
        """(N, 2, 2): the spread of a measurement about each predicted position (px^2): the position's
        own and the measurement noise's."""
        return self.P[:, :2, :2] + np.eye(2) * MEASURE_PX ** 2

    def update(self, i: int, z: np.ndarray, S_inv: np.ndarray) -> None:
        """Point ``i`` measured at ``z`` (its inverse innovation covariance from :meth:`predict`)."""
        K = self.P[i][:, :2] @ S_inv
        self.x[i] = self.x[i] + K @ (z - self.x[i, :2])
        self.P[i] = (np.eye(4) - K @ self._H) @ self.P[i]


class FaceMarkerTracker:
    """Label and track the markers of a layout through a take (temporal state lives here).

    Parameters
    ----------
    layout : MarkerLayout
    mode : {"colour", "intensity", "uv"}
    classes : {colour: MarkerClass}, optional
        Default: the layout's hand-set ranges, else calibrated by :meth:`warm_up`.
    override : {fdp: (2,) position}, optional
        Manual first-frame labels.
    """

    warmup_frames = 10

    def __init__(self, layout: MarkerLayout, mode: str = "colour",
                 classes: dict[str, MarkerClass] | None = None,
                 override: dict[str, np.ndarray] | None = None):
        self.layout, self.mode = layout, mode
        # Without colour (intensity mode) all markers are one class.
        self.colours = ["bright"] * len(layout.markers) if mode == "intensity" else [m.colour
                                                                                     for m in layout.markers]
        if classes is None and mode == "intensity" and "bright" in layout.ranges:
            n = len(layout.markers)
            classes = {"bright": MarkerClass("bright", n, layout.ranges["bright"], layout.min_area_px,
                                             layout.max_area_px)}
        self.classes = classes if classes is not None else (None if mode == "intensity" else layout.classes())
        self.override = override
        N = len(layout.markers)
        self._filters = PointFilters(N)
        self._missed = np.full(N, 10 ** 6)    # frames since the last match (huge: never seen)
        self._labelled = False
        self._last_t: float | None = None

    @property
    def needs_warmup(self) -> bool:
        return self.classes is None

    def warm_up(self, frames: list[np.ndarray]) -> MarkerClass:
        counts = {c: self.colours.count(c) for c in dict.fromkeys(self.colours)}
        classes = calibrate_ranges(frames, counts, self.mode, max_area_px=self.layout.max_area_px)
        self.classes = {c.name: c for c in classes}
        return classes[0]

    def _detect(self, image: np.ndarray,
                boxes: dict[str, tuple[int, int, int, int]] | None = None) -> dict[str, np.ndarray]:
        """Each colour's candidates (K, 2) in the image: in its box (x0, y0, x1, y1) of ``boxes``, or in the
        whole frame without them."""
        import cv2

        if self.classes is None:
            raise InputError("facial marker ranges are not set: give them in the layout or call warm_up() "
                             "first")
        h, w = image.shape[:2]
        if boxes is None:
            boxes = {colour: (0, 0, w, h) for colour in self.classes}
        # One colour conversion over the box that holds them all (a colour with none of its markers
        # seen yet has an empty box).
        used = np.array([b for b in boxes.values() if b[2] > b[0] and b[3] > b[1]]).reshape(-1, 4)
        if not len(used):
            return {colour: np.zeros((0, 2)) for colour in self.classes}
        (ux0, uy0), (ux1, uy1) = used[:, :2].min(axis=0), used[:, 2:].max(axis=0)
        view = image[uy0:uy1, ux0:ux1]
        hsv = None if self.mode == "intensity" else cv2.cvtColor(view, cv2.COLOR_BGR2HSV)
        out = {}
        for colour, cls in self.classes.items():
            x0, y0, x1, y1 = boxes.get(colour, (0, 0, 0, 0))
            if x1 <= x0 or y1 <= y0:
                out[colour] = np.zeros((0, 2))
                continue
            part = np.s_[y0 - uy0:y1 - uy0, x0 - ux0:x1 - ux0]
            wide = MarkerClass(cls.name, cls.count + EXTRA_CANDIDATES, cls.range, cls.min_area_px,
                               cls.max_area_px)
            b = segment(view[part], wide, self.mode, None if hsv is None else hsv[part])
            out[colour] = b.xy_px[b.found] + (x0, y0)
        return out

    def _search_boxes(self, width: int, height: int) -> dict[str, tuple[int, int, int, int]] | None:
        """Per colour, (x0, y0, x1, y1): around its markers' gates (the filters' predicted positions and
        innovation covariances, once predicted for this frame) while most markers were seen in the last
        frame; None (the whole frame) when they were not (labelling, or the face lost)."""
        followed = self._missed < COAST_FRAMES
        if not self._labelled or followed.sum() < max(2, len(followed) // 2):
            return None
        # The gate's half extent along x and y: sqrt(chi2 * S_xx), sqrt(chi2 * S_yy).
        S = self._filters.innovation_covariances()
        reach = np.maximum(np.sqrt(GATE_CHI2 * np.stack([S[:, 0, 0], S[:, 1, 1]], axis=1)), SEARCH_MARGIN_PX)
        p = self._filters.positions
        # Hidden markers too: each waits where it was last seen, near where it will show again.
        known = self._missed < 10 ** 6
        boxes = {}
        for colour in self.classes or {}:
            rows = known & (np.array(self.colours) == colour)
            if not rows.any():
                boxes[colour] = (0, 0, 0, 0)
                continue
            lo = np.floor((p[rows] - reach[rows]).min(axis=0))
            hi = np.ceil((p[rows] + reach[rows]).max(axis=0))
            boxes[colour] = (int(min(max(lo[0], 0), width)), int(min(max(lo[1], 0), height)),
                             int(max(min(hi[0], width), 0)), int(max(min(hi[1], height), 0)))
        return boxes

    def _initialise(self, detections: dict[str, np.ndarray],
                    labelled: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Label the markers from the layout and start their filters; ``labelled`` is
        :func:`label_first_frame`'s (fitted, projected) for these detections, when already computed."""
        fitted, projected = labelled or label_first_frame(self.layout.neutral, self.colours, detections,
                                                          return_projection=True)
        if self.override:
            xy = np.full((len(self.layout.markers), 2), np.nan)
            for i, fdp in enumerate(self.layout.names):
                if fdp in self.override:
                    det = detections.get(self.colours[i], np.zeros((0, 2)))
                    if len(det):
                        xy[i] = det[np.argmin(np.linalg.norm(det - self.override[fdp], axis=1))]
            missing = ~np.isfinite(xy[:, 0])
            xy[missing] = fitted[missing]
        else:
            xy = fitted
        found = np.isfinite(xy[:, 0])
        if found.sum() < max(2, len(xy) // 2):
            return
        f = self._filters
        f.start(np.ones(len(xy), bool), np.where(found[:, None], xy, 0.0), (MEASURE_PX, 100.0))
        # A marker hidden in the labelling frame waits where the fitted layout puts it, with a wide
        # gate, and is acquired when it shows.
        unseen = ~found & np.isfinite(projected[:, 0])
        f.start(unseen, projected[unseen], (15.0, 1.0))
        self._missed[:] = np.where(found, 0, np.where(unseen, COAST_FRAMES, 10 ** 6))
        self._labelled = True

    def _labelled_now(self) -> FaceMarkers:
        """The markers just labelled (from the layout), as this frame's result."""
        xy = np.where(self._missed[:, None] == 0, self._filters.positions, np.nan)
        return FaceMarkers(xy, self._missed == 0)

    def __call__(self, image: np.ndarray, time_s: float | None = None) -> FaceMarkers:
        N = len(self.layout.markers)
        dt = 1 / 30 if (self._last_t is None or time_s is None) else max(time_s - self._last_t, 1e-4)
        self._last_t = time_s
        if not self._labelled:
            detections = self._detect(image)
            self._initialise(detections)
            if not self._labelled:
                return FaceMarkers(np.full((N, 2), np.nan), np.zeros(N, bool))
            return self._labelled_now()
        # Predict (constant velocity; a marker unseen for a while stops coasting), then look around the
        # predictions.
        f = self._filters
        S_inv = f.predict(dt, stop=self._missed >= COAST_FRAMES)
        detections = self._detect(image, self._search_boxes(image.shape[1], image.shape[0]))
        matched = np.zeros(N, bool)
        for colour, det in detections.items():
            idx = np.array([i for i, c in enumerate(self.colours) if c == colour
                            and self._missed[i] < 10 ** 6])
            if not len(idx) or not len(det):
                continue
            d = det[None] - f.positions[idx, None]                       # (n, m, 2) innovations
            m2 = np.einsum("nmi,nij,nmj->nm", d, S_inv[idx], d)          # Mahalanobis^2
            cost = np.where(m2 <= GATE_CHI2, m2, 1e9)
            rows, cols = linear_sum_assignment(cost)
            for r, c in zip(rows, cols):
                if cost[r, c] >= 1e9:
                    continue
                i = idx[r]
                f.update(i, det[c], S_inv[i])
                matched[i] = True
        self._missed = np.where(matched, 0, self._missed + 1)
        xy = np.where(matched[:, None], f.positions, np.nan)
        if self.override is None and matched.sum() >= 3:
            tracked = layout_residual(self.layout.neutral, xy)
            if tracked > RELABEL_RESIDUAL:
                fresh = label_first_frame(self.layout.neutral, self.colours, detections,
                                          return_projection=True)
                if layout_residual(self.layout.neutral, fresh[0]) < RELABEL_GAIN * tracked:
                    self._initialise(detections, fresh)
                    return self._labelled_now()
        if not matched.any() and all(len(d) == 0 for d in detections.values()):
            # Nothing seen at all: the face is gone; label afresh when it comes back.
            if (self._missed > 30).all():
                self._labelled = False
        return FaceMarkers(xy, matched)
