"""Score the three-marker head tracker on a rendered clip (shared by the tests and bench/markers.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocap2anim.axes import euler_seed_from_quat, quat_angle_between
from mocap2anim.head.three_point import ThreePointTracker, follow
from mocap2anim.track import Warmup


@dataclass
class RigScore:
    condition: str
    method: str
    eligible: int            # frames with all three markers visible and apart
    posed_rate: float        # posed / eligible
    wrong: int               # frames posed more than 5 deg off (any frame)
    median_deg: np.ndarray   # (3,) per-axis (alpha, beta, gamma) over posed frames
    p95_deg: np.ndarray
    max_angle_deg: float     # largest rotation error of a posed frame

    def line(self) -> str:
        return (f"{self.condition:12s} {self.method:16s} posed {100 * self.posed_rate:5.1f} % of "
                f"{self.eligible:3d}, "
                f"wrong {self.wrong:3d}, median {np.round(self.median_deg, 2)} p95 "
                f"{np.round(self.p95_deg, 2)} deg, max {self.max_angle_deg:6.2f} deg")


def angle_errors(est_deg, true_deg):
    return np.abs((est_deg - true_deg + 180) % 360 - 180)


def warm_up_as_track_does(tracker: ThreePointTracker, frames) -> str:
    """Calibrate ``tracker`` as ``track`` does (:class:`mocap2anim.track.Warmup`: the first frames, or
    the next ones when no rig is found there); which frames it used, in words. Raises InputError as
    ``track`` does when no try finds the rig."""
    warmup = Warmup(tracker)
    for image in frames:
        if warmup.add(image, image) is not None:
            return warmup.text()
    warmup.finish()
    return warmup.text()


def score_rig(clip, frames, method: str = "markers3", tracker: ThreePointTracker | None = None) -> RigScore:
    tracker = tracker or ThreePointTracker(clip.camera, approx=method == "markers3-approx")
    if tracker.needs_warmup:
        warm_up_as_track_does(tracker, frames)
    poses = follow(tracker, frames)
    found = np.array([p.found for p in poses])
    q = np.array([p.quat_wxyz for p in poses])
    eligible = clip.visible.all(axis=1) & clip.apart
    err = angle_errors(euler_seed_from_quat(q), euler_seed_from_quat(clip.quat_wxyz))
    angle = np.full(len(frames), np.nan)
    angle[found] = np.rad2deg(quat_angle_between(q[found], clip.quat_wxyz[found]))
    limit = 5.0 if method == "markers3" else 60.0
    wrong = int(np.sum(found & (angle > limit)))
    ok = found & np.isfinite(err).all(axis=1)
    med = np.median(err[ok], axis=0) if ok.any() else np.full(3, np.nan)
    p95 = np.percentile(err[ok], 95, axis=0) if ok.any() else np.full(3, np.nan)
    return RigScore(clip.condition, method, int(eligible.sum()),
                    float(found[eligible].mean()) if eligible.any() else 1.0,
                    wrong, med, p95, float(np.nanmax(angle)) if found.any() else float("nan"))
