"""Square-marker dictionaries (ArUco, AprilTag) by name, for the fiducial head tracker and ChArUco
calibration alike (neither imports the other)."""

from __future__ import annotations

import cv2

from .errors import InputError

__all__ = ["DICTIONARIES", "aruco_dictionary"]

DICTIONARIES = {
    "apriltag_16h5": cv2.aruco.DICT_APRILTAG_16h5,
    "apriltag_25h9": cv2.aruco.DICT_APRILTAG_25h9,
    "apriltag_36h10": cv2.aruco.DICT_APRILTAG_36h10,
    "apriltag_36h11": cv2.aruco.DICT_APRILTAG_36h11,
    "aruco_original": cv2.aruco.DICT_ARUCO_ORIGINAL,
    "aruco_mip_36h12": cv2.aruco.DICT_ARUCO_MIP_36h12,
    **{f"{n}x{n}_{k}": getattr(cv2.aruco, f"DICT_{n}X{n}_{k}") for n in (4, 5, 6, 7)
       for k in (50, 100, 250, 1000)},
}


def aruco_dictionary(name: str) -> "cv2.aruco.Dictionary":
    """The predefined dictionary called ``name`` (e.g. ``"apriltag_36h11"``, ``"4x4_50"``)."""
    key = name.lower().replace("-", "_")
    if key not in DICTIONARIES:
        raise InputError(f"--fiducial-dict is {name!r}, expected one of {', '.join(sorted(DICTIONARIES))}")
    return cv2.aruco.getPredefinedDictionary(DICTIONARIES[key])
