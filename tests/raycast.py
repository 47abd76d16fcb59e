"""A small 3D ray caster for test material: shaded spheres, ellipsoids and textured quads seen by a
pinhole camera with lens distortion, composited on a real photograph, with motion blur.

It shares nothing with the code under test: rays are cast per sub-pixel sample through the camera
(distorted pixels are undistorted with OpenCV's model, so the lens is rendered, not warped after the
fact), surfaces are intersected in 3D, shaded (ambient + Lambert + Phong highlight) and
anti-aliased by supersampling; motion blur averages sub-frame renders across the shutter. Truth is
the 3D scene itself: marker centres projected with OpenCV, and whether anything lies in front of
them.

Conventions: the OpenCV camera frame (x right, y down, z forward), metres; images BGR uint8.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["Lens", "Sphere", "Ellipsoid", "Quad", "render", "project", "visible_centres", "srgb_to_linear",
           "linear_to_srgb"]


@dataclass(frozen=True)
class Lens:
    """A pinhole camera with OpenCV's distortion model (k1, k2, p1, p2, k3)."""

    width: int
    height: int
    f: float
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.f, 0, (self.width - 1) / 2], [0, self.f, (self.height - 1) / 2], [0, 0, 1.0]])

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit ray directions (N, 3) through image points (pixels, in the distorted image)."""
        pts = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
        if any(self.dist):
            until = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
            xy = cv2.undistortPointsIter(pts.reshape(-1, 1, 2), self.matrix, np.array(self.dist), None, None,
                                         until).reshape(-1, 2)
        else:
            xy = (pts - self.matrix[:2, 2]) / self.f
        d = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass(frozen=True)
class Sphere:
    centre: np.ndarray
    radius: float
    albedo: tuple[float, float, float]          # linear RGB
    glow: float = 0.0                           # fluorescence: light that does not depend on the angle
    specular: float = 0.5
    shininess: float = 40.0

    def hit(self, d: np.ndarray) -> np.ndarray:
        """Distance along each ray (N,) to the first intersection, inf where missed."""
        c = np.asarray(self.centre, float)
        b = d @ c
        disc = b * b - (c @ c - self.radius ** 2)
        t = b - np.sqrt(np.maximum(disc, 0.0))
        return np.where((disc > 0) & (t > 0), t, np.inf)

    def normal(self, p: np.ndarray) -> np.ndarray:
        n = p - np.asarray(self.centre, float)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def colour(self, p: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.albedo, float), p.shape)

    def bound(self) -> tuple[np.ndarray, float]:
        return np.asarray(self.centre, float), self.radius


@dataclass(frozen=True)
class Ellipsoid:
    """An axis-aligned ellipsoid (a hand, a cup seen side on)."""

    centre: np.ndarray
    radii: np.ndarray
    albedo: tuple[float, float, float]
    glow: float = 0.0
    specular: float = 0.15
    shininess: float = 10.0

    def hit(self, d: np.ndarray) -> np.ndarray:
        r = np.asarray(self.radii, float)
        c = np.asarray(self.centre, float) / r
        ds = d / r
        a = np.einsum("ij,ij->i", ds, ds)
        b = ds @ c
        disc = b * b - a * (c @ c - 1.0)
        t = (b - np.sqrt(np.maximum(disc, 0.0))) / a
        return np.where((disc > 0) & (t > 0), t, np.inf)

    def normal(self, p: np.ndarray) -> np.ndarray:
        r = np.asarray(self.radii, float)
        n = (p - np.asarray(self.centre, float)) / r ** 2
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def colour(self, p: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.asarray(self.albedo, float), p.shape)

    def bound(self) -> tuple[np.ndarray, float]:
        return np.asarray(self.centre, float), float(np.max(self.radii))


@dataclass(frozen=True)
class Quad:
    """A flat textured rectangle: ``corners`` (4, 3) in order top-left, top-right, bottom-right,
    bottom-left of ``texture`` ((h, w) grey or (h, w, 3) linear RGB, 0..1)."""

    corners: np.ndarray
    texture: np.ndarray
    specular: float = 0.05
    shininess: float = 20.0
    glow: float = 0.0
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def _frame(self):
        p0, p1, _, p3 = np.asarray(self.corners, float)
        eu, ev = p1 - p0, p3 - p0
        n = np.cross(eu, ev)
        return p0, eu, ev, n / np.linalg.norm(n)

    def hit(self, d: np.ndarray) -> np.ndarray:
        p0, eu, ev, n = self._frame()
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (p0 @ n) / denom
        p = d * t[:, None]
        u, v = self._uv(p)
        ok = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        return np.where(ok, t, np.inf)

    def _uv(self, p: np.ndarray):
        p0, eu, ev, _ = self._frame()
        q = p - p0
        return (q @ eu) / (eu @ eu), (q @ ev) / (ev @ ev)

    def normal(self, p: np.ndarray) -> np.ndarray:
        n = self._frame()[3]
        return np.broadcast_to(-n if n[2] > 0 else n, p.shape)

    def colour(self, p: np.ndarray) -> np.ndarray:
        u, v = self._uv(p)
        tex = self.texture
        h, w = tex.shape[:2]
        x = np.clip((u * w).astype(int), 0, w - 1)
        y = np.clip((v * h).astype(int), 0, h - 1)
        c = tex[y, x]
        return np.repeat(c[:, None], 3, axis=1) if c.ndim == 1 else c

    def bound(self) -> tuple[np.ndarray, float]:
        c = np.asarray(self.corners, float)
        centre = c.mean(axis=0)
        return centre, float(np.max(np.linalg.norm(c - centre, axis=1)))


def srgb_to_linear(image_bgr: np.ndarray) -> np.ndarray:
    x = image_bgr[..., ::-1].astype(np.float64) / 255.0
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(rgb: np.ndarray) -> np.ndarray:
    x = np.clip(rgb, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    return np.round(s[..., ::-1] * 255.0).astype(np.uint8)


def project(lens: Lens, points: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points -> (N, 2) pixels, through the lens model."""
    pts, _ = cv2.projectPoints(np.asarray(points, float).reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                               lens.matrix, np.array(lens.dist))
    return pts.reshape(-1, 2)


def visible_centres(lens: Lens, spheres: list[Sphere], others: list) -> np.ndarray:
    """(N,) bool: the ray to each sphere's centre meets that sphere first, inside the image."""
    out = []
    for s in spheres:
        c = np.asarray(s.centre, float)
        d = (c / np.linalg.norm(c))[None]
        own = s.hit(d)[0]
        front = min((o.hit(d)[0] for o in others if o is not s), default=np.inf)
        u, v = project(lens, c[None])[0]
        inside = 0 <= u < lens.width and 0 <= v < lens.height
        out.append(bool(inside and own < front))
    return np.array(out)


def _screen_box(lens: Lens, obj, pad: int = 2) -> tuple[int, int, int, int] | None:
    centre, radius = obj.bound()
    if centre[2] - radius <= 1e-3:
        return None
    ring = []
    for axis in np.eye(3):
        for sgn in (-1, 1):
            ring.append(centre + sgn * radius * axis)
    ring = np.array(ring)
    ring[:, 2] = np.maximum(ring[:, 2], 1e-3)
    uv = project(lens, ring)
    # the silhouette of a sphere reaches beyond its axis points by up to r / (z - r) in perspective
    grow = radius * lens.f / max(centre[2] - radius, 1e-3) * 0.5
    x0, y0 = np.floor(uv.min(axis=0) - grow) - pad
    x1, y1 = np.ceil(uv.max(axis=0) + grow) + pad
    x0, y0 = max(int(x0), 0), max(int(y0), 0)
    x1, y1 = min(int(x1), lens.width - 1), min(int(y1), lens.height - 1)
    if x1 < x0 or y1 < y0:
        return None
    return x0, y0, x1, y1


def _merge(boxes: list[tuple[int, int, int, int]]) -> list[tuple[int, int, int, int]]:
    boxes = list(boxes)
    merged = True
    while merged:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                if a[0] <= b[2] + 1 and b[0] <= a[2] + 1 and a[1] <= b[3] + 1 and b[1] <= a[3] + 1:
                    boxes[i] = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                    del boxes[j]
                    merged = True
                    break
            if merged:
                break
    return boxes


def _shade(objs, d, light_dir, gain, ambient):
    """Linear RGB (N, 3) of the nearest surface per ray, and a (N,) coverage mask."""
    t_all = np.stack([o.hit(d) for o in objs], axis=0) if objs else np.full((1, d.shape[0]), np.inf)
    nearest = np.argmin(t_all, axis=0)
    t = t_all[nearest, np.arange(d.shape[0])]
    hit = np.isfinite(t)
    rgb = np.zeros((d.shape[0], 3))
    light = np.asarray(light_dir, float)
    light = light / np.linalg.norm(light)
    for k, o in enumerate(objs):
        m = hit & (nearest == k)
        if not m.any():
            continue
        p = d[m] * t[m, None]
        n = o.normal(p)
        albedo = o.colour(p)
        lam = np.clip(n @ light, 0.0, None)
        r = 2 * (n @ light)[:, None] * n - light
        spec = np.clip(np.einsum("ij,ij->i", r, -d[m]), 0.0, None) ** o.shininess * o.specular
        rgb[m] = albedo * (ambient + (1 - ambient) * lam)[:, None] * gain + spec[:, None] * gain
        rgb[m] += albedo * o.glow
    return rgb, hit


def render(lens: Lens, frames: list[list], background_bgr: np.ndarray, light_dir=(-0.4, -0.6, -1.0),
           gain: float = 1.0, ambient: float = 0.35, samples: int = 3) -> np.ndarray:
    """Render the objects over a photograph.

    Parameters
    ----------
    lens : Lens
    frames : list of object lists
        One scene per sub-frame across the shutter (one for no motion blur); they are averaged.
    background_bgr : (H, W, 3) uint8
        The photograph behind the objects (it is scaled by ``gain`` too: the light changes on all).
    light_dir : direction towards the light, camera frame
    gain : light level (1 normal, 0.5 a dip of -50 %)
    samples : sub-pixel samples per axis (anti-aliasing)

    Returns
    -------
    (H, W, 3) uint8 BGR
    """
    bg = srgb_to_linear(background_bgr) * gain
    out = bg.copy()
    boxes = [b for objs in frames for o in objs if (b := _screen_box(lens, o)) is not None]
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    for x0, y0, x1, y1 in _merge(boxes):
        ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
        su = (xs[..., None, None] + offsets[None, None, None, :]).repeat(samples, axis=2)
        sv = (ys[..., None, None] + offsets[None, None, :, None]).repeat(samples, axis=3)
        d = lens.rays(su, sv)
        acc = np.zeros(d.shape[:1] + (3,))
        behind = np.repeat(bg[y0:y1 + 1, x0:x1 + 1].reshape(-1, 3), samples * samples, axis=0)
        for objs in frames:
            rgb, hit = _shade(objs, d, light_dir, gain, ambient)
            acc += np.where(hit[:, None], rgb, behind)
        acc /= len(frames)
        h, w = ys.shape
        out[y0:y1 + 1, x0:x1 + 1] = acc.reshape(h, w, samples * samples, 3).mean(axis=2)
    return linear_to_srgb(out)
