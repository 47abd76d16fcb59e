"""Gaze from pupil positions and the measured head pose: eyeballs in 3D, and gaze a rig can use (numpy only).

The pupil tracker's own gaze (:mod:`mocap2anim.eyes.pupils`) reads the pupils' image offsets from a
point on the face, which a turning head disturbs. When the take has the head's pose (rotation,
translation and the camera it was measured with), each eye is an eyeball carried by the head: at the
neutral frames the performer looks at the camera, so the eyeball's centre lies behind the neutral
pupil on the camera's ray, :data:`EYEBALL_RADIUS_M` further on; per frame the head carries the centre,
the pupil's ray meets the eyeball, and the line from centre to pupil is the eye's direction in the
head's frame.

Either way, :func:`plausible_gaze` keeps what a rig can use: the eyes turn within the human range and
together (conjugate gaze plus a small vergence); a frame where one eye leaves that range, or the two
disagree, is lost for both (the timeline bridges it) rather than keyed cross-eyed.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EYEBALL_RADIUS_M", "MAX_YAW_DEG", "MAX_PITCH_DEG", "MAX_VERGENCE_DEG", "MAX_PITCH_DISPARITY_DEG",
           "gaze_from_pose", "plausible_gaze"]

#: Rotation centre of the eye to its apparent pupil, metres: about 11.5 mm in adults (the centre of
#: rotation sits 13.5 mm behind the cornea's apex, the entrance pupil 3 mm behind it).
EYEBALL_RADIUS_M = 0.0115
#: Human eye rotation limits and the most two eyes disagree at a working distance, degrees.
MAX_YAW_DEG = 45.0
MAX_PITCH_DEG = 40.0
MAX_VERGENCE_DEG = 8.0
MAX_PITCH_DISPARITY_DEG = 5.0


def _rays(px: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(..., 2) pixels -> (..., 3) unit rays in the camera frame."""
    h = np.concatenate([px, np.ones(px.shape[:-1] + (1,))], axis=-1) @ np.linalg.inv(K).T
    return h / np.linalg.norm(h, axis=-1, keepdims=True)


def _angles(look: np.ndarray) -> np.ndarray:
    """(..., 3) look directions (camera axes; an eye looking at the camera has z < 0) -> (..., 2) yaw
    (towards +x, the subject's left) and pitch (towards +y, down), degrees."""
    yaw = np.arctan2(look[..., 0], -look[..., 2])
    pitch = np.arctan2(look[..., 1], np.hypot(look[..., 0], look[..., 2]))
    return np.rad2deg(np.stack([yaw, pitch], axis=-1))


def gaze_from_pose(pupils_px: np.ndarray, neutral_px: np.ndarray, rotation: np.ndarray,
                   translation_m: np.ndarray,
                   camera_matrix: np.ndarray, neutral_rotation: np.ndarray, neutral_translation_m: np.ndarray,
                   radius_m: float = EYEBALL_RADIUS_M) -> np.ndarray:
    """Each eye's yaw and pitch in the head's frame, relative to looking at the camera at neutral.

    Parameters
    ----------
    pupils_px : (F, 2, 2) float array
        The subject's left and right pupil per frame, pixels; NaN where lost.
    neutral_px : (2, 2) float array
        Their neutral positions (the performer looking at the camera).
    rotation : (F, 3, 3) float array
        Head rotation in the camera frame; NaN where lost.
    translation_m : (F, 3) float array
        Head origin in the camera frame, metres.
    camera_matrix : (3, 3) float array
    neutral_rotation : (3, 3), neutral_translation_m : (3,)
        The head's neutral pose. The eyes are taken at the depth of the head's origin (for a
        forehead fiducial they sit 1-2 cm deeper: a 3 % error of scale, so of angle).
    radius_m : float

    Returns
    -------
    (F, 2, 2) float array
        Per frame, per eye (left, right): yaw (towards the subject's left) and pitch (down), degrees;
        NaN where the pupil, the pose, or the ray's meeting with the eyeball is missing.
    """
    K = np.asarray(camera_matrix, float)
    R = np.asarray(rotation, float)
    t = np.asarray(translation_m, float)
    R0, t0 = np.asarray(neutral_rotation, float), np.asarray(neutral_translation_m, float)
    ray0 = _rays(np.asarray(neutral_px, float), K)                          # (2, 3)
    pupil0 = ray0 * (t0[2] / ray0[:, 2:])                                    # at the head origin's depth
    centre0 = pupil0 + radius_m * ray0                                       # behind, along the ray
    look0 = _angles((pupil0 - centre0) / radius_m)                           # (2, 2): at the camera
    # Carry the centres with the head: camera <- head frame at neutral <- head frame now.
    centre_head = np.einsum("ji,ej->ei", R0, centre0 - t0)                   # (2, 3) head frame
    centres = np.einsum("fij,ej->fei", R, centre_head) + t[:, None, :]       # (F, 2, 3)
    rays = _rays(np.where(np.isfinite(pupils_px), pupils_px, 0.0), K)        # (F, 2, 3)
    # The ray's nearer meeting with the sphere |s ray - c| = r.
    b = np.einsum("fei,fei->fe", rays, centres)
    disc = b ** 2 - (np.einsum("fei,fei->fe", centres, centres) - radius_m ** 2)
    with np.errstate(invalid="ignore"):
        s = b - np.sqrt(disc)
    pupil = s[..., None] * rays
    look_cam = (pupil - centres) / radius_m
    look_head = np.einsum("fji,fej->fei", R, look_cam)                       # into the head frame...
    look_neutral = np.einsum("ij,fej->fei", R0, look_head)                   # ...drawn at the neutral pose
    angles = _angles(look_neutral) - look0[None]
    lost = ~np.isfinite(pupils_px).all(axis=-1) | ~(disc >= 0) | ~np.isfinite(R).all(axis=(1, 2))[:, None]
    return np.where(lost[..., None], np.nan, angles)


def plausible_gaze(left_deg: np.ndarray, right_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keep the frames where both eyes turn within the human range and together.

    Parameters
    ----------
    left_deg, right_deg : (F, 2) float arrays
        Yaw and pitch per eye, degrees (NaN where lost).

    Returns
    -------
    left_deg, right_deg : (F, 2) float arrays
        NaN for both eyes where either is lost, out of range (:data:`MAX_YAW_DEG`,
        :data:`MAX_PITCH_DEG`) or the two disagree (vergence beyond :data:`MAX_VERGENCE_DEG`, pitch
        beyond :data:`MAX_PITCH_DISPARITY_DEG`).
    rejected : (F,) bool
        Frames dropped here (not counting frames already lost).
    """
    L, Rr = np.asarray(left_deg, float), np.asarray(right_deg, float)
    seen = np.isfinite(L).all(axis=1) & np.isfinite(Rr).all(axis=1)
    with np.errstate(invalid="ignore"):
        in_range = ((np.abs(L[:, 0]) <= MAX_YAW_DEG) & (np.abs(Rr[:, 0]) <= MAX_YAW_DEG)
                    & (np.abs(L[:, 1]) <= MAX_PITCH_DEG) & (np.abs(Rr[:, 1]) <= MAX_PITCH_DEG))
        together = ((np.abs(L[:, 0] - Rr[:, 0]) <= MAX_VERGENCE_DEG)
                    & (np.abs(L[:, 1] - Rr[:, 1]) <= MAX_PITCH_DISPARITY_DEG))
    keep = seen & in_range & together
    nan = np.full_like(L, np.nan)
    return np.where(keep[:, None], L, nan), np.where(keep[:, None], Rr, nan), seen & ~keep
