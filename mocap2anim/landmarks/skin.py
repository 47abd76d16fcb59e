"""Feature points followed by the skin's own texture, from where the face-landmark model puts them.

A face-landmark model regresses every point from the whole face: its brows move with its lids and with
the head's pitch, its points follow 80-90 % of a turning face, and its first frame (found by the
detector) is scaled unlike the frames it tracks. What the skin does around a point is in the picture:
here a patch of skin around each followed point, cut from the first posed frame, is looked for in every
later frame.

Both patches are taken in the face's own plane at the point: the head model and the frame's head pose
(:class:`~mocap2anim.landmarks.tracker.LandmarkTracker`) map a plane through the point, facing halfway
between the head's forward axis and the point's direction from the head's centre, into the picture
(a homography), and the frame is resampled on that plane at the reference's pixel size. A head turn
then changes the patch only where the skin is not flat, an error of the pose shifts it (and the search
finds it), and the offset found is the skin's motion on the face. The search is centred on the model's
point, so a motion the model sees is followed however large; where the patch does not match
(normalised correlation under :data:`MIN_MATCH`, or the plane turned more than :data:`MAX_VIEW_DEG`
from the camera), the model's point is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["SkinPatch", "SKIN_PATCHES", "SkinFollower", "MIN_MATCH", "MAX_VIEW_DEG"]


@dataclass(frozen=True, slots=True)
class SkinPatch:
    """A followed point's patch on the face, millimetres: half its width and height, how far it is
    looked for to each side and up and down of the model's point, and how far its centre lies towards
    the face's middle from the point."""

    half_w: float
    half_h: float
    search_x: float
    search_y: float
    inward: float = 0.0


#: The followed feature points. Brows: wide and low patches of brow, the outer brows' 5-17 mm in from
#: the brow's end (the end lies on the temple's curve, where a turned head's outline and the background
#: enter the patch: on the rendered performer the right outer brow's FAP correlated 0.39 with the truth
#: with the patch 1-13 mm in, 0.79 so); lips and chin: the contour's edge; eye corners and nostrils,
#: which expressions barely move, serve as the rigid points of a landmarks take
#: (:data:`mocap2anim.fdp.LANDMARK_RIGID_FDPS`).
#: The jaw moves the chin and lower lip up to about 12 mm, a brow raise 5-10 mm.
SKIN_PATCHES: dict[str, SkinPatch] = {
    "4.1": SkinPatch(10, 5, 4, 8), "4.2": SkinPatch(10, 5, 4, 8),
    "4.5": SkinPatch(6, 4, 4, 8, inward=11), "4.6": SkinPatch(6, 4, 4, 8, inward=11),
    "8.1": SkinPatch(6, 3, 4, 6), "8.2": SkinPatch(6, 3, 4, 10), "2.1": SkinPatch(8, 5, 4, 10),
    "8.3": SkinPatch(4, 3, 6, 6), "8.4": SkinPatch(4, 3, 6, 6),
    "3.7": SkinPatch(4, 3, 3, 3), "3.8": SkinPatch(4, 3, 3, 3), "3.11": SkinPatch(4, 3, 3, 3),
    "3.12": SkinPatch(4, 3, 3, 3), "9.1": SkinPatch(4, 3, 3, 3), "9.2": SkinPatch(4, 3, 3, 3),
}
#: A patch matching worse than this (normalised cross-correlation) is not taken.
MIN_MATCH = 0.6
#: Patches whose plane is turned further than this from the camera are not looked for.
MAX_VIEW_DEG = 60.0
#: The reference patch's samples per image pixel at the point (0.8 and 1.25 follow the rendered
#: performer as well).
SAMPLES_PER_PX = 1.0
#: ... but no finer than this on the face, metres (a close face costs what one at about 0.45 m does).
MIN_STEP_M = 0.0005


class SkinFollower:
    """Feature points refined by their skin's texture, frame after frame (state: the reference
    patches, from the first frame it is given).

    Parameters
    ----------
    names : sequence of str, length N
        The tracker's feature points (those in :data:`SKIN_PATCHES` are followed).
    model_points : (N, 3) float array
        The points on the head model (metres, the model's frame: x right, y down, z away from the
        camera that saw it first).
    camera_matrix : (3, 3) float array
    head_centre_depth_m : float
        How far the head's centre lies behind the model's origin (each patch's plane faces halfway
        between the head's forward axis and the point's direction from there).
    """

    def __init__(self, names, model_points: np.ndarray, camera_matrix: np.ndarray,
                 head_centre_depth_m: float = 0.08):
        self._K = np.asarray(camera_matrix, dtype=np.float64)
        self._rows = [i for i, n in enumerate(names) if n in SKIN_PATCHES]
        self._patch = [SKIN_PATCHES[names[i]] for i in self._rows]
        P = np.asarray(model_points, dtype=np.float64)[self._rows]
        self._P = P
        radial = P - np.array([0.0, 0.0, head_centre_depth_m])
        radial /= np.linalg.norm(radial, axis=1, keepdims=True)
        n = radial + np.array([0.0, 0.0, -1.0])
        self._n = n / np.linalg.norm(n, axis=1, keepdims=True)
        e1 = np.array([1.0, 0.0, 0.0]) - self._n[:, :1] * self._n
        self._e1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
        self._e2 = np.cross(self._n, self._e1)                      # up the face
        self._templates: list[np.ndarray | None] | None = None
        self._step = np.zeros(len(self._rows))                      # metres per sample

    @property
    def followed(self) -> list[int]:
        """Indices (into ``names``) of the followed points."""
        return list(self._rows)

    def __call__(self, grey: np.ndarray, R: np.ndarray, t: np.ndarray, points_px: np.ndarray) -> np.ndarray:
        """The points refined in one frame.

        Parameters
        ----------
        grey : (H, W) uint8 array
        R, t : (3, 3), (3,) float arrays
            The head pose: camera = R model + t.
        points_px : (N, 2) float array
            The model's points (NaN where not seen).

        Returns
        -------
        (N, 2) float array
            A copy, the followed points replaced where their skin was found.
        """
        out = np.array(points_px, dtype=np.float64)
        planes, facing = self._planes(R, t)
        if self._templates is None:
            self._reference(grey, planes, facing, R, t, out)
            return out
        todo = [k for k, i in enumerate(self._rows)
                if self._templates[k] is not None and facing[k] and np.isfinite(out[i]).all()]
        if not todo:
            return out
        model = _on_planes(planes[todo], out[[self._rows[k] for k in todo]])
        for k, at in zip(todo, model):
            found = self._find(grey, planes[k], k, at)
            if found is not None:
                out[self._rows[k]] = found
        return out

    def _planes(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3, 3) homographies from each followed point's plane (metres, origin at the point) to
        pixels, and (M,) whether the plane faces the camera within :data:`MAX_VIEW_DEG`."""
        p = self._P @ R.T + t
        n = self._n @ R.T
        with np.errstate(invalid="ignore", divide="ignore"):
            facing = (p[:, 2] > 0) & (-(n * p).sum(axis=1) / np.linalg.norm(p, axis=1)
                                      >= np.cos(np.deg2rad(MAX_VIEW_DEG)))
        planes = self._K @ np.stack([self._e1 @ R.T, self._e2 @ R.T, p], axis=2)
        return planes, facing

    def _sample(self, grey, H, k: int, centre: np.ndarray, half_w: float, half_h: float):
        """The picture resampled on the plane around ``centre`` (metres), (2h+1, 2w+1) float32."""
        s = self._step[k]
        w, h = int(round(half_w / 1000 / s)), int(round(half_h / 1000 / s))
        S = np.array([[s, 0.0, centre[0] - w * s], [0.0, s, centre[1] - h * s], [0.0, 0.0, 1.0]])
        return cv2.warpPerspective(grey, H @ S, (2 * w + 1, 2 * h + 1),
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                   borderMode=cv2.BORDER_REPLICATE).astype(np.float32)

    def _inward(self, k: int) -> np.ndarray:
        return np.array([-np.sign(self._P[k, 0]) * self._patch[k].inward / 1000, 0.0])

    def _reference(self, grey, planes, facing, R, t, points_px) -> None:
        self._templates = []
        seen = np.isfinite(points_px[self._rows]).all(axis=1)
        at_all = _on_planes(planes, np.where(seen[:, None], points_px[self._rows], 0.0))
        for k in range(len(self._rows)):
            if not (facing[k] and seen[k] and np.isfinite(at_all[k]).all()):
                self._templates.append(None)
                continue
            self._step[k] = max((R @ self._P[k] + t)[2] / self._K[0, 0] / SAMPLES_PER_PX, MIN_STEP_M)
            patch = self._patch[k]
            # The skin followed is where the model put the point in this frame.
            tmpl = self._sample(grey, planes[k], k, at_all[k] + self._inward(k), patch.half_w, patch.half_h)
            self._templates.append(tmpl if tmpl.std() > 1.0 else None)     # no texture, nothing to follow

    def _find(self, grey, H: np.ndarray, k: int, model: np.ndarray) -> np.ndarray | None:
        """Where the point's skin is in this frame (pixels), searched around ``model`` (the model's
        point on the plane, metres); None where no patch matches."""
        assert self._templates is not None
        tmpl = self._templates[k]
        assert tmpl is not None
        patch = self._patch[k]
        window = self._sample(grey, H, k, model + self._inward(k), patch.half_w + patch.search_x,
                              patch.half_h + patch.search_y)
        score = cv2.matchTemplate(window, tmpl, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(score)
        if not best >= MIN_MATCH:
            return None
        rows, cols = score.shape
        dx = _vertex(score[by, bx - 1], best, score[by, bx + 1]) if 0 < bx < cols - 1 else 0.0
        dy = _vertex(score[by - 1, bx], best, score[by + 1, bx]) if 0 < by < rows - 1 else 0.0
        # The window's centre is the model's point: the template's offset from there, in samples.
        s = self._step[k]
        x = model[0] + (bx + dx - (cols - 1) / 2) * s
        y = model[1] + (by + dy - (rows - 1) / 2) * s
        q = H @ np.array([x, y, 1.0])
        return q[:2] / q[2]


def _on_planes(H: np.ndarray, points_px: np.ndarray) -> np.ndarray:
    """Pixels' positions on their planes (metres, NaN where none), through each plane's homography to
    pixels: (M, 3, 3) and (M, 2) -> (M, 2)."""
    if not len(H):
        return np.zeros((0, 2))
    u = np.linalg.solve(H, np.column_stack([points_px, np.ones(len(points_px))])[..., None])[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.abs(u[:, 2:]) > 1e-12, u[:, :2] / u[:, 2:], np.nan)


def _vertex(a: float, b: float, c: float) -> float:
    """Sub-sample offset of a peak ``b`` between its neighbours ``a`` and ``c`` (a parabola's vertex)."""
    den = a - 2.0 * b + c
    return min(max(0.5 * (a - c) / den, -0.5), 0.5) if den < 0 else 0.0
