"""A known pattern aligned to a picture by a homography: inverse-compositional ECC.

The enhanced correlation coefficient (Evangelidis & Psarakis 2008, "Parametric image alignment using
enhanced correlation coefficient maximization") is what ``cv2.findTransformECC`` maximises: the
correlation of the zero-mean template with the zero-mean warped picture, indifferent to contrast and
brightness. OpenCV solves it forward-additively: each iteration warps the picture *and its two
gradient images* and rebuilds the 8 Jacobian images and their Hessian over the template's pixels,
0.2-0.4 ms an iteration for a 40-80 px marker.

The pattern of a fiducial is the same in every frame, so here the template side is linearised
instead (the inverse-compositional form, Baker & Matthews 2004): its gradients, Jacobian and Hessian
are computed once per pattern and size (:class:`PatternModel`), and an iteration is one warp of the
picture, its smoothing and one product of the (8, N) Jacobian with it. The update is the ECC's closed
form with the roles of template and picture exchanged, and the warp is composed with the inverse of the
increment. On a 40-80 px tag it is 2-3 times faster than ``cv2.findTransformECC`` from the same start.

Both images are smoothed in the template's frame. Smoothing the picture in its own pixels before the
warp, as ``cv2.findTransformECC`` does, gives it another blur than the template's wherever the warp
scales or tilts, and in perspective a blur that varies across the marker; that biases the fit. On
pictures rendered by area sampling (``tests/test_pattern_ecc.py``) the corners are 0.026 px from the
truth (median, frontal) and 0.043 px at 45 deg; smoothed before the warp they were 0.055 and 0.085,
and ``cv2.findTransformECC`` is 0.15.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["PatternModel", "align_pattern"]


@dataclass(frozen=True, slots=True)
class PatternModel:
    """What an alignment needs of one template, computed once (:meth:`of`).

    Attributes
    ----------
    size : (width, height) of the template, pixels
    gauss : int
        Side of the Gaussian kernel both images are smoothed with (``cv2.findTransformECC``'s
        ``gaussFiltSize``).
    t0 : (N,) float32 array
        The smoothed template, zero-mean.
    jacobian : (8, N) float32 array
        Derivatives of the smoothed template by the increment's 8 parameters (zero-mean rows), in
        coordinates centred on the template and scaled by half its size (for conditioning).
    hessian_inv : (8, 8) float64 array
    jt : (8,) float64 array
        ``jacobian @ t0``.
    tt_minus_tpt : float
        ``|t0|^2 - t0' P t0`` with ``P`` the projection onto the Jacobian's span: the numerator of the
        update's scale.
    norm_t : float
        ``|t0|``.
    to_normalised, from_normalised : (3, 3) float64 arrays
        Template pixels -> centred, scaled coordinates, and back.
    """

    size: tuple[int, int]
    gauss: int
    t0: np.ndarray
    jacobian: np.ndarray
    hessian_inv: np.ndarray
    jt: np.ndarray
    tt_minus_tpt: float
    norm_t: float
    to_normalised: np.ndarray
    from_normalised: np.ndarray

    @classmethod
    def of(cls, template: np.ndarray, gauss: int = 5) -> "PatternModel":
        """The model of a (H, W) uint8 or float template."""
        t = np.asarray(template, np.float32)
        h, w = t.shape
        if gauss > 0:
            t = cv2.GaussianBlur(t, (gauss, gauss), 0)
        gx = cv2.Sobel(t, cv2.CV_32F, 1, 0, ksize=1, borderType=cv2.BORDER_REPLICATE) * 0.5
        gy = cv2.Sobel(t, cv2.CV_32F, 0, 1, ksize=1, borderType=cv2.BORDER_REPLICATE) * 0.5
        s = 0.5 * max(w, h)
        cx, cy = 0.5 * (w - 1), 0.5 * (h - 1)
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
        xn, yn = ((xs - cx) / s).ravel(), ((ys - cy) / s).ravel()
        tu, tv = gx.ravel().astype(np.float64) * s, gy.ravel().astype(np.float64) * s
        radial = tu * xn + tv * yn
        # d t(D(p) x) / dp at p = 0, D = [[1+p0, p2, p4], [p1, 1+p3, p5], [p6, p7, 1]] (normalised coords).
        J = np.stack([tu * xn, tv * xn, tu * yn, tv * yn, tu, tv, -radial * xn, -radial * yn])
        J -= J.mean(axis=1, keepdims=True)
        t0 = t.ravel().astype(np.float64)
        t0 -= t0.mean()
        hessian_inv = np.linalg.inv(J @ J.T)
        jt = J @ t0
        to_n = np.array([[1 / s, 0, -cx / s], [0, 1 / s, -cy / s], [0, 0, 1.0]])
        return cls((w, h), gauss, t0.astype(np.float32), J.astype(np.float32), hessian_inv, jt,
                   float(t0 @ t0 - jt @ hessian_inv @ jt), float(np.linalg.norm(t0)), to_n,
                   np.linalg.inv(to_n))


def align_pattern(model: PatternModel, image: np.ndarray, warp: np.ndarray, iterations: int = 20,
                  eps: float = 1e-4) -> tuple[float, np.ndarray] | None:
    """Refine the homography that maps the template onto ``image``.

    Parameters
    ----------
    model : PatternModel
    image : (H, W) uint8 or float32 array
        The picture (a crop around the pattern will do). Each warp of it into the template's frame is
        smoothed there, as the template is, not the picture in its own pixels.
    warp : (3, 3) float array
        Template pixel -> image pixel, the starting guess (pixel centres at integer coordinates, as
        ``cv2.warpPerspective`` has them).
    iterations : int
    eps : float
        Stop when the correlation changes by less than this.

    Returns
    -------
    (correlation, warp (3, 3) float64), or None when the correlation turns negative (the images do not
    overlap or are not alike) or the warp degenerates.
    """
    img = np.asarray(image, np.float32)
    H = np.asarray(warp, np.float64)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    kernel = (model.gauss, model.gauss)
    rho = last = np.nan
    for _ in range(max(int(iterations), 1)):
        iw = cv2.warpPerspective(img, H, model.size, flags=flags, borderMode=cv2.BORDER_REPLICATE)
        if model.gauss > 0:
            # Smoothed in the template's pixels, as the template was: smoothing the picture in its own
            # pixels blurs it by another width in the template's frame wherever the warp scales or
            # tilts, and that biases the fit.
            iw = cv2.GaussianBlur(iw, kernel, 0)
        iw = iw.ravel()
        iw0 = iw - iw.mean()
        norm_i = float(np.linalg.norm(iw0))
        if not norm_i > 0:
            return None
        it = float(iw0 @ model.t0)
        rho = it / (norm_i * model.norm_t)
        if abs(rho - last) < eps:
            break
        last = rho
        g = (model.jacobian @ iw0).astype(np.float64)
        den = it - float(g @ model.hessian_inv @ model.jt)
        if not den > 0:
            return None
        dp = model.hessian_inv @ ((model.tt_minus_tpt / den) * g - model.jt)
        D = np.array([[1 + dp[0], dp[2], dp[4]], [dp[1], 1 + dp[3], dp[5]], [dp[6], dp[7], 1.0]])
        try:
            H = H @ (model.from_normalised @ np.linalg.inv(D) @ model.to_normalised)
        except np.linalg.LinAlgError:
            return None
        if not np.isfinite(H).all() or abs(H[2, 2]) < 1e-12:
            return None
        H /= H[2, 2]
    return float(rho), H
