"""Camera intrinsics: the camera file, a pinhole from a field of view, and chessboard / ChArUco calibration.

The camera file (``docs/camera-format.md``) is JSON::

    {"format": "mocap2anim.camera", "version": 1,
     "width_px": 640, "height_px": 480,
     "fx": 600.0, "fy": 600.0, "cx": 319.5, "cy": 239.5,
     "distortion": [k1, k2, p1, p2, k3],
     "rms_px": 0.21}

``cx, cy`` use the convention of the rest of mocap2anim: pixel centres at integer coordinates, so an
ideal centred camera has ``cx = (width - 1) / 2``. Distortion coefficients are OpenCV's.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from .atomic import atomic_output
from .errors import InputError
from .json_files import read_json_document

__all__ = ["Camera", "load_camera", "save_camera", "calibrate_chessboard", "CalibrationResult",
           "DEFAULT_HFOV_DEG", "ApproximateCameraWarning"]

CAMERA_FORMAT = "mocap2anim.camera"
#: Horizontal field of view assumed without a camera file (a typical webcam).
DEFAULT_HFOV_DEG = 60.0


class ApproximateCameraWarning(UserWarning):
    """No camera file was given: translations are only approximate."""


@dataclass(frozen=True, slots=True)
class Camera:
    """Pinhole intrinsics with OpenCV distortion.

    Attributes
    ----------
    width_px, height_px : int
    fx, fy, cx, cy : float
        Focal lengths and principal point, pixels.
    distortion : tuple of float
        OpenCV's (k1, k2, p1, p2[, k3[, k4, k5, k6]]).
    approximate : bool
        Made from a field of view, not calibrated.
    """

    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))
    approximate: bool = False

    def __post_init__(self):
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"camera {name} is {v!r}, expected a positive focal length in pixels")
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"camera {name} is {v!r}, expected a number of pixels")
        if len(self.distortion) not in (4, 5, 8, 12, 14):
            raise InputError(f"camera distortion has {len(self.distortion)} coefficients, expected 4, 5, 8, "
                             f"12 or 14")

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.distortion, dtype=np.float64)

    @classmethod
    def from_fov(cls, width_px: int, height_px: int, hfov_deg: float = DEFAULT_HFOV_DEG,
                 warn: bool = True) -> "Camera":
        """An ideal pinhole with square pixels and the given horizontal field of view.

        Warns (:class:`ApproximateCameraWarning`) that translations are then only approximate;
        rotations barely depend on the focal length.
        """
        if not 0 < hfov_deg < 180:
            raise InputError(f"field of view is {hfov_deg} deg, expected between 0 and 180")
        f = (width_px / 2) / math.tan(math.radians(hfov_deg) / 2)
        if warn:
            warnings.warn(f"no camera file: assuming a {hfov_deg:g} deg horizontal field of view "
                          f"(f = {f:.0f} px); translation is only approximate (run 'mocap2anim calibrate')",
                          ApproximateCameraWarning, stacklevel=2)
        return cls(width_px, height_px, f, f, (width_px - 1) / 2, (height_px - 1) / 2, approximate=True)

    def scaled_to(self, width_px: int, height_px: int) -> "Camera":
        """The same camera for a video of another resolution (same aspect ratio)."""
        sx, sy = width_px / self.width_px, height_px / self.height_px
        if abs(sx - sy) > 1e-3:
            raise InputError(f"camera file is for {self.width_px}x{self.height_px}, the video is "
                             f"{width_px}x{height_px}: the aspect ratios differ")
        return Camera(width_px, height_px, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                      (self.cy + 0.5) * sy - 0.5, self.distortion, self.approximate)

    def to_json(self, rms_px: float | None = None) -> dict:
        doc = {"format": CAMERA_FORMAT, "version": 1, "width_px": self.width_px, "height_px": self.height_px,
               "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
               "distortion": list(self.distortion)}
        if rms_px is not None:
            doc["rms_px"] = rms_px
        return doc


def load_camera(path: str | os.PathLike) -> Camera:
    """Read a camera file.

    Raises
    ------
    InputError
        Missing, not JSON, wrong format, or a field with a bad value (named in the message).
    """
    doc = read_json_document(path, "camera file", CAMERA_FORMAT)
    try:
        return Camera(width_px=int(doc["width_px"]), height_px=int(doc["height_px"]), fx=float(doc["fx"]),
                      fy=float(doc["fy"]), cx=float(doc["cx"]), cy=float(doc["cy"]),
                      distortion=tuple(float(v) for v in doc.get("distortion", [0, 0, 0, 0, 0])))
    except KeyError as exc:
        raise InputError(f"camera file {str(path)!r}: field {exc.args[0]!r} is missing") from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"camera file {str(path)!r}: {exc}") from None


def save_camera(camera: Camera, path: str | os.PathLike, force: bool = False,
                rms_px: float | None = None) -> Path:
    """Write a camera file atomically."""
    with atomic_output(path, force) as tmp:
        tmp.write_text(json.dumps(camera.to_json(rms_px), indent=2) + "\n", encoding="utf-8")
    return Path(path)


@dataclass(frozen=True, slots=True)
class CalibrationResult:
    """A calibrated camera and how well it fits.

    Attributes
    ----------
    camera : Camera
    rms_px : float
        RMS reprojection error over all used corners, pixels.
    used : tuple of str
        Images in which the board was found.
    rejected : tuple of str
        Images in which it was not.
    """

    camera: Camera
    rms_px: float
    used: tuple[str, ...]
    rejected: tuple[str, ...]


def calibrate_chessboard(images: Sequence[str | os.PathLike], board: tuple[int, int], square_m: float,
                         charuco_dict: str | None = None) -> CalibrationResult:
    """Calibrate from photos of a chessboard (inner corners ``cols x rows``) or a ChArUco board.

    Parameters
    ----------
    images : sequence of paths
        Photos (or a video's frames saved as images) of the board in varied poses.
    board : (cols, rows)
        Chessboard: inner corners per row and per column. ChArUco: squares per row and per column.
    square_m : float
        Side of one square, metres.
    charuco_dict : str, optional
        A fiducial dictionary name (e.g. ``"4x4_50"``) to use a ChArUco board.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    InputError
        Fewer than three usable views, or images of different sizes.
    """
    import cv2

    from .frames import open_frames

    cols, rows = board
    obj_points, img_points, used, rejected = [], [], [], []
    size = None
    if charuco_dict is not None:
        from .aruco import aruco_dictionary

        charuco = cv2.aruco.CharucoBoard((cols, rows), square_m, square_m * 0.75,
                                         aruco_dictionary(charuco_dict))
        detector = cv2.aruco.CharucoDetector(charuco)
    grid = np.zeros((cols * rows, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    for path in images:
        with open_frames(path) as src:
            frame = next(iter(src))
        grey = cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
        if size is None:
            size = grey.shape[::-1]
        elif grey.shape[::-1] != size:
            raise InputError(f"image {str(path)!r} is {grey.shape[1]}x{grey.shape[0]}, expected "
                             f"{size[0]}x{size[1]} like the first image")
        if charuco_dict is None:
            found, corners = cv2.findChessboardCorners(grey, (cols, rows),
                                                       cv2.CALIB_CB_ADAPTIVE_THRESH
                                                       | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not found:
                rejected.append(str(path))
                continue
            corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1),
                                       (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
            obj_points.append(grid)
            img_points.append(corners)
        else:
            ch_corners, ch_ids, _, _ = detector.detectBoard(grey)
            if ch_ids is None or len(ch_ids) < 6:
                rejected.append(str(path))
                continue
            obj, img = charuco.matchImagePoints(ch_corners, ch_ids)
            obj_points.append(obj.astype(np.float32))
            img_points.append(img.astype(np.float32))
        used.append(str(path))
    if len(used) < 3:
        raise InputError(f"the board was found in {len(used)} of {len(used) + len(rejected)} images, "
                         f"expected at least 3 (check --board: inner corners for a chessboard)")
    assert size is not None, "set by the first image used"
    rms, K, dist, _, _ = cv2.calibrateCamera(obj_points, img_points, size, None, None)
    camera = Camera(size[0], size[1], float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                    tuple(float(v) for v in np.ravel(dist)))
    return CalibrationResult(camera, float(rms), tuple(used), tuple(rejected))
