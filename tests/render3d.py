"""3D truth: a performer rendered with Blender (the PyPI ``bpy``, Workbench), with everything the
trackers estimate known exactly.

The performer is built here from its own numbers, not from the library's models:

- a head (an ellipsoid with a nose and a brow ridge) wearing a real portrait (scikit-image's astronaut;
  its colours scaled for a darker face on request, :data:`SKINS`) projected from the front, with two
  holes where the eyes are and a slit between the lips;
- eyeballs (sclera, iris, pupil, on a sphere of :data:`EYEBALL_RADIUS_M`, glossy: the key light leaves a
  small glint on the cornea; the iris brown, blue, light blue, grey or hazel, :data:`IRISES`) that turn in
  their sockets by a known gaze, and upper lids (a skin shell with a lash line) that close over them;
- a face that deforms: shape keys (jaw open, smile left/right, brows up left/right, upper lip up) move
  the skin and the texture with it (the jaw takes the skin below the slit down, so the mouth opens onto
  a dark cavity, the upper teeth showing); coloured facial markers (small spheres) sit on the skin at their
  MPEG-4 feature points and move with it;
- a 30 mm AprilTag 36h11 on a band on the forehead; a real photograph (scikit-image's coffee) behind.

It is driven by a known animation (:func:`performance`): head rotation and translation, shape values,
gaze in degrees, lid closure. :func:`render_clip` writes the video (H.264, noise added before encoding)
and the truth: head pose in the camera frame (OpenCV axes), 3D and 2D marker positions with their
visibility (a ray cast: the nose hides a cheek when the head turns), pupils in pixels, gaze, blink state,
FAP values. The FAP truth is measured on the animated points themselves (their displacement in the head's
frame along the direction each FAP names, in this performer's own FAPUs), so a wrong axis or sign in
``mocap2anim.mpeg4`` disagrees with it.

Renders are cached by a hash of this file and the arguments (:func:`cached_clip`), so a test run renders
each clip once.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

W, H, FPS = 640, 480, 30
FOCAL_PX = 900.0
#: The portrait's pixels per metre on the face, and the image point that sits between the eyes.
TEXTURE_PX_PER_M = 726.0
TEXTURE_EYES_PX = (224.2, 101.3)
HEAD_RADII = (0.076, 0.095, 0.118)        # Blender axes: half width (x), half depth (y), half height (z)
EYE_Z = 0.030
EYE_X = 0.031                              # half the eye separation (62 mm between the pupils)
EYEBALL_RADIUS_M = 0.0118
EYE_DEPTH_M = 0.0125                       # eyeball centre behind the skin surface
IRIS_DEG, PUPIL_DEG = 31.0, 11.0           # angular radii on the eyeball
#: Iris colours (linear RGB): a light iris is no darker than the skin's shadows, only its pupil is dark.
IRISES = {"brown": (0.32, 0.2, 0.1), "blue": (0.30, 0.40, 0.52), "light blue": (0.42, 0.55, 0.68),
          "grey": (0.45, 0.52, 0.50), "hazel": (0.36, 0.40, 0.26)}
#: The portrait's colours scaled (a darker face under the same light; hair and brows darken with it).
SKINS = {"portrait": (1.0, 1.0, 1.0), "darker": (0.85, 0.85, 0.85), "dark": (0.65, 0.585, 0.52),
         "darkest": (0.45, 0.41, 0.38)}
HOLE = (0.0105, 0.0052)                    # eye opening half width, half height
# Elevation of the upper lid's margin (shut: the lashes along the opening's lower edge).
LID_OPEN_DEG, LID_CLOSED_DEG = 48.0, -27.0
TAG_M = 0.030
TAG_Z = 0.083
MARKER_RADIUS_M = 0.0032
HEAD_DISTANCE_M = 0.55

#: Feature points as (x, z) on the skin: measured on the portrait (image point -> metres).
def _fdp_from_px(px: float | np.ndarray, py: float | np.ndarray) -> tuple:
    """Portrait pixels (scalars or arrays) -> head-local (x, z), metres."""
    return ((px - TEXTURE_EYES_PX[0]) / TEXTURE_PX_PER_M,
            EYE_Z + (TEXTURE_EYES_PX[1] - py) / TEXTURE_PX_PER_M)


FDP_XZ = {
    "2.1": _fdp_from_px(224.5, 178), "8.1": _fdp_from_px(224.5, 137), "8.2": _fdp_from_px(224.5, 153),
    "8.3": _fdp_from_px(244, 142.5), "8.4": _fdp_from_px(205, 143),
    "4.1": _fdp_from_px(238, 88), "4.2": _fdp_from_px(210, 88), "4.5": _fdp_from_px(260, 92),
    "4.6": _fdp_from_px(191, 92), "9.1": _fdp_from_px(234, 130), "9.2": _fdp_from_px(215, 130),
    "9.3": _fdp_from_px(224.5, 126), "9.15": _fdp_from_px(224.5, 128.5),
}
#: The FAP each marked point drives, and the head-frame direction (Blender axes: +x the face's own left,
#: +z up) of a positive value, written from the MPEG-4 standard's words ("raise" is up, "stretch_l" is
#: towards the face's left), with this performer's FAPU.
FAP_TRUTH = {
    "open_jaw": ("2.1", (0, 0, -1), "MNS"), "lower_t_midlip_o": ("8.1", (0, 0, -1), "MNS"),
    "raise_b_midlip_o": ("8.2", (0, 0, 1), "MNS"),
    "stretch_l_cornerlip_o": ("8.3", (1, 0, 0), "MW"), "stretch_r_cornerlip_o": ("8.4", (-1, 0, 0), "MW"),
    "raise_l_cornerlip_o": ("8.3", (0, 0, 1), "MNS"), "raise_r_cornerlip_o": ("8.4", (0, 0, 1), "MNS"),
    "raise_l_i_eyebrow": ("4.1", (0, 0, 1), "ENS"), "raise_r_i_eyebrow": ("4.2", (0, 0, 1), "ENS"),
    "raise_l_o_eyebrow": ("4.5", (0, 0, 1), "ENS"), "raise_r_o_eyebrow": ("4.6", (0, 0, 1), "ENS"),
}
#: The demo's marker set: colour per feature point.
MARKER_COLOURS = {"4.1": "green", "4.2": "green", "4.5": "green", "4.6": "green", "8.1": "blue",
                  "8.2": "blue", "8.3": "blue", "8.4": "blue", "2.1": "blue", "9.1": "magenta",
                  "9.2": "magenta"}
RGB = {"green": (0.16, 0.78, 0.22), "blue": (0.08, 0.35, 0.9), "magenta": (0.82, 0.16, 0.78)}


def _relief(x, z):
    """How far the nose and the brow ridge stand out of the ellipsoid (metres) at (x, z)."""
    nose = 0.016 * np.exp(-0.5 * ((x / 0.009) ** 2 + ((z + 0.004) / 0.016) ** 2))
    ridge = 0.006 * np.exp(-0.5 * ((z - 0.046) / 0.007) ** 2 - 0.5 * (x / 0.042) ** 4)
    return nose + ridge


def surface_y(x, z):
    """The front skin's y (Blender: the face looks along -y) at (x, z), head-local metres."""
    a, b, c = HEAD_RADII
    inside = np.clip(1 - (np.asarray(x) / a) ** 2 - (np.asarray(z) / c) ** 2, 0, None)
    return -b * np.sqrt(inside) - _relief(x, z)


def surface_normal(x, z, eps=1e-4):
    p = lambda x_, z_: np.array([x_, surface_y(x_, z_), z_])
    n = np.cross(p(x, z + eps) - p(x, z - eps), p(x + eps, z) - p(x - eps, z))
    return n / np.linalg.norm(n)


# --------------------------------------------------------------------------------------------------
# Shapes: displacement of a skin point per unit shape value (head-local metres).

def _gauss(x, z, cx, cz, s):
    return np.exp(-0.5 * ((x - cx) ** 2 + (z - cz) ** 2) / s ** 2)


#: The mouth's opening: a slit in the skin from lip corner to lip corner along the lower edge of the
#: portrait's upper teeth (texture pixels: the corners at (204.5, 141) and (243.5, 141), 7.3 px lower in
#: the middle). The jaw moves the skin below it, so the mouth opens onto a dark cavity.
MOUTH_CORNERS_PX = ((204.5, 141.0), (243.5, 141.0))
MOUTH_SAG_PX = 7.3


def _mouth_middle_and_half_width() -> tuple[float, float]:
    """Head-local x of the middle between the lip corners and half their distance, metres."""
    (x0, _), (x1, _) = (_fdp_from_px(*corner) for corner in MOUTH_CORNERS_PX)
    return 0.5 * (x0 + x1), 0.5 * (x1 - x0)


def _across_mouth(x: np.ndarray) -> np.ndarray:
    """Head-local x (metres) as -1 .. 1 from lip corner to lip corner; (N,)."""
    middle, half = _mouth_middle_and_half_width()
    return (np.asarray(x, float) - middle) / half


def mouth_slit_z(x: np.ndarray) -> np.ndarray:
    """The slit's z at head-local x (metres), and NaN beyond the lip corners; (N,)."""
    u = _across_mouth(x)
    _, z = _fdp_from_px(0.0, MOUTH_CORNERS_PX[0][1] + MOUTH_SAG_PX * (1 - u ** 2))
    return np.where(np.abs(u) < 1, z, np.nan)


def _mouth_span(x: np.ndarray) -> np.ndarray:
    """1 in the middle of the mouth, falling to 0 at the lip corners and beyond; (N,)."""
    return np.clip(1 - _across_mouth(x) ** 2, 0, 1)


def shape_offsets(x: np.ndarray, z: np.ndarray) -> dict[str, np.ndarray]:
    """{shape: (N, 3) displacement at full value} for skin points (x, z) on the front of the head.

    The jaw moves the skin below the mouth's slit (:func:`mouth_slit_z`) down as one piece in the
    middle of the mouth, less towards the lip corners; the skin above the slit (the upper lip and
    teeth) stays, so the mouth opens."""
    x, z = np.asarray(x, float), np.asarray(z, float)
    mouth_z = FDP_XZ["8.3"][1]
    out = {}
    ramp = np.clip((mouth_z - 0.006 - z) / 0.018, 0, 1)
    span = _mouth_span(x)
    with np.errstate(invalid="ignore"):
        below = z < mouth_slit_z(x)                       # False beyond the corners (NaN)
    jaw = np.where(below, np.maximum(ramp, span), ramp * (1 - span)) * np.exp(-0.5 * (x / 0.05) ** 2)
    out["jaw_open"] = np.stack([0 * x, -0.002 * jaw, -0.011 * jaw], -1)
    for side, sign in (("L", 1), ("R", -1)):
        cx, cz = FDP_XZ["8.3"][0] * sign, FDP_XZ["8.3"][1]
        g = _gauss(x, z, cx, cz, 0.009)
        out[f"smile_{side}"] = np.stack([sign * 0.0045 * g, 0 * g, 0.0035 * g], -1)
        g = np.exp(-0.5 * (((x - sign * 0.034) / 0.022) ** 2 + ((z - 0.047) / 0.007) ** 2))
        out[f"brow_up_{side}"] = np.stack([0 * g, 0 * g, 0.0055 * g], -1)
    g = _gauss(x, z, 0.0, FDP_XZ["8.1"][1], 0.007)
    out["upper_lip_up"] = np.stack([0 * g, 0 * g, 0.003 * g], -1)
    return out


SHAPES = ("jaw_open", "smile_L", "smile_R", "brow_up_L", "brow_up_R", "upper_lip_up")


# --------------------------------------------------------------------------------------------------
# The animation.

@dataclass
class Performance:
    """What the performer does, per frame.

    Attributes
    ----------
    time_s : (F,) seconds
    head_rot_deg : (F, 3) yaw (towards the face's left), pitch (down), roll (towards the face's right),
        degrees, applied as R = Rz(yaw) Rx(pitch) Ry(roll) in Blender axes
    head_pos_m : (F, 3) head centre, Blender world (camera at the origin looking along +y)
    shapes : {name: (F,)} shape values 0..1
    gaze_deg : (F, 2) yaw (towards the face's left) and pitch (down) of both eyes, degrees
    closure : (F,) upper lid closure, 0 open .. 1 shut
    """

    time_s: np.ndarray
    head_rot_deg: np.ndarray
    head_pos_m: np.ndarray
    shapes: dict
    gaze_deg: np.ndarray
    closure: np.ndarray


def _bump(t, start, stop):
    u = np.clip((t - start) / (stop - start), 0, 1)
    return np.sin(np.pi * u) ** 2


def performance(n: int = 90, fps: int = FPS, head_deg: float = 1.0, gaze_deg: float = 1.0,
                blinks_s: tuple[float, ...] = (1.25, 2.35),
                distance_m: float = HEAD_DISTANCE_M) -> Performance:
    """The test animation: neutral for 0.5 s (the trackers' neutral), then head, face and eyes moving.

    ``head_deg`` and ``gaze_deg`` scale the head and eye motion (0 holds them still); ``distance_m`` is
    the head's from the camera (beyond 1.5 m, put the background farther: ``background_m``).
    """
    t = np.arange(n) / fps
    on = np.clip((t - 0.5) / 0.4, 0, 1)
    on = on * on * (3 - 2 * on)
    rot = head_deg * on[:, None] * np.column_stack([
        16 * np.sin(2 * np.pi * (t - 0.5) / 2.6), 8 * np.sin(2 * np.pi * (t - 0.5) / 1.9),
        6 * np.sin(2 * np.pi * (t - 0.5) / 3.1)])
    pos = np.column_stack([0.015 * on * np.sin(2 * np.pi * t / 2.9), distance_m + 0.02 * on * np.sin(t),
                           0.01 * on * np.sin(2 * np.pi * t / 2.3)])
    shapes = {"jaw_open": 0.9 * _bump(t, 0.7, 1.7), "smile_L": _bump(t, 1.5, 2.5),
              "smile_R": 0.7 * _bump(t, 1.8, 2.8), "brow_up_L": _bump(t, 2.0, 2.9),
              "brow_up_R": 0.8 * _bump(t, 0.9, 1.9), "upper_lip_up": _bump(t, 2.2, 3.0)}
    gaze = gaze_deg * on[:, None] * np.column_stack([22 * np.sin(2 * np.pi * (t - 0.5) / 1.7),
                                                    12 * np.sin(2 * np.pi * (t - 0.5) / 2.3 + 0.8)])
    closure = np.zeros(n)
    for b in blinks_s:        # 2 frames closing, 3 shut, 2 opening
        k = int(round(b * fps))
        ramp = [0.5, 0.85, 1, 1, 1, 0.85, 0.5]
        for i, c in enumerate(ramp):
            if 0 <= k + i - 1 < n:
                closure[k + i - 1] = max(closure[k + i - 1], c)
    return Performance(t, rot, pos, shapes, gaze, closure)


SWAY_YAW_DEG, SWAY_PERIOD_S = 35.0, 2.4


def sway(n: int = 80, seed: int = 9) -> Performance:
    """A head swaying +-35 deg in yaw through frontal, filmed at a variable rate (25-45 ms between
    frames, as a phone does), face and eyes still: the fiducial's export test."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.025, 0.045, n - 1))])
    yaw = SWAY_YAW_DEG * np.sin(2 * np.pi * t / SWAY_PERIOD_S)
    rot = np.column_stack([yaw, np.zeros(n), np.zeros(n)])
    pos = np.tile([0.0, HEAD_DISTANCE_M, 0.0], (n, 1))
    return Performance(t, rot, pos, {s: np.zeros(n) for s in SHAPES}, np.zeros((n, 2)), np.zeros(n))


def turn(n: int = 42, yaw_deg: float = 40.0) -> Performance:
    """A head that turns fast to ``yaw_deg`` (40) to one side, blinks there, and swings to 0.9 of it the
    other way (up to 4.5 deg a frame at 40), eyes moving: the pupil tracker's turned-head test.
    Neutral for the first 10 frames."""
    t = np.arange(n) / FPS
    k = np.arange(n, dtype=float)
    ramp = lambda a, b: np.clip((k - a) / (b - a), 0, 1) ** 2 * (3 - 2 * np.clip((k - a) / (b - a), 0, 1))
    yaw = yaw_deg * (ramp(10, 19) - 1.9 * ramp(27, 41))
    rot = np.column_stack([yaw, 6.0 * np.sin(k / 7.0) * ramp(8, 14), 4.0 * ramp(12, 30)])
    pos = np.column_stack([0.01 * ramp(10, 30), np.full(n, HEAD_DISTANCE_M), np.zeros(n)])
    gaze = np.column_stack([12.0 * np.sin(k / 5.0), 6.0 * np.cos(k / 6.0) - 6.0]) * ramp(10, 14)[:, None]
    closure = np.zeros(n)
    closure[20:27] = [0.5, 0.85, 1, 1, 1, 0.85, 0.5]
    return Performance(t, rot, pos, {s: np.zeros(n) for s in SHAPES}, gaze, closure)


#: Head poses (yaw, pitch, roll, degrees) turned 30-41 deg, rolled and pitched, to both sides: the far eye
#: near the head's outline, the near one where a face box found on the turned head has its middle.
TURNED_POSES = ((34, 20, 11), (39, 21, 13), (41, 19, 15), (41, 15, 15), (39, 10, 16), (34, 3, 15),
                (-34, -13, -5), (-39, -7, -8), (-41, 0, -10), (-41, 7, -12), (-39, 13, -14), (-34, 17, -15))


def turned_poses() -> Performance:
    """One frame for each of :data:`TURNED_POSES`, eyes open and ahead, face neutral: each frame is a take
    (or a batch chunk) that starts on a turned head."""
    n = len(TURNED_POSES)
    rot = np.array(TURNED_POSES, float)
    pos = np.column_stack([np.zeros(n), np.full(n, HEAD_DISTANCE_M), np.zeros(n)])
    return Performance(np.arange(n) / FPS, rot, pos, {s: np.zeros(n) for s in SHAPES}, np.zeros((n, 2)),
                       np.zeros(n))


def sway_rotation(t: np.ndarray) -> np.ndarray:
    """The sway's true head rotation at any times (F,), OpenCV camera axes, (F, 3, 3)."""
    yaw = SWAY_YAW_DEG * np.sin(2 * np.pi * np.asarray(t) / SWAY_PERIOD_S)
    return np.array([BLENDER_TO_CV @ head_matrix(np.array([y, 0, 0])) @ BLENDER_TO_CV.T for y in yaw])


def sway_key_errors(times_s: np.ndarray, head_quat_wxyz: np.ndarray) -> np.ndarray:
    """Degrees, per key (F,): a sway's keyed head rotations (F, 4) at ``times_s`` (F,), relative to the
    first key, against the sway's true rotation at each key's own time relative to the true first key
    (what an animator measures from)."""
    from mocap2anim.axes import quat_angle_between, quat_conjugate, quat_from_matrix, quat_multiply

    q = np.asarray(head_quat_wxyz, np.float64)
    keyed = quat_multiply(quat_conjugate(q[:1]), q)
    R = sway_rotation(times_s)
    truth = np.array([quat_from_matrix(R[0].T @ Rk) for Rk in R])
    return np.rad2deg(quat_angle_between(keyed, truth))


# --------------------------------------------------------------------------------------------------
# Geometry helpers (no bpy).

def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def head_matrix(rot_deg: np.ndarray) -> np.ndarray:
    """Head rotation in Blender world axes, (3, 3). Yaw turns the face (-y) towards +x (its left)."""
    yaw, pitch, roll = np.deg2rad(rot_deg)
    # pitch down: the face's forward (-y) tips to -z, a rotation about +x; roll towards the face's right
    # (-x) for the top of the head: a rotation about -y... about the face's forward axis (-y), positive.
    return _rz(yaw) @ _rx(pitch) @ _ry(-roll)


def eye_matrix(gaze_deg: np.ndarray) -> np.ndarray:
    """An eyeball's rotation in the head's frame: yaw towards +x (the face's left), pitch down."""
    yaw, pitch = np.deg2rad(gaze_deg)
    return _rz(yaw) @ _rx(pitch)


#: Blender world -> OpenCV camera axes for a camera at the origin looking along +y, z up.
BLENDER_TO_CV = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


def camera_matrix() -> np.ndarray:
    """The intrinsics in OpenCV's convention (pixel centres at integers), (3, 3)."""
    return np.array([[FOCAL_PX, 0, W / 2 - 0.5], [0, FOCAL_PX, H / 2 - 0.5], [0, 0, 1.0]])


def project(world: np.ndarray) -> np.ndarray:
    """Blender world points (..., 3) -> pixels (..., 2)."""
    cam = np.asarray(world) @ BLENDER_TO_CV.T
    uvw = cam @ camera_matrix().T
    return uvw[..., :2] / uvw[..., 2:]


def eye_centres() -> np.ndarray:
    """(2, 3) head-local eyeball centres: the subject's left (+x) first."""
    out = []
    for sign in (1, -1):
        x = sign * EYE_X
        out.append([x, surface_y(x, EYE_Z) + EYE_DEPTH_M, EYE_Z])
    return np.array(out)


def marker_points(shape_values: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """{FDP: (3,) head-local marker centre} with the shapes at the given values (neutral if None)."""
    out = {}
    for fdp, (x, z) in FDP_XZ.items():
        base = np.array([x, surface_y(x, z), z])
        n = surface_normal(x, z)
        n = n if n[1] < 0 else -n                          # outwards: towards -y on the face
        p = base + n * 0.55 * MARKER_RADIUS_M
        if shape_values:
            offs = shape_offsets(np.array([x]), np.array([z]))
            for name, v in shape_values.items():
                p = p + v * offs[name][0]
        out[fdp] = p
    return out


def fapus_m() -> dict[str, float]:
    """This performer's FAPUs (metres per unit), from its own neutral points."""
    m = marker_points()
    es = 2 * EYE_X
    mw = float(np.linalg.norm(m["8.3"] - m["8.4"]))
    mns = float(m["9.15"][2] - m["8.1"][2])
    ens = float(EYE_Z - m["9.15"][2])
    return {"ES": es / 1024, "MW": mw / 1024, "MNS": mns / 1024, "ENS": ens / 1024}


def truth_faps(perf: Performance) -> dict[str, np.ndarray]:
    """{FAP name: (F,)} measured on the animated points (head frame, this performer's FAPUs)."""
    units = fapus_m()
    neutral = marker_points()
    out = {name: np.zeros(len(perf.time_s)) for name in FAP_TRUTH}
    for k in range(len(perf.time_s)):
        moved = marker_points({s: float(v[k]) for s, v in perf.shapes.items()})
        for name, (fdp, direction, unit) in FAP_TRUTH.items():
            out[name][k] = float((moved[fdp] - neutral[fdp]) @ np.array(direction, float)) / units[unit]
    return out


# --------------------------------------------------------------------------------------------------
# The Blender scene.

def _image(bpy, name: str, rgb: np.ndarray):
    """A packed Blender image from an (h, w, 3) float RGB array (row 0 at the top)."""
    h, w = rgb.shape[:2]
    img = bpy.data.images.new(name, w, h)
    rgba = np.concatenate([rgb[::-1], np.ones((h, w, 1))], axis=2).astype(np.float32)
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    return img


def _material(bpy, name: str, image):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Cubic"
    nt.links.new(tex.outputs[0], nt.nodes["Principled BSDF"].inputs[0])
    nt.nodes.active = tex
    return mat


def _flat(bpy, name, rgb):
    return _material(bpy, name, _image(bpy, name, np.ones((2, 2, 3)) * np.array(rgb)))


def _mesh(bpy, name, verts, faces, uvs=None):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(v) for v in verts], [], [tuple(f) for f in faces])
    if uvs is not None:
        layer = me.uv_layers.new(name="UV")
        loops = np.zeros(len(me.loops), dtype=np.int64)
        me.loops.foreach_get("vertex_index", loops)
        layer.data.foreach_set("uv", uvs[loops].ravel())
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _grid_sphere(rows, cols):
    """A lat-long unit sphere with poles on z: vertices (V, 3) and quad/tri faces."""
    verts = [(0, 0, 1.0)]
    for r in range(1, rows):
        phi = np.pi * r / rows
        for c in range(cols):
            th = 2 * np.pi * c / cols
            verts.append((np.sin(phi) * np.cos(th), np.sin(phi) * np.sin(th), np.cos(phi)))
    verts.append((0, 0, -1.0))
    faces = [(0, 1 + c, 1 + (c + 1) % cols) for c in range(cols)]
    for r in range(rows - 2):
        for c in range(cols):
            a, b = 1 + r * cols + c, 1 + r * cols + (c + 1) % cols
            faces.append((a, a + cols, b + cols, b))
    last, base = len(verts) - 1, 1 + (rows - 2) * cols
    faces += [(last, base + (c + 1) % cols, base + c) for c in range(cols)]
    return np.array(verts), faces


def _portrait_rgb() -> np.ndarray:
    import skimage.data

    return skimage.data.astronaut().astype(np.float64) / 255.0


def _texture_uv(x, z):
    px = TEXTURE_EYES_PX[0] + x * TEXTURE_PX_PER_M
    py = TEXTURE_EYES_PX[1] + (EYE_Z - z) * TEXTURE_PX_PER_M
    return np.column_stack([px / 512.0, 1 - py / 512.0])


def _build_head(bpy, skin_rgb=(1.0, 1.0, 1.0)):
    a, b, c = HEAD_RADII
    unit, faces = _grid_sphere(120, 160)
    v = unit * [a, b, c]
    front = v[:, 1] < 0
    v[front, 1] -= _relief(v[front, 0], v[front, 2])
    centres = eye_centres()
    with np.errstate(invalid="ignore"):
        above_slit = v[:, 2] - mouth_slit_z(v[:, 0])      # NaN beyond the lip corners
    keep, cut, slit = [], np.zeros(len(v), bool), np.zeros(len(v), bool)
    for f in faces:
        fc = v[list(f)].mean(axis=0)
        hole = any(((fc[0] - e[0]) / HOLE[0]) ** 2 + ((fc[2] - e[2]) / HOLE[1]) ** 2 < 1 for e in centres)
        side = above_slit[list(f)]
        across = bool(np.isfinite(side).all() and side.min() < 0 < side.max())
        if fc[1] < 0 and across:
            slit[list(f)] = True
        elif not (hole and fc[1] < 0):
            keep.append(f)
        else:
            cut[list(f)] = True
    # Snap the vertices on each hole's rim onto its ellipse, so the eye opening is smooth, not stepped.
    used = np.zeros(len(v), bool)
    used[np.array([i for f in keep for i in f])] = True
    for i in np.flatnonzero(used & cut & front):
        e = centres[np.argmin(np.abs(centres[:, 0] - v[i, 0]))]
        dx, dz = v[i, 0] - e[0], v[i, 2] - e[2]
        r = np.hypot(dx / HOLE[0], dz / HOLE[1])
        if r > 0:
            v[i, 0], v[i, 2] = e[0] + dx / r, e[2] + dz / r
            v[i, 1] = surface_y(v[i, 0], v[i, 2])
    # The mouth: the faces across the slit are gone; their vertices above it close down onto it and
    # those below close up, 10 um apart, so that the closed mouth shows the portrait as it is.
    for i in np.flatnonzero(used & slit):
        v[i, 2] = mouth_slit_z(v[i, 0]) + np.copysign(1e-5, above_slit[i])
        v[i, 1] = surface_y(v[i, 0], v[i, 2])
    ob = _mesh(bpy, "Head", v, keep, _texture_uv(v[:, 0], v[:, 2]))
    ob.data.materials.append(_material(bpy, "Skin", _image(bpy, "Portrait", _portrait_rgb() * skin_rgb)))
    ob.shape_key_add(name="Basis", from_mix=False)
    offs = shape_offsets(v[:, 0], v[:, 2])
    for name in SHAPES:
        kb = ob.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", (v + offs[name] * front[:, None]).ravel())
        kb.value = 0.0
    return ob


def _band(rows: int, stops: list[tuple[float, tuple[float, float, float]]]) -> np.ndarray:
    """A (rows, 4, 3) texture whose colour depends on the row: stops (fraction from the top, RGB)."""
    img = np.zeros((rows, 4, 3))
    for r in range(rows):
        u = (r + 0.5) / rows
        colour = stops[-1][1]
        for limit, rgb in stops:
            if u <= limit:
                colour = rgb
                break
        img[r] = colour
    return img


def _build_eye(bpy, name, centre, parent, iris_rgb):
    unit, faces = _grid_sphere(64, 64)
    # The pole (row 0, +z) becomes the pupil: rotate +z onto -y (the gaze).
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    verts = unit * EYEBALL_RADIUS_M
    polar = np.arccos(np.clip(unit[:, 2], -1, 1))
    uv = np.column_stack([np.full(len(unit), 0.5), 1 - polar / np.pi])
    ob = _mesh(bpy, name, verts @ R.T, faces, uv)
    tex = _band(720, [(PUPIL_DEG / 180, (0.02, 0.02, 0.025)), (IRIS_DEG / 180, iris_rgb),
                      (1.0, (0.9, 0.88, 0.86))])
    mat = _material(bpy, name + "Mat", _image(bpy, name + "Tex", tex))
    mat.roughness, mat.specular_intensity = 0.03, 0.5           # a wet cornea: a small, sharp glint
    ob.data.materials.append(mat)
    ob.parent = parent
    ob.location = centre
    ob.rotation_mode = "XYZ"
    return ob


def _build_lid(bpy, name, centre, parent, skin_rgb):
    """The upper lid: the upper half of a shell a little larger than the eyeball, a lash line at its
    margin; it turns about the eye's horizontal axis."""
    unit, faces = _grid_sphere(48, 64)
    upper = unit[:, 2] >= -1e-9
    idx = np.full(len(unit), -1)
    idx[upper] = np.arange(upper.sum())
    faces = [tuple(idx[list(f)]) for f in faces if all(upper[list(f)])]
    verts = unit[upper] * (EYEBALL_RADIUS_M + 0.0004)          # inside the skin, just over the eyeball
    elev = np.arcsin(np.clip(unit[upper][:, 2], -1, 1))
    uv = np.column_stack([np.full(len(verts), 0.5), elev / (np.pi / 2)])
    ob = _mesh(bpy, name, verts, faces, uv)
    lashes = (0.08, 0.06, 0.05)
    tex = _band(64, [(0.9, skin_rgb), (1.0, lashes)])        # the last rows (elevation near 0) are lashes
    ob.data.materials.append(_material(bpy, name + "Mat", _image(bpy, name + "Tex", tex)))
    ob.parent = parent
    ob.location = centre
    ob.rotation_mode = "XYZ"
    return ob


def _build_socket(bpy, name, centre, parent, skin_rgb):
    """The eye's socket: a skin-coloured tube from the opening's rim in the skin back to the eyeball,
    so that a turned head shows flesh past the eyeball, not the head's hollow inside."""
    n = 64
    theta = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x = centre[0] + 1.03 * HOLE[0] * np.cos(theta)
    z = centre[2] + 1.03 * HOLE[1] * np.sin(theta)
    outer = np.column_stack([x, surface_y(x, z) + 0.0005, z])                # just behind the skin
    # Straight back (along the face's forward axis) to the eyeball: seen edge-on from the front.
    dx, dz = x - centre[0], z - centre[2]
    back = np.sqrt((EYEBALL_RADIUS_M + 0.0001) ** 2 - dx ** 2 - dz ** 2)
    inner = np.column_stack([x, centre[1] - back, z])
    verts = np.vstack([outer, inner]) - centre
    # Wound so that the normals face the opening's axis: the inside of the tube is what is seen.
    faces = [(i, n + i, n + (i + 1) % n, (i + 1) % n) for i in range(n)]
    ob = _mesh(bpy, name, verts, faces, np.full((2 * n, 2), 0.5))
    ob.data.materials.append(_flat(bpy, name + "Mat", tuple(0.8 * np.asarray(skin_rgb))))
    ob.parent = parent
    ob.location = centre
    return ob


def _build_mouth(bpy, parent):
    """The mouth's cavity: a dark hollow behind the slit, 2 mm behind the skin at its rim and 14 mm in
    its middle, wide enough for the open jaw."""
    xc, corners_half = _mouth_middle_and_half_width()
    half = corners_half + 0.005
    top = float(mouth_slit_z(np.array([xc - 0.99 * corners_half]))[0]) + 0.004
    bottom = float(mouth_slit_z(np.array([xc]))[0]) - 0.018
    xs, zs = np.linspace(xc - half, xc + half, 25), np.linspace(bottom, top, 17)
    X, Z = np.meshgrid(xs, zs)
    u, w = (X - xc) / half, (Z - 0.5 * (top + bottom)) / (0.5 * (top - bottom))
    depth = 0.002 + 0.012 * np.cos(0.5 * np.pi * u) * np.cos(0.5 * np.pi * w)
    verts = np.column_stack([X.ravel(), (surface_y(X, Z) + depth).ravel(), Z.ravel()])
    nx = len(xs)
    faces = [(r * nx + c, r * nx + c + 1, (r + 1) * nx + c + 1, (r + 1) * nx + c)
             for r in range(len(zs) - 1) for c in range(nx - 1)]
    ob = _mesh(bpy, "Mouth", verts, faces, np.full((len(verts), 2), 0.5))
    ob.data.polygons.foreach_set("use_smooth", [True] * len(faces))
    mat = _flat(bpy, "MouthMat", (0.25, 0.07, 0.08))
    mat.roughness, mat.metallic, mat.specular_intensity = 1.0, 1.0, 0.0   # no white studio highlight
    ob.data.materials.append(mat)
    ob.parent = parent
    return ob


def _tube(path: np.ndarray, radius: float, closed: bool, sides: int = 8):
    """Vertices and quads of a tube of ``radius`` along the points ``path`` (N, 3)."""
    n = len(path)
    verts, faces = [], []
    for i in range(n):
        ahead = path[(i + 1) % n] if closed or i < n - 1 else path[i]
        behind = path[i - 1] if closed or i > 0 else path[i]
        t = ahead - behind
        t = t / np.linalg.norm(t)
        a = np.cross(t, [0.0, 1.0, 0.0] if abs(t[1]) < 0.9 else [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(t, a)
        for j in range(sides):
            phi = 2 * np.pi * j / sides
            verts.append(path[i] + radius * (np.cos(phi) * a + np.sin(phi) * b))
    for i in range(n if closed else n - 1):
        i2 = (i + 1) % n
        for j in range(sides):
            j2 = (j + 1) % sides
            faces.append((i * sides + j, i * sides + j2, i2 * sides + j2, i2 * sides + j))
    return np.array(verts), faces


#: Glasses: lens half width and height, how far the frame stands in front of the skin at the eyes,
#: and the frame's (tube) radius, metres.
LENS = (0.025, 0.0175)
GLASSES_FRONT_M, FRAME_RADIUS_M = 0.013, 0.0016
#: The other style, ``glasses="thick"``: rectangular lenses with rounded corners (a superellipse of this
#: power) in a thick dark frame, its top bar just under the brows.
THICK_LENS, THICK_FRAME_RADIUS_M, THICK_POWER = (0.026, 0.016), 0.0035, 5.0


def _build_glasses(bpy, parent, style: str = "round"):
    """A dark frame (two rims, a bridge, temples going back to the ears) and, on each lens, two small
    bright reflections of a window; the lenses themselves are clear (not modelled). ``style``: "round"
    (thin round rims) or "thick" (:data:`THICK_LENS`)."""
    centres = eye_centres()
    y0 = float(surface_y(centres[0][0], centres[0][2])) - GLASSES_FRONT_M
    theta = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    thick = style == "thick"
    lens, radius = (THICK_LENS, THICK_FRAME_RADIUS_M) if thick else (LENS, FRAME_RADIUS_M)
    parts = []
    for e in centres:
        cx, cz = e[0] + np.sign(e[0]) * 0.003, e[2] - 0.002
        if thick:
            c, s = np.cos(theta), np.sin(theta)
            shape = np.sign(c) * np.abs(c) ** (2 / THICK_POWER), np.sign(s) * np.abs(s) ** (2 / THICK_POWER)
            rim = np.column_stack([cx + lens[0] * shape[0], np.full(72, y0), cz + 0.002 + lens[1] * shape[1]])
        else:
            rim = np.column_stack([cx + LENS[0] * np.cos(theta), np.full(72, y0),
                                   cz + LENS[1] * np.sin(theta) * (1 - 0.15 * (np.sin(theta) < 0))])
        parts.append(_tube(rim, radius, closed=True))
        outer = cx + np.sign(e[0]) * lens[0]
        temple = np.array([[outer, y0, cz + 0.006], [np.sign(e[0]) * 0.074, y0 + 0.02, cz + 0.006],
                           [np.sign(e[0]) * 0.079, 0.0, cz + 0.004]])
        parts.append(_tube(temple, radius, closed=False))
    inner = centres[0][0] + 0.003 - lens[0]
    bridge = np.array([[inner, y0, centres[0][2] + 0.004], [0.0, y0 - 0.003, centres[0][2] + 0.007],
                       [-inner, y0, centres[0][2] + 0.004]])
    parts.append(_tube(bridge, radius, closed=False))
    verts, faces, base = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces += [tuple(i + base for i in q) for q in f]
        base += len(v)
    v = np.vstack(verts)
    frame = _mesh(bpy, "Glasses", v, faces, np.full((len(v), 2), 0.5))
    frame.data.materials.append(_flat(bpy, "GlassesMat", (0.04, 0.035, 0.03)))
    frame.parent = parent
    # Reflections: flat bright ellipses just in front of each lens, upper outer and lower inner.
    disc = np.column_stack([np.cos(theta), np.zeros(72), np.sin(theta)])
    for i, e in enumerate(centres):
        cx, cz = e[0] + np.sign(e[0]) * 0.003, e[2] - 0.002
        for j, (dx, dz, a, b) in enumerate(((0.55, 0.45, 0.006, 0.0025), (-0.35, -0.5, 0.004, 0.0018))):
            centre = np.array([cx + np.sign(e[0]) * dx * LENS[0], y0 - 0.001, cz + dz * LENS[1]])
            pts = centre + disc * [a, 0, b]
            ob = _mesh(bpy, f"Glint_{i}{j}", np.vstack([centre, pts]),
                       [(0, 1 + k, 1 + (k + 1) % 72) for k in range(72)], np.full((73, 2), 0.5))
            ob.data.materials.append(_flat(bpy, f"GlintMat{i}{j}", (1.0, 1.0, 1.0)))
            ob.parent = parent
    return frame


def _build_tag(bpy, parent, marker_id: int = 3, centre=None, right=(1.0, 0.0, 0.0), quiet_px: int = 16,
               name: str = "Tag"):
    """A TAG_M tag (its black square) with a white quiet zone of ``quiet_px`` (the 80 px tag image has
    8 cells of 10 px: 36h11's 6 and its black border), upright, facing along ``right`` x z (default: on
    the forehead, facing the camera)."""
    tag = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11),
                                        marker_id, 80)
    quiet = quiet_px
    img = np.pad(tag, quiet, constant_values=255)
    side = TAG_M * img.shape[0] / tag.shape[0]
    if centre is None:
        centre = np.array([0.0, surface_y(0.0, TAG_Z - side / 2) - 0.002, TAG_Z])
    hs = side / 2
    u, up = np.asarray(right, float) * hs, np.array([0, 0, hs])
    c = np.asarray(centre, float)
    verts = np.array([c - u - up, c + u - up, c + u + up, c - u + up])
    uvs = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    ob = _mesh(bpy, name, verts, [(0, 1, 2, 3)], uvs)
    rgb = np.repeat(img[..., None] / 255.0, 3, axis=2)
    ob.data.materials.append(_material(bpy, f"{name}Mat", _image(bpy, f"{name}Tex", rgb)))
    mat = ob.active_material.node_tree.nodes.active
    mat.interpolation = "Closest"
    ob.parent = parent
    return ob


#: The head band of tags (``tag="band"``): ids left to right, the band's radius about a vertical axis
#: and the tags' spacing on it; the middle tag sits where the single tag does.
BAND_IDS, BAND_RADIUS_M, BAND_SPACING_DEG = (2, 3, 4), 0.075, 32.0


def band_tags() -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The band's tags: (id, centre (3,), right (3,)) each, head-local Blender metres."""
    front = np.array([0.0, surface_y(0.0, TAG_Z - 0.6 * TAG_M) - 0.002, TAG_Z])
    axis = front + [0, BAND_RADIUS_M, 0]
    out = []
    for k, marker_id in enumerate(BAND_IDS):
        a = np.deg2rad(BAND_SPACING_DEG * (k - (len(BAND_IDS) - 1) / 2))
        centre = axis + BAND_RADIUS_M * np.array([np.sin(a), -np.cos(a), 0.0])
        out.append((marker_id, centre, np.array([np.cos(a), np.sin(a), 0.0])))
    return out


def band_board() -> dict:
    """The band as a tag board file (``mocap2anim.tag_board``), written from the render's own geometry:
    each tag's black-square corners in the middle tag's OpenCV frame (x right, y up, z to the camera)."""
    tags = band_tags()
    origin = tags[len(tags) // 2][1]
    h = TAG_M / 2
    out = []
    for marker_id, centre, right in tags:
        up = np.array([0, 0, 1.0])
        corners = [centre - h * right + h * up, centre + h * right + h * up, centre + h * right - h * up,
                   centre - h * right - h * up]
        board = [[p[0] - origin[0], p[2] - origin[2], -(p[1] - origin[1])] for p in corners]
        out.append({"id": marker_id, "corners_m": board})
    return {"format": "mocap2anim.tag_board", "version": 1, "dictionary": "apriltag_36h11", "tags": out}


def _build_background(bpy, d: float = 1.6):
    """The photograph ``d`` metres from the camera, filling the view."""
    import skimage.data

    rgb = skimage.data.coffee().astype(np.float64) / 255.0
    hw = (W / 2) / FOCAL_PX * d * 1.15
    hh = hw * rgb.shape[0] / rgb.shape[1]
    verts = np.array([[-hw, d, -hh], [hw, d, -hh], [hw, d, hh], [-hw, d, hh]])
    ob = _mesh(bpy, "Background", verts, [(0, 1, 2, 3)], np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]))
    ob.data.materials.append(_material(bpy, "BgMat", _image(bpy, "BgTex", rgb)))
    return ob


def workbench(sc):
    """Render ``sc`` with Workbench, studio light and specular highlights, colours from the materials'
    image textures, W x H; returns it."""
    sc.render.engine = "BLENDER_WORKBENCH"
    sc.display.shading.light = "STUDIO"
    sc.display.shading.color_type = "TEXTURE"
    sc.display.shading.show_specular_highlight = True
    sc.view_settings.view_transform = "Standard"
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = W, H, 100
    return sc


def build_scene(bpy, markers: bool = True, tag: bool | str = True, glasses: bool | str = False,
                background_m: float = 1.6, iris: str = "brown", skin: str = "portrait"):
    """The whole scene; returns the objects the animation drives."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = workbench(bpy.context.scene)
    sc.display.render_aa = "8"
    sc.view_settings.exposure = 0.6
    sc.render.image_settings.file_format = "PNG"
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = 36.0
    cam_data.lens = FOCAL_PX / W * 36.0
    cam_data.clip_start = 0.05
    cam = bpy.data.objects.new("Camera", cam_data)
    sc.collection.objects.link(cam)
    cam.rotation_euler = (np.pi / 2, 0, 0)
    sc.camera = cam
    _build_background(bpy, background_m)
    head = _build_head(bpy, SKINS[skin])
    head.rotation_mode = "QUATERNION"
    skin_rgb = tuple(_portrait_rgb()[int(TEXTURE_EYES_PX[1] - 12), int(TEXTURE_EYES_PX[0] + 22)]
                     * SKINS[skin])
    objs = {"head": head, "eyes": [], "lids": [], "markers": {}}
    for i, c in enumerate(eye_centres()):
        side = "L" if i == 0 else "R"
        objs["eyes"].append(_build_eye(bpy, f"Eye_{side}", c, head, IRISES[iris]))
        objs["lids"].append(_build_lid(bpy, f"Lid_{side}", c, head, skin_rgb))
        _build_socket(bpy, f"Socket_{side}", c, head, skin_rgb)
    _build_mouth(bpy, head)
    if tag == "band":
        for marker_id, centre, right in band_tags():
            objs[f"tag{marker_id}"] = _build_tag(bpy, head, marker_id, centre, right, quiet_px=12,
                                                 name=f"Tag{marker_id}")
    elif tag:
        objs["tag"] = _build_tag(bpy, head)
    if glasses:
        _build_glasses(bpy, head, glasses if isinstance(glasses, str) else "round")
    if markers:
        unit, faces = _grid_sphere(10, 14)
        for fdp, colour in MARKER_COLOURS.items():
            ob = _mesh(bpy, f"Marker_{fdp}", unit * MARKER_RADIUS_M, faces, np.full((len(unit), 2), 0.5))
            ob.data.materials.append(_flat(bpy, f"M{fdp}", RGB[colour]))
            ob.parent = head
            objs["markers"][fdp] = ob
    return objs


def _pose(bpy, objs, perf: Performance, k: int):
    head = objs["head"]
    R = head_matrix(perf.head_rot_deg[k])
    from mathutils import Matrix

    head.matrix_world = Matrix.Translation(perf.head_pos_m[k]) @ Matrix(R.tolist()).to_4x4()
    for name, values in perf.shapes.items():
        head.data.shape_keys.key_blocks[name].value = float(values[k])
    E = eye_matrix(perf.gaze_deg[k])
    for eye in objs["eyes"]:
        eye.rotation_euler = Matrix(E.tolist()).to_euler("XYZ")
    margin = LID_OPEN_DEG + (LID_CLOSED_DEG - LID_OPEN_DEG) * perf.closure[k]
    for lid in objs["lids"]:
        lid.rotation_euler = (np.deg2rad(-margin), 0, 0)    # the shell's margin is at elevation 0
    moved = marker_points({s: float(v[k]) for s, v in perf.shapes.items()})
    for fdp, ob in objs["markers"].items():
        ob.location = moved[fdp]
    bpy.context.view_layer.update()


def _visible(bpy, world_point, target) -> bool:
    from mathutils import Vector

    dg = bpy.context.evaluated_depsgraph_get()
    p = Vector(world_point)
    d = p.length
    hit, loc, _, _, ob, _ = bpy.context.scene.ray_cast(dg, Vector((0, 0, 0)), p / d, distance=d + 0.01)
    return bool(hit and (ob.name == target or (loc - p).length < 1.5 * MARKER_RADIUS_M))


@dataclass
class Clip:
    video: Path
    truth: dict


def render_clip(folder: str | os.PathLike, perf: Performance | None = None, markers: bool = True,
                tag: bool | str = True, noise: float = 2.0, seed: int = 5, progress: bool = False,
                glasses: bool | str = False, background_m: float = 1.6, iris: str = "brown",
                skin: str = "portrait") -> Clip:
    """Render ``perf`` into ``folder/clip.mp4`` with ``folder/truth.json``; returns the clip."""
    import bpy

    from mocap2anim.axes import quat_from_matrix
    from mocap2anim.frames import write_video

    perf = perf or performance()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    objs = build_scene(bpy, markers=markers, tag=tag, glasses=glasses, background_m=background_m, iris=iris,
                       skin=skin)
    rng = np.random.default_rng(seed)
    still = folder / "frame.png"
    bpy.context.scene.render.filepath = str(still)
    frames, truth = [], {k: [] for k in ("head_quat_wxyz", "head_t_m", "markers_px", "markers_visible",
                                         "markers_head_m", "pupils_left_px", "pupils_right_px")}
    centres = eye_centres()
    for k in range(len(perf.time_s)):
        _pose(bpy, objs, perf, k)
        bpy.ops.render.render(write_still=True)
        img = cv2.imread(str(still)).astype(np.float64)
        frames.append(np.clip(img + rng.normal(0, noise, img.shape), 0, 255).astype(np.uint8))
        R = head_matrix(perf.head_rot_deg[k])
        pos = perf.head_pos_m[k]
        truth["head_quat_wxyz"].append(quat_from_matrix(BLENDER_TO_CV @ R @ BLENDER_TO_CV.T).tolist())
        truth["head_t_m"].append((BLENDER_TO_CV @ pos).tolist())
        moved = marker_points({s: float(v[k]) for s, v in perf.shapes.items()})
        pts = {f: R @ p + pos for f, p in moved.items() if f in MARKER_COLOURS}
        truth["markers_head_m"].append([moved[f].tolist() for f in MARKER_COLOURS])
        truth["markers_px"].append([project(pts[f]).tolist() for f in MARKER_COLOURS])
        truth["markers_visible"].append([_visible(bpy, pts[f], f"Marker_{f}") if markers else False
                                         for f in MARKER_COLOURS])
        E = eye_matrix(perf.gaze_deg[k])
        for side, c in zip(("left", "right"), centres):
            pupil = c + E @ np.array([0, -EYEBALL_RADIUS_M, 0])
            truth[f"pupils_{side}_px"].append(project(R @ pupil + pos).tolist())
        if progress:
            print(f"\rrendered {k + 1}/{len(perf.time_s)}", end="", flush=True)
    still.unlink(missing_ok=True)
    video = write_video(folder / "clip.mp4", frames, perf.time_s, fps=FPS, crf=18, force=True)
    truth.update({
        "format": "mocap2anim.render3d truth", "width": W, "height": H, "fps": FPS,
        "camera_matrix": camera_matrix().tolist(), "time_s": perf.time_s.tolist(),
        "head_rot_deg": perf.head_rot_deg.tolist(), "marker_fdps": list(MARKER_COLOURS),
        "marker_colours": [MARKER_COLOURS[f] for f in MARKER_COLOURS],
        "gaze_deg": perf.gaze_deg.tolist(), "closure": perf.closure.tolist(),
        "blink": (perf.closure >= 0.95).tolist(), "eyes_open": (perf.closure <= 0.2).tolist(),
        "shapes": {k: v.tolist() for k, v in perf.shapes.items()},
        "faps": {k: v.tolist() for k, v in truth_faps(perf).items()}, "fapus_m": fapus_m(),
        "tag_m": TAG_M, "tag_dict": "apriltag_36h11", "eyeball_radius_m": EYEBALL_RADIUS_M,
    })
    if tag == "band":
        truth["tag_board"] = band_board()
    (folder / "truth.json").write_text(json.dumps(truth))
    return Clip(video, truth)


def cached_clip(cache_root: str | os.PathLike, name: str, **kwargs) -> Clip:
    """:func:`render_clip` once per source version and arguments: reuse ``cache_root/name-<hash>``."""
    perf_kwargs = kwargs.pop("perf_kwargs", {})
    make = kwargs.pop("make", performance)
    key = hashlib.sha1(Path(__file__).read_bytes() + repr(sorted(kwargs.items())).encode()
                       + repr(sorted(perf_kwargs.items())).encode() + make.__name__.encode()).hexdigest()[:12]
    folder = Path(cache_root) / f"{name}-{key}"
    with cache_lock(folder):
        if (folder / "truth.json").exists() and (folder / "clip.mp4").exists():
            return Clip(folder / "clip.mp4", json.loads((folder / "truth.json").read_text()))
        return render_clip(folder, make(**perf_kwargs), **kwargs)


@contextmanager
def cache_lock(folder: Path):
    """Hold ``folder``'s lock meanwhile: test processes running side by side (pytest -n) render each
    cached clip once, the others waiting for it."""
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / f"{folder.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def write_layout(path: str | os.PathLike, name: str = "render3d: 11 coloured markers") -> Path:
    """The marker layout of the rendered performer (``mocap2anim.layout``), from its own neutral points."""
    pts = marker_points()
    es = 2 * EYE_X
    rows = [{"fdp": f, "colour": c,
             "neutral_xy": [round(float(pts[f][0] / es), 3), round(float((EYE_Z - pts[f][2]) / es), 3)]}
            for f, c in MARKER_COLOURS.items()]
    doc = {"format": "mocap2anim.layout", "name": name, "camera": "static", "mode": "colour",
           "max_area_px": 600, "markers": rows}
    Path(path).write_text(json.dumps(doc, indent=1))
    return Path(path)


def write_camera(path: str | os.PathLike) -> Path:
    """The render camera as a ``mocap2anim.camera`` file."""
    from mocap2anim.camera import Camera, save_camera

    K = camera_matrix()
    return save_camera(Camera(W, H, K[0, 0], K[1, 1], K[0, 2], K[1, 2]), path, force=True)
