"""A 2D face of given proportions with MPEG-4 feature points, and expressions given in FAP values.

Positions are image pixels (x right, y down) of a frontal, non-mirrored view: the face's left is the
image's right.
"""

from __future__ import annotations

import numpy as np

from mocap2anim.mpeg4 import FAP_BY_NAME, Fapus

#: Feature points tracked by the test faces (a superset of the seed's 8- and 11-marker set-ups).
POINTS = ("2.1", "2.2", "2.3", "2.4", "2.5", "3.1", "3.2", "3.3", "3.4", "3.5", "3.6", "4.1", "4.2", "4.3",
          "4.4", "4.5", "4.6", "8.1", "8.2", "8.3", "8.4", "9.1", "9.2", "9.15", "11.1")


def neutral_face(es: float = 120.0, mw: float = 95.0, mns: float = 40.0, ens: float = 75.0,
                 irisd: float = 20.0, centre=(320.0, 240.0)) -> dict[str, np.ndarray]:
    """Neutral FDP positions for a face with these distances (pixels)."""
    cx, cy = centre
    eye_y = cy - ens * 0.6
    nose_y = eye_y + ens
    mouth_y = nose_y + mns
    p = {
        "3.5": (cx + es / 2, eye_y),
        "3.6": (cx - es / 2, eye_y),                # pupils (left is image right)
        "3.1": (cx + es / 2, eye_y - irisd / 2), "3.2": (cx - es / 2, eye_y - irisd / 2),
        "3.3": (cx + es / 2, eye_y + irisd / 2), "3.4": (cx - es / 2, eye_y + irisd / 2),
        "4.1": (cx + es * 0.2, eye_y - 0.5 * ens), "4.2": (cx - es * 0.2, eye_y - 0.5 * ens),
        "4.3": (cx + es * 0.5, eye_y - 0.6 * ens), "4.4": (cx - es * 0.5, eye_y - 0.6 * ens),
        "4.5": (cx + es * 0.8, eye_y - 0.5 * ens), "4.6": (cx - es * 0.8, eye_y - 0.5 * ens),
        "9.15": (cx, nose_y), "9.1": (cx + es * 0.15, nose_y - 0.1 * ens),
        "9.2": (cx - es * 0.15, nose_y - 0.1 * ens),
        "8.1": (cx, mouth_y - 0.12 * mns), "2.2": (cx, mouth_y), "2.3": (cx, mouth_y + 0.02 * mns),
        "8.2": (cx, mouth_y + 0.3 * mns), "8.3": (cx + mw / 2, mouth_y), "8.4": (cx - mw / 2, mouth_y),
        "2.4": (cx + mw * 0.45, mouth_y), "2.5": (cx - mw * 0.45, mouth_y),
        "2.1": (cx, mouth_y + 1.2 * mns), "11.1": (cx, eye_y - 1.6 * ens),
    }
    return {k: np.array(v, dtype=np.float64) for k, v in p.items()}


def true_fapus(es=120.0, mw=95.0, mns=40.0, ens=75.0, irisd=20.0) -> Fapus:
    return Fapus(IRISD=irisd / 1024, ES=es / 1024, ENS=ens / 1024, MNS=mns / 1024, MW=mw / 1024)


def express(neutral: dict[str, np.ndarray], fapus: Fapus, faps: dict[str, float]) -> dict[str, np.ndarray]:
    """Move each FAP's feature point by value * FAPU along the FAP's axis (face -> image coordinates)."""
    out = {k: v.copy() for k, v in neutral.items()}
    for name, value in faps.items():
        fap = FAP_BY_NAME[name]
        d = fap.axis[:2] * value * fapus.unit(fap.unit)
        out[fap.fdp] += np.array([d[0], -d[1]])
    return out
