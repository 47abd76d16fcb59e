"""Head pose from three markers on a head rig (Schoo 2006, section 3.1.1), the seed's way and properly.

The rig: a left and a right marker ``a`` apart and a front marker ``b`` in front of their midpoint,
all on one horizontal plane (the seed: a = 600 mm, b = 300 mm, camera d = 2000 mm away). "Left" and
"right" are as seen in the image with the head facing the camera (the seed's rule assigns the leftmost
centroid to the left marker). In the head frame (x image-right, y down, z away from the camera at the
neutral pose, like the camera's axes; origin at the midpoint of left and right):
``L = (-a/2, 0, 0)``, ``R = (a/2, 0, 0)``, ``F = (0, 0, -b)``.

Two pose methods:

- ``markers3-approx``, the seed's eq. 3.4-3.6: with the front marker's offset from the L-R midpoint
  converted to millimetres by the scale ``a / |R - L|``, ``alpha = asin(vertical / b)``,
  ``beta = asin(horizontal / b)``, ``gamma = atan((Ry - Ly) / (Rx - Lx))``.
- ``markers3``: the exact perspective pose of the known rig from its three image points and the
  camera (P3P), with translation.

Why the seed's y-axis error: under a yaw ``beta`` the L-R baseline is foreshortened in the image to
``a cos(beta)``, but the approximation takes it as ``a`` to set the scale, so it computes
``asin(tan(beta))`` instead of ``beta`` (21.3 deg for 20, 35.3 deg for 30); the front marker,
``b`` nearer the camera, is also magnified by ``d / (d - b)`` in perspective. Pitch does not shorten
the baseline, so only the y axis suffers. ``tests/test_three_point.py`` shows both; ``markers3`` has
neither.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..axes import euler_seed_from_quat, quat_angle_between, quat_from_euler_seed, quat_from_matrix
from ..camera import Camera
from ..errors import InputError
from ..markers.segment import Blobs, MarkerClass, calibrate_ranges, segment

__all__ = ["HeadRig", "ThreePointPose", "order_seed_rule", "Correspondence", "pose_approx", "pose_perspective",
           "ThreePointTracker", "LABELS"]

LABELS = ("left", "right", "front")


@dataclass(frozen=True, slots=True)
class HeadRig:
    """Geometry of the three-marker head rig, metres."""

    a_m: float = 0.6
    b_m: float = 0.3

    def __post_init__(self):
        if not (self.a_m > 0 and self.b_m > 0):
            raise InputError(f"head rig a = {self.a_m} m, b = {self.b_m} m: both must be positive")

    @property
    def points_m(self) -> np.ndarray:
        """(3, 3) left, right, front in the head frame."""
        return np.array([[-self.a_m / 2, 0, 0], [self.a_m / 2, 0, 0], [0, 0, -self.b_m]], dtype=np.float64)


@dataclass(frozen=True, slots=True)
class ThreePointPose:
    """The result for one frame (the fields the take's head block records).

    Attributes
    ----------
    found : bool
    quat_wxyz : (4,) float array
    translation_m : (3,) float array or None
        None for the approximation, which gives no translation.
    error_px : float
        Distance of the labelled points from the previous frame's prediction (a tracking residual; 0
        when no prediction).
    points_px : (3, 2) float array
        Image points labelled left, right, front.
    seed_rule_violated : bool
        The seed's leftmost/rightmost rule would have labelled this frame differently.
    reason : str
    """

    found: bool
    quat_wxyz: np.ndarray
    translation_m: np.ndarray | None
    error_px: float
    points_px: np.ndarray
    seed_rule_violated: bool = False
    reason: str = ""

    @property
    def euler_deg(self) -> np.ndarray:
        return euler_seed_from_quat(self.quat_wxyz)


def order_seed_rule(points_px: np.ndarray) -> np.ndarray:
    """The seed's correspondence: leftmost -> left, rightmost -> right, the other -> front.

    Parameters
    ----------
    points_px : (3, 2) float array

    Returns
    -------
    (3,) int array: indices of the left, right and front point.
    """
    by_x = np.argsort(points_px[:, 0], kind="stable")
    return np.array([by_x[0], by_x[2], by_x[1]])


class Correspondence:
    """Labels three points left/right/front using the previous frames, so that the seed's assumption
    (the front marker stays between the other two in x) can be relaxed.

    Each label's position is predicted with constant velocity; the labelling that moves the points
    least from their predictions (of the 6 permutations) wins. The first frame, and any frame after
    a loss, falls back to the seed's rule.
    """

    def __init__(self):
        self._last: np.ndarray | None = None
        self._velocity = np.zeros((3, 2))

    def reset(self) -> None:
        self._last = None
        self._velocity = np.zeros((3, 2))

    def __call__(self, points_px: np.ndarray) -> tuple[np.ndarray, float]:
        """Return (3,) indices of left, right, front and the prediction residual in pixels."""
        if self._last is None:
            order = order_seed_rule(points_px)
            residual = 0.0
        else:
            predicted = self._last + self._velocity
            best, residual = None, math.inf
            for perm in itertools.permutations(range(3)):
                cost = float(np.sum((points_px[list(perm)] - predicted) ** 2))
                if cost < residual:
                    best, residual = np.array(perm), cost
            order = best
            residual = math.sqrt(residual / 3)
        labelled = points_px[order]
        if self._last is not None:
            self._velocity = labelled - self._last
        self._last = labelled
        return order, residual


def pose_approx(points_px: np.ndarray, rig: HeadRig) -> np.ndarray:
    """The seed's eq. 3.4-3.6 (orthographic, scale from the L-R baseline).

    Parameters
    ----------
    points_px : (3, 2) float array, labelled left, right, front

    Returns
    -------
    (4,) quaternion of R = Rx(alpha) Rz(gamma) Ry(beta).
    """
    L, R, F = points_px
    baseline = R - L
    gamma = math.atan2(baseline[1], baseline[0])                       # eq. 3.6
    mm_per_px = rig.a_m / max(np.linalg.norm(baseline), 1e-9)
    offset = F - (L + R) / 2
    c, s = math.cos(-gamma), math.sin(-gamma)
    horizontal = (c * offset[0] - s * offset[1]) * mm_per_px            # roll removed
    vertical = (s * offset[0] + c * offset[1]) * mm_per_px
    alpha = math.asin(np.clip(vertical / rig.b_m, -1, 1))               # eq. 3.4
    beta = math.asin(np.clip(-horizontal / rig.b_m, -1, 1))             # eq. 3.5
    return quat_from_euler_seed(np.degrees([alpha, beta, gamma]))


def pose_perspective(points_px: np.ndarray, rig: HeadRig, camera: Camera,
                     previous_wxyz: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """The exact perspective pose of the rig from its three labelled image points (P3P).

    P3P has up to four solutions; those with every marker in front of the camera and the front marker
    nearer the camera than the other two are kept, and the one closest to the previous rotation (or,
    without one, to facing the camera) wins.

    Returns
    -------
    (quat_wxyz (4,), translation_m (3,)) or None when no solution is plausible.
    """
    n, rvecs, tvecs = cv2.solveP3P(rig.points_m, np.ascontiguousarray(points_px, dtype=np.float64),
                                   camera.matrix, camera.dist_coeffs, flags=cv2.SOLVEPNP_P3P)
    reference = previous_wxyz if previous_wxyz is not None else np.array([1.0, 0, 0, 0])
    best, best_angle = None, math.inf
    for rvec, tvec in zip(rvecs[:n], tvecs[:n]):
        R = cv2.Rodrigues(rvec)[0]
        cam = rig.points_m @ R.T + tvec.ravel()
        if np.any(cam[:, 2] <= 0) or cam[2, 2] >= min(cam[0, 2], cam[1, 2]):
            continue
        q = quat_from_matrix(R)
        angle = float(quat_angle_between(q, reference))
        if angle < best_angle:
            best, best_angle = (q, tvec.ravel().astype(np.float64)), angle
    return best


def _lost(reason: str, approx: bool) -> ThreePointPose:
    return ThreePointPose(False, np.full(4, np.nan), None if approx else np.full(3, np.nan), float("nan"),
                          np.full((3, 2), np.nan), reason=reason)


class ThreePointTracker:
    """Segment the three rig markers, label them and solve the head pose, frame by frame.

    Parameters
    ----------
    camera : Camera
    rig : HeadRig
    marker : MarkerClass or None
        The rig markers' class (count 3). None: calibrated automatically from the first frames
        (:meth:`warm_up`).
    mode : {"colour", "intensity", "uv"}
    approx : bool
        Use the seed's approximation (``markers3-approx``) instead of the perspective pose.
    colour : str
        The markers' colour name, a hint for the automatic calibration (the seed used orange).
    """

    warmup_frames = 10

    def __init__(self, camera: Camera, rig: HeadRig = HeadRig(), marker: MarkerClass | None = None,
                 mode: str = "colour", approx: bool = False, colour: str = "orange"):
        if marker is not None and marker.count != 3:
            raise InputError(f"the head rig has 3 markers, the marker class says {marker.count}")
        self.camera, self.rig, self.marker, self.mode, self.approx = camera, rig, marker, mode, approx
        self.colour = colour
        self.correspondence = Correspondence()
        self._previous: np.ndarray | None = None

    @property
    def needs_warmup(self) -> bool:
        return self.marker is None

    def warm_up(self, frames: list[np.ndarray]) -> MarkerClass:
        """Calibrate the marker range from the first frames; returns the class chosen."""
        self.marker = calibrate_ranges(frames, {self.colour: 3}, self.mode)[0]
        return self.marker

    def __call__(self, image: np.ndarray) -> ThreePointPose:
        if self.marker is None:
            raise InputError("the head-rig marker range is not set: give it or call warm_up() first")
        hsv = None if self.mode == "intensity" else cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        blobs: Blobs = segment(image, self.marker, self.mode, hsv)
        if not blobs.found.all():
            self.correspondence.reset()
            return _lost(f"{int(blobs.found.sum())} of 3 head markers found", self.approx)
        order, residual = self.correspondence(blobs.xy_px)
        points = blobs.xy_px[order]
        violated = not np.array_equal(order, order_seed_rule(blobs.xy_px))
        if self.approx:
            q, t = pose_approx(points, self.rig), None
        else:
            solved = pose_perspective(points, self.rig, self.camera, self._previous)
            if solved is None:
                return _lost("no plausible pose for the three markers", self.approx)
            q, t = solved
        if self._previous is not None and np.dot(q, self._previous) < 0:
            q = -q
        self._previous = q
        return ThreePointPose(True, q, t, residual, points, violated)
